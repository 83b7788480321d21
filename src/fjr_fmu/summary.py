"""The end-of-run summary, for the robot system (columns it recognises).

Computed row by row as the run goes (memory does not grow with its length):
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
    """Feed it every row of a run (``row``); ``result`` gives the figures."""

    def __init__(self, columns: list[str]):
        at = {c: i for i, c in enumerate(columns)}
        self.i = {key: at.get(name) for key, name in COLUMNS.items()}
        self.before: list = []          # the last two rows
        self.rows, self.h = 0, None
        self.max = dict.fromkeys(("P", "V", "f", "tau1", "tau2"), 0.0)
        self.min_f = np.inf

    def has(self, *keys: str) -> bool:
        return all(self.i[k] is not None for k in keys)

    def row(self, r) -> None:
        i, m = self.i, self.max
        if self.before:
            last = self.before[-1]
            if self.h is None:
                self.h = r[0] - last[0]
            if self.has("P_d", "y"):                 # P_d of t_k (recorded at t_k+1) - y(t_k)
                m["P"] = max(m["P"], abs(r[i["P_d"]] - last[i["y"]]))
            if self.has("f_d", "f"):
                m["f"] = max(m["f"], abs(r[i["f_d"]] - last[i["f"]]))
        if self.rows >= 3 and self.has("P_d", "yd"):
            # P_d' at t_k-2 by the central difference of P_d(t_k-3) and
            # P_d(t_k-1), recorded at rows k-2 and k; against yd(t_k-2), row k-2
            first = self.before[0]
            rate = (r[i["P_d"]] - first[i["P_d"]]) / (2.0 * self.h)
            m["V"] = max(m["V"], abs(rate - first[i["yd"]]))
        for k in ("tau1", "tau2"):
            if self.has(k):
                m[k] = max(m[k], abs(r[i[k]]))
        if self.has("f"):
            self.min_f = min(self.min_f, r[i["f"]])
        self.before = (self.before + [r])[-2:]
        self.rows += 1

    def result(self) -> dict[str, float]:
        if self.rows < 3:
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
    for r in data:
        summary.row(r)
    return summary.result()
