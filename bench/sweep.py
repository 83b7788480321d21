"""Speed of fjr-cosim sweep: 100 runs of exp2 (3 s each, noise seeds 1..100).

Measured in one run so the ratios hold on a noisy machine:

- one run on a worker's system (``fjr_fmu.app.sweep_run.run_point``, in this
  process): its stepping time, and the per-run overhead around it (reset,
  parameters and initialisation, summary, the row) as a fraction of it;
- the LocalCluster the sweep starts: its start-up (cluster, workers,
  client) apart, then the 100 runs: wall time, runs/s, and the parallel
  efficiency 100 x stepping time / (workers x wall);
- the same 100 runs on a ``dask scheduler`` and N ``dask worker``
  processes started here as separate processes (N = 1, 2, 3 on this
  2-core machine unless --workers says otherwise).

Each sweep's first run on a worker extracts and instantiates the system:
that is inside the sweep's wall time.

``--memory`` instead measures the client's peak memory for 1 000 and
10 000 short runs (10 ms each): rows are streamed, so it should not grow.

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
from pathlib import Path

from fjr_fmu.app.system import build_system
from fjr_fmu.app import sweep as sw
from fjr_fmu.app import sweep_run as worker_run


def arguments(ssp: Path, out: Path, runs: int) -> argparse.Namespace:
    return argparse.Namespace(ssp=str(ssp), parameter_set=None, set=[], stop_time=None,
                              step_size=None, algorithm="gauss-seidel", keep_runs=None,
                              samples=None, output=str(out), vary=[f"plant.noise.seed=1:{runs}"])


def one_run(ssp: Path, settings: sw.Settings, repeat: int = 5) -> tuple[float, float]:
    """(stepping time, run_point wall time) of one exp2 run, the median of
    ``repeat`` runs on a system made once (as on a worker)."""
    data = ssp.read_bytes()
    worker_run.run_point(data, settings, 0, ("plant.noise.seed",), ("1",))      # make the system
    system = worker_run._system(data, settings)
    spent = {}
    initialise = system.execution.initialise.__func__

    def timed_initialise(self):
        t0 = time.perf_counter()
        initialise(self)
        spent["init"] = time.perf_counter() - t0
    run = system.execution.run.__func__

    def timed_run(self, *args, **kwargs):
        t0 = time.perf_counter()
        run(self, *args, **kwargs)
        spent["run"] = time.perf_counter() - t0
    type(system.execution).initialise = timed_initialise
    type(system.execution).run = timed_run
    stepping, wall = [], []
    try:
        for seed in range(2, 2 + repeat):
            row = worker_run.run_point(data, settings, 0, ("plant.noise.seed",), (str(seed),))
            assert row[sw.STATUS] == "ok", row
            stepping.append(spent["run"] - spent["init"])
            wall.append(row[sw.WALL])
    finally:
        type(system.execution).initialise = initialise
        type(system.execution).run = run
        worker_run._drop_system()
    return statistics.median(stepping), statistics.median(wall)


def sweep_on(client, ssp: Path, settings, runs: int, folder: Path) -> tuple[float, float]:
    """Wall time of ``runs`` seeds through the sweep's own loop, and the
    sum of the runs' own wall times (as the workers measured them)."""
    out = folder / f"sweep-{time.monotonic_ns()}.csv"
    writer = sw.RowWriter(out, ["plant.noise.seed", sw.STATUS, sw.WALL])
    todo = ((i, (str(s),)) for i, s in enumerate(range(1, runs + 1)))
    t0 = time.perf_counter()
    try:
        sw.execute(client, ssp.read_bytes(), settings, ("plant.noise.seed",), todo, writer,
                   sw.Progress(runs, 0))
    finally:
        writer.close()
    wall = time.perf_counter() - t0
    rows = [line.split(",") for line in out.read_text().splitlines()[1:]]
    assert len(rows) == runs and all(r[1] == "ok" for r in rows), rows[:3]
    return wall, sum(float(r[2]) for r in rows)


