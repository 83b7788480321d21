"""The end-of-run summary, for the robot system (columns it recognises).

Computed block by block as the run goes (memory does not grow with its length):
max tracking errors, max torques and min contact force, where the recorded
columns allow. P error = controller.P_d - plant.y, velocity error =
controller.P_d_dot - plant.yd (the trajectory's analytic P_d'), force error
= controller.f_d - plant.f, each sampler value on the time it was computed
at (a sampler's value recorded at t_k+1 belongs to t_k, as in
:class:`~fjr_fmu.cosim.results.Aligned`).
"""

from __future__ import annotations

import numpy as np

# the labels of the error figures (as printed, and the sweep's columns)
P_ERR, V_ERR, F_ERR = "max |P_d - P| (m)", "max |P_d' - P'| (m/s)", "max |f_d - f| (N)"
TAU_MAX, F_MIN = "max |tau[{n}]| (N m)", "min f (N)"
# every figure a summary can give, in its order
FIGURES = (P_ERR, V_ERR, F_ERR, TAU_MAX.format(n=1), TAU_MAX.format(n=2), F_MIN)

COLUMNS = {"P_d": "controller.P_d", "y": "plant.y", "P_d_dot": "controller.P_d_dot",
           "yd": "plant.yd", "f_d": "controller.f_d",
           "f": "plant.f", "tau1": "controller.tau[1]", "tau2": "controller.tau[2]"}


class RobotSummary:
    """Feed it every row of a run, a block at a time (``rows``); ``result``
    gives the figures."""

    def __init__(self, columns: list[str]):
        at = {c: i for i, c in enumerate(columns)}
        self.i = {key: at.get(name) for key, name in COLUMNS.items()}
        self.tail = np.zeros((0, len(columns)))     # the last row before this block
        self.count = 0
        self.max = dict.fromkeys(("P", "V", "f", "tau1", "tau2"), 0.0)
        self.min_f = np.inf

    def has(self, *keys: str) -> bool:
        return all(self.i[k] is not None for k in keys)

    def rows(self, block: np.ndarray) -> None:
        if not len(block):
            return
        i, m = self.i, self.max
        X = np.concatenate([self.tail, block])      # the last row before, then the block

        def peak(key, values):
            if len(values):
                m[key] = max(m[key], float(np.abs(values).max()))
        # desired of t_k (recorded at t_k+1, row k+1) - actual at t_k (row k)
        for key, desired, actual in (("P", "P_d", "y"), ("V", "P_d_dot", "yd"), ("f", "f_d", "f")):
            if self.has(desired, actual):
                peak(key, X[1:, i[desired]] - X[:-1, i[actual]])
        for key in ("tau1", "tau2"):
            if self.has(key):
                peak(key, block[:, i[key]])
        if self.has("f"):
            self.min_f = min(self.min_f, float(block[:, i["f"]].min()))
        self.tail = X[-1:].copy()
        self.count += len(block)

    def result(self) -> dict[str, float]:
        if self.count < 2:
            return {}
        out = {}
        if self.has("P_d", "y"):
            out[P_ERR] = float(self.max["P"])
        if self.has("P_d_dot", "yd"):
            out[V_ERR] = float(self.max["V"])
        if self.has("f_d", "f"):
            out[F_ERR] = float(self.max["f"])
        for n in (1, 2):
            if self.has(f"tau{n}"):
                out[TAU_MAX.format(n=n)] = float(self.max[f"tau{n}"])
        if self.has("f"):
            out[F_MIN] = float(self.min_f)
        return out


def robot_summary(columns: list[str], data: np.ndarray) -> dict[str, float]:
    """The summary of a whole results table."""
    summary = RobotSummary(columns)
    summary.rows(data)
    return summary.result()
