"""FjrEstimator: x_hat = [q, q', q'', q'''] and f, f' from the sensors.

In the step from t_k it takes the readings y(t_k) and the controller's last
v (the commanded q''''), and holds the estimate x_hat(t_k) as its output.
"""

import copy

import numpy as np

from fjr_fmu.model.closedloop import estimate_signals
from fjr_fmu.fmu.components import ESTIMATOR
from fjr_fmu.model.estimator import LQE, make_estimator
from fjr_fmu.fmu.fmi import Component, stretched
from fjr_fmu.fmu.values import flatten
from fjr_fmu.model.parameters import Setup
from fjr_fmu.model.plant import initial_state
from fjr_fmu.model.sensors import Measurement


class FjrEstimator(Component, declaration=ESTIMATOR):
    def build(self, p):
        return make_estimator(p["estimation"], p["robot"], p["wall"], p["sampling"].h)

    def _reading(self):
        v = self.values
        return Measurement(np.array(self.vec("q_meas")), np.array(self.vec("qd_meas")),
                           np.array(self.vec("qm_meas")), np.array(self.vec("qmd_meas")),
                           float(v["f_meas"]))

    def outputs_at_start(self):
        # What the first sample will show, without spending it.
        return flatten(estimate_signals(copy.deepcopy(self.model).update(self._reading(), None)))

    def outputs_held(self):
        # the rest state at A its parameters imply
        rest = initial_state(Setup(robot=self.group("robot"), wall=self.group("wall"),
                                   task=self.group("task")))
        f0 = self.group("task").f0 if self.group("wall").model != "none" else 0.0
        zero = np.zeros(2)
        return flatten({"q_hat": rest.q, "qd_hat": zero, "qdd_hat": zero, "qddd_hat": zero,
                        "f_hat": f0, "fd_hat": 0.0})

    def impossible_inputs(self):
        return stretched("q_meas", self.vec("q_meas"))

    def advance(self, t, h):
        v_prev = None if self.first_sample else np.array(self.vec("v"))
        return flatten(estimate_signals(self.model.update(self._reading(), v_prev)))

    def fast_arrays(self):
        e = self.model
        if isinstance(e, LQE):
            return "FJR_LQE", {"arm": e.arm.ws.arrays, "force": e.force.ws.arrays}
        return "FJR_TRANSFORM", e.kernel.arrays
