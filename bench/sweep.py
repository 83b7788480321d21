"""Speed of fjr-cosim sweep: 100 runs of exp2 (3 s each, noise seeds 1..100).

Measured in one run so the ratios hold on a noisy machine:

- one run on a worker's system (``fjr_fmu.app.sweep.run.run_point``, in this
  process, before and after the sweeps): its stepping time, and the per-run
  overhead around it, by part: the reset (fmi2Reset, the parameter set read
  again), the initialisation (setupExperiment, the parameters through FMI,
  the initial value transfer, exitInitializationMode), the rest (summary,
  the row), each as a fraction of the stepping;
- the LocalCluster the sweep starts: its start-up (cluster, workers,
  client) apart, then the 100 runs: wall time, runs/s, and the parallel
  efficiency 100 x stepping time / (workers x wall);
- the same 100 runs on as many plain processes as cores, without dask
  (each on a system made once): the efficiency the machine gives at the
  moment, the ceiling of the sweep's;
- the same 100 runs on a ``dask scheduler`` and N ``dask worker``
  processes started here as separate processes (N = 1, 2, 3 on this
  2-core machine unless --workers says otherwise).

With each sweep: the CPU time of the sweep's own processes (the client,
with the LocalCluster's scheduler; the workers) per run, and the share
of the machine's CPU other processes took meanwhile (/proc/stat): on
shared cores that share is lost to the sweep, whatever it does.

Each sweep's first run on a worker extracts and instantiates the system:
that is inside the sweep's wall time.

``--memory`` instead measures the client's memory in one sweep of 10 000
short runs (10 ms each), at 1 000 and at 10 000 rows: rows are streamed, so
it should not grow; and its peak, with the table at the end.

Run: python bench/sweep.py [--runs 100] [--workers 1 2 3] | [--memory]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from fjr_fmu.app.system import build_system
from fjr_fmu.app.sweep import engine, prepare, spec
from fjr_fmu.app.sweep.rows import RowFile
from fjr_fmu.app.sweep import run as worker_run
from fjr_fmu.cosim.execution import Execution

TICK = os.sysconf("SC_CLK_TCK")
PARTS = ("stepping", "reset", "initialisation", "rest")


def arguments(ssp: Path, out: Path, runs: int) -> argparse.Namespace:
    return argparse.Namespace(ssp=str(ssp), parameter_set=None, set=[], stop_time=None,
                              step_size=None, algorithm="gauss-seidel", keep_runs=None,
                              samples=None, output=str(out), vary=[f"plant.noise.seed=1:{runs}"])


@contextmanager
def timing(spent: dict, *names: str):
    """Execution's methods ``names`` timed into ``spent`` (the last call's seconds)."""
    saved = {n: getattr(Execution, n) for n in names}

    def timed(name, f):
        def call(self, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return f(self, *args, **kwargs)
            finally:
                spent[name] = time.perf_counter() - t0
        return call
    for n, f in saved.items():
        setattr(Execution, n, timed(n, f))
    try:
        yield
    finally:
        for n, f in saved.items():
            setattr(Execution, n, f)


def one_run(ssp: Path, settings: worker_run.Settings, repeat: int = 9) -> dict[str, float]:
    """The parts of one exp2 run on a system made once (as on a worker),
    each the mean of ``repeat`` runs (so that they add up to the whole):
    stepping, reset, initialisation, the rest, and the whole run."""
    data = ssp.read_bytes()
    worker_run.run_point(data, settings, 0, ("plant.noise.seed",), ("1",))      # make the system
    spent, parts = {}, {k: [] for k in PARTS + ("whole",)}
    try:
        with timing(spent, "reset", "initialise", "run"):
            for seed in range(2, 2 + repeat):
                row = worker_run.run_point(data, settings, 0, ("plant.noise.seed",), (str(seed),))
                assert row[worker_run.STATUS] == "ok", row
                parts["stepping"].append(spent["run"] - spent["initialise"])
                parts["reset"].append(spent["reset"])
                parts["initialisation"].append(spent["initialise"])
                parts["whole"].append(row[worker_run.WALL])
                parts["rest"].append(row[worker_run.WALL] - spent["run"] - spent["reset"])
    finally:
        worker_run._drop_system()
    return {k: statistics.fmean(v) for k, v in parts.items()}


def _plain(ssp: str, settings, seeds: list[int], barrier, done) -> None:
    """One plain process of :func:`plain_processes`."""
    data = Path(ssp).read_bytes()
    worker_run.run_point(data, settings, 0, ("plant.noise.seed",), ("1",))      # make the system
    barrier.wait()
    for seed in seeds:
        worker_run.run_point(data, settings, 0, ("plant.noise.seed",), (str(seed),))
    done.put(time.perf_counter())


def plain_processes(ssp: Path, settings, runs: int, cores: int) -> float:
    """Wall time of ``runs`` runs shared by ``cores`` plain processes (no
    dask), each on a system made once, from the moment all are ready: what
    the machine gives at the moment, the ceiling of a sweep's efficiency."""
    import multiprocessing
    ctx = multiprocessing.get_context("spawn")
    barrier, done = ctx.Barrier(cores + 1), ctx.Queue()
    procs = [ctx.Process(target=_plain, args=(str(ssp), settings, list(range(2 + i, 2 + runs, cores)),
                                              barrier, done)) for i in range(cores)]
    for p in procs:
        p.start()
    barrier.wait()
    t0 = time.perf_counter()
    end = max(done.get() for _ in procs)
    for p in procs:
        p.join()
    return end - t0


