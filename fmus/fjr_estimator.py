"""FjrEstimator: x_hat = [q, q', q'', q'''] and f, f' from the sensors.

In the step from t_k it takes the readings y(t_k) and the controller's last
v (the commanded q''''), and holds the estimate x_hat(t_k) as its output.
"""

import copy

import numpy as np

from fjr_fmu.closedloop import estimate_signals
from fjr_fmu.components import ESTIMATOR
from fjr_fmu.estimator import LQE, make_estimator
from fjr_fmu.fmi import Component, flatten
from fjr_fmu.sensors import Measurement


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

    def advance(self, t, h):
        v_prev = None if self.k == 0 else np.array(self.vec("v"))
        return flatten(estimate_signals(self.model.update(self._reading(), v_prev)))

    def fast_arrays(self):
        e = self.model
        if isinstance(e, LQE):
            return "FJR_LQE", {"arm": e.arm.ws.arrays, "force": e.force.ws.arrays}
        return "FJR_TRANSFORM", e.kernel.arrays
