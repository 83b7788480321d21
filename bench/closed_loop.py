"""The in-process closed loop of every scenario: tracking figures and wall
time (the README's results table and the performance baseline the
co-simulation is compared with). Each row says how x is estimated and
which switching gains Kd_p, Kd_f the controller uses.
Run: python bench/closed_loop.py [SCENARIO ...]"""

import sys
import time

from fjr_fmu.model.closedloop import simulate, tracking_errors
from fjr_fmu.model.scenarios import SCENARIOS


def estimator(sc) -> str:
    if sc.estimation.mode == "lqe":
        return "LQE"
    return "transform, " + ("true parameters" if sc.transform_model == "plant" else "nominal model")


def main(names):
    print("| scenario | x from | Kd_p, Kd_f | max P err (mm) | max P' err (mm/s) | max f err (N) "
          "| max abs tau (N m) | wall time (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in names or SCENARIOS:
        sc = SCENARIOS[name]
        t0 = time.perf_counter()
        r = simulate(sc)
        wall = time.perf_counter() - t0
        e = tracking_errors(sc, r)
        print(f"| {name} | {estimator(sc)} | {sc.gains.Kd_p:g}, {sc.gains.Kd_f:g} "
              f"| {e['P'] * 1e3:.4g} | {e['V'] * 1e3:.4g} | {e['f']:.3g} | "
              f"{e['tau'][0]:.3g}, {e['tau'][1]:.3g} | {wall:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
