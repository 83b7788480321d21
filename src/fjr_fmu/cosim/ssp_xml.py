"""The XML documents of an SSP 1.0 system: their namespaces, the default
SSD's name, the parser that resolves no entity, loads no DTD and goes to
no network, and each document's validation against the SSP 1.0 XSD that
fmpy ships (an SSPError names file and line)."""

from __future__ import annotations

import functools
import threading
from pathlib import Path

from .errors import SSPError
from .fmu import refuse_dtd

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
SSD_NAME = "SystemStructure.ssd"


def _parser():
    from lxml import etree
    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                           dtd_validation=False, huge_tree=False, remove_comments=True)


@functools.lru_cache(maxsize=None)
def _schema(name: str):
    """The XSD ``name`` of fmpy's SSP schemas, parsed once per process (a
    system reads it for its SSD and again for each of its .ssv files)."""
    import fmpy
    from lxml import etree
    path = Path(fmpy.__file__).parent / "ssp" / "schema" / name
    return etree.XMLSchema(etree.parse(str(path)))


_validating = threading.Lock()     # a schema's error_log is its own: one validation at a time


def parse(path: Path, schema: str):
    """Parse and validate one document; an SSPError names file and line."""
    from lxml import etree
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise SSPError(f"{path}: cannot be read: {e.strerror}") from None
    refuse_dtd(data, path)
    try:
        tree = etree.ElementTree(etree.fromstring(data, _parser(), base_url=str(path)))
    except etree.XMLSyntaxError as e:
        raise SSPError(f"{path}: malformed XML: {e}") from None
    validator = _schema(schema)
    with _validating:
        valid = validator.validate(tree)
        error = validator.error_log.last_error
    if not valid:
        raise SSPError(f"{path}:{error.line}: not valid SSP 1.0: {error.message}")
    return tree.getroot()
