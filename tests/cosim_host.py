"""Our own C co-simulation host (tests/c_host/cosim.c) from the tests:
compiled for linux64 (cc) or win64 (x86_64-w64-mingw32-gcc), a config
written for a set of unpacked FMUs (or from one of our SSP systems), run
natively with an empty environment or under wine, its CSV read back.

A missing mingw-w64 or wine makes the test that needs it skip, naming the
Debian package that brings it."""

from __future__ import annotations

import csv
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

HERE = Path(__file__).parent
SOURCE = HERE / "c_host" / "cosim.c"
C99 = ["-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Werror"]
PLATFORMS = {            # compiler, Debian package, flags, executable's suffix
    "linux64": ("cc", "gcc", [], ["-ldl", "-lm"], ""),
    # the C99 printf and strtod of mingw-w64 (msvcrt's "%.17g" is not exact);
    # libgcc linked in, so the .exe and .dll need no DLL of the compiler's
    "win64": ("x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64", ["-D__USE_MINGW_ANSI_STDIO=1"],
              ["-static-libgcc"], ".exe"),
}
WINE = ("wine", "wine64", "/usr/lib/wine/wine64")     # what Debian's wine / wine64 install
TIMEOUT = 600


def fmi_headers() -> Path:
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


def compiler(platform: str) -> str:
    """The C compiler for ``platform``. Without one a win64 test skips; a
    linux64 one fails, as the other C tests do (conftest.py): cc is a
    given of the project's machines."""
    cc, package = PLATFORMS[platform][:2]
    found = shutil.which(cc)
    if found is None:
        (pytest.skip if platform == "win64" else pytest.fail)(
            f"{platform} needs {cc}: apt-get install {package}")
    return found


def compile_c(platform: str, sources: list[Path], target: Path, shared: bool = False) -> Path:
    """C99 ``sources`` compiled for ``platform`` into ``target`` (a shared
    library if ``shared``), with the FMI 2.0 headers fmpy ships."""
    _, _, defines, libraries, _ = PLATFORMS[platform]
    kind = (["-shared"] + (["-fPIC"] if platform == "linux64" else [])) if shared else []
    target.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([compiler(platform), *C99, *defines, *kind, f"-I{fmi_headers()}",
                    *map(str, sources), "-o", str(target), *libraries], check=True)
    return target


def compile_host(platform: str, folder: Path) -> Path:
    """tests/c_host/cosim.c compiled for ``platform`` into ``folder``."""
    return compile_c(platform, [SOURCE], folder / f"cosim-{platform}{PLATFORMS[platform][4]}")


def wine() -> str:
    """The wine loader; the test skips if there is none."""
    for name in WINE:
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("win64 under wine needs wine: apt-get install wine64 wine")


def wine_prefix(folder: Path) -> dict[str, str]:
    """A fresh wine prefix in ``folder`` (made once: 10 - 30 s), as the
    environment the host runs in under wine."""
    env = {"WINEPREFIX": str(folder), "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml=",
           "HOME": str(folder.parent), "PATH": "/usr/bin:/bin"}
    done = subprocess.run([wine(), "wineboot", "--init"], env=env, capture_output=True, text=True,
                          timeout=TIMEOUT)
    if done.returncode != 0:
        pytest.fail(f"wineboot --init failed ({done.returncode}): {done.stderr[-2000:]}")
    return env


def end_wine(env: dict[str, str]) -> None:
    """The wineserver of this prefix (alone) told to end."""
    server = shutil.which("wineserver") or "/usr/lib/wine/wineserver64"
    if Path(server).exists():
        subprocess.run([server, "-k"], env=env, capture_output=True, timeout=60)


def windows_path(path: Path) -> str:
    """A Linux absolute path as wine's drive Z: shows it."""
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")


# --- the configuration -------------------------------------------------------

@dataclass
class Var:
    """One end of a connection, a start value or a column: component, value
    reference, type (Real, Integer, Boolean, String)."""

    fmu: str
    vr: int
    type: str


@dataclass
class Fmu:
    name: str
    folder: Path              # the unpacked FMU
    identifier: str           # its CoSimulation modelIdentifier
    guid: str


def unpacked_fmu(name: str, folder: Path) -> Fmu:
    """Component ``name`` of the unpacked FMU in ``folder``."""
    from fmpy import read_model_description
    md = read_model_description(str(folder))
    return Fmu(name, Path(folder), md.coSimulation.modelIdentifier, md.guid)


