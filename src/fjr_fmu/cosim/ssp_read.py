"""Read an SSP 1.0 system (``.ssp`` archive or unpacked folder) into a plain
configuration, as libcosim's ssp_loader does: the master never touches XML.

Read: components (FMUs), their connectors, connections with their linear
transformations, parameter bindings (.ssv files and inline
ssd:ParameterValues), the DefaultExperiment with the step size from the
OSP annotation. Every document is validated against the SSP 1.0 XSD that
fmpy ships; XML entities, DTDs and network access are refused
(:mod:`fjr_fmu.cosim.ssp_xml`); archive members may not leave the
extraction folder (:mod:`fjr_fmu.cosim.ssp_archive`, the unpacking:
:mod:`fjr_fmu.cosim.fmu.unpack`). The configuration read:
:mod:`fjr_fmu.cosim.ssp_config`.

Variants (SSP 1.0): every ``.ssd`` at the root of a system is a
variant of it, named by its ``name`` attribute; ``SystemStructure.ssd`` is
the default. One variant is read at a time. Its parameters are, for each
component, all its bindings applied in document order, a later binding's
value winning (SSP 1.0). Older systems selected one binding by the
name of its parameter set (fjr-cosim's system.ssp before issue 22 bound
every scenario in one SSD): a name that is no variant but names parameter
sets in the bindings still selects those (:meth:`SystemConfig.parameters`).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path, PurePosixPath

from .errors import SSPError
from .fmu import EXTRACT_LIMIT, check_depth, refuse_dtd
from .ssp_archive import _extract_sources, _safe_extract, input_kind
from .ssp_config import Component, Connection, Connector, ParameterSet, SystemConfig
from .ssp_xml import NS, SSD_NAME, _parser, parse


def load(path: str | Path, limit: float = EXTRACT_LIMIT, variant: str | None = None) -> SystemConfig:
    """The system in ``path`` (an .ssp archive or a folder holding the SSD;
    an archive unpacks to at most ``limit`` bytes): its variant named
    ``variant``, or the default one (SystemStructure.ssd) if it has no
    variant of that name (see :meth:`SystemConfig.parameters`)."""
    path = Path(path)
    archive = None if input_kind(path) == "folder" else path
    root = path if archive is None else _safe_extract(path, limit)
    try:
        variants = variant_files(root)
        name = variant if variant in variants else None
        if archive is not None:
            _extract_sources(archive, root, limit, variants[name] if name else root / SSD_NAME)
        config = _read_ssd(root, variants, name)
    except BaseException:
        if archive is not None:
            shutil.rmtree(root, ignore_errors=True)
        raise
    config.cleanup = [root] if archive is not None else []
    config.archive, config.limit = archive, limit
    return config


def variant_files(root: Path) -> dict[str, Path]:
    """The variants of the system in folder ``root``: each ``.ssd`` at the
    root, named by its ``name`` attribute (the file's stem where it has
    none), the default (SystemStructure.ssd) first, then by name."""
    default = root / SSD_NAME
    if not default.is_file():
        raise SSPError(f"{root}: no {SSD_NAME}")
    variants: dict[str, Path] = {}
    for path in [default] + sorted(p for p in root.glob("*.ssd") if p != default and p.is_file()):
        name = _variant_name(path)
        if name in variants:
            raise SSPError(f"{root}: two variants named {name!r}: {variants[name].name} and "
                           f"{path.name} (the name attribute of an SSD names its variant)")
        variants[name] = path
    first, *others = variants.items()
    return dict([first] + sorted(others))


def _variant_name(path: Path) -> str:
    """An SSD's name attribute, read without validation (the full reading
    of the variant checks it); the file's stem if it has none."""
    from lxml import etree
    try:
        data = path.read_bytes()
        refuse_dtd(data, path)
        return etree.fromstring(data, _parser()).get("name") or path.stem
    except (OSError, etree.XMLSyntaxError, SSPError):
        pass
    return path.stem


