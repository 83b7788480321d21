"""Open-loop inputs for plant tests: the torques that would make the arm
follow the task exactly (inverse dynamics of the desired motion and force)."""

import numpy as np

from fjr_fmu.model import arm as model
from fjr_fmu.model.controller import desired_jets
from fjr_fmu.model.parameters import Setup


def task_jets(setup: Setup, t: float):
    """q .. q'''' and F .. F'' of the task at time t for the plant's arm."""
    return desired_jets(setup.plant_robot, setup, t)


def task_torque(setup: Setup, t: float) -> np.ndarray:
    return model.inverse_dynamics(setup.plant_robot, *task_jets(setup, t))
