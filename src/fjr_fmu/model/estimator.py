"""Estimation of the linearised state x = [q, q', q'', q'''] (section 5.3).

=============  =======================================================  ======
identifier     meaning                                                  paper
=============  =======================================================  ======
x_hat          estimate of [q, q', q'', q'''], shape (4, 2) (a jet)     eq 21
v              commanded q'''' from the controller, drives prediction   eq 55
A, B           integrator chain, exact zero-order-hold discretisation   eq 54
C              measured orders (q, q' for the arm; f for the force)     eq 56
Qd, R          process noise (Van Loan) and measurement covariances      -
L, P           Kalman gain and error covariance                         eq 58-59
=============  =======================================================  ======

Two modes, as the paper's two experiments:

- ``transform`` (experiment 1): link and motor positions and velocities and
  the contact force are measured noise-free; q'' and q''' follow from the
  inverse of T (eq 19) with the robot model it is given (the plant's true
  parameters in experiment 1, notes 5), and f' from the rigid
  wall: in contact n.X''' = 0 fixes f' (see :func:`transform`).
- ``lqe`` (experiment 2): only q, q' (noisy) and f are measured. A Kalman
  filter on the quadruple-integrator chain q'''' = v (eqs 54-58, with the
  process-noise term G Qf G^T that eq 59 misses; G = B) estimates x. It
  starts from the first measurement (q, q' from it, q'' = q''' = 0 with the
  prior spread below) and runs the time-varying Riccati recursion, which
  converges to the steady-state discrete gain.

f' in experiment 2 (the paper is silent): a second Kalman filter on the
chain f'' = w (white), measuring f, gives f and f'. It needs no model and
no motor measurement; its lag on f' is that of a filter of bandwidth
(q_f / r_f)^(1/4)-ish, far above the force loop's kf = 60 /s.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..native import layout
from . import arm as model
from .. import native
from .parameters import Estimation, Robot, Wall
from .sensors import Measurement


class Estimate(NamedTuple):
    x: np.ndarray      # [q, q', q'', q'''] (4, 2)
    f: float           # normal contact force
    fd: float          # its time derivative


@native.twin("chain_matrices")
def chain_matrices(order: int, h: float, q_psd: float) -> tuple[np.ndarray, ...]:
    """Exact discretisation of the integrator chain x^(order) = u + w, white
    w of spectral density q_psd, u held over the sample (eq 54 per joint).

    The chain is nilpotent, so e^(A s) is a finite Taylor sum and
    e^(A s) G = [s^(n-1)/(n-1)!, ..., s, 1]: with a = n-1-i, b = n-1-j,

        A_ij = h^(j-i) / (j-i)!,  B_i = h^(a+1) / (a+1)!,
        Qd_ij = q int_0^h s^a s^b / (a! b!) ds = q h^(a+b+1) / ((a+b+1) a! b!).

    (Van Loan's expm form gives the same up to a cancellation that costs
    digits in Qd's smallest entries.) setup.c's fjr_chain_matrices in
    production (numpy's power differs from C's pow in the last bit)."""
    n = order
    i, j = np.indices((n, n))
    A = np.where(j >= i, h ** np.clip(j - i, 0, None) / _factorial(np.clip(j - i, 0, None)), 0.0)
    a = n - 1 - np.arange(n)
    B = (h ** (a + 1) / _factorial(a + 1))[:, None]
    ai, bj = a[:, None], a[None, :]
    Qd = q_psd * h ** (ai + bj + 1) / ((ai + bj + 1) * _factorial(ai) * _factorial(bj))
    return A, B, Qd


def _factorial(k: np.ndarray) -> np.ndarray:
    return np.vectorize(math.factorial, otypes=[float])(k)


class ChainKF:
    """Kalman filters on one integrator chain for m independent channels
    (the joints): the estimate is a jet (order, m). The channels share A, B,
    C and R; each has its process-noise density q_psd[c], so its own
    covariance and gain. The channels are computed together, as stacks of
    matrices: at these sizes numpy's per-call cost, not the arithmetic, is
    what a filter step costs. With the compiled kernels (:mod:`fjr_fmu.native`)
    a step after the first is kernels.c's ``fjr_kf_update``, on the same
    arrays."""

    def __init__(self, order: int, measured: int, h: float, q_psd,
                 r_std: np.ndarray, prior_std: np.ndarray):
        q_psd = np.atleast_1d(np.asarray(q_psd, dtype=float))
        m = len(q_psd)
        A, B, unit = chain_matrices(order, h, 1.0)
        self.C = np.eye(order)[:measured]
        self.prior = np.diag(np.asarray(prior_std, dtype=float) ** 2)
        self.eyes = np.repeat(np.eye(order)[None], m, axis=0)
        # the filter's arrays, shared with the kernel; x, P, L set by the first measurement
        self.ws = native.Buffers(A=A, B=B, Qd=q_psd[:, None, None] * unit,
                                 R=np.diag(np.asarray(r_std, dtype=float) ** 2),
                                 y=np.zeros((measured, m)), u=np.zeros(m), x=np.zeros((order, m)),
                                 P=np.zeros((m, order, order)), L=np.zeros((m, order, measured)))
        self.started = False

    A = property(lambda self: self.ws.A)
    B = property(lambda self: self.ws.B)
    Qd = property(lambda self: self.ws.Qd)
    R = property(lambda self: self.ws.R)
    x = property(lambda self: self.ws.x if self.started else None, doc="estimate (order, m)")
    P = property(lambda self: self.ws.P if self.started else None, doc="covariance (m, n, n)")
    gain = property(lambda self: self.ws.L if self.started else None, doc="last gain (m, n, p)")

    def steady_state(self, channel: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Steady-state prior covariance (discrete Riccati) and Kalman gain."""
        import scipy.linalg as sl        # here: scipy costs an FMU 0.3 s of start-up
        P = sl.solve_discrete_are(self.A.T, self.C.T, self.Qd[channel], self.R)
        return P, P @ self.C.T @ np.linalg.inv(self.C @ P @ self.C.T + self.R)

    def crossover_frequency(self, channel: int = 0, w_max: float = 1e4) -> float:
        """Frequency (rad/s) where the largest singular value of the return
        ratio falls through 1 (criterion b of section 5.3). The paper's
        L(s) = C (sI - A)^-1 K_f in its sampled form, with the steady-state
        gain: L(z) = C (zI - A)^-1 A L at z = e^(j w h)."""
        _, L = self.steady_state(channel)
        h = self.A[0, 1]
        w = np.logspace(-2, np.log10(min(w_max, np.pi / h)), 4000)
        n = len(self.A)
        gain = [np.linalg.svd(self.C @ np.linalg.solve(np.exp(1j * wi * h) * np.eye(n) - self.A,
                                                       self.A @ L), compute_uv=False)[0] for wi in w]
        below = np.nonzero(np.array(gain) < 1.0)[0]
        return float(w[below[0]]) if len(below) else float("inf")

    def update(self, y: np.ndarray, u: np.ndarray | None) -> np.ndarray:
        """Predict with the input u (m,) held over the last sample (skipped
        at the first call, which starts from y), then correct with y
        (measured, m). C measures the first p orders, so C P C^T, C P and
        L C are slices."""
        ws, p = self.ws, len(y)
        if not self.started:
            ws.x[:] = 0.0
            ws.x[:p] = y
            ws.P[:] = self.prior
            ws.P[:, :p, :p] = ws.R
            ws.L[:] = 0.0
            self.started = True
            return ws.x
        return self._step(y, u)

    @native.twin("kf_step")
    def _step(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        ws, p = self.ws, len(y)
        x = ws.A @ ws.x + ws.B * u
        P = ws.A @ ws.P @ ws.A.T + ws.Qd
        L = P[:, :, :p] @ _inverse(P[:, :p, :p] + ws.R)       # P C^T S^-1 (S symmetric)
        ws.x[:] = x + (L @ (y - x[:p]).T[:, :, None])[:, :, 0].T
        IKC = self.eyes.copy()
        IKC[:, :, :p] -= L
        LT = L.transpose(0, 2, 1)
        ws.P[:] = IKC @ P @ IKC.transpose(0, 2, 1) + L @ ws.R @ LT     # Joseph form
        ws.L[:] = L
        return ws.x


_ADJUGATE_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0]])


