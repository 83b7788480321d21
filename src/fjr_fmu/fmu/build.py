"""Build the three FMUs from the sources, reproducibly.

Each FMU carries its own copy of this package under a name that contains a
hash of the sources (``fjr_fmu_<hash>``) and a slave module named likewise,
so FMUs of different builds can share one Python process (pythonfmu loads
all of them into one interpreter) and none picks up an installed fjr_fmu.

pythonfmu writes the archive; this module then rewrites its
modelDescription.xml where pythonfmu falls short (engineering notes 9):
ModelStructure with the real output dependencies and the InitialUnknowns
FMI 2.0 requires, units with UnitDefinitions, a GUID derived from the
sources, no generation date; and it repacks the archive with sorted
entries and fixed timestamps, so the same sources give the same bytes.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .. import native
from .components import LOOP
from .declaration import interface_table as _interface_table

PACKAGE = Path(__file__).resolve().parents[1]                # fjr_fmu
SLAVES_DIR = PACKAGE.parents[1] / "fmus"
SLAVES = {d.identifier: d.script for d in LOOP}         # FMU -> its script in fmus/
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
SHIM = Path(__file__).resolve().with_name("shim") / "fjr_shim.c"
# what an FMU runs: the maths, the compiled maths and the FMI layer (not
# the co-simulation master nor the command line)
CARRIED = ("__init__.py", "model", "native", "fmu")


class BuildError(RuntimeError):
    pass


def source_hash() -> str:
    """Hash of everything an FMU runs: the package parts it carries, the
    shim and the slave scripts."""
    digest = hashlib.sha256()
    carried = sorted(p for name in CARRIED for p in ([PACKAGE / name] if name.endswith(".py")
                                                    else (PACKAGE / name).rglob("*"))
                     if p.suffix in (".py", ".c", ".h") and "__pycache__" not in p.parts)
    for path in carried + sorted(SLAVES_DIR.glob("*.py")):
        name = path.relative_to(PACKAGE if path.is_relative_to(PACKAGE) else SLAVES_DIR)
        digest.update(str(name).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]


def build_all(dest: str | Path = "build", progress=None) -> list[Path]:
    """Build FjrPlant.fmu, FjrEstimator.fmu, FjrController.fmu into ``dest``;
    ``progress(path)`` after each is written (a build takes seconds each)."""
    if not SLAVES_DIR.is_dir():
        raise BuildError(f"slave scripts not found in {SLAVES_DIR}: build from a source "
                         f"checkout (pip install -e .)")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    built = []
    for identifier in SLAVES:
        built.append(build_one(identifier, dest))
        if progress:
            progress(built[-1])
    return built


def _fmu_builder():
    """pythonfmu's FmuBuilder, with the installed pythonfmu's binaries. A
    pythonfmu FMU run in this process (fjr_fmu.run, then a build) puts the
    copy of pythonfmu it carries first on sys.path, and that copy has no
    binaries: its builder would write FMUs without any."""
    from pythonfmu import builder
    if not (builder.HERE / "resources" / "binaries").is_dir():
        from importlib.metadata import PackageNotFoundError, distribution
        try:
            installed = Path(distribution("pythonfmu").locate_file("pythonfmu"))
        except PackageNotFoundError:
            installed = None
        if installed is None or not (installed / "resources" / "binaries").is_dir():
            raise BuildError(f"pythonfmu here ({builder.HERE}) has no binaries to build "
                             f"FMUs with: pip install pythonfmu")
        builder.HERE = installed
    return builder.FmuBuilder


def build_one(identifier: str, dest: Path) -> Path:
    FmuBuilder = _fmu_builder()
    digest = source_hash()
    vendored = f"fjr_fmu_{digest}"
    with tempfile.TemporaryDirectory(prefix="fjr_build_") as tmp:
        tmp = Path(tmp)
        _copy_carried(tmp / vendored)
        script = tmp / f"{SLAVES[identifier]}_{digest}.py"
        source = (SLAVES_DIR / f"{SLAVES[identifier]}.py").read_text()
        script.write_text(re.sub(r"^(from|import) fjr_fmu\b", rf"\1 {vendored}", source, flags=re.M))
        raw = tmp / "out"
        FmuBuilder.build_FMU(script, dest=raw, project_files=[tmp / vendored],
                             needsExecutionTool=False, canGetAndSetFMUstate=True,
                             canSerializeFMUstate=True, canHandleVariableCommunicationStepSize=False)
        component = _slave_class(tmp, script, identifier)
        target = dest / f"{identifier}.fmu"
        _repack(raw / f"{identifier}.fmu", target, component, digest)
    return target


def _copy_carried(folder: Path) -> None:
    """The package parts an FMU runs, into ``folder`` (its vendored copy)."""
    folder.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "shim", "*.so")
    for name in CARRIED:
        if name.endswith(".py"):
            shutil.copy(PACKAGE / name, folder / name)
        else:
            shutil.copytree(PACKAGE / name, folder / name, ignore=ignore)


def _slave_class(tmp: Path, script: Path, identifier: str):
    import importlib.util
    import sys
    sys.path.insert(0, str(tmp))
    try:
        spec = importlib.util.spec_from_file_location(script.stem, script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return getattr(module, identifier)
    finally:
        # Forget the modules imported from the temporary folder: an FMU
        # loaded later in this process must import its own copy (which
        # also carries the compiled kernels), not find these in sys.modules.
        sys.path.remove(str(tmp))
        vendored = script.stem.replace(SLAVES[identifier], "fjr_fmu")
        for name in [n for n in sys.modules if n in (script.stem, vendored)
                     or n.startswith(vendored + ".")]:
            del sys.modules[name]


def _repack(raw: Path, target: Path, component, digest: str) -> None:
    with zipfile.ZipFile(raw) as zin:
        entries = {name: zin.read(name) for name in zin.namelist()}
    entries["modelDescription.xml"] = model_description(
        entries["modelDescription.xml"], component, digest)
    identifier = component.__name__
    linux = f"binaries/linux64/{identifier}.so"
    entries[f"binaries/linux64/{identifier}_pythonfmu.so"] = entries.pop(linux)
    entries[linux] = compile_shim(identifier, _status_vr(entries["modelDescription.xml"]))
    shipped = native.SHIPPED.relative_to(PACKAGE).as_posix()
    entries[f"resources/fjr_fmu_{digest}/{shipped}"] = compile_kernels()
    write_archive(entries, target)


def write_archive(entries: dict[str, bytes], target: Path) -> None:
    """An FMU archive of ``entries`` (name -> bytes): sorted, fixed dates and
    modes, so the same entries give the same bytes; written aside and renamed."""
    tmp_target = target.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp_target, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zout.writestr(info, entries[name])
    tmp_target.replace(target)


def model_description(xml: bytes, component, digest: str) -> bytes:
    """pythonfmu's modelDescription.xml, completed (see module doc)."""
    from .snapshot import guid
    root = ET.fromstring(xml)
    identifier = root.get("modelName")
    root.set("guid", guid(identifier, digest))
    root.attrib.pop("generationDateAndTime", None)
    root.set("description", component.description)
    _add_units(root, component.units())
    _add_default_experiment(root)
    _write_structure(root, component.declaration.start_input_names())
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _add_units(root, units: dict[str, str]) -> None:
    for sv in root.iter("ScalarVariable"):
        real = sv.find("Real")
        if real is not None and sv.get("name") in units:
            real.set("unit", units[sv.get("name")])
    definitions = ET.Element("UnitDefinitions")
    for unit in sorted(set(units.values())):
        ET.SubElement(definitions, "Unit", name=unit)
    children = list(root)
    position = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
    root.insert(position, definitions)


