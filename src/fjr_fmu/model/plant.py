"""The eight-state flexible-joint arm against a wall (eqs 1-2, notes 2).

State Y = [q1 q2 qm1 qm2 q1' q2' qm1' qm2'] (eq 11 drops qm2: typo), plus a
contact flag. The end effector exerts F = n f on the wall, f >= 0.

- rigid wall: while in contact, f is the force that keeps the constraint
  n.X = x_w (with Baumgarte stabilisation, so it does not drift); the end
  effector lifts off when f would become negative and, back at the wall,
  impacts perfectly plastically (the normal velocity is removed).
- compliant wall: f = k_w pen + c_w pen' while pressing (pen = n.X - x_w > 0).
- no wall: free motion.

:func:`advance` integrates one communication step with the torque held
constant, with fixed RK sub-steps; contact changes are located inside the
step by root finding on the integrator's own step, not snapped to the grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from math import cos, isfinite, nan, sin
from typing import NamedTuple

import numpy as np

from ..native import layout
from . import arm as model
from .. import native
from .parameters import Integration, Robot, Setup, Wall

MAX_EVENTS_PER_STEP = 20


class PlantError(RuntimeError):
    """The plant cannot go on (chattering contact, non-finite state)."""


class PlantState(NamedTuple):
    Y: np.ndarray          # [q, qm, q', qm'] (8,)
    contact: bool          # end effector on (rigid) or in (compliant) the wall

    @property
    def q(self):
        return self.Y[0:2]

    @property
    def qm(self):
        return self.Y[2:4]

    @property
    def qd(self):
        return self.Y[4:6]

    @property
    def qmd(self):
        return self.Y[6:8]


@dataclass(frozen=True)
class Plant:
    """What the plant simulates: the arm (with payload), the wall, numerics."""

    robot: Robot = field(default_factory=Robot)
    wall: Wall = field(default_factory=Wall)
    integration: Integration = field(default_factory=Integration)

    @classmethod
    def from_setup(cls, setup: Setup, integration: Integration | None = None) -> Plant:
        return cls(setup.plant_robot, setup.wall, integration or Integration())

    @cached_property
    def kernel_buffers(self) -> native.Buffers:
        """fjr_plant_t of kernels.h, and the arrays of its kernels (compiled.py)."""
        params = layout.pack("fjr_plant_t", robot=self.robot, wall=self.wall,
                             integration=self.integration)
        return native.Buffers(params=params, Y=np.zeros(8), tau=np.zeros(2), out=np.zeros(8),
                              X=np.zeros((2, 2)), contact=np.zeros(1),
                              events=np.zeros((MAX_EVENTS_PER_STEP, 2)))

    # --- the right-hand side, written out for 2x2 speed ----------------------
    # The integrator calls this 4 times per sub-step; generic jets cost ~100x
    # more. Its only Python spelling (plant.c follows it operation by
    # operation): tests/test_model.py holds its free motion to an independent
    # Lagrangian, tests/test_plant.py's inverse-dynamics round trip its
    # contact force to fjr_fmu.model.arm.

    def _terms(self, Y):
        """Everything eqs 1-2 and the contact need at state Y, as floats:
        D^-1 h1 (h1 = K (qm - q) - C - Bl q'), J^T n, D^-1 J^T n, n.X - x_w,
        n.J q' and n.J' q'."""
        r, (nx, ny) = self.robot, self.wall.n
        q1, q2, qm1, qm2, w1, w2, _, _ = Y.tolist()
        try:
            s1, c1, s2, c2 = sin(q1), cos(q1), sin(q2), cos(q2)
            s12, c12 = sin(q1 + q2), cos(q1 + q2)
        except ValueError:      # an infinite angle: NaN, as C's sin gives, so the step
            s1 = c1 = s2 = c2 = s12 = c12 = nan      # fails as a PlantError, not here
        D11, D12, D22 = r.d1 + 2 * r.d2 * c2, r.d3 + r.d2 * c2, r.d3
        h1 = (r.k1 * (qm1 - q1) + r.d2 * s2 * (2 * w1 * w2 + w2 * w2) - r.bl1 * w1,
              r.k2 * (qm2 - q2) - r.d2 * s2 * w1 * w1 - r.bl2 * w2)
        J11, J12 = -r.l1 * s1 - r.l2 * s12, -r.l2 * s12
        J21, J22 = r.l1 * c1 + r.l2 * c12, r.l2 * c12
        Jn = (J11 * nx + J21 * ny, J12 * nx + J22 * ny)
        w12 = w1 + w2
        pen = nx * (r.l1 * c1 + r.l2 * c12) + ny * (r.l1 * s1 + r.l2 * s12) - self.wall.x_w
        pen_d = Jn[0] * w1 + Jn[1] * w2
        pen_dd0 = -(nx * (r.l1 * c1 * w1 * w1 + r.l2 * c12 * w12 * w12)
                    + ny * (r.l1 * s1 * w1 * w1 + r.l2 * s12 * w12 * w12))
        D = (D11, D12, D22)
        return _solve_D(D, h1), Jn, _solve_D(D, Jn), pen, pen_d, pen_dd0

    def penetration(self, Y: np.ndarray) -> tuple[float, float]:
        """pen = n.X - x_w (> 0 inside the wall) and its rate n.J q'."""
        return self._terms(Y)[3:5]

    def _force(self, terms, contact: bool) -> float:
        if not contact or self.wall.model == "none":
            return 0.0
        Dh1, Jn, DJn, pen, pen_d, pen_dd0 = terms
        if self.wall.model == "compliant":
            return max(0.0, self.wall.k_w * pen + self.wall.c_w * pen_d)
        # f = (n J D^-1 J^T n)^-1 [n J D^-1 h1 + n J' q' + 2a pen' + b^2 pen]
        # (notes 2): the force that makes pen'' = -2 a pen' - b^2 pen.
        a, b = self.integration.alpha, self.integration.beta
        return ((Jn[0] * Dh1[0] + Jn[1] * Dh1[1] + pen_dd0 + 2 * a * pen_d + b * b * pen)
                / (Jn[0] * DJn[0] + Jn[1] * DJn[1]))

    @native.twin("contact_force")
    def contact_force(self, Y: np.ndarray, contact: bool) -> float:
        """Normal force f the end effector exerts on the wall in state Y."""
        return self._force(self._terms(Y), contact)

    @native.twin("end_effector")
    def end_effector(self, Y: np.ndarray) -> np.ndarray:
        """[[x, y], [x', y']] of the end effector in state Y (model.X to order 1)."""
        return model.X(self.robot, np.stack([Y[0:2], Y[4:6]]))

    def rhs(self, Y: np.ndarray, tau, contact: bool) -> np.ndarray:
        """Y' from eqs 1-2: q'' = D^-1 (h1 - J^T n f), Im qm'' = tau - Bm qm'
        - K (qm - q), with the contact force f of the current mode."""
        r = self.robot
        terms = self._terms(Y)
        f = self._force(terms, contact)
        Dh1, _, DJn = terms[0], terms[1], terms[2]
        q1, q2, qm1, qm2, w1, w2, wm1, wm2 = Y.tolist()
        return np.array([
            w1, w2, wm1, wm2,
            Dh1[0] - DJn[0] * f, Dh1[1] - DJn[1] * f,
            (tau[0] - r.bm1 * wm1 - r.k1 * (qm1 - q1)) / r.Im1,
            (tau[1] - r.bm2 * wm2 - r.k2 * (qm2 - q2)) / r.Im2])

    # --- events ---------------------------------------------------------------

    def guard(self, Y: np.ndarray, contact: bool) -> float:
        """Must stay <= 0 in the current mode; crossing zero is an event."""
        if self.wall.model == "none":
            return -1.0
        if self.wall.model == "rigid" and contact:
            return -self.contact_force(Y, True)      # lift-off when f < 0
        pen, _ = self.penetration(Y)
        return -pen if contact else pen              # leave / reach the wall

    def switch(self, Y: np.ndarray, contact: bool) -> PlantState:
        """The state just after a contact event in mode ``contact``."""
        if self.wall.model == "compliant" or contact:
            return PlantState(Y, not contact)
        Y = self.plastic_impact(Y)
        return PlantState(Y, bool(self.contact_force(Y, True) >= 0.0))

    def plastic_impact(self, Y: np.ndarray) -> np.ndarray:
        """Remove the normal velocity with an impulse along J^T n:
        q'+ = q'- - D^-1 J^T n (n J D^-1 J^T n)^-1 n J q'-. Motor velocities
        are unchanged: the joint springs transmit no impulse."""
        r, n = self.robot, self.wall.n
        q, qd = Y[0:2], Y[4:6]
        Jn = model.J(r, q[None])[0].T @ n
        Dinv_Jn = np.linalg.solve(model.D(r, q[None])[0], Jn)
        Y = Y.copy()
        Y[4:6] = qd - Dinv_Jn * (Jn @ qd) / (Jn @ Dinv_Jn)
        return Y


def _solve_D(D: tuple[float, float, float], b) -> tuple[float, float]:
    """D^-1 b for the symmetric 2x2 D = (D11, D12, D22)."""
    D11, D12, D22 = D
    det = D11 * D22 - D12 * D12
    return ((D22 * b[0] - D12 * b[1]) / det, (D11 * b[1] - D12 * b[0]) / det)


# --- integration ---------------------------------------------------------------

def rk4(plant: Plant, Y: np.ndarray, tau: np.ndarray, contact: bool, h: float) -> np.ndarray:
    """One classical Runge-Kutta step of length h in a fixed contact mode."""
    k1 = plant.rhs(Y, tau, contact)
    k2 = plant.rhs(Y + 0.5 * h * k1, tau, contact)
    k3 = plant.rhs(Y + 0.5 * h * k2, tau, contact)
    k4 = plant.rhs(Y + h * k3, tau, contact)
    return Y + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


@native.twin("rk4_guard")
def rk4_guard(plant: Plant, Y: np.ndarray, tau: np.ndarray, contact: bool,
              h: float) -> tuple[np.ndarray, float]:
    """The RK4 step and the guard at its end."""
    Y1 = rk4(plant, Y, tau, contact, h)
    return Y1, plant.guard(Y1, contact)


class Event(NamedTuple):
    t: float            # time of the event, relative to the step start
    contact: bool       # the contact flag after it


def substep(plant: Plant, state: PlantState, tau: np.ndarray, h: float,
            t0: float = 0.0) -> tuple[PlantState, list[Event]]:
    """Integrate over [t0, t0 + h], locating and handling contact events."""
    Y, contact = state
    t, end, events = t0, t0 + h, []
    while t < end:
        left = end - t
        Y1, g1 = rk4_guard(plant, Y, tau, contact, left)
        if g1 <= 0.0:
            return PlantState(Y1, contact), events
        if not np.isfinite(g1):
            raise PlantError(f"plant state is no longer finite near t = {t:.9g} s")
        if len(events) == MAX_EVENTS_PER_STEP:
            raise PlantError(f"contact chatters: {len(events)} events within "
                             f"{h:g} s near t = {t:.9g} s")
        s = _event_time(plant, Y, tau, contact, left)
        state_after = plant.switch(rk4_guard(plant, Y, tau, contact, s)[0], contact)
        Y, contact = state_after
        t += s
        events.append(Event(t, contact))
    return PlantState(Y, contact), events


def _event_time(plant, Y, tau, contact, left) -> float:
    """First s in (0, left] where the guard of the RK step of length s is 0."""
    def g(s):
        return rk4_guard(plant, Y, tau, contact, s)[1]
    if plant.guard(Y, contact) >= 0.0:
        return 0.0
    return brentq(g, 0.0, left, xtol=1e-14, rtol=4 * np.finfo(float).eps)


def brentq(f, a: float, b: float, xtol: float, rtol: float, maxiter: int = 100) -> float:
    """A root of f in [a, b] (f(a), f(b) of opposite signs): Brent's method
    step for step as scipy.optimize.brentq (its brentq.c), so the events
    land where they did when the FMUs used scipy; an FMU's run time needs
    numpy only (tests hold the two equal)."""
    xpre, xcur = float(a), float(b)
    fpre, fcur = f(xpre), f(xcur)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if (fpre < 0.0) == (fcur < 0.0):
        raise PlantError("event location: the guard has the same sign at both ends of the step")
    xblk = fblk = spre = scur = 0.0
    for _ in range(maxiter):
        if fpre != 0.0 and fcur != 0.0 and (fpre < 0.0) != (fcur < 0.0):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:                                     # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:                                                # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry                          # good short step
            else:
                spre = scur = sbis                               # bisect
        else:
            spre = scur = sbis                                   # bisect
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = f(xcur)
    raise PlantError(f"event location did not converge in {maxiter} iterations")


@native.twin("advance")
def advance(plant: Plant, state: PlantState, tau, h: float) -> tuple[PlantState, list[Event]]:
    """Advance the plant over one communication step of length h with the
    torque ``tau`` held constant (zero-order hold). Returns the new state and
    the contact events inside the step (times relative to its start).
    Compiled: plant.c's fjr_plant_advance, these steps in C."""
    tau = np.asarray(tau, dtype=float)
    if tau.shape != (2,) or not all(map(isfinite, tau.tolist())):
        raise PlantError(f"torque must be two finite numbers, got {tau.tolist()}")
    n = plant.integration.substeps
    events: list[Event] = []
    for i in range(n):
        # sub-step boundaries from an integer counter, never by addition
        t_i, t_next = i * h / n, (i + 1) * h / n
        state, ev = substep(plant, state, tau, t_next - t_i, t_i)
        events += ev
    _check_diverged(plant, state)
    return state, events


SPEEDS = ("qd[1]", "qd[2]", "qmd[1]", "qmd[2]")


def _check_diverged(plant: Plant, state: PlantState) -> None:
    Y = state.Y.tolist()
    if not all(map(isfinite, Y)):
        raise PlantError("plant state is no longer finite")
    omega_max = plant.integration.omega_max
    for name, w in zip(SPEEDS, Y[4:]):
        if abs(w) > omega_max:
            raise PlantError(f"the loop diverged: {name} = {w:.4g} rad/s "
                             f"exceeds Integration.omega_max = {omega_max:g} rad/s")


def initial_state(setup: Setup) -> PlantState:
    """At rest at A, pressing the wall with the preload f0 (notes 2), for
    the arm the plant simulates: :func:`rest_state` of the plant's robot."""
    Y, contact = rest_state(setup.plant_robot, setup.wall, setup.task)
    return PlantState(Y, contact)


@native.twin("rest_state")
def rest_state(robot: Robot, wall: Wall, task) -> tuple[np.ndarray, bool]:
    """Y and the contact flag at rest at A pressing with the preload f0:
    qm0 = q0 + K^-1 J(q0)^T n f0, all velocities zero. A compliant wall is
    entered by f0 / k_w so that it carries the preload; without a wall the
    preload is zero. (setup.c's fjr_rest_state in production.)"""
    f0 = task.f0 if wall.model != "none" else 0.0
    depth = f0 / wall.k_w if wall.model == "compliant" else 0.0
    q0 = model.inverse_kinematics(robot, wall.x_w + depth, task.y_A)
    Jn = model.J(robot, q0[None])[0].T @ wall.n
    qm0 = q0 + Jn * f0 / np.array([robot.k1, robot.k2])
    contact = wall.model != "none" and (wall.model == "rigid" or depth > 0)
    return np.concatenate([q0, qm0, np.zeros(4)]), contact