def _inverse(S: np.ndarray) -> np.ndarray:
    """Inverses of a stack of small symmetric innovation covariances (1x1
    and 2x2 by formula: numpy's general routines cost more than the filter)."""
    if S.shape[1:] == (1, 1):
        return 1.0 / S
    if S.shape[1:] == (2, 2):           # [[d, -b], [-b, a]] / (a d - b^2)
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        return S[:, ::-1, ::-1] * _ADJUGATE_SIGNS / det[:, None, None]
    return np.linalg.inv(S)


class LQE:
    """Experiment 2: x_hat from noisy q, q' and v; f, f' from f."""

    def __init__(self, est: Estimation, h: float):
        self.arm = ChainKF(4, 2, h, [est.q_f1, est.q_f2], [est.r_q, est.r_qd],
                           [est.r_q, est.r_qd, est.prior_qdd, est.prior_qddd])
        self.force = ChainKF(2, 1, h, est.q_force, [est.r_f], [est.r_f, est.prior_fd])

    def update(self, y: Measurement, v_prev: np.ndarray | None) -> Estimate:
        x = self.arm.update(np.array([y.q, y.qd]), v_prev)
        f = self.force.update(np.array([[y.f]]), None if v_prev is None else np.zeros(1))
        return Estimate(x.copy(), float(f[0, 0]), float(f[1, 0]))


