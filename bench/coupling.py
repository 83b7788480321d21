"""Gauss-Seidel against Jacobi coupling on every scenario: the tracking
errors of each and the largest difference between the two runs (the
README's coupling table).

Run: python bench/coupling.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from fjr_fmu.app.system import build_system
from fjr_fmu.fmu.components import DIAGNOSTICS
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.results import CSVObserver
from fjr_fmu.model.scenarios import SCENARIOS
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.app.summary import robot_summary


def run(ssp: Path, scenario: str, algorithm: str, out: Path) -> tuple[list[str], np.ndarray]:
    config = load(ssp, variant=scenario)
    execution = Execution(config, scenario, algorithm=algorithm, record=tuple(DIAGNOSTICS),
                          stop_time=SCENARIOS[scenario].setup.task.duration)
    observer = CSVObserver(out, execution.columns())
    try:
        execution.run(observer)
    finally:
        columns = execution.columns()
        observer.close()
        execution.close()
        config.close()
    return columns, observer.array()


def main():
    work = Path(tempfile.mkdtemp(prefix="fjr_bench_"))
    ssp = build_system(work / "build")
    print("| scenario | P err GS (mm) | P err Jacobi (mm) | f err GS (N) | f err Jacobi (N) "
          "| max abs y diff (mm) | max abs f diff (N) |")
    print("|---|---|---|---|---|---|---|")
    for name in SCENARIOS:
        columns, gs = run(ssp, name, "gauss-seidel", work / "gs.csv")
        _, jac = run(ssp, name, "jacobi", work / "jac.csv")
        a, b = robot_summary(columns, gs), robot_summary(columns, jac)
        y, f = columns.index("plant.y"), columns.index("plant.f")
        fa, fb = a.get("max |f_d - f| (N)", 0.0), b.get("max |f_d - f| (N)", 0.0)
        print(f"| {name} | {1e3 * a['max |P_d - P| (m)']:.4g} | {1e3 * b['max |P_d - P| (m)']:.4g} "
              f"| {fa:.3g} | {fb:.3g} | {1e3 * np.abs(gs[:, y] - jac[:, y]).max():.3g} "
              f"| {np.abs(gs[:, f] - jac[:, f]).max():.3g} |")


if __name__ == "__main__":
    main()
