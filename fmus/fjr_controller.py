"""FjrController: the robust hybrid position/force controller.

In the step from t_k it takes x_hat(t_k) and the force, and holds tau_k and
v_k (and its diagnostics) as its outputs.
"""

import copy

import numpy as np

from fjr_fmu.model.closedloop import controller_signals
from fjr_fmu.fmu.components import CONTROLLER
from fjr_fmu.model.controller import Controller
from fjr_fmu.fmu.fmi import Component, stretched
from fjr_fmu.fmu.values import flatten


class FjrController(Component, declaration=CONTROLLER):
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
        return flatten(controller_signals(self.model.held(self.t0)))

    def impossible_inputs(self):
        return stretched("q_hat", self.vec("q_hat"))

    def advance(self, t, h):
        gains = self.group("gains")                     # tunable between steps
        if gains != self.model.gains:
            self.model.gains = gains
        return self._update(self.model, t)

    def fast_arrays(self):
        # the step Python just took packed the current gains into kernel.params
        return "FJR_CONTROLLER", self.model.kernel.arrays