class Transform:
    """Experiment 1: x from the full measured state through the inverse of T,
    :func:`transform` (kernels.c's ``fjr_transform`` with the compiled kernels)."""

    def __init__(self, robot: Robot, wall: Wall):
        self.robot, self.wall = robot, wall
        self.kernel = native.Buffers(params=layout.pack("fjr_transform_t", robot=robot, wall=wall),
                                     y=layout.pack("fjr_measurement_t", q=[0, 0], qd=[0, 0],
                                                   qm=[0, 0], qmd=[0, 0], f=0),
                                     out=layout.pack("fjr_estimate_t", x=np.zeros(8), fd=0))

    @native.twin("transform")
    def update(self, y: Measurement, v_prev=None) -> Estimate:
        return transform(self.robot, self.wall, y)


def transform(robot: Robot, wall: Wall, y: Measurement) -> Estimate:
    """The inverse of T (eq 19) with the robot model ``robot``:

        q''  = D^-1 (K (qm - q) - C - Bl q' - J^T F)                  (eq 1)
        q''' = D^-1 (K (qm' - q') - [D' q'' + C' + Bl q'' + J'^T F + J^T F'])

    The bracket is W' with q''' = 0. Pressing a rigid wall, f' is what keeps
    n.X''' = n.(J q''' + a_3) = 0, a_3 = X''' at q''' = 0:
    f' = (n J D^-1 r + n.a_3) / (n J D^-1 J^T n), r = K (qm' - q') - W'|_(q'''=0, F'=0).
    Off the wall (f <= 0) or without one, f' = 0."""
    n, f = wall.n, float(y.f)
    F = np.stack([n * f, np.zeros(2)])                          # F, F' = 0
    q = np.stack([y.q, y.qd, model.link_acceleration(robot, y.q, y.qd, y.qm, F[0]),
                  np.zeros(2)])                                 # q''' = 0 in W' below
    r = robot.K @ (y.qmd - y.qd) - model.W(robot, q, F)[1]
    D = model.D(robot, q[:1])[0]
    JTn = model.J(robot, q[:1])[0].T @ n
    fd = 0.0
    if wall.model != "none" and f > 0:
        DJ = np.linalg.solve(D, JTn)
        fd = float((DJ @ r + model.X(robot, q)[3] @ n) / (JTn @ DJ))
    q[3] = np.linalg.solve(D, r - JTn * fd)
    return Estimate(q, f, fd)


def make_estimator(est: Estimation, robot: Robot, wall: Wall, h: float):
    """The estimator ``est.mode`` names; the transform reads through ``robot``."""
    return Transform(robot, wall) if est.mode == "transform" else LQE(est, h)
