"""Build the standalone FMUs: the three components as self-contained C
binaries, with nothing to install on the host (no Python, no numpy).

Each FMU's binary is the FMI 2.0 layer written once for all three
(native/fmi2.c), the instance (native/instance.c, component.c, instance_state.c: what
fmi.Component and the slaves do in Python), the kernels every FMU runs
(kernels.c, arm.c, setup.c, fast.c, noise.c, validate.c, fjr_math.c), and the
component's own tables generated here from its declaration: its variables
(:func:`fjr_fmu.fmu.description.c_source`), the variables its compiled step
reads and writes (kernels.h's ``_in_t``, ``_out_t``, by name), the inputs
its start outputs use, and its GUID. Binaries are compiled for every
platform whose compiler is present: ``linux64`` with the C compiler
(``$CC``, else ``cc``), ``win64`` with ``x86_64-w64-mingw32-gcc``.

The model description is the pythonfmu flavour's (:mod:`fjr_fmu.fmu.build`
derives it from the same declarations), with this flavour's GUID and
generation tool: the two flavours are one component to a host.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.etree import ElementTree as ET

from .. import native
from ..native import layout
from .build import BuildError, build_one, source_hash, write_archive
from .components import LOOP
from .description import c_source, rows
from .snapshot import guid

NATIVE = Path(native.__file__).parent
# the FMI layer, the instance and the parameter checks, on top of the kernels
# every FMU runs (native.SOURCES, but the co-simulation master's loop and
# its crash guard, which is POSIX)
SOURCES = ("fmi2.c", "fmi2_states.c", "instance.c", "instance_variables.c", "component.c",
           "component_step.c", "instance_state.c", "validate.c", "validate_text.c",
           "validate_classes.c") + tuple(
    p.name for p in native.SOURCES if p.name not in ("master.c", "guard.c"))
FLAGS = ["-shared", "-O2", "-ffp-contract=off", "-std=c99", "-Wall", "-Werror"]
# platform -> (compiler, its Debian package, binary suffix, flags, libraries)
PLATFORMS = {
    "linux64": (os.environ.get("CC", "cc"), "gcc", ".so",
                ["-fPIC", "-fvisibility=hidden", "-D_POSIX_C_SOURCE=200809L"], ["-lm"]),
    "win64": ("x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64", ".dll",
              ["-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-Wl,--no-insert-timestamp"], []),
}
GENERATION_TOOL = "fjr-cosim standalone (C)"


def standalone_guid(identifier: str) -> str:
    return guid(f"{identifier}/standalone", source_hash())


def _c_number(x: float) -> str:
    return repr(float(x)) if x == x and abs(x) != float("inf") else ("INFINITY" if x > 0 else "-INFINITY")


def io_source(declaration) -> str:
    """fjr_io and fjr_guid of one component (native/instance.h)."""
    from ..model.controller import COND_MAX
    from ..model.trajectory import S9_DERIVATIVES
    vr = {row.name: i for i, row in enumerate(rows(declaration))}

    def refs(names):
        return ", ".join(str(vr[n]) for n in names) or "0"

    ins = list(layout.slots(f"fjr_{declaration.name}_in_t"))
    outs = list(layout.slots(f"fjr_{declaration.name}_out_t"))
    for end, names, declared in (("in", ins, declaration.inputs), ("out", outs, declaration.outputs)):
        if sorted(names) != sorted(v.name for v in declared):
            raise BuildError(f"fjr_{declaration.name}_{end}_t of kernels.h does not name the "
                             f"{declaration.name}'s {end}puts: {', '.join(names)}")
    start = declaration.start_input_names()
    s9 = ",\n    ".join("{" + ", ".join(_c_number(a) for a in [0.0] * (10 - len(c)) + c) + "}"
                        for c in S9_DERIVATIVES[:5])
    return f"""
static const int in_vr[] = {{{refs(ins)}}};
static const int out_vr[] = {{{refs(outs)}}};
static const int start_vr[] = {{{refs(start)}}};
static const double s9[5][10] = {{
    {s9}}};
const fjr_io_t fjr_io = {{{len(ins)}, {len(outs)}, in_vr, out_vr, {len(start)}, start_vr, s9,
                          {_c_number(COND_MAX)}}};
const char fjr_guid[] = "{standalone_guid(declaration.identifier)}";
"""


def generated_source(declaration) -> str:
    """The component's generated C: its description and its io."""
    return c_source(declaration) + '\n#include "instance.h"\n' + io_source(declaration)


def compilers() -> dict[str, str]:
    """The platforms whose compiler is here -> compiler; a line for each that is not."""
    return {p: spec[0] for p, spec in PLATFORMS.items() if shutil.which(spec[0])}


def missing_platforms() -> list[str]:
    """One line per platform left out, naming the package that brings its compiler."""
    return [f"{p}: no {spec[0]} (Debian package {spec[1]}): left out"
            for p, spec in PLATFORMS.items() if not shutil.which(spec[0])]


