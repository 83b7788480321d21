"""Read an SSP 1.0 system (``.ssp`` archive or unpacked folder) into a plain
configuration, as libcosim's ssp_loader does: the master never touches XML.

Read: components (FMUs), their connectors, connections with their linear
transformations, parameter bindings (.ssv files and inline
ssd:ParameterValues), the DefaultExperiment with the step size from the
OSP annotation. Every document is validated against the SSP 1.0 XSD that
fmpy ships; XML entities, DTDs and network access are refused; archive
members may not leave the extraction folder (the unpacking:
:mod:`fjr_fmu.cosim.fmu.unpack`).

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

import functools
import math
import os
import shutil
import stat
import tempfile
import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from .errors import SSPError, UsageError, did_you_mean
from .fmu import EXTRACT_LIMIT, check_depth, checked_members, extract, refuse_dtd

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
SSD_NAME = "SystemStructure.ssd"


class UnknownName(SSPError, UsageError):
    """A variable or parameter set the system does not have (exit code 2)."""


@dataclass
class Connector:
    name: str
    kind: str            # input, output, parameter, calculatedParameter, inout
    type: str | None     # Real, Integer, Boolean, String, or None (not given)


@dataclass
class ParameterSet:
    name: str | None
    values: dict[str, tuple[str, object]]   # parameter name -> (type, value)
    source: str = "inline"                  # the .ssv it came from


@dataclass
class Component:
    name: str
    source: Path
    connectors: dict[str, Connector]
    parameter_sets: list[ParameterSet]

    def values(self) -> dict[str, tuple[str, object]]:
        """What SSP 1.0 applies: every binding in document order, a later
        binding's value winning."""
        merged = {}
        for pset in self.parameter_sets:
            merged.update(pset.values)
        return merged

    def values_of(self, name: str) -> dict[str, tuple[str, object]]:
        """The values of the first binding whose parameter set is named
        ``name`` (the reading of older systems); none if it has no such set."""
        return next((s.values for s in self.parameter_sets if s.name == name), {})

    def conflicts(self) -> list[tuple[str, list[tuple[ParameterSet, object]]]]:
        """The variables several bindings set to different values, each with
        the bindings that set it and their values, in document order."""
        setters: dict[str, list[tuple[ParameterSet, object]]] = {}
        for pset in self.parameter_sets:
            for var, value in pset.values.items():
                setters.setdefault(var, []).append((pset, value))
        return [(var, found) for var, found in setters.items()
                if len({repr(v) for _, v in found}) > 1]


@dataclass
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class SystemConfig:
    name: str                                 # the variant's name (its SSD's name attribute)
    root: Path
    components: dict[str, Component]          # in the order the SSD lists them
    connections: list[Connection]
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None
    cleanup: list[Path] = field(default_factory=list)
    variants: dict[str, Path] = field(default_factory=dict)   # name -> SSD, the default first
    ssd: Path | None = None                   # the SSD this configuration was read from
    archive: Path | None = None               # the .ssp root was unpacked from (None: a folder)
    limit: float = EXTRACT_LIMIT              # what the archive may unpack to

    @property
    def default_variant(self) -> str:
        return next(iter(self.variants), self.name)

    def binding_names(self) -> list[str]:
        """The names of the parameter sets this variant's bindings carry."""
        names = []
        for c in self.components.values():
            names += [p.name for p in c.parameter_sets if p.name and p.name not in names]
        return names

    def parameter_set_names(self) -> list[str]:
        """The names --parameter-set takes: the variants, then the names of
        parameter sets in this variant's bindings (older systems)."""
        names = list(self.variants) or [self.name]
        return names + [n for n in self.binding_names() if n not in names]

    def merges(self, name: str | None) -> bool:
        """Whether ``name`` means this variant as SSP 1.0 reads it (all
        bindings), not one named parameter set of its bindings."""
        return name is None or name == self.name

    def parameters(self, name: str | None = None) -> dict[str, dict[str, tuple[str, object]]]:
        """Each component's parameter values: this variant's (``name`` None
        or this variant's name) by the SSP 1.0 rule, or, where ``name`` is
        no variant but names parameter sets of the bindings (an older
        system), the first binding of that name of each component."""
        if self.merges(name):
            return {c: comp.values() for c, comp in self.components.items()}
        if name in self.variants:
            raise SSPError(f"parameter set {name!r} is the variant {self.variants[name].name}, "
                           f"not the {self.ssd.name if self.ssd else 'SSD'} read: load the "
                           f"system with variant={name!r}")
        if name in self.binding_names():
            return {c: comp.values_of(name) for c, comp in self.components.items()}
        raise UnknownName(self.unknown(name))

    def unknown(self, name: str) -> str:
        """The message for a parameter set this system does not have."""
        variants = [f"{v} (default)" if v == self.default_variant else v
                    for v in (self.variants or [self.name])]
        others = [n for n in self.binding_names() if n not in self.variants]
        return (f"unknown parameter set {name!r}; the system's variants: {', '.join(variants)}"
                + (f"; parameter sets its bindings name: {', '.join(others)}" if others else "")
                + did_you_mean(name, list(self.variants or [self.name]) + others))

    def binding_conflicts(self) -> list[str]:
        """One line per component whose bindings set one variable to
        different values (SSP 1.0 applies them in order: the last wins)."""
        lines = []
        for cname, comp in self.components.items():
            found = comp.conflicts()
            if not found:
                continue
            var, setters = found[0]
            first = setters[0]
            other = next(s for s in setters if repr(s[1]) != repr(first[1]))
            named = first[0].name and len({p.name for p, _ in setters}) == len(setters)
            lines.append(f"component {cname!r}: {len(comp.parameter_sets)} parameter bindings "
                         f"set {len(found)} variable{'s' if len(found) != 1 else ''} to different "
                         f"values, e.g. {var} = {_setter(first)}, {_setter(other)}; SSP 1.0 "
                         f"applies them in order, the last one wins ({_setter(setters[-1])})"
                         + ("; --parameter-set NAME applies the sets named NAME alone"
                            if named else ""))
        return lines

    def read_variant(self, name: str) -> SystemConfig:
        """Another variant of the same system, from the same folder (which
        this configuration keeps and removes), what it references unpacked
        there first."""
        if name not in self.variants:
            raise UnknownName(self.unknown(name))
        if self.archive is not None:
            _extract_sources(self.archive, self.root, self.limit, self.variants[name])
        config = _read_ssd(self.root, self.variants, name)
        config.archive, config.limit = self.archive, self.limit
        return config

    def close(self) -> None:
        for path in self.cleanup:
            shutil.rmtree(path, ignore_errors=True)
        self.cleanup.clear()


