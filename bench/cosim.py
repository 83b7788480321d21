"""Speed of the whole loop: fjr-cosim (three FMUs, the compiled loop and the
Python one) against libcosim, pinned to one CPU and not.

For the 3 s exp2 task at 1 ms. Each measurement runs in a child process,
once as it is and once under ``taskset -c 0`` (the fair comparison:
libcosim steps on a worker thread that hands each step over to the host's
thread, which costs a kernel round trip when they sit on two CPUs), all in
one run of this script so the ratios hold on a noisy machine. Each figure
is the best of --repeat runs. fjr-cosim records what ``fjr-cosim run``
records (the robot's signals) into a CSV and the run summary, as the
command does; libcosim runs with no observer, and with a time-series
observer of the same columns. The FMUs' own doStep time is what the
compiled loop measures around the fmi2DoStep calls alone (clock_gettime
inside master.c). ``--scaling`` adds how wall time and peak memory grow
with the stop time (each a fresh ``fjr-cosim run`` process) and with the
number of recorded variables.

Run: python bench/cosim.py [--repeat N] [--scaling]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fjr_fmu.app.summary import RobotSummary
from fjr_fmu.app.system import build_system
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.results import CSVObserver, Fanout
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.fmu.components import DIAGNOSTICS

T_TASK = 3.0
STEPS = round(T_TASK / 1e-3)


def fjr_cosim(ssp: Path, out: Path, loop="compiled", record=tuple(DIAGNOSTICS), timed=False):
    """(set-up s, run s, parts or None, columns) of one run recorded as
    ``fjr-cosim run`` records it: the CSV and the summary. ``timed``: the
    parts in seconds, the feeds, doSteps and reads inside the compiled loop,
    the initialisation and the compiled loop's calls (the stepping) as a
    whole."""
    t0 = time.perf_counter()
    config = load(ssp)
    execution = Execution(config, record=record, loop=loop)
    observer = Fanout(CSVObserver(out, execution.columns()), RobotSummary(execution.columns()))
    clocks = {"initialise": 0.0, "stepping": 0.0}
    if timed:
        spent = execution.compiled.time_calls()
        execution.initialise = _clocked(execution.initialise, clocks, "initialise")
        execution.compiled.steps = _clocked(execution.compiled.steps, clocks, "stepping")
    t1 = time.perf_counter()
    execution.run(observer)
    observer.observers[0].close()
    t2 = time.perf_counter()
    columns = execution.columns()
    execution.close()
    config.close()
    parts = dict(zip(("feed", "doStep", "read"), spent.tolist()), **clocks) if timed else None
    return t1 - t0, t2 - t1, parts, columns


def _clocked(fn, clocks: dict, name: str):
    """``fn``, its wall time summed into clocks[name]."""
    def clocked(*args):
        t = time.perf_counter()
        try:
            return fn(*args)
        finally:
            clocks[name] += time.perf_counter() - t
    return clocked


def libcosim(ssp: Path, columns: list[str]) -> tuple[float, float, float]:
    """(set-up s, run without observer s, run recording ``columns`` s)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    t0 = time.perf_counter()
    bare = CosimExecution.from_ssp_file(ssp_path=str(ssp))
    t1 = time.perf_counter()
    bare.simulate_until(target_time=int(T_TASK * 1e9))
    t2 = time.perf_counter()
    observed = CosimExecution.from_ssp_file(ssp_path=str(ssp))
    observer = CosimObserver.create_time_series()
    observed.add_observer(observer)
    index = {s.name.decode(): s.index for s in observed.slave_infos()}
    refs = {n: {v.name.decode(): v.reference for v in observed.slave_variables(i)}
            for n, i in index.items()}
    for column in columns[1:]:
        component, variable = column.split(".", 1)
        observer.start_time_series(index[component], value_reference=refs[component][variable],
                                   variable_type=CosimVariableType.REAL)
    t3 = time.perf_counter()
    observed.simulate_until(target_time=int(T_TASK * 1e9))
    t4 = time.perf_counter()
    return t1 - t0, t2 - t1, t4 - t3


def child(ssp: Path, repeat: int) -> dict:
    """Every figure of one process, each the best of ``repeat``."""
    work = Path(tempfile.mkdtemp(prefix="fjr_bench_child_"))
    runs = []
    try:
        for _ in range(repeat):
            setup, run, _, columns = fjr_cosim(ssp, work / "r.csv")
            _, python, _, _ = fjr_cosim(ssp, work / "p.csv", loop="python")
            _, timed, parts, _ = fjr_cosim(ssp, work / "t.csv", timed=True)
            lc = libcosim(ssp, columns) if _has_libcosim() else (float("nan"),) * 3
            runs.append(dict(setup=setup, run=run, python=python, timed=timed, **parts,
                             lc_setup=lc[0], lc_bare=lc[1], lc_observed=lc[2]))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    best = {key: min(r[key] for r in runs) for key in runs[0]}
    best["columns"] = len(columns) - 1
    return best


