"""Cost of one 1 kHz sample of the controller (the in-process loop's and the
controller FMU's hottest part): kernels.c's and the Python reference's
(model.py's jets), measured in one run.
Run: python bench/controller_sample.py"""

import time

import numpy as np

from fjr_fmu import native
from fjr_fmu.model.controller import Controller, desired_jets
from fjr_fmu.model.parameters import Gains, Setup


def per_sample(n=2000) -> float:
    """Best of five runs of n samples, seconds per sample."""
    setup = Setup()
    controller = Controller(setup.plant_robot, setup.wall, setup.task, Gains(), 1e-3)
    q, F = desired_jets(setup.plant_robot, setup, 0.7)
    x = q[:4] + 1e-4
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for k in range(n):
            controller.update(0.7, x, F[0, 0], F[1, 0])
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main():
    times = {}
    for name, python_only in (("compiled (kernels.c)", False), ("Python reference", True)):
        native.PYTHON_ONLY = python_only
        if python_only or native.kernels() is not None:
            times[name] = per_sample()
            print(f"controller.update, {name}: {times[name] * 1e6:.1f} us per sample")
    if len(times) == 2:
        compiled, reference = times.values()
        print(f"Python reference / compiled: {reference / compiled:.1f}")


if __name__ == "__main__":
    main()