def _number(x: float) -> str:
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def _add_default_experiment(root) -> None:
    """The default scenario's task length and sample time (as in
    system.ssp), so a host that honours DefaultExperiment runs the task
    at the step the samplers accept."""
    from ..model.scenarios import DEFAULT, SCENARIOS
    default = SCENARIOS[DEFAULT]
    experiment = ET.Element("DefaultExperiment", startTime="0",
                            stopTime=_number(default.setup.task.duration),
                            stepSize=_number(default.sampling.h))
    children = [c.tag for c in root]
    later = [i for i, tag in enumerate(children) if tag in ("VendorAnnotations", "ModelVariables")]
    root.insert(later[0], experiment)


def _write_structure(root, start_inputs: list[str]) -> None:
    """Outputs depend on no input directly (they change only in doStep);
    in initialisation mode they are computed from the start values of
    ``start_inputs``."""
    variables = list(root.find("ModelVariables"))
    index = {sv.get("name"): i + 1 for i, sv in enumerate(variables)}
    outputs = [sv for sv in variables if sv.get("causality") == "output"]
    inputs = " ".join(str(index[name]) for name in start_inputs)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    out = ET.SubElement(structure, "Outputs")
    init = ET.SubElement(structure, "InitialUnknowns")
    for sv in outputs:
        ET.SubElement(out, "Unknown", index=str(index[sv.get("name")]), dependencies="")
        ET.SubElement(init, "Unknown", index=str(index[sv.get("name")]), dependencies=inputs)