def _has_libcosim() -> bool:
    import importlib.util
    return importlib.util.find_spec("libcosimpy") is not None


def measured(ssp: Path, repeat: int, pinned: bool) -> dict:
    command = [sys.executable, __file__, "--child", str(ssp), "--repeat", str(repeat)]
    if pinned:
        command = ["taskset", "-c", "0"] + command
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.splitlines()[-1])


def report(figures: dict[str, dict]) -> None:
    names = list(figures)
    print(f"exp2, {T_TASK:g} s at 1 ms ({STEPS} steps), "
          f"{figures[names[0]]['columns']} recorded variables; best of the repeats")
    print(f"{'':38s}" + "".join(f"{n:>22s}" for n in names))

    def line(label, fn):
        print(f"  {label:36s}" + "".join(f"{fn(f):>22s}" for f in figures.values()))
    us = lambda s: f"{s:.3f} s {1e6 * s / STEPS:5.1f} us"   # noqa: E731
    line("fjr-cosim run, compiled loop", lambda f: us(f["run"]))
    line("fjr-cosim run, Python loop", lambda f: us(f["python"]))
    with_libcosim = all(f["lc_bare"] == f["lc_bare"] for f in figures.values())   # not nan
    if with_libcosim:
        line("libcosim, no observer", lambda f: us(f["lc_bare"]))
        line("libcosim, same columns observed", lambda f: us(f["lc_observed"]))
        line("fjr-cosim / libcosim (no observer)", lambda f: f"{f['run'] / f['lc_bare']:.2f}")
        line("fjr-cosim / libcosim (observed)", lambda f: f"{f['run'] / f['lc_observed']:.2f}")
    else:
        print("  libcosim: not measured (libcosimpy is not installed: pip install libcosimpy)")
    line("real-time factor", lambda f: f"{T_TASK / f['run']:.0f}")
    line("the FMUs' own doSteps", lambda f: us(f["doStep"]))
    line("  fmi2SetReal, fmi2GetReal", lambda f: us(f["feed"] + f["read"]))
    line("  initialisation", lambda f: us(f["initialise"]))
    line("  the compiled loop's calls", lambda f: us(f["stepping"]))
    line("the compiled loop / the FMUs' doSteps", lambda f: f"{f['stepping'] / f['doStep']:.2f}")
    line("run / the FMUs' doSteps", lambda f: f"{f['run'] / f['doStep']:.2f}")
    line("set-up: load, extract, instantiate", lambda f: f"{f['setup']:.3f} s")
    if with_libcosim:
        line("libcosim set-up", lambda f: f"{f['lc_setup']:.3f} s")
    print("targets: fjr-cosim / libcosim <= 1.0 pinned and ahead unpinned; real-time factor "
          ">= 80; within 1.5x of the FMUs' doSteps")


def peak_rss_run(ssp: Path, stop: float, out: Path, extra=()) -> tuple[float, float]:
    """(wall s, peak RSS MiB) of ``fjr-cosim run`` in a fresh process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(ssp), "--stop-time",
                             str(stop), "-o", str(out), *extra], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise RuntimeError(f"fjr-cosim run --stop-time {stop} failed ({status})")
    return wall, usage.ru_maxrss / 1024


def scaling(ssp: Path, work: Path) -> None:
    print("stop time (fresh process each): wall s, peak RSS MiB, us per step")
    for stop in (3.0, 30.0, 300.0):
        wall, rss = peak_rss_run(ssp, stop, work / "s.csv")
        print(f"  {stop:6g} s  {wall:8.2f}  {rss:7.1f}  {1e6 * wall / (stop / 1e-3):7.1f}")
    print("recorded variables (3 s): columns, run s")
    everything = [f"{c}.{v}" for c, comp in load(ssp).components.items() for v in comp.connectors]
    for names in ((), tuple(DIAGNOSTICS), tuple(dict.fromkeys(DIAGNOSTICS + everything))):
        _, run, _, columns = fjr_cosim(ssp, work / "c.csv", record=names)
        print(f"  {len(columns) - 1:4d}  {run:.3f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scaling", action="store_true", help="also stop time 3/30/300 s, columns")
    parser.add_argument("--repeat", type=int, default=5, help="best of N for each figure")
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.repeat)))
        return
    work = Path(tempfile.mkdtemp(prefix="fjr_bench_"))
    ssp = build_system(work / "build")
    if not _has_libcosim():
        print("libcosimpy is not installed (pip install libcosimpy): libcosim is not measured")
    figures = {"unpinned": measured(ssp, args.repeat, False)}
    if shutil.which("taskset"):
        figures["pinned (taskset -c 0)"] = measured(ssp, args.repeat, True)
    report(figures)
    if args.scaling:
        scaling(ssp, work)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
