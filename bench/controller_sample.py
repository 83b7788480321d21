"""Cost of one 1 kHz sample of the controller (the in-process loop's and the
controller FMU's hottest part), measured in one run.
Run: python bench/controller_sample.py"""

import time

import numpy as np

from fjr_fmu.controller import Controller, desired_jets
from fjr_fmu.parameters import Gains, Setup


def main(n=2000):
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
    print(f"controller.update: {best * 1e6:.0f} us per sample "
          f"({1e-3 / best:.1f} samples per ms of wall time)")


if __name__ == "__main__":
    main()