def value_text(type_: str, value) -> str:
    if type_ == "Real":
        return repr(float(value))          # the shortest text that reads back to the double
    if type_ == "Boolean":
        return "1" if value else "0"
    if type_ == "Integer":
        return str(int(value))
    if "\n" in str(value) or "\r" in str(value):
        raise ValueError(f"a String start value for the host must be one line: {value!r}")
    return str(value)


def config_text(fmus: list[Fmu], step: float, stop: float, platform: str = "linux64",
                starts: list[tuple[Var, object]] = (),
                links: list[tuple[Var, Var, float, float]] = (),
                records: list[tuple[Var, str]] = (), start: float = 0.0,
                order: list[str] | None = None, algorithm: str = "gauss-seidel") -> str:
    """The host's config (see cosim.c): ``links`` as (from, to, factor,
    offset), ``records`` as (variable, column name), paths as the host on
    ``platform`` sees them."""
    path = windows_path if platform == "win64" else lambda p: str(Path(p).resolve())
    lines = []
    for f in fmus:
        words = [f.name, path(f.folder), f.identifier, f.guid]
        if any(not w or any(c.isspace() for c in w) for w in words):
            raise ValueError(f"the host's config takes no blanks in names or paths: {words}")
        lines.append("fmu " + " ".join(words))
    lines += [f"set {v.fmu} {v.vr} {v.type} {value_text(v.type, x)}" for v, x in starts]
    for a, b, factor, offset in links:
        transformation = f" {factor!r} {offset!r}" if (factor, offset) != (1.0, 0.0) else ""
        lines.append(f"connect {a.fmu} {a.vr} {b.fmu} {b.vr} {a.type}{transformation}")
    lines += [f"record {v.fmu} {v.vr} {v.type} {column}" for v, column in records]
    lines += [f"start {start!r}", f"step {step!r}", f"stop {stop!r}", f"algorithm {algorithm}"]
    if order is not None:
        lines.append("order " + " ".join(order))
    return "\n".join(lines) + "\n"


# --- from an SSP system ----------------------------------------------------------

class _Component:
    """What the project's ordering functions need of a slave."""

    def __init__(self, name, md):
        from fjr_fmu.cosim.rules import feedthrough, start_dependencies
        self.name, self.direct, self.start = name, feedthrough(md), start_dependencies(md)

    def feedthrough(self):
        return self.direct

    def start_inputs(self):
        return self.start


