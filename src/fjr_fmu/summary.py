"""The end-of-run summary, for the robot system (columns it recognises).

Computed block by block as the run goes (memory does not grow with its length):
max tracking errors, max torques and min contact force, where the recorded
columns allow. P error = controller.P_d - plant.y, force error =
controller.f_d - plant.f, each sampler value on the time it was computed at
(a sampler's value recorded at t_k+1 belongs to t_k, as in
:class:`~fjr_fmu.results.Aligned`). The velocity error uses the central
difference of P_d (its error, h^2/6 max|P_d'''| < 1e-6 m/s at 1 ms, is far
below what it measures).
"""

from __future__ import annotations

import numpy as np

COLUMNS = {"P_d": "controller.P_d", "y": "plant.y", "yd": "plant.yd", "f_d": "controller.f_d",
           "f": "plant.f", "tau1": "controller.tau[1]", "tau2": "controller.tau[2]"}


class RobotSummary:
    """Feed it every row of a run, a block at a time (``rows``); ``result``
    gives the figures."""

    def __init__(self, columns: list[str]):
        at = {c: i for i, c in enumerate(columns)}
        self.i = {key: at.get(name) for key, name in COLUMNS.items()}
        self.tail = np.zeros((0, len(columns)))     # the last two rows before this block
        self.count, self.h = 0, None
        self.max = dict.fromkeys(("P", "V", "f", "tau1", "tau2"), 0.0)
        self.min_f = np.inf

    def has(self, *keys: str) -> bool:
        return all(self.i[k] is not None for k in keys)

    def rows(self, block: np.ndarray) -> None:
        if not len(block):
            return
        i, m = self.i, self.max
        X = np.concatenate([self.tail, block])      # X[j] is row k[j] of the run
        k = self.count - len(self.tail) + np.arange(len(X))
        new = k >= self.count
        if self.h is None and len(X) >= 2:          # k[0] = 0 until there are two rows
            self.h = X[1, 0] - X[0, 0]

        def peak(key, values):
            if len(values):
                m[key] = max(m[key], float(np.abs(values).max()))
        if self.has("P_d", "y"):                    # P_d of t_k (recorded at t_k+1) - y(t_k)
            peak("P", (X[1:, i["P_d"]] - X[:-1, i["y"]])[new[1:]])
        if self.has("f_d", "f"):
            peak("f", (X[1:, i["f_d"]] - X[:-1, i["f"]])[new[1:]])
        if self.has("P_d", "yd") and len(X) >= 3:
            # P_d' at t_k-2 by the central difference of P_d(t_k-3) and
            # P_d(t_k-1), recorded at rows k-2 and k; against yd(t_k-2), row k-2
            rate = (X[2:, i["P_d"]] - X[:-2, i["P_d"]]) / (2.0 * self.h)
            peak("V", (rate - X[:-2, i["yd"]])[new[2:] & (k[2:] >= 3)])
        for key in ("tau1", "tau2"):
            if self.has(key):
                peak(key, block[:, i[key]])
        if self.has("f"):
            self.min_f = min(self.min_f, float(block[:, i["f"]].min()))
        self.tail = X[-2:].copy()
        self.count += len(block)

    def result(self) -> dict[str, float]:
        if self.count < 3:
            return {}
        out = {}
        if self.has("P_d", "y"):
            out["max |P_d - P| (m)"] = float(self.max["P"])
            if self.has("yd"):
                out["max |P_d' - P'| (m/s)"] = float(self.max["V"])
        if self.has("f_d", "f"):
            out["max |f_d - f| (N)"] = float(self.max["f"])
        for n in (1, 2):
            if self.has(f"tau{n}"):
                out[f"max |tau[{n}]| (N m)"] = float(self.max[f"tau{n}"])
        if self.has("f"):
            out["min f (N)"] = float(self.min_f)
        return out


def robot_summary(columns: list[str], data: np.ndarray) -> dict[str, float]:
    """The summary of a whole results table."""
    summary = RobotSummary(columns)
    summary.rows(data)
    return summary.result()
