"""Set-up time of the master: a whole fresh ``fjr-cosim run`` of the
default system and its parts, then the set-up against the number of
components.

**Fresh runs.** ``fjr-cosim run build/system.ssp`` in a new process each
time, the wall time from its start to its exit and its CPU time (user +
system, which the machine's other work changes less; medians of --runs):
with a cold cache of unpacked FMUs (emptied before each run), with a warm
one (used once before), and with ``FJR_NO_CACHE=1`` (as ``--no-cache``),
all in one ``$XDG_CACHE_HOME`` of the bench's (the host's CSV writer
compiles the kernels there once). Then the same runs again in a process
that times its own parts (medians; each part timed around the call that
does it): start and imports (the process's start up to the SSP's
loading), load (reading the SSP), extract (the FMUs unpacked or found in
the cache), instantiate (the rest of the set-up: model descriptions,
libraries, fmi2Instantiate, the plan), run (initialisation and the
steps), write (closing the results file) and exit (the return from main
to the process's end). The two kinds of run are interleaved, so the
machine's load falls on all alike; the last line gives the ratios.
``PYTHONDONTWRITEBYTECODE`` (the bench says whether it is set) makes
every run compile this package's own sources again; the FMUs' sources in
the cache are compiled when they are unpacked.

``--ref REF`` adds fresh runs of git revision REF's package (the same
FMUs, the same machine, interleaved). The floor is a fresh python that
only imports numpy, fmpy and lxml, which every run needs (the FMUs'
Python shares the process): what a run costs beyond it is ours.

**Set-up against the number of components.**
A chain of n trivial gains (TrivialGain from tests/trivial, direct
feedthrough: gain_i.y -> gain_i+1.u), listed in the SSD in reverse so the
Gauss-Seidel order has to be found, loaded with fjr_fmu.cosim.ssp_read and set
up by fjr_fmu.cosim.execution.Execution: the connection rules, the order, the
recorded variables and the transfer plan. What is not measured: the FMUs
are not unpacked or instantiated (10 000 copies of a pythonfmu FMU are 6.5
GB unpacked); every component shares one model description and a stub
instance. ``--ref REF`` sets up the same systems with the master.py of git
revision REF as well, in the same run (only up to --ref-max components:
it was cubic).

Run: python bench/set_up.py [--runs 9] [--ssp build/system.ssp] [--sizes 300 1000 3000 10000]
[--ref main] [--fresh-only]
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmpy import read_model_description

from fjr_fmu.cosim import execution as master
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.cosim.ssp_xml import NS

HERE = Path(__file__).resolve().parent


def chain_ssd(folder: Path, n: int) -> Path:
    comps = "".join(
        f'<ssd:Component name="g{i}" source="resources/TrivialGain.fmu"><ssd:Connectors>'
        f'<ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
        f'<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>'
        f'</ssd:Connectors></ssd:Component>' for i in reversed(range(n)))
    links = "".join(f'<ssd:Connection startElement="g{i}" startConnector="y" endElement="g{i + 1}" '
                    f'endConnector="u"/>' for i in range(n - 1))
    (folder / "SystemStructure.ssd").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>'
        f'<ssd:SystemStructureDescription xmlns:ssd="{NS["ssd"]}" xmlns:ssc="{NS["ssc"]}" '
        f'version="1.0" name="chain"><ssd:System name="s"><ssd:Elements>{comps}</ssd:Elements>'
        f'<ssd:Connections>{links}</ssd:Connections></ssd:System>'
        f'<ssd:DefaultExperiment startTime="0" stopTime="1"/></ssd:SystemStructureDescription>')
    return folder


class StubFMU:
    """What set-up needs of an instance: a component pointer and C functions."""

    component = None

    def __init__(self):
        self.dll = self

    def __getitem__(self, name):
        return ctypes.CFUNCTYPE(ctypes.c_int)(lambda: 0)


def setup_time(module, folder: Path, md) -> tuple[float, float]:
    """(loading the SSD, setting up the Execution) in seconds."""
    def instantiate(name, *args):
        slave = module.Slave(name, md, StubFMU(), str(folder / "none"),
                             {v.name: v for v in md.modelVariables})
        if hasattr(slave, "by_vr"):
            slave.by_vr = {(v.type, v.valueReference): v for v in md.modelVariables}
        return slave
    setattr(module, "instantiate" if hasattr(module, "instantiate") else "_instantiate", instantiate)
    module.Slave.close = lambda self: None
    t0 = time.perf_counter()
    config = load(folder)
    t1 = time.perf_counter()
    execution = module.Execution(config, step_size=0.01)
    t2 = time.perf_counter()
    assert [execution.slaves[i].name for i in execution.order[:3]] == ["g0", "g1", "g2"]
    execution.slaves = []                      # nothing to terminate
    return t1 - t0, t2 - t1


def master_at(ref: str):
    """The module of Execution at git revision ``ref``: its src/fjr_fmu as a
    package of another name (its own imports are relative), in the layout
    of that revision (fjr_fmu.master before the layers, cosim.execution
    after)."""
    folder = Path(tempfile.mkdtemp())
    tar = subprocess.run(["git", "archive", ref, "src/fjr_fmu"], cwd=HERE.parent,
                         capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=tar, check=True)
    (folder / "src" / "fjr_fmu").rename(folder / "fjr_fmu_ref")
    sys.path.insert(0, str(folder))
    for name in ("fjr_fmu_ref.cosim.execution", "fjr_fmu_ref.master"):
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError:
            continue
    raise SystemExit(f"{ref}: no master found")


# --- fresh runs -------------------------------------------------------------------

PARTS = ("start + imports", "load", "extract", "instantiate", "run", "write", "exit")

# Run in the child: fjr-cosim run with a clock around each part (the
# parent passes its clock at the spawn; time.time is one clock for both).
TIMED_RUN = """
import json, sys, time
spawned, report = float(sys.argv[1]), sys.argv[2]
parts = dict.fromkeys(("load", "extract", "instantiate", "run", "write"), 0.0)

