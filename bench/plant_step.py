"""Plant cost per 1 ms communication step, and what it is spent on.

Prints wall time per step of fjr_fmu.model.plant.advance over the 3 s task (task
torques, rigid contact), per right-hand-side evaluation, and the ratio of
the generic jet model to the plant's hand-written kernel, all measured in
this one run. Run: python bench/plant_step.py
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from open_loop import task_torque  # noqa: E402

from fjr_fmu.model import arm  # noqa: E402
from fjr_fmu.model.parameters import Integration, Setup  # noqa: E402
from fjr_fmu.model.plant import Plant, advance, initial_state  # noqa: E402

H, STEPS = 1e-3, 3000


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    setup = Setup()
    taus = [task_torque(setup, k * H) for k in range(STEPS)]
    state0 = initial_state(setup)
    for n in (1, 2, 4):
        plant = Plant.from_setup(setup, Integration(substeps=n))

        def task():
            state = state0
            for tau in taus:
                state, _ = advance(plant, state, tau, H)
        t = best_of(task, 3)
        print(f"substeps={n}: {t:.3f} s for the 3 s task, {t / STEPS * 1e6:.1f} us/step, "
              f"real-time factor {3.0 / t:.1f}")
    plant = Plant.from_setup(setup)
    Y, tau = state0.Y, taus[0]
    n = 20000
    t_kernel = best_of(lambda: [plant.rhs(Y, tau, True) for _ in range(n)]) / n
    r = plant.robot
    F = plant.wall.n * 1.0

    def jets():
        for _ in range(n // 100):
            arm.link_acceleration(r, Y[0:2], Y[4:6], Y[2:4], F)
    t_jets = best_of(jets) / (n // 100)
    print(f"rhs (kernel): {t_kernel * 1e6:.1f} us; arm.link_acceleration (jets): "
          f"{t_jets * 1e6:.1f} us; jets / kernel = {t_jets / t_kernel:.0f}")
    t_id = best_of(lambda: [task_torque(setup, 0.7) for _ in range(200)]) / 200
    print(f"inverse dynamics + joint jets of one task sample (controller-side maths): "
          f"{t_id * 1e6:.0f} us")


if __name__ == "__main__":
    main()
