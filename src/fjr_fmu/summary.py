"""The end-of-run summary, for the robot system (columns it recognises)."""

from __future__ import annotations

import numpy as np


def robot_summary(columns: list[str], data: np.ndarray) -> dict[str, float]:
    """Max tracking errors, max torques and min contact force, where the
    recorded columns allow: P error = controller.P_d - plant.y, force error
    = controller.f_d - plant.f. A sampler's output recorded at t_k+1 is what
    it computed at t_k, so the desired values are aligned one row back.
    The velocity error uses the central difference of P_d (its error,
    h^2/6 |P_d'''| < 1e-6 m/s at 1 ms, is far below what it measures)."""
    col = {c: i for i, c in enumerate(columns)}
    out = {}
    if len(data) < 3:
        return out
    t = data[:, 0]

    def series(name, sampled=False):
        values = data[:, col[name]]
        return values[1:] if sampled else values[:-1]
    if "controller.P_d" in col and "plant.y" in col:
        P_d, y = series("controller.P_d", True), series("plant.y")
        out["max |P_d - P| (m)"] = float(np.abs(P_d - y).max())
        if "plant.yd" in col:
            h = t[1] - t[0]
            Pd_rate = np.gradient(P_d, h)
            out["max |P_d' - P'| (m/s)"] = float(np.abs(Pd_rate - series("plant.yd"))[1:-1].max())
    if "controller.f_d" in col and "plant.f" in col:
        out["max |f_d - f| (N)"] = float(np.abs(series("controller.f_d", True) - series("plant.f")).max())
    for i in (1, 2):
        if f"controller.tau[{i}]" in col:
            out[f"max |tau[{i}]| (N m)"] = float(np.abs(data[:, col[f"controller.tau[{i}]"]]).max())
    if "plant.f" in col:
        out["min f (N)"] = float(data[:, col["plant.f"]].min())
    return out