def timed(owner, name, part, minus=()):
    real = getattr(owner, name)
    def wrapper(*args, **kw):
        before = {p: parts[p] for p in minus}
        t = time.perf_counter()
        try:
            return real(*args, **kw)
        finally:
            parts[part] += time.perf_counter() - t - sum(parts[p] - before[p] for p in minus)
    setattr(owner, name, wrapper)

def first_load(*args, **kw):
    parts.setdefault("start + imports", time.time() - spawned)
    return real_load(*args, **kw)

from fjr_fmu.app import cli
from fjr_fmu.cosim import execution, results, ssp_read
from fjr_fmu.cosim.fmu import cache as fmu_cache, load as slave
real_load = ssp_read.load
ssp_read.load = first_load
timed(ssp_read, "load", "load")
timed(fmu_cache, "checkout", "extract")
timed(slave, "_unpacked", "extract")
timed(execution.Execution, "__init__", "instantiate", minus=("extract",))
timed(execution.Execution, "run", "run")
for observer in (results.CSVObserver, results.MATObserver):
    timed(observer, "close", "write")
sys.argv[1:] = sys.argv[3:]
def ended():
    parts["ended"] = time.time()
    with open(report, "w") as f:
        json.dump(parts, f)
real_exit = cli.os._exit
cli.os._exit = lambda code: (ended(), real_exit(code))   # fjr-cosim's own exit after a run
cli.entry()
"""


def fresh_run(argv: list[str], env: dict, timed: bool, work: Path) -> dict[str, float]:
    """One fresh process running ``fjr-cosim <argv>``: its wall time and
    CPU time (user + system: what other work on the machine changes
    least), and its parts if ``timed``."""
    report = work / "parts.json"
    t0, spawned = time.perf_counter(), time.time()
    # python -m fjr_fmu: what the console script runs, and what --ref's older trees have too
    command = ([sys.executable, "-c", TIMED_RUN, repr(spawned), str(report)] if timed
               else [sys.executable, "-m", "fjr_fmu"]) + argv
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall, ended = time.perf_counter() - t0, time.time()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(command[:1] + argv)} failed ({proc.returncode})")
    if not timed:
        return {"whole": wall, "cpu": usage.ru_utime + usage.ru_stime}
    parts = json.loads(report.read_text())
    parts["exit"] = ended - parts.pop("ended")
    return parts | {"whole": wall}


def fresh_runs(ssp: Path, runs: int, ref: str | None) -> None:
    work = Path(tempfile.mkdtemp(prefix="fjr_bench_"))
    argv = ["run", str(ssp), "-o", str(work / "r.csv")]
    warm = work / "warm"
    base = {k: v for k, v in os.environ.items() if k != "FJR_NO_CACHE"} | {"XDG_CACHE_HOME": str(warm)}

    def cold(i):
        shutil.rmtree(warm / "fjr-cosim" / "fmus", ignore_errors=True)
        return base
    cases = {"cold cache": cold, "warm cache": lambda i: base,
             "--no-cache": lambda i: base | {"FJR_NO_CACHE": "1"}}
    timed = set(cases)
    if ref:                                   # that revision's package first on the path
        cases[ref] = lambda i: base | {"PYTHONPATH": str(source_at(ref, work))}
    print(f"fresh fjr-cosim run {ssp}, median of {runs} (s); PYTHONDONTWRITEBYTECODE "
          f"{'set' if os.environ.get('PYTHONDONTWRITEBYTECODE') else 'not set'}")
    fresh_run(argv, base, False, work)               # fills the warm cache
    whole = {name: [] for name in cases}
    cpu = {name: [] for name in cases}
    parts = {name: [] for name in timed}
    floor = []
    for i in range(runs):                  # interleaved: the machine's load falls on all alike
        floor.append(_floor(base))
        for name, env in cases.items():
            untimed = fresh_run(argv, env(i), False, work)
            whole[name].append(untimed["whole"])
            cpu[name].append(untimed["cpu"])
            if name in timed:
                parts[name].append(fresh_run(argv, env(i), True, work))
    print(f"{'':12s}  {'whole':>7s}  {'CPU':>7s}  "
          + "  ".join(f"{p:>{max(7, len(p))}s}" for p in PARTS) + "  whole (timed)")
    medians = {name: statistics.median(w) for name, w in whole.items()}
    cpus = {name: statistics.median(c) for name, c in cpu.items()}
    for name in cases:
        line = f"{name:12s}  {medians[name]:7.3f}  {cpus[name]:7.3f}"
        if name in timed:
            median = {p: statistics.median(r[p] for r in parts[name]) for p in PARTS + ("whole",)}
            line += "  " + "  ".join(f"{median[p]:{max(7, len(p))}.3f}" for p in PARTS)
            line += f"  {median['whole']:13.3f}"
        print(line)
    print(f"the floor: python importing {', '.join(FLOOR)} (what every run needs): "
          f"{statistics.median(floor):.3f}; warm cache - floor: "
          f"{medians['warm cache'] - statistics.median(floor):.3f}")
    for what, m in (("whole", medians), ("CPU", cpus)):
        print(f"{what}, warm cache / --no-cache: {m['warm cache'] / m['--no-cache']:.2f}; "
              f"cold cache / --no-cache: {m['cold cache'] / m['--no-cache']:.2f}"
              + (f"; warm cache / {ref}: {m['warm cache'] / m[ref]:.2f}" if ref else ""))
    shutil.rmtree(work, ignore_errors=True)


FLOOR = ("numpy", "fmpy", "fmpy.fmi2", "lxml.etree")


def _floor(env: dict) -> float:
    """Wall time of a fresh python that only imports FLOOR: what the host
    (and the FMUs' Python, which shares the process) cannot do without."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", f"import {', '.join(FLOOR)}"], env=env, check=True)
    return time.perf_counter() - t0


def source_at(ref: str, work: Path) -> Path:
    """src/ of git revision ``ref``, unpacked once into ``work``."""
    folder = work / "ref"
    if not folder.exists():
        tar = subprocess.run(["git", "archive", ref, "src"], cwd=HERE.parent,
                             capture_output=True, check=True).stdout
        folder.mkdir()
        subprocess.run(["tar", "-x", "-C", str(folder)], input=tar, check=True)
    return folder / "src"


# --- set-up against the number of components ----------------------------------------

def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=9, help="fresh runs per case (median)")
    parser.add_argument("--ssp", type=Path, default=HERE.parent / "build" / "system.ssp")
    parser.add_argument("--fresh-only", action="store_true", help="only the fresh runs")
    parser.add_argument("--sizes", type=int, nargs="+", default=[300, 1000, 3000, 10000])
    parser.add_argument("--ref", help="also time this git revision: its fresh runs, its set-up")
    parser.add_argument("--ref-max", type=int, default=300)
    args = parser.parse_args()
    fresh_runs(args.ssp, args.runs, args.ref)
    if args.fresh_only:
        return
    chain(args)


def chain(args) -> None:
    from pythonfmu.builder import FmuBuilder
    work = Path(tempfile.mkdtemp())
    fmu = FmuBuilder.build_FMU(HERE.parent / "tests" / "trivial" / "trivial_gain.py", dest=work)
    md = read_model_description(str(fmu))
    old = master_at(args.ref) if args.ref else None
    print("components  load SSD (s)  set-up (s)  set-up per component (us)"
          + (f"  set-up at {args.ref} (s)" if old else ""))
    for n in args.sizes:
        folder = work / f"chain{n}"
        (folder / "resources").mkdir(parents=True)
        chain_ssd(folder, n)
        load_s, setup_s = setup_time(master, folder, md)
        line = f"{n:10d}  {load_s:12.3f}  {setup_s:10.3f}  {1e6 * setup_s / n:25.1f}"
        if old and n <= args.ref_max:
            line += f"  {setup_time(old, folder, md)[1]:10.3f}"
        print(line, flush=True)


if __name__ == "__main__":
    sys.exit(main())
