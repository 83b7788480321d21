"""Open-loop inputs for plant tests: the torques that would make the arm
follow the task exactly (inverse dynamics of the desired motion and force)."""

import numpy as np

from fjr_fmu import model
from fjr_fmu.parameters import Setup
from fjr_fmu.trajectory import X_d, f_d


def task_jets(setup: Setup, t: float):
    """q .. q'''' and F .. F'' of the task at time t (end effector on the
    line x = x_w, pressing with f_d)."""
    robot, wall = setup.plant_robot, setup.wall
    Xj = X_d(setup.task, wall.x_w, t)
    q = model.joint_jet(robot, model.inverse_kinematics(robot, *Xj[0]), Xj)
    f = f_d(setup.task, t) if wall.model != "none" else np.zeros(3)
    return q, np.outer(f, wall.n)


def task_torque(setup: Setup, t: float) -> np.ndarray:
    return model.inverse_dynamics(setup.plant_robot, *task_jets(setup, t))