def local_cluster(ssp: Path, settings, runs: int, workers: int, folder: Path):
    """(start-up, wall, sum of the runs' wall times) on the sweep's LocalCluster."""
    t0 = time.perf_counter()
    with sw._client(workers, None) as client:
        client.wait_for_workers(workers)
        startup = time.perf_counter() - t0
        return (startup, *sweep_on(client, ssp, settings, runs, folder))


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
            return sweep_on(client, ssp, settings, runs, folder)
    finally:
        for p in procs[1:] + procs[:1]:
            p.send_signal(signal.SIGTERM)
            p.wait(60)


def client_memory(ssp: Path, runs: int, folder: Path) -> tuple[float, float]:
    """(wall time, the client's own peak RSS in MiB) of ``fjr-cosim sweep``
    of ``runs`` 10 ms runs in a fresh process (its workers not counted)."""
    code = ("import resource, sys; from fjr_fmu.app.cli import main; code = main(sys.argv[1:]); "
            "print('peak', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(code)")
    out = folder / f"memory-{runs}.csv"
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code, "sweep", str(ssp), "--stop-time", "0.01",
                           "--vary", f"plant.noise.seed=1:{runs}", "-o", str(out)],
                          capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    assert out.read_text().count("\n") == runs + 1
    peak = next(int(line.split()[1]) for line in done.stdout.splitlines() if line.startswith("peak"))
    return wall, peak / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 3],
                        help="dask worker processes against one scheduler")
    parser.add_argument("--memory", action="store_true",
                        help="only the client's peak memory for 1 000 and 10 000 short runs")
    args = parser.parse_args()
    if args.memory:
        with tempfile.TemporaryDirectory(prefix="fjr_bench_") as tmp:
            ssp = build_system(Path(tmp) / "build")
            for runs in (1000, 10000):
                wall, peak = client_memory(ssp, runs, Path(tmp))
                print(f"{runs} runs of 10 ms: {wall:.1f} s, {runs / wall:.0f} runs/s, "
                      f"client peak RSS {peak:.1f} MiB")
        return
    cores = os.cpu_count()
    with tempfile.TemporaryDirectory(prefix="fjr_bench_") as tmp:
        folder = Path(tmp)
        ssp = build_system(folder / "build")
        settings, _ = sw._prepare(arguments(ssp, folder / "x.csv", args.runs),
                                  [sw.parse_vary(f"plant.noise.seed=1:{args.runs}")])
        print(f"{cores} cores; load average {os.getloadavg()[0]:.1f} at the start")
        before = one_run(ssp, settings)
        startup, wall, busy = local_cluster(ssp, settings, args.runs, cores, folder)
        after = one_run(ssp, settings)
        stepping, per_run = ((a + b) / 2 for a, b in zip(before, after))
        print(f"one exp2 run (3 s) on a worker's system, in this process (before and after "
              f"the sweep): stepping {before[0]:.4f}, {after[0]:.4f} s; whole run "
              f"{before[1]:.4f}, {after[1]:.4f} s; overhead (reset, parameters, "
              f"initialisation, summary) {(per_run - stepping) / stepping:.1%} of the stepping")
        ideal = args.runs * stepping / cores
        print(f"LocalCluster of {cores} workers: start-up {startup:.2f} s (apart); "
              f"{args.runs} runs in {wall:.2f} s = {args.runs / wall:.1f} runs/s; "
              f"wall / (runs x stepping / workers) = {wall / ideal:.3f}: parallel efficiency "
              f"{ideal / wall:.2f}; the workers busy with runs {busy / (cores * wall):.0%} of the time")
        for n in args.workers:
            wall, busy = separate_processes(ssp, settings, args.runs, n, folder)
            used = min(n, cores)
            print(f"dask scheduler + {n} dask worker process{'es' if n > 1 else ''}: "
                  f"{args.runs} runs in {wall:.2f} s = {args.runs / wall:.1f} runs/s, "
                  f"efficiency vs {used} core{'s' if used > 1 else ''} "
                  f"{args.runs * stepping / used / wall:.2f}, workers busy {busy / (n * wall):.0%}")
        print(f"load average {os.getloadavg()[0]:.1f} at the end")

if __name__ == "__main__":
    main()
