"""The master's Python step loop (``Execution.step``, the fallback of the
compiled loop: see bench/cosim.py for that one) against the master of a
git revision, in one process, interleaved: the ratio holds on a loaded
machine.

Each run sets up the default system (exp2, the robot's signals recorded),
initialises, and times the 3000 calls of Execution.step alone (no
observer). Best and median over --runs runs of each.

Run: python bench/step_loop.py [--ref main] [--runs 10]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fjr_fmu.cosim import execution as master
from fjr_fmu.app.system import build_system
from fjr_fmu.fmu.components import DIAGNOSTICS
from fjr_fmu.cosim.ssp_read import load
from set_up import master_at


def step_loop(module, ssp: Path) -> float:
    config = load(ssp)
    execution = module.Execution(config, record=tuple(DIAGNOSTICS))
    try:
        execution.initialise()
        start = time.perf_counter()
        for k in range(execution.steps):
            execution.step(k)
        return time.perf_counter() - start
    finally:
        execution.close()
        config.close()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--ref", default="main")
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    ssp = build_system(Path(tempfile.mkdtemp()))
    masters = {"this tree": master, args.ref: master_at(args.ref)}
    times = {name: [] for name in masters}
    for r in range(args.runs):
        for name in (list(masters) if r % 2 else list(masters)[::-1]):
            times[name].append(step_loop(masters[name], ssp))
    for name, t in times.items():
        print(f"{name:10s} 3000 steps: best {1e3 * min(t):.1f} ms, median {1e3 * np.median(t):.1f} ms")
    mine, ref = times["this tree"], times[args.ref]
    print(f"this tree / {args.ref}: best {min(mine) / min(ref):.3f}, "
          f"median {np.median(mine) / np.median(ref):.3f}")


if __name__ == "__main__":
    main()