def _read_ssd(root: Path, variants: dict[str, Path], name: str | None) -> SystemConfig:
    """Variant ``name`` (None: the default) of the system in ``root``."""
    ssd_path = variants[name] if name is not None else root / SSD_NAME
    doc = parse(ssd_path, "SystemStructureDescription.xsd")
    system = doc.find("ssd:System", NS)
    elements = system.find("ssd:Elements", NS)
    components = {}
    for el in (elements if elements is not None else []):
        tag = el.tag.split("}")[1]
        if tag != "Component":
            raise SSPError(f"{ssd_path}:{el.sourceline}: nested ssd:{tag} "
                           f"{el.get('name')!r}: only FMU components are supported")
        if el.get("name") in components:
            raise SSPError(f"{ssd_path}:{el.sourceline}: two components named {el.get('name')!r}")
        components[el.get("name")] = _component(root, ssd_path, el)
    if not components:
        raise SSPError(f"{ssd_path}: the system has no components: nothing to run")
    connections = [_connection(c) for c in system.findall("ssd:Connections/ssd:Connection", NS)]
    # named as variant_files names it: an empty name is the file's stem
    config = SystemConfig(doc.get("name") or ssd_path.stem, root, components, connections,
                          variants=variants, ssd=ssd_path)
    _experiment(doc, config)
    return config


def _component(root: Path, ssd_path: Path, el) -> Component:
    kind = el.get("type", "application/x-fmu-sharedlibrary")
    if kind != "application/x-fmu-sharedlibrary":
        raise SSPError(f"{ssd_path}:{el.sourceline}: component {el.get('name')!r} has type "
                       f"{kind!r}: only FMUs are supported")
    connectors = {}
    for c in el.findall("ssd:Connectors/ssd:Connector", NS):
        types = [child.tag.split("}")[1] for child in c if child.tag.startswith(f"{{{NS['ssc']}}}")]
        connectors[c.get("name")] = Connector(c.get("name"), c.get("kind"), types[0] if types else None)
    sets = [_binding(root, ssd_path, b) for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)]
    return Component(el.get("name"), _resource(root, el.get("source"), ssd_path, el), connectors, sets)


def _resource(root: Path, source: str, ssd_path: Path, el) -> Path:
    name = PurePosixPath(source)
    if name.is_absolute() or ".." in name.parts or "://" in source:
        raise SSPError(f"{ssd_path}:{el.sourceline}: source {source!r} must be a relative "
                       f"path inside the system")
    check_depth(f"{ssd_path}:{el.sourceline}: source", source)
    return root / name


def _binding(root: Path, ssd_path: Path, b) -> ParameterSet:
    prefix = b.get("prefix", "")
    if b.get("source"):
        ssv_path = _resource(root, b.get("source"), ssd_path, b)
        if not ssv_path.is_file():
            raise SSPError(f"{ssd_path}:{b.sourceline}: parameter file {b.get('source')!r} is missing")
        pset = parse(ssv_path, "SystemStructureParameterValues.xsd")
    else:
        pset = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
        if pset is None:
            raise SSPError(f"{ssd_path}:{b.sourceline}: ParameterBinding with neither a "
                           f"source nor inline ParameterValues")
    values = {}
    source = b.get("source") or f"inline in {ssd_path.name}"
    for p in pset.findall("ssv:Parameters/ssv:Parameter", NS):
        value = next(iter(p))
        kind = value.tag.split("}")[1]
        raw = value.get("value")
        converted = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1"),
                     "String": str}.get(kind, str)(raw)
        values[prefix + p.get("name")] = (kind, converted)
    return ParameterSet(pset.get("name"), values, source)


def _connection(c) -> Connection:
    t = c.find("ssc:LinearTransformation", NS)
    return Connection(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                      c.get("endConnector"),
                      float(t.get("factor", 1.0)) if t is not None else 1.0,
                      float(t.get("offset", 0.0)) if t is not None else 0.0)


def _experiment(doc, config: SystemConfig) -> None:
    ex = doc.find("ssd:DefaultExperiment", NS)
    if ex is None:
        return
    config.start_time = float(ex.get("startTime", 0.0))
    config.stop_time = float(ex.get("stopTime")) if ex.get("stopTime") else None
    fixed = ex.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    if fixed is not None and fixed.get("baseStepSize") is not None:
        # Annotations are xs:any to the schema: check the number here.
        raw = fixed.get("baseStepSize")
        try:
            h = float(raw)
        except ValueError:
            h = math.nan
        if not (math.isfinite(h) and h > 0):
            raise SSPError(f"{config.ssd}:{fixed.sourceline}: osp:FixedStepAlgorithm "
                           f"baseStepSize={raw!r} is not a positive number of seconds")
        config.step_size = h

