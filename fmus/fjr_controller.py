"""FjrController: the robust hybrid position/force controller.

In the step from t_k it takes x_hat(t_k) and the force, and holds tau_k and
v_k (and its diagnostics) as its outputs.
"""

import copy

import numpy as np

from fjr_fmu import native
from fjr_fmu.closedloop import controller_signals
from fjr_fmu.controller import Controller
from fjr_fmu.fmi import Component, Var, flatten, stretched, vector
from fjr_fmu.parameters import Gains, Robot, Sampling, Setup, Task, Wall
from fjr_fmu.plant import initial_state
from fjr_fmu.trajectory import X_d, f_d

_AT_A = initial_state(Setup())


class FjrController(Component):
    description = "Robust sliding-mode hybrid position/force controller with exact feedback linearisation (sections 3-5)"
    groups = (("robot", Robot), ("wall", Wall), ("task", Task), ("gains", Gains), ("sampling", Sampling))
    tunable = ("gains",)
    step_size_group = "sampling"
    inputs = (vector("q_hat", "rad", "estimated link angle", _AT_A.q)
              + vector("qd_hat", "rad/s", "estimated link velocity", np.zeros(2))
              + vector("qdd_hat", "rad/s2", "estimated link acceleration", np.zeros(2))
              + vector("qddd_hat", "rad/s3", "estimated link jerk", np.zeros(2))
              + [Var("f_meas", "N", "measured normal force", Setup().task.f0),
                 Var("fd_hat", "N/s", "estimated rate of the normal force", 0.0)])
    outputs = (vector("tau", "N m", "motor torque") + vector("v", "rad/s4", "commanded q''''")
               + [Var("P_d", "m", "desired position along the wall"),
                  Var("f_d", "N", "desired normal force"),
                  Var("S_p", "m/s3", "position sliding surface"),
                  Var("S_f", "N/s", "force sliding surface"),
                  Var("e_P", "m", "position error (desired - estimated) along the wall"),
                  Var("e_f", "N", "force error (desired - measured)")])

    def build(self, p):
        return Controller(p["robot"], p["wall"], p["task"], p["gains"], p["sampling"].h)

    def _update(self, controller, t):
        x = np.array([self.vec("q_hat"), self.vec("qd_hat"), self.vec("qdd_hat"), self.vec("qddd_hat")])
        return flatten(controller_signals(controller.update(t, x, self.values["f_meas"],
                                                            self.values["fd_hat"])))

    def outputs_at_start(self):
        return self._update(copy.deepcopy(self.model), self.t0)

    def outputs_held(self):
        # before the first sample: the static preload torque at A of its own model, v = 0
        c = self.model
        rest = initial_state(Setup(robot=c.robot, wall=c.wall, task=c.task))
        return flatten({"tau": c.robot.K @ (rest.qm - rest.q), "v": np.zeros(2),
                        "P_d": X_d(c.task, c.wall.x_w, self.t0)[0] @ c.wall.t,
                        "f_d": f_d(c.task, self.t0)[0] if c.contact else 0.0,
                        "S_p": 0.0, "S_f": 0.0, "e_P": 0.0, "e_f": 0.0})

    def impossible_inputs(self):
        return stretched("q_hat", self.vec("q_hat"))

    def advance(self, t, h):
        gains = self.group("gains")                     # tunable between steps
        if gains != self.model.gains:
            self.model.gains = gains
        return self._update(self.model, t)

    def fast_arrays(self):
        # the step Python just took packed the current gains into kernel.params
        return native.CONTROLLER, self.model.kernel.arrays, 0