def _setter(setter: tuple[ParameterSet, tuple[str, object]]) -> str:
    """A binding's value of a variable, and which binding it is."""
    pset, (_, value) = setter
    return f"{value!r} in {pset.name or pset.source}"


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


def _safe_extract(archive: Path, limit: float) -> Path:
    """The SSDs at the root of an .ssp (its variants), unpacked into a new
    temporary folder (what one of them references: :func:`_extract_sources`)."""
    target = Path(tempfile.mkdtemp(prefix="fjr_ssp_"))
    try:
        try:
            with zipfile.ZipFile(archive) as z:
                names = z.namelist()
            if SSD_NAME not in names:
                raise SSPError(f"{archive}: no {SSD_NAME} at the root of the archive")
            extract(archive, target, limit,
                    {PurePosixPath(n) for n in names if "/" not in n and n.endswith(".ssd")})
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise SSPError(f"{archive}: not an SSP archive (a zip file): {e}") from None
    except BaseException:
        shutil.rmtree(target, ignore_errors=True)
        raise
    return target


def _extract_sources(archive: Path, target: Path, limit: float, ssd: Path) -> None:
    """The files the SSD ``ssd`` references that are not unpacked into
    ``target`` yet (another variant's FMUs are), unpacked from ``archive``."""
    wanted = {m for m in _referenced(ssd) if not target.joinpath(*m.parts).exists()}
    try:
        extract(archive, target, limit, wanted)
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise SSPError(f"{archive}: not an SSP archive (a zip file): {e}") from None


def _referenced(ssd: Path) -> set[PurePosixPath]:
    """The files an SSD names as sources (components, parameter files),
    read without validation: what extraction needs; the full reading
    checks them."""
    from lxml import etree
    try:
        root = etree.fromstring(ssd.read_bytes(), _parser())
    except etree.XMLSyntaxError:
        return set()                           # the full reading reports it
    return {PurePosixPath(el.get("source")) for el in root.iter(f"{{{NS['ssd']}}}Component",
                                                                 f"{{{NS['ssd']}}}ParameterBinding")
            if el.get("source")}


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


def input_kind(path: Path) -> str:
    """"file" or "folder"; anything else (missing, a FIFO, a device) is
    refused without opening it."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise SSPError(f"{path}: no such file or folder") from None
    except OSError as e:
        raise SSPError(f"{path}: cannot be read: {e.strerror}") from None
    if stat.S_ISDIR(mode):
        return "folder"
    if not stat.S_ISREG(mode):
        raise SSPError(f"{path}: not a regular file or folder (a FIFO, device or socket)")
    return "file"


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
    config = SystemConfig(doc.get("name") or system.get("name"), root, components, connections,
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


def fmu_variable_names(fmu: Path, limit: float = EXTRACT_LIMIT) -> set[str]:
    """Variable names of an FMU, from its modelDescription.xml alone (none
    if it cannot be read within ``limit`` bytes: the run says why)."""
    from lxml import etree
    try:
        with zipfile.ZipFile(fmu) as z:
            checked_members(fmu, z, limit, {PurePosixPath("modelDescription.xml")})
            with z.open("modelDescription.xml") as md:
                data = md.read(int(limit) + 1)[:int(limit)]
        refuse_dtd(data, fmu)
        root = etree.fromstring(data, _parser())
    except (zipfile.BadZipFile, KeyError, OSError, etree.XMLSyntaxError, SSPError):
        return set()
    return {sv.get("name") for sv in root.iter("ScalarVariable")}
