"""The standalone C FMUs against the pythonfmu ones, measured in one run
(ratios, since the machine is shared and noisy):

- a fresh ``fjr-cosim run`` (a new process, the whole exp2 task) of each
  flavour's system.ssp, alternated, median of --repeat;
- one sweep run on a worker's system, in this process (as bench/sweep.py
  measures it): the per-run initialisation (setupExperiment, the
  parameters through FMI, the initial value transfer,
  exitInitializationMode) and the stepping, each flavour;
- a sweep of --runs exp2 runs (noise seeds) on the sweep's LocalCluster of
  one worker per core: runs/s of each flavour.

Run: python bench/standalone.py [--repeat 7] [--runs 200]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from sweep import arguments, local_cluster, one_run             # noqa: E402 (bench/sweep.py)

from fjr_fmu.app.sweep import prepare, spec                     # noqa: E402
from fjr_fmu.app.system import build_system                      # noqa: E402


def fresh_runs(systems: dict[str, Path], repeat: int, folder: Path) -> dict[str, float]:
    """Median wall time of a fresh ``fjr-cosim run`` of each system, alternated."""
    times = {name: [] for name in systems}
    for _ in range(repeat):
        for name, ssp in systems.items():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "fjr_fmu", "run", str(ssp), "-o",
                            str(folder / f"{name}.csv")], check=True, capture_output=True)
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--runs", type=int, default=200)
    args = parser.parse_args()
    cores = os.cpu_count()
    with tempfile.TemporaryDirectory(prefix="fjr_bench_") as tmp:
        folder = Path(tmp)
        systems = {"pythonfmu": build_system(folder / "python"),
                   "standalone": build_system(folder / "c", standalone=True)}
        print(f"{cores} cores; load average {os.getloadavg()[0]:.1f} at the start")
        fresh = fresh_runs(systems, args.repeat, folder)
        print(f"a fresh fjr-cosim run of exp2 (3 s), median of {args.repeat}: "
              + ", ".join(f"{n} {t:.3f} s" for n, t in fresh.items())
              + f"; standalone / pythonfmu {fresh['standalone'] / fresh['pythonfmu']:.2f}")
        vary = f"plant.noise.seed=1:{args.runs}"
        runs_per_s, parts = {}, {}
        for name, ssp in systems.items():
            settings = prepare.prepare(arguments(ssp, folder / f"{name}-x.csv", args.runs),
                                       [spec.parse_vary(vary)]).settings
            parts[name] = one_run(ssp, settings)
            _, wall, _, _ = local_cluster(ssp, settings, args.runs, cores, folder)
            runs_per_s[name] = args.runs / wall
        for name, p in parts.items():
            print(f"{name}: one run on a worker's system: initialisation "
                  f"{p['initialisation'] * 1e3:.2f} ms, reset {p['reset'] * 1e3:.2f} ms, "
                  f"stepping {p['stepping'] * 1e3:.1f} ms, whole {p['whole'] * 1e3:.1f} ms")
        print(f"sweep of {args.runs} runs on {cores} workers: "
              + ", ".join(f"{n} {r:.1f} runs/s" for n, r in runs_per_s.items())
              + f"; standalone / pythonfmu {runs_per_s['standalone'] / runs_per_s['pythonfmu']:.2f}x")
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
