"""Speed of the whole loop: in-process, fjr-cosim (three FMUs), libcosim.

For the 3 s exp2 task at 1 ms, measured in one run so the ratios hold on a
noisy machine: wall times, real-time factors, the ratios the performance
issue asks for, and a per-step breakdown. ``--scaling`` adds how wall time
and peak memory grow with the stop time (3, 30, 300 s, each run a fresh
``fjr-cosim run`` process) and with the number of recorded variables.

Run: python bench/cosim.py [--scaling] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fjr_fmu import native
from fjr_fmu.app.system import build_system
from fjr_fmu.fmu.components import DIAGNOSTICS
from fjr_fmu.model.closedloop import Loop, record
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.results import CSVObserver, Fanout
from fjr_fmu.model.scenarios import DEFAULT, SCENARIOS
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.app.summary import RobotSummary

T_TASK = 3.0


def in_process() -> tuple[float, dict[str, float]]:
    """Wall time of the in-process loop and its parts, us per step."""
    sc = SCENARIOS[DEFAULT]
    loop = Loop(sc)
    parts = dict.fromkeys(("sensors", "estimator", "controller", "plant", "recording"), 0.0)
    clock = time.perf_counter
    start = clock()
    for k in range(sc.steps + 1):
        t0 = clock()
        t = k * sc.sampling.h
        f = loop.plant.contact_force(loop.state.Y, loop.state.contact)
        y = loop.sensors.measure(loop.state.Y, f)
        t1 = clock()
        est = loop.estimator.update(y, loop.v)
        t2 = clock()
        out = loop.controller.update(t, est.x, y.f, est.fd)
        loop.v = out.v
        t3 = clock()
        record(loop.plant, loop.state, f, y, est, out, t)
        t4 = clock()
        if k < sc.steps:
            loop.step(out.tau)
        t5 = clock()
        for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t5 - t4, t4 - t3)):
            parts[name] += dt
    wall = clock() - start
    return wall, {name: 1e6 * v / sc.steps for name, v in parts.items()}


class TimedExecution(Execution):
    """The master with a clock around each kind of work (for the breakdown)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.spent = dict.fromkeys(("feed", "doStep", "read"), 0.0)

    def _timed(self, what, fn, *args):
        t0 = time.perf_counter()
        fn(*args)
        self.spent[what] += time.perf_counter() - t0

    def _feed(self, i, t):
        self._timed("feed", super()._feed, i, t)

    def _do_step(self, i, t, h):
        self._timed("doStep", super()._do_step, i, t, h)

    def _read(self, i, t):
        self._timed("read", super()._read, i, t)


def python_in_process() -> float:
    """Wall time of the in-process loop on the Python reference maths."""
    native.PYTHON_ONLY = True
    try:
        return in_process()[0]
    finally:
        native.PYTHON_ONLY = False


def fjr_cosim(ssp: Path, out: Path, cls=Execution, record=tuple(DIAGNOSTICS)):
    """(set-up s, run s, recording s, execution, columns) of one fjr-cosim
    run, recorded as ``fjr-cosim run`` does: the CSV and the summary."""
    t0 = time.perf_counter()
    config = load(ssp)
    execution = cls(config, record=record)
    observer = Fanout(CSVObserver(out, execution.columns()), RobotSummary(execution.columns()))
    t1 = time.perf_counter()
    rows = observer.rows
    spent = [0.0]

    def timed_rows(block):
        t = time.perf_counter()
        rows(block)
        spent[0] += time.perf_counter() - t
    observer.rows = timed_rows
    execution.run(observer)
    t2 = time.perf_counter()
    columns = execution.columns()
    observer.observers[0].close()
    execution.close()
    config.close()
    return t1 - t0, t2 - t1, spent[0], execution, columns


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


FRESH_SETUP = """
import sys, time
t0 = time.perf_counter()
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.ssp_read import load
t1 = time.perf_counter()
execution = Execution(load(sys.argv[1]))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
execution.close()
"""