def _compiler(platform: str):
    """(compiler, flags, suffix, libraries) of ``platform``; BuildError naming
    the package where its compiler is missing."""
    from ..model.sensors import BLOCK
    cc, package, suffix, flags, libs = PLATFORMS[platform]
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler {cc} for {platform} (apt-get install {package})")
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    return cc, [*FLAGS, *flags, f"-I{headers}", f"-I{NATIVE}", f"-DFJR_NOISE_BLOCK={BLOCK}"], suffix, libs


def _run(cmd: list[str], cwd: str, what: str) -> None:
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if done.returncode:
        raise BuildError(f"compiling {what} failed:\n{done.stderr.strip()}")


def compile_objects(platform: str, folder: Path) -> list[Path]:
    """SOURCES compiled for ``platform`` into ``folder``, once for the three
    FMUs (only their tables differ): the object files, in SOURCES' order."""
    cc, flags, _, _ = _compiler(platform)
    folder.mkdir(parents=True, exist_ok=True)
    _run([cc, "-c", *flags, *(str(NATIVE / s) for s in SOURCES)], str(folder),
         f"the standalone FMUs' C for {platform}")
    return [folder / f"{Path(s).stem}.o" for s in SOURCES]


def compile_binary(declaration, platform: str, objects: list[Path] | None = None) -> bytes:
    """The FMU binary of ``declaration`` for ``platform``: SOURCES (or their
    ``objects``, compile_objects) and its generated tables; a compile error
    is a BuildError with the compiler's message."""
    cc, flags, suffix, libs = _compiler(platform)
    with tempfile.TemporaryDirectory(prefix="fjr_standalone_") as tmp:
        generated = Path(tmp) / f"{declaration.identifier}_tables.c"
        generated.write_text(generated_source(declaration))
        out = Path(tmp) / f"{declaration.identifier}{suffix}"
        # the generated source by its name alone, from its folder: the same
        # sources give the same bytes (no temporary path in the binary)
        inputs = map(str, objects) if objects else (str(NATIVE / s) for s in SOURCES)
        _run([cc, *flags, *inputs, generated.name, "-o", out.name, *libs], tmp,
             f"the standalone {declaration.identifier} for {platform}")
        return out.read_bytes()


def model_description(pythonfmu_xml: bytes, identifier: str) -> bytes:
    """The pythonfmu flavour's model description with this flavour's GUID and tool."""
    root = ET.fromstring(pythonfmu_xml)
    root.set("guid", standalone_guid(identifier))
    root.set("generationTool", GENERATION_TOOL)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_one_standalone(declaration, dest: Path, platforms: list[str], descriptions: Path,
                         binary=compile_binary) -> Path:
    """``declaration``'s FMU in ``dest``; ``binary(declaration, platform)``
    gives its binaries (compile_binary, or a compile already under way)."""
    with zipfile.ZipFile(build_one(declaration.identifier, descriptions)) as z:
        xml = z.read("modelDescription.xml")
    entries = {"modelDescription.xml": model_description(xml, declaration.identifier)}
    for platform in platforms:
        suffix = PLATFORMS[platform][2]
        entries[f"binaries/{platform}/{declaration.identifier}{suffix}"] = \
            binary(declaration, platform)
    target = dest / f"{declaration.identifier}.fmu"
    write_archive(entries, target)
    return target


def build_all_standalone(dest: str | Path = "build/standalone", progress=None,
                         notice=None) -> list[Path]:
    """FjrPlant.fmu, FjrEstimator.fmu, FjrController.fmu as standalone FMUs in
    ``dest``, for every platform whose compiler is here: ``notice(line)``
    for each platform left out, ``progress(path)`` after each FMU is written."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    platforms = list(compilers())
    if "linux64" not in platforms:
        raise BuildError(f"no C compiler ({PLATFORMS['linux64'][0]}) found: apt-get install gcc")
    for line in missing_platforms():
        if notice:
            notice(line)
    built = []
    # the compilers run side by side in processes: the shared C once per
    # platform, then each FMU's tables and link; meanwhile, in this process,
    # the pythonfmu builds that give the model descriptions, one after another
    with tempfile.TemporaryDirectory(prefix="fjr_descriptions_") as tmp, \
            ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        objects = {p: pool.submit(compile_objects, p, Path(tmp) / p) for p in platforms}
        compiling = {(d.identifier, p): pool.submit(lambda d, p: compile_binary(
                         d, p, objects[p].result()), d, p) for d in LOOP for p in platforms}

        def binary(declaration, platform):
            return compiling[declaration.identifier, platform].result()
        for d in LOOP:
            built.append(build_one_standalone(d, dest, platforms, Path(tmp), binary))
            if progress:
                progress(built[-1])
    return built