def cpu_seconds(pid: int) -> float:
    """user + system CPU of a process (all its threads, those ended too)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def machine_busy() -> float:
    """CPU seconds the machine spent busy since boot, all cores."""
    with open("/proc/stat") as f:
        user, nice, system, idle, iowait, irq, softirq, steal = map(int, f.readline().split()[1:9])
    return (user + nice + system + irq + softirq + steal) / TICK


class CPU:
    """The CPU the sweep's processes (``pids``) and the others used in a block."""

    def __init__(self, pids: dict[str, list[int]]):
        self.pids = pids

    def __enter__(self):
        self.start = self._now()
        return self

    def _now(self):
        return machine_busy(), {k: sum(map(cpu_seconds, p)) for k, p in self.pids.items()}

    def __exit__(self, *exc):
        end = self._now()
        self.ours = {k: end[1][k] - self.start[1][k] for k in self.pids}
        self.others = end[0] - self.start[0] - sum(self.ours.values())

    def said(self, runs: int, wall: float, cores: int) -> str:
        ours = ", ".join(f"{k} {v / runs * 1e3:.1f}" for k, v in self.ours.items())
        return (f"CPU per run (ms): {ours}; other processes took {max(self.others, 0) / (cores * wall):.0%}"
                f" of the {cores} cores meanwhile")


def sweep_on(client, ssp: Path, settings, runs: int, folder: Path) -> tuple[float, float]:
    """Wall time of ``runs`` seeds through the sweep's own loop, and the
    sum of the runs' own wall times (as the workers measured them)."""
    out = folder / f"sweep-{time.monotonic_ns()}.csv"
    writer = RowFile.create(out)
    writer.header(["plant.noise.seed", worker_run.STATUS, worker_run.WALL])
    todo = ((i, (str(s),)) for i, s in enumerate(range(1, runs + 1)))
    t0 = time.perf_counter()
    try:
        engine.execute(client, ssp.read_bytes(), settings, ("plant.noise.seed",), todo, writer,
                       engine.Progress(runs))
    finally:
        writer.close()
    wall = time.perf_counter() - t0
    rows = [line.split(",") for line in out.read_text().splitlines()[1:]]
    assert len(rows) == runs and all(r[1] == "ok" for r in rows), rows[:3]
    return wall, sum(float(r[2]) for r in rows)


def local_cluster(ssp: Path, settings, runs: int, workers: int, folder: Path):
    """(start-up, wall, sum of the runs' wall times, CPU) on the sweep's LocalCluster."""
    import psutil
    t0 = time.perf_counter()
    with engine._client(workers, None) as client:
        client.wait_for_workers(workers)
        startup = time.perf_counter() - t0
        pids = {"client and scheduler": [os.getpid()],
                "workers": [p.pid for p in psutil.Process().children(recursive=True)]}
        with CPU(pids) as cpu:
            wall, busy = sweep_on(client, ssp, settings, runs, folder)
        return startup, wall, busy, cpu


def separate_processes(ssp: Path, settings, runs: int, workers: int, folder: Path):
    from distributed import Client
    dask = str(Path(sys.executable).parent / "dask")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    # as the sweep's LocalCluster: no statistical profiler on the workers
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], **quiet)]
    try:
        procs += [subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--no-nanny",
                                    "--no-dashboard", "--local-directory", str(folder)], **quiet)
                  for _ in range(workers)]
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(workers, timeout=60)
            pids = {"client": [os.getpid()], "scheduler": [procs[0].pid],
                    "workers": [p.pid for p in procs[1:]]}
            with CPU(pids) as cpu:
                wall, busy = sweep_on(client, ssp, settings, runs, folder)
            return wall, busy, cpu
    finally:
        for p in procs[1:] + procs[:1]:
            p.send_signal(signal.SIGTERM)
            p.wait(60)


# In the sweep's process: its RSS when the output holds 1 000 and 10 000 rows
# (the streaming, before the end's table reads the file), and its peak.
WATCH = """
import resource, sys, threading, time
from fjr_fmu.app.cli import main

def rss():
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) for l in f if l.startswith("VmRSS")) / 1024

def watch(path, marks):
    rows, f = -1, None
    while marks:
        try:
            f = f or open(path, "rb")
            rows += f.read(1 << 16).count(b"\\n")
        except OSError:
            pass
        while marks and rows >= marks[0]:
            print("rows", marks.pop(0), rss(), flush=True)
        time.sleep(0.05)

threading.Thread(target=watch, args=(sys.argv[1], MARKS), daemon=True).start()
code = main(sys.argv[2:])
print("peak", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
sys.exit(code)
"""
MEMORY_MARKS = (1000, 10000)