def fresh_setup(ssp: Path) -> tuple[float, float]:
    """(imports s, load + extract + instantiate s) in a fresh process, where
    the FMUs' first import of their package copy and numpy counts too."""
    done = subprocess.run([sys.executable, "-c", FRESH_SETUP, str(ssp)], capture_output=True,
                          text=True, check=True)
    imports, setup = map(float, done.stdout.split())
    return imports, setup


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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scaling", action="store_true", help="also stop time 3/30/300 s, columns")
    parser.add_argument("--repeat", type=int, default=1, help="best of N for the 3 s figures")
    args = parser.parse_args()
    native.kernels()                  # compiled on first use: not inside a timing
    work = Path(tempfile.mkdtemp(prefix="fjr_bench_"))
    ssp = build_system(work / "build")
    runs = []
    for _ in range(args.repeat):       # each figure the best of the repeats (the machine is shared)
        wall_ip, parts = in_process()
        setup, run, recording, _, columns = fjr_cosim(ssp, work / "r.csv")
        _, _, _, timed, _ = fjr_cosim(ssp, work / "t.csv", TimedExecution)
        lc_setup, lc_bare, lc_observed = libcosim(ssp, columns)
        runs.append(dict(wall_ip=wall_ip, setup=setup, run=run, recording=recording,
                         lc_setup=lc_setup, lc_bare=lc_bare, lc_observed=lc_observed,
                         parts=parts, spent=timed.spent, columns=len(columns)))
    b = {key: min(r[key] for r in runs) for key in runs[0] if key not in ("parts", "spent")}
    b.update(parts=runs[0]["parts"], spent=runs[0]["spent"], columns=runs[0]["columns"])
    wall_py = python_in_process()
    imports, fresh = fresh_setup(ssp)
    n = round(T_TASK / 1e-3)
    lib = native.kernels()
    print(f"exp2, {T_TASK:g} s at 1 ms ({n} steps), {b['columns'] - 1} recorded variables; "
          f"kernels: {'compiled, ' + lib._name if lib else 'none (Python maths)'}")
    print(f"  in-process loop         {b['wall_ip']:.3f} s   real-time factor {T_TASK / b['wall_ip']:.2f}")
    print(f"  in-process, Python maths {wall_py:.3f} s   real-time factor {T_TASK / wall_py:.2f}")
    print(f"  fjr-cosim run           {b['run']:.3f} s   real-time factor {T_TASK / b['run']:.2f}"
          f"   (+ {b['setup']:.3f} s load, extract, instantiate)")
    print(f"  (in a fresh process: {imports:.3f} s imports, {fresh:.3f} s load, extract, instantiate)")
    print(f"  libcosim, no observer   {b['lc_bare']:.3f} s   (+ {b['lc_setup']:.3f} s set-up)")
    print(f"  libcosim, same columns  {b['lc_observed']:.3f} s")
    print(f"  co-simulation / in-process      {b['run'] / b['wall_ip']:.2f}")
    print(f"  fjr-cosim / libcosim (observed) {b['run'] / b['lc_observed']:.2f}")
    print(f"  fjr-cosim / libcosim (bare)     {b['run'] / b['lc_bare']:.2f}")
    print("per step (us):")
    for name, us in b["parts"].items():
        print(f"  in-process {name:11s} {us:7.1f}")
    print("  (the fjr-cosim parts from a run with a clock around each call, which adds ~1 us a call)")
    spent = {k: 1e6 * v / n for k, v in b["spent"].items()}
    print(f"  fjr-cosim doStep (the FMUs' compiled steps) {spent['doStep']:7.1f}")
    print(f"  fjr-cosim feed (fmi2SetReal)                {spent['feed']:7.1f}")
    print(f"  fjr-cosim read (fmi2GetReal, finite check)  {spent['read']:7.1f}")
    print(f"  fjr-cosim recording (CSV and summary)       {1e6 * b['recording'] / n:7.1f}")
    if args.scaling:
        print("stop time (fresh process each): wall s, peak RSS MiB, us per step")
        for stop in (3.0, 30.0, 300.0):
            wall, rss = peak_rss_run(ssp, stop, work / "s.csv")
            print(f"  {stop:6g} s  {wall:8.2f}  {rss:7.1f}  {1e6 * wall / (stop / 1e-3):7.1f}")
        print("recorded variables (3 s): columns, run s")
        everything = [f"{c}.{v}" for c, comp in load(ssp).components.items()
                      for v in comp.connectors]
        for names in ((), tuple(DIAGNOSTICS), tuple(dict.fromkeys(DIAGNOSTICS + everything))):
            _, run, _, _, columns = fjr_cosim(ssp, work / "c.csv", record=names)
            print(f"  {len(columns) - 1:4d}  {run:.3f}")


if __name__ == "__main__":
    main()