def _status_vr(xml: bytes) -> int:
    from .fmi import STATUS
    sv = next(sv for sv in ET.fromstring(xml).iter("ScalarVariable") if sv.get("name") == STATUS)
    return int(sv.get("valueReference"))


def compile_shim(identifier: str, status_vr: int) -> bytes:
    """The linux64 binary: fjr_shim.c compiled with the system C compiler."""
    import os
    import subprocess
    import sysconfig

    import fmpy
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler ({cc}) found: the FMU binary is a small C shim "
                         f"(apt-get install gcc)")
    libpython = sysconfig.get_config_var("INSTSONAME")
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory(prefix="fjr_shim_") as tmp:
        out = Path(tmp) / f"{identifier}.so"
        cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-Werror", f"-I{headers}", f"-I{PACKAGE / 'native'}",
               f'-DLIBPYTHON="{libpython}"', f'-DREAL_LIB="{identifier}_pythonfmu.so"',
               f"-DSTATUS_VR={status_vr}", *map(str, sorted(SHIM.parent.glob("*.c"))), "-o",
               str(out), "-ldl"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode:
            raise BuildError(f"compiling the FMU shim failed: {done.stderr.strip()}")
        return out.read_bytes()


def compile_kernels() -> bytes:
    """kernels.c for linux64, which the FMU's package copy loads (native.py):
    compiled once for the same sources, flags and compiler (the three FMUs
    carry the same library)."""
    return _kernels(native.source_digest(), os.environ.get("CC", "cc"))


@functools.lru_cache(maxsize=1)
def _kernels(digest: str, cc: str) -> bytes:
    with tempfile.TemporaryDirectory(prefix="fjr_kernels_") as tmp:
        out = Path(tmp) / native.SHIPPED.name
        try:
            native.compile_to(out)
        except RuntimeError as e:
            raise BuildError(f"{e}: the FMUs carry their maths compiled (apt-get install gcc)") from None
        return out.read_bytes()


def slave_classes() -> dict[str, type]:
    """The three slave classes, imported from fmus/ against this package."""
    import importlib.util
    classes = {}
    for identifier, module in SLAVES.items():
        spec = importlib.util.spec_from_file_location(f"_fjr_slave_{module}", SLAVES_DIR / f"{module}.py")
        loaded = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(loaded)
        classes[identifier] = getattr(loaded, identifier)
    return classes


def interface_table() -> str:
    """The table (docs/fmus-in-other-tools.md) of FMU inputs and outputs, from the declarations."""
    return _interface_table(LOOP)
