"""The in-process closed loop: sensors -> estimator -> controller -> plant at
1 kHz with the timing of notes section 6.

At t_k = k h (k from an integer counter) the sensors sample the plant, the
estimator predicts with v_(k-1) and corrects with y(t_k), the controller
computes tau_k and v_k from x_hat(t_k), and the plant integrates over
[t_k, t_k+1) with tau_k held. This is the reference the co-simulation must
equal, and the performance baseline.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .controller import Controller
from .estimator import make_estimator
from .plant import Plant, advance, initial_state
from .scenarios import Scenario
from .sensors import Sensors
from .trajectory import X_d


class Loop:
    """The four parts of the loop and the sample counter: one step at a time."""

    def __init__(self, sc: Scenario):
        self.scenario = sc
        self.plant = Plant.from_setup(sc.setup, sc.integration)
        self.state = initial_state(sc.setup)
        self.sensors = Sensors(sc.noise)
        self.estimator = make_estimator(sc.estimation, sc.estimator_robot, sc.setup.wall, sc.sampling.h)
        self.controller = Controller(sc.controller_robot, sc.setup.wall, sc.setup.task,
                                     sc.gains, sc.sampling.h)
        self.k = 0
        self.v = None

    def sample(self) -> dict:
        """Sense, estimate and control at t_k; the record of this sample."""
        t = self.k * self.scenario.sampling.h
        f = self.plant.contact_force(self.state.Y, self.state.contact)
        y = self.sensors.measure(self.state.Y, f)
        est = self.estimator.update(y, self.v)
        out = self.controller.update(t, est.x, y.f, est.fd)
        self.v = out.v
        return record(self.plant, self.state, f, y, est, out, t)

    def step(self, tau) -> None:
        """Integrate the plant over [t_k, t_k+1) with tau held."""
        self.state, _ = advance(self.plant, self.state, tau, self.scenario.sampling.h)
        self.k += 1


def record(plant, state, f, y, est, out, t) -> dict:
    return {"time": t, **plant_signals(plant, state, f, y), **estimate_signals(est),
            **controller_signals(out)}


def plant_signals(plant, state, f, y) -> dict:
    """What the plant shows: true state, end effector, force, sensor readings."""
    (x, y_), (xd, yd) = plant.end_effector(state.Y).tolist()
    return {"q": state.q, "qd": state.qd, "qm": state.qm, "qmd": state.qmd,
            "x": x, "y": y_, "xd": xd, "yd": yd,
            "f": f, "contact": float(state.contact),
            "q_meas": y.q, "qd_meas": y.qd, "qm_meas": y.qm, "qmd_meas": y.qmd, "f_meas": y.f}


def estimate_signals(est) -> dict:
    return {"q_hat": est.x[0], "qd_hat": est.x[1], "qdd_hat": est.x[2], "qddd_hat": est.x[3],
            "f_hat": est.f, "fd_hat": est.fd}


def controller_signals(out) -> dict:
    """The controller's outputs; S_p, e_P along the path (the last position
    direction: the tangent, also in free motion)."""
    return {"tau": out.tau, "v": out.v, "P_d": out.P_d, "f_d": out.f_d,
            "S_p": float(out.S_p[-1]), "S_f": out.S_f, "e_P": float(out.e_P[-1]), "e_f": out.e_f,
            "P_d_dot": out.P_d_dot}


def simulate(sc: Scenario, progress: Callable[[int, int], None] | None = None) -> dict:
    """Run the scenario over its task; arrays of every recorded signal at
    t_0 .. t_N (the controller also runs at t_N; its torque is not applied)."""
    loop = Loop(sc)
    n = sc.steps
    rows = []
    for k in range(n + 1):
        rows.append(loop.sample())
        if k < n:
            loop.step(rows[-1]["tau"])
        if progress:
            progress(k, n)
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}


def tracking_errors(sc: Scenario, r: dict) -> dict:
    """Max |desired - actual| on the true plant: P (position along the path,
    m), V (its rate, m/s), f (normal force, N), and x, xd (the other
    coordinate, position-controlled in free motion); max |tau| (N m)."""
    Xd = np.array([X_d(sc.setup.task, sc.setup.wall.x_w, t)[:2] for t in r["time"]])
    return {"P": np.abs(Xd[:, 0, 1] - r["y"]).max(), "V": np.abs(Xd[:, 1, 1] - r["yd"]).max(),
            "f": np.abs(r["f_d"] - r["f"]).max(), "x": np.abs(Xd[:, 0, 0] - r["x"]).max(),
            "xd": np.abs(Xd[:, 1, 0] - r["xd"]).max(), "tau": np.abs(r["tau"]).max(axis=0)}