def client_memory(ssp: Path, folder: Path) -> tuple[float, dict[int, float], float]:
    """(wall time, the client's RSS in MiB at MEMORY_MARKS rows, its peak)
    of one ``fjr-cosim sweep`` of 10 000 runs of 10 ms in a fresh process
    (its LocalCluster's scheduler in it, its workers not counted)."""
    runs, out = MEMORY_MARKS[-1], folder / "memory.csv"
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", WATCH.replace("MARKS", repr(list(MEMORY_MARKS))),
                           str(out), "sweep", str(ssp), "--stop-time", "0.01",
                           "--vary", f"plant.noise.seed=1:{runs}", "-o", str(out)],
                          capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    assert out.read_text().count("\n") == runs + 1
    lines = [line.split() for line in done.stdout.splitlines()]
    at = {int(w[1]): float(w[2]) for w in lines if w[:1] == ["rows"]}
    return wall, at, next(float(w[1]) for w in lines if w[:1] == ["peak"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 3],
                        help="dask worker processes against one scheduler")
    parser.add_argument("--memory", action="store_true",
                        help="only the client's memory over 10 000 short runs")
    args = parser.parse_args()
    if args.memory:
        with tempfile.TemporaryDirectory(prefix="fjr_bench_") as tmp:
            ssp = build_system(Path(tmp) / "build")
            wall, at, peak = client_memory(ssp, Path(tmp))
            print(f"{MEMORY_MARKS[-1]} runs of 10 ms: {wall:.1f} s, {MEMORY_MARKS[-1] / wall:.0f} "
                  f"runs/s; client RSS " + ", ".join(f"{v:.1f} MiB at {n} rows" for n, v in at.items())
                  + f"; peak {peak:.1f} MiB (with the end's table of all rows)")
        return
    cores = os.cpu_count()
    with tempfile.TemporaryDirectory(prefix="fjr_bench_") as tmp:
        folder = Path(tmp)
        ssp = build_system(folder / "build")
        settings = prepare.prepare(arguments(ssp, folder / "x.csv", args.runs),
                                   [spec.parse_vary(f"plant.noise.seed=1:{args.runs}")]).settings
        print(f"{cores} cores; load average {os.getloadavg()[0]:.1f} at the start")
        before = one_run(ssp, settings)
        startup, wall, busy, cpu = local_cluster(ssp, settings, args.runs, cores, folder)
        after = one_run(ssp, settings)
        run = {k: (before[k] + after[k]) / 2 for k in before}
        stepping = run["stepping"]
        print(f"one exp2 run (3 s) on a worker's system, in this process (before and after "
              f"the sweep): stepping {before['stepping']:.4f}, {after['stepping']:.4f} s; whole run "
              f"{before['whole']:.4f}, {after['whole']:.4f} s")
        print(f"  its overhead {(run['whole'] - stepping) / stepping:.1%} of the stepping "
              f"({(run['whole'] - stepping) * 1e3:.1f} ms): " + ", ".join(
                  f"{k} {run[k] * 1e3:.1f} ms ({run[k] / stepping:.1%})" for k in PARTS[1:]))
        ideal = args.runs * stepping / cores
        print(f"LocalCluster of {cores} workers: start-up {startup:.2f} s (apart); "
              f"{args.runs} runs in {wall:.2f} s = {args.runs / wall:.1f} runs/s; "
              f"wall / (runs x stepping / workers) = {wall / ideal:.3f}: parallel efficiency "
              f"{ideal / wall:.2f}; the workers busy with runs {busy / (cores * wall):.0%} of the time")
        print(f"  {cpu.said(args.runs, wall, cores)}")
        plain = plain_processes(ssp, settings, args.runs, cores)
        print(f"{cores} plain processes (no dask), the same {args.runs} runs: {plain:.2f} s: "
              f"efficiency {ideal / plain:.2f}, what the machine gave then; the LocalCluster's "
              f"wall time {wall / plain:.2f} x theirs")
        for n in args.workers:
            wall, busy, cpu = separate_processes(ssp, settings, args.runs, n, folder)
            used = min(n, cores)
            print(f"dask scheduler + {n} dask worker process{'es' if n > 1 else ''}: "
                  f"{args.runs} runs in {wall:.2f} s = {args.runs / wall:.1f} runs/s, "
                  f"efficiency vs {used} core{'s' if used > 1 else ''} "
                  f"{args.runs * stepping / used / wall:.2f}, workers busy {busy / (n * wall):.0%}")
            print(f"  {cpu.said(args.runs, wall, cores)}")
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