def config_from_ssp(ssp: Path, folder: Path, platform: str = "linux64",
                    parameter_set: str | None = None, stop_time: float | None = None,
                    step_size: float | None = None, record: tuple[str, ...] = (),
                    algorithm: str = "gauss-seidel") -> tuple[str, list[str]]:
    """The host's config for one of our SSP systems (an .ssp or a folder),
    its FMUs unpacked into ``folder``/<component>, and its columns.

    Read by the project's SSP reader and checked by its rules: the SSD's
    connections with their transformations, the chosen parameter set's
    values (None: each component's first binding, as ``fjr-cosim run``),
    the DefaultExperiment's stop time and step (0.001 s if none), every
    connected output recorded and ``record`` (COMPONENT.VARIABLE) too, the
    connections in the order start values flow and the Gauss-Seidel order
    of the project's master (for the robot: estimator, controller, plant)."""
    from fmpy import read_model_description

    from fjr_fmu.cosim.algorithm import gauss_seidel_order, start_links
    from fjr_fmu.cosim.execution import DEFAULT_STEP
    from fjr_fmu.cosim.fmu import EXTRACT_LIMIT, extract
    from fjr_fmu.cosim.rules import check_connections
    from fjr_fmu.cosim.ssp_read import SSPError, load
    from fjr_fmu.cosim.transfer import Link

    system = load(ssp)
    try:
        fmus, mds = [], {}
        for name, comp in system.components.items():
            target = Path(folder) / name
            target.mkdir(parents=True)
            extract(comp.source, target, EXTRACT_LIMIT)
            fmus.append(unpacked_fmu(name, target))
            mds[name] = read_model_description(str(target))
        variables = {n: {v.name: v for v in md.modelVariables} for n, md in mds.items()}
        components = [_Component(n, md) for n, md in mds.items()]
        resolved, problems = check_connections(system, variables,
                                               {c.name: c.direct for c in components})
        if problems:
            raise SSPError(problems[0])
        index = {f.name: i for i, f in enumerate(fmus)}
        found = [Link(index[c.start_element], src.valueReference, index[c.end_element],
                      dst.valueReference, src.type, c.factor, c.offset, src.name, dst.name)
                 for c, src, dst in resolved]

        def var(i: int, name: str) -> Var:
            v = variables[fmus[i].name][name]
            return Var(fmus[i].name, v.valueReference, v.type)
        strings = [f"{fmus[k.source].name}.{k.source_name}" for k in found if k.type == "String"]
        if strings:
            raise SSPError(f"the C host passes no String: connection from {strings[0]}")
        links = [(var(k.source, k.source_name), var(k.target, k.target_name), k.factor, k.offset)
                 for k in start_links(components, found)]
        starts = []
        for f in fmus:
            for name, (_, value) in system.components[f.name].values_of(parameter_set).items():
                if name not in variables[f.name]:
                    raise SSPError(f"parameter set {parameter_set or 'default'}: component "
                                   f"{f.name!r} has no variable {name!r}")
                starts.append((var(index[f.name], name), value))
        wanted = [f"{fmus[k.source].name}.{k.source_name}" for k in found]
        records = []
        for item in dict.fromkeys(wanted + list(record)):
            comp, _, name = item.partition(".")
            if comp not in index or name not in variables[comp]:
                raise SSPError(f"cannot record {item!r}: no such component.variable")
            if variables[comp][name].type == "String":
                raise SSPError(f"cannot record {item!r}: a String, and the results hold numbers")
            records.append((var(index[comp], name), item))
        step = step_size or system.step_size or DEFAULT_STEP
        stop = stop_time if stop_time is not None else system.stop_time
        if stop is None:
            raise SSPError(f"{ssp}: the system gives no stop time: pass stop_time")
        order = [fmus[i].name for i in gauss_seidel_order(components, found)]
        text = config_text(fmus, step, stop, platform, starts, links, records,
                           system.start_time, order, algorithm)
    finally:
        system.close()
    return text, [column for _, column in records]


# --- a run ---------------------------------------------------------------------------

@dataclass
class Results:
    columns: list[str]        # time first
    rows: list[list[float]]
    text: bytes               # the CSV as the host wrote it

    def column(self, name: str) -> list[float]:
        j = self.columns.index(name)
        return [row[j] for row in self.rows]


def read_csv(path: Path) -> Results:
    text = Path(path).read_bytes()
    lines = text.decode().splitlines()
    columns = next(csv.reader(lines[:1]))
    rows = [[float(x) for x in line.split(",")] for line in lines[1:] if not line.startswith("#")]
    return Results(columns, rows, text)


def run(host: Path, config: str, folder: Path, platform: str = "linux64",
        env: dict[str, str] | None = None, wine_env: dict[str, str] | None = None,
        check: bool = True) -> tuple[subprocess.CompletedProcess, Results | None]:
    """The host run on ``config`` (text) in ``folder``: natively (linux64)
    with ``env`` (default: an empty environment, as ``env -i``: no python3
    on PATH) or under wine with ``wine_env`` (see :func:`wine_prefix`).
    The process and its results (None if it wrote no CSV); with ``check``
    a failed run fails the test with its stderr."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config").write_text(config)
    csv_path = folder / "results.csv"
    if platform == "win64":
        command = [wine(), str(host), windows_path(folder / "config"), windows_path(csv_path)]
        env = wine_env
    else:
        command = [str(host), str(folder / "config"), str(csv_path)]
        env = {} if env is None else env
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    if check and done.returncode != 0:
        pytest.fail(f"the host failed ({done.returncode}): {done.stderr[-3000:]}")
    return done, read_csv(csv_path) if csv_path.exists() else None


def run_system(host: Path, ssp: Path, folder: Path, platform: str = "linux64",
               env: dict[str, str] | None = None, wine_env: dict[str, str] | None = None,
               **options) -> Results:
    """One of our SSP systems run by the host (``options`` as
    :func:`config_from_ssp` takes them), in ``folder``: e.g. the standalone
    robot under wine, ``run_system(win_host, ssp, tmp, "win64", wine_env=...)``."""
    config, _ = config_from_ssp(ssp, folder / "fmus", platform, **options)
    return run(host, config, folder / "run", platform, env, wine_env)[1]
