"""Robust hybrid position/force controller (sections 3-5, notes section 4).

One call of :meth:`Controller.update` is the maths of one 1 kHz sample.

==========  ==============================================================  =====
identifier  meaning                                                         paper
==========  ==============================================================  =====
E           position directions: [t] pressing the wall, [n, t] in free      eq 25
            motion (both coordinates position-controlled)
z_p         desired - actual position along E, and its derivatives          eq 33
z_f         f_d - f, and z_f'                                               eq 34
I_p, I_f    integrals of z_p, z_f (controller states)                       eq 33-34
S_p         (d/dt + kp)^4 I_p = z''' + 4kp z'' + 6kp^2 z' + 4kp^3 z + kp^4 I eq 33*
S_f         (d/dt + kf)^2 I_f = z_f' + 2kf z_f + kf^2 I_f                   eq 34
Gamma       commanded [P'''', f''] = desired + surface terms + Kd sat(S/phi) eq 41,43*
v           commanded q'''' = J^-1 (E P'''' - a_q), a_q = X'''' at q''''=0   eq 27
tau         inverse dynamics of the controller's model (hat) at v, F''      eq 20, 42
Kd          switching gains; default from the disturbance bound (eq 52)     eq 52
==========  ==============================================================  =====

(*) eq 33 prints ^2 (typo); eq 43 prints -Kd: with z = desired - actual the
switching term enters with +, so that S' = -Kd sat(S/phi) (notes 4).
sat(x) = x for |x| <= 1, sgn(x) otherwise (eq 64 drops the |x|).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..native import layout
from . import arm as model
from .. import native
from .parameters import Gains, Robot, Setup, Task, Wall
from .trajectory import S9_DERIVATIVES, X_d, f_d

COND_MAX = 1e6   # cond(J) beyond which the arm is taken to be singular


class ControllerError(ValueError):
    """The controller cannot compute a torque (singular J, non-finite input)."""


class Output(NamedTuple):
    tau: np.ndarray      # motor torques (2,)
    v: np.ndarray        # commanded q'''' (2,), for the estimator
    P_d: float           # desired tangential position
    f_d: float           # desired normal force
    S_p: np.ndarray      # position sliding surface(s)
    S_f: float           # force sliding surface
    e_P: np.ndarray      # position error(s) z_p
    e_f: float           # force error z_f
    P_d_dot: float       # desired tangential velocity P_d'


def sat(x):
    return np.clip(x, -1.0, 1.0)


def directions(wall: Wall) -> np.ndarray:
    """Columns: the position-controlled directions (eq 25's R_p)."""
    return wall.t[:, None] if wall.model != "none" else np.stack([wall.n, wall.t], axis=1)


def torque(robot: Robot, x: np.ndarray, F: np.ndarray, X4: np.ndarray,
           f2: float, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Torque and q'''' that give end-effector X'''' = X4 and normal-force
    f'' = f2 from state x = [q, q', q'', q'''] with F = [F, F']:
    q'''' = J^-1 (X4 - a_q) (eq 27), tau from eq 20."""
    q = np.concatenate([x[:4], np.zeros((1, 2))])
    Jq = model.J(robot, q[:1])[0]
    a_q = model.X(robot, q)[4]
    q[4] = np.linalg.solve(Jq, X4 - a_q)
    return model.inverse_dynamics(robot, q, np.concatenate([F[:2], [n * f2]])), q[4]


def linear_terms(robot: Robot, x, F, E, n, contact: bool):
    """tau = H Gamma + g (eq 40 in the constraint frame): H's columns for the
    position directions E and, pressing, the normal force; g at Gamma = 0."""
    m = E.shape[1]
    def tau_of(Gamma):
        return torque(robot, x, F, E @ Gamma[:m], Gamma[m] if contact else 0.0, n)[0]
    size = m + int(contact)
    g = tau_of(np.zeros(size))
    H = np.stack([tau_of(e) - g for e in np.eye(size)], axis=1)
    return H, g


class Controller:
    """The sliding-mode hybrid controller with its own ("hat") robot model.

    :meth:`update` is the Python reference of one sample, on model.py's
    jets; with the compiled kernels (:mod:`fjr_fmu.native`) kernels.c's
    ``fjr_controller_update`` runs instead. Both keep the controller's
    state in ``kernel.state`` (fjr_controller_state_t): the integrals I_p
    (one per direction) and I_f, the last sample's z_p and z_f (trapezoid
    rule), and 1 once there was one."""

    def __init__(self, robot: Robot, wall: Wall, task: Task, gains: Gains, h: float):
        self.robot, self.wall, self.task, self.gains, self.h = robot, wall, task, gains, h
        self.E = directions(wall)
        self.contact = wall.model != "none"
        self.hold = hold_torque(robot, wall, task)
        self.kernel = native.Buffers(params=self.params(),
                                     state=np.zeros(len(layout.slots("fjr_controller_state_t"))),
                                     x=np.zeros((4, 2)),
                                     out=np.zeros(len(layout.slots("fjr_sample_t"))))
        self.packed_gains = gains            # the gains kernel.params holds

    def check_state(self) -> None:
        """ValueError unless the state (a restored one) says 0 or 1 for
        whether there was a sample (``started``, a flag to the kernel)."""
        started = self.kernel.state[layout.slots("fjr_controller_state_t")["started"]]
        if started not in (0.0, 1.0):
            raise ValueError(f"field model.kernel.state holds started = {float(started)!r}: "
                             f"a flag must be 0 or 1")

    def params(self) -> np.ndarray:
        """fjr_controller_t of kernels.h."""
        s9 = [[0.0] * (10 - len(c)) + c for c in S9_DERIVATIVES[:5]]
        return layout.pack("fjr_controller_t", robot=self.robot, wall=self.wall, task=self.task,
                           gains=self.gains, sampling={"h": self.h}, cond_max=COND_MAX, s9=s9,
                           hold=self.hold)

    @native.twin("controller_update")
    def update(self, t: float, x: np.ndarray, f: float, fd: float) -> Output:
        """Torque from the estimate x = [q, q', q'', q'''] and the force f, f'
        at sample time t."""
        self.check_finite(x, f, fd)
        x = np.asarray(x, dtype=float)
        c = np.linalg.cond(model.J(self.robot, x[:1])[0])
        if c > COND_MAX:
            raise singular_error(x, c)
        g, E, n = self.gains, self.E, self.wall.n
        kp, kf = g.kp, g.kf
        Xd = X_d(self.task, self.wall.x_w, t)
        z = (Xd[:4] - model.X(self.robot, x)) @ E                   # z .. z''' per direction
        fdj = f_d(self.task, t) if self.contact else np.zeros(3)
        z_f = fdj[:2] - [f, fd] if self.contact else np.zeros(2)
        tg = self.wall.t
        if t < self.task.t_rest:          # the rest at A: the preload held open loop
            return Output(self.hold.copy(), np.zeros(2), float(Xd[0] @ tg), float(fdj[0]),
                          np.zeros(E.shape[1]), 0.0, z[0], float(z_f[0]), float(Xd[1] @ tg))
        I_p, I_f = self._integrate(z[0], z_f[0])
        S_p = z[3] + 4 * kp * z[2] + 6 * kp ** 2 * z[1] + 4 * kp ** 3 * z[0] + kp ** 4 * I_p
        P4 = (Xd[4] @ E + 4 * kp * z[3] + 6 * kp ** 2 * z[2] + 4 * kp ** 3 * z[1]
              + kp ** 4 * z[0] + g.Kd_p * sat(S_p / g.phi_p))
        S_f = z_f[1] + 2 * kf * z_f[0] + kf ** 2 * I_f
        f2 = fdj[2] + 2 * kf * z_f[1] + kf ** 2 * z_f[0] + g.Kd_f * sat(S_f / g.phi_f)
        F = np.outer([f, fd], n) if self.contact else np.zeros((2, 2))
        tau, v = torque(self.robot, x, F, E @ P4, f2 if self.contact else 0.0, n)   # eqs 27, 20
        return Output(tau, v, float(Xd[0] @ tg), float(fdj[0]), S_p, float(S_f), z[0],
                      float(z_f[0]), float(Xd[1] @ tg))

    @native.twin("controller_held")
    def held(self, t: float) -> Output:
        """The outputs before the first sample, at time t: the torque that
        holds the arm at A (:func:`hold_torque`), v = 0, the desired
        position, rate and force; surfaces and errors 0."""
        Xd, m = X_d(self.task, self.wall.x_w, t), self.E.shape[1]
        return Output(self.hold.copy(), np.zeros(2), float(Xd[0] @ self.wall.t),
                      float(f_d(self.task, t)[0]) if self.contact else 0.0, np.zeros(m), 0.0,
                      np.zeros(m), 0.0, float(Xd[1] @ self.wall.t))

    def _integrate(self, z_p: np.ndarray, z_f: float) -> tuple[np.ndarray, float]:
        """I_p, I_f by the trapezoid rule up to this sample (kept in the state)."""
        s, m = layout.View("fjr_controller_state_t", self.kernel.state), len(z_p)
        I_p, I_f = s.I_p[:m].copy(), s.I_f
        if s.started:
            I_p = I_p + 0.5 * self.h * (s.z_p[:m] + z_p)
            I_f = I_f + 0.5 * self.h * (s.z_f + z_f)
        s.I_p[:m], s.I_f, s.z_p[:m], s.z_f, s.started = I_p, I_f, z_p, z_f, 1.0
        return I_p, I_f

    @staticmethod
    def check_finite(x, f, fd):
        if not (np.all(np.isfinite(x)) and math.isfinite(f) and math.isfinite(fd)):
            raise ControllerError(f"controller input is not finite: x = {x.tolist()}, "
                                  f"f = {f}, f' = {fd}")


def hold_torque(robot: Robot, wall: Wall, task: Task) -> np.ndarray:
    """The motor torque that holds the arm at rest at A pressing with the
    preload f0, from this model: K (qm0 - q0) of the rest state (notes 2).
    During the task's rest (``task.t_rest``) the controller holds it open
    loop while the estimator converges."""
    from .plant import initial_state                 # here: plant needs no controller
    rest = initial_state(Setup(robot=robot, wall=wall, task=task))
    return robot.K @ (rest.qm - rest.q)


def singular_error(x: np.ndarray, c: float) -> ControllerError:
    return ControllerError(f"Jacobian is singular at q = {x[0].tolist()} rad "
                           f"(cond(J) = {c:.3g} > {COND_MAX:g}): the arm is "
                           f"stretched or folded, the end effector cannot be steered")


def desired_jets(robot: Robot, setup: Setup, t: float) -> tuple[np.ndarray, np.ndarray]:
    """q .. q'''' and F .. F'' of the ideal task motion at time t."""
    wall = setup.wall
    Xj = X_d(setup.task, wall.x_w, t)
    q = model.joint_jet(robot, model.inverse_kinematics(robot, *Xj[0]), Xj)
    f = f_d(setup.task, t) if wall.model != "none" else np.zeros(3)
    return q, np.outer(f, wall.n)


def switching_gains(hat: Robot, true: Robot, setup: Setup, gains: Gains,
                    mu_p: float, mu_f: float, samples: int = 301) -> tuple[float, float]:
    """Kd_p, Kd_f from the disturbance bound (eq 52) for the uncertainty
    "the plant is ``true`` while the controller models ``hat``", with the
    transform estimator (experiment 1) reading the true plant through
    ``hat``.

    On the ideal task motion the true plant answers the controller's torque
    tau_hat = H_hat (Gamma + delta) + g_hat with [P'''', f''] = H^-1 (tau_hat - g),
    so S' = -pi - (I + Delta) Kd sat(S/phi) with (eq 51)

        I + Delta = H^-1 H_hat,   pi = H^-1 (tau_hat - g) - Gamma,
        delta = [4kp (z_hat''' - z''') + 6kp^2 (z_hat'' - z''), 2kf (z_hat_f' - z_f')]

    (eq 48: what the estimation error puts into the equivalent control).
    Eq 52, (I + Delta) Kd >= mu + |pi|, holds row by row for all t if
    Kd_i (1 + min Delta_ii) - sum_j max |Delta_ij| Kd_j = mu_i + max |pi_i|.
    mu (> 0) is the reaching rate outside the boundary layer."""
    wall, E, n = setup.wall, directions(setup.wall), setup.wall.n
    contact = wall.model != "none"
    pis, deltas = [], []
    for t in np.linspace(0.0, setup.task.duration, samples):
        q, F = desired_jets(true, setup, t)
        Gamma = np.concatenate([X_d(setup.task, wall.x_w, t)[4] @ E,
                                [f_d(setup.task, t)[2]] if contact else []])
        delta = _estimation_error_term(hat, true, wall, gains, q, F, E)[:len(Gamma)]
        H_hat, g_hat = linear_terms(hat, q[:4], F, E, n, contact)
        H, g = linear_terms(true, q[:4], F, E, n, contact)
        pis.append(np.linalg.solve(H, H_hat @ (Gamma + delta) + g_hat - g) - Gamma)
        deltas.append(np.linalg.solve(H, H_hat) - np.eye(len(Gamma)))
    pis, deltas = np.abs(pis), np.array(deltas)
    A = -np.abs(deltas).max(axis=0)
    np.fill_diagonal(A, 1.0 + deltas.diagonal(axis1=1, axis2=2).min(axis=0))
    mu = np.array([mu_p] * E.shape[1] + ([mu_f] if contact else []))
    Kd = np.linalg.solve(A, mu + pis.max(axis=0))
    if np.any(Kd <= 0) or np.any(np.diag(A) <= 0):
        raise ValueError("the uncertainty is too large for eq 52: (I + Delta) is not "
                         "diagonally dominant along the task")
    return float(Kd[:E.shape[1]].max()), float(Kd[-1]) if contact else 0.0


def _estimation_error_term(hat, true, wall, gains, q, F, E):
    """delta of eq 48 when the transform estimator reads the true state
    (qm from eq 1 of the true robot) through the model ``hat``."""
    from .estimator import transform            # imported here: estimator needs no controller
    from .sensors import Measurement
    qm = model.motor_jet(true, q, F)
    est = transform(hat, wall, Measurement(q[0], q[1], qm[0], qm[1], float(F[0] @ wall.n)))
    dX = (model.X(true, q[:4]) - model.X(hat, est.x)) @ E     # z_hat - z = X - X_hat
    kp, kf = gains.kp, gains.kf
    delta_p = 4 * kp * dX[3] + 6 * kp ** 2 * dX[2]
    delta_f = 2 * kf * (float(F[1] @ wall.n) - est.fd)
    return np.concatenate([delta_p, [delta_f]])
