"""The end-of-run summary, for the robot system (columns it recognises)."""

from __future__ import annotations

import numpy as np

from .results import Aligned


def robot_summary(columns: list[str], data: np.ndarray) -> dict[str, float]:
    """Max tracking errors, max torques and min contact force, where the
    recorded columns allow: P error = controller.P_d - plant.y, force error
    = controller.f_d - plant.f, each sampler value on the time it was
    computed at (:class:`~fjr_fmu.results.Aligned`). The velocity error uses
    the central difference of P_d (its error, h^2/6 max|P_d'''| < 1e-6 m/s
    at 1 ms, is far below what it measures)."""
    out = {}
    if len(data) < 3:
        return out
    s = Aligned(columns, data)
    if s.has("controller.P_d", "plant.y"):
        P_d = s["controller.P_d"]
        out["max |P_d - P| (m)"] = float(np.abs(P_d - s["plant.y"]).max())
        if s.has("plant.yd"):
            rate = np.gradient(P_d, s.t[1] - s.t[0])
            out["max |P_d' - P'| (m/s)"] = float(np.abs(rate - s["plant.yd"])[1:-1].max())
    if s.has("controller.f_d", "plant.f"):
        out["max |f_d - f| (N)"] = float(np.abs(s["controller.f_d"] - s["plant.f"]).max())
    for i in (1, 2):
        if s.has(f"controller.tau[{i}]"):
            out[f"max |tau[{i}]| (N m)"] = float(np.abs(data[:, s.col[f"controller.tau[{i}]"]]).max())
    if s.has("plant.f"):
        out["min f (N)"] = float(data[:, s.col["plant.f"]].min())
    return out
