"""Kinematics and dynamics of the two-link flexible-joint arm (eqs 1-8, 20).

Every function takes the link angles as a jet ``q`` (see :mod:`fjr_fmu.model.jets`):
``q[0] = q``, ``q[1] = q'``, ``q[2] = q''`` ... of shape (n+1, 2), and returns
the jet of its quantity, so one formula gives the quantity and all the time
derivatives the controller needs.

==========  =========================================================  ======
identifier  meaning                                                    paper
==========  =========================================================  ======
X           end-effector position [l1 c1 + l2 c12, l1 s1 + l2 s12]     -
J           Jacobian dX/dq                                             eq 6
D           link inertia matrix                                        eq 5
C           Coriolis/centrifugal vector d2 s2 [-(2q1'q2'+q2'^2), q1'^2] eq 4*
W           D q'' + C + Bl q' + J^T F  (= K (qm - q) by eq 1)          -
tau         motor torque of the inverse-dynamics map                   eq 20
M, N        Im K^-1 D and Im K^-1: the q'''' and J^T F'' coefficients  eq 20
h_p, h_f    the rest of eq 20, without and with the contact force      eq 20
==========  =========================================================  ======

(*) eq 4 is garbled in the paper; this is the form from the Christoffel
symbols of D (engineering notes section 1).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .jets import leibniz, sin_cos
from .parameters import Robot

# D = D0 + d2 cos(q2) E
_E = np.array([[2.0, 1.0], [1.0, 0.0]])


def _trig(q: np.ndarray):
    """Jets of sin/cos of q1, q1 + q2 and q2 (read-only: they are shared)."""
    q = np.ascontiguousarray(q, dtype=float)
    return _trig_cached(q.tobytes(), q.shape)


@lru_cache(maxsize=32)
def _trig_cached(data: bytes, shape: tuple[int, ...]):
    # One controller sample asks for the same angles' jets ~7 times (X, J,
    # D, C, W ...): computed once per distinct jet.
    q = np.frombuffer(data).reshape(shape)
    s, c = sin_cos(np.stack([q[:, 0], q[:, 0] + q[:, 1], q[:, 1]], axis=1))
    s.setflags(write=False)
    c.setflags(write=False)
    return s, c


def X(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Jet of the end-effector position, shape (n+1, 2)."""
    s, c = _trig(q)
    return np.stack([robot.l1 * c[:, 0] + robot.l2 * c[:, 1],
                     robot.l1 * s[:, 0] + robot.l2 * s[:, 1]], axis=1)


def J(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Jet of the Jacobian of eq 6, shape (n+1, 2, 2)."""
    s, c = _trig(q)
    l1, l2 = robot.l1, robot.l2
    return np.stack([
        np.stack([-l1 * s[:, 0] - l2 * s[:, 1], -l2 * s[:, 1]], axis=1),
        np.stack([l1 * c[:, 0] + l2 * c[:, 1], l2 * c[:, 1]], axis=1),
    ], axis=1)


def D(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Jet of the inertia matrix of eq 5, shape (n+1, 2, 2)."""
    _, c = _trig(q)
    jet = robot.d2 * c[:, 2, None, None] * _E
    jet[0] += [[robot.d1, robot.d3], [robot.d3, robot.d3]]
    return jet


def C(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Jet of the Coriolis/centrifugal vector, one order less than q."""
    s, _ = _trig(q[:-1])
    qd1, qd2 = q[1:, 0:1], q[1:, 1:2]
    w = np.concatenate([-(2.0 * leibniz(qd1, qd2) + leibniz(qd2, qd2)),
                        leibniz(qd1, qd1)], axis=1)
    return robot.d2 * leibniz(s[:, 2:3], w)


def C_matrix(robot: Robot, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The matrix C(q, q') with C(q, q') q' = C and D' - 2 C(q, q') skew."""
    h = robot.d2 * np.sin(q[1])
    return h * np.array([[-qd[1], -(qd[0] + qd[1])], [qd[0], 0.0]])


def W(robot: Robot, q: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Jet of W = D q'' + C + Bl q' + J^T F = K (qm - q), eq 1.

    ``q`` of order n >= 2 and ``F`` of order m give W of order min(n-2, m)."""
    JT = np.swapaxes(J(robot, q), 1, 2)
    n = min(len(q) - 2, len(F))
    return (leibniz(D(robot, q), q[2:], np.matmul)[:n]
            + C(robot, q)[:n]
            + (q[1:] @ robot.Bl)[:n]
            + leibniz(JT, F, np.matmul)[:n])


def inverse_dynamics(robot: Robot, q: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Motor torque that makes the arm follow ``q`` (q .. q'''') while the end
    effector exerts ``F`` (F, F', F'') on the environment (eq 20 corrected):

        qm = q + K^-1 W,   tau = Im qm'' + Bm qm' + K (qm - q)
           = Im (q'' + K^-1 W'') + Bm (q' + K^-1 W') + W.
    """
    w = W(robot, q, F)
    Kinv = 1.0 / np.array([robot.k1, robot.k2])
    qm_dd = q[2] + Kinv * w[2]
    qm_d = q[1] + Kinv * w[1]
    return robot.Im @ qm_dd + robot.Bm @ qm_d + w[0]


def motor_jet(robot: Robot, q: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Jet of the motor angles qm = q + K^-1 W (from eq 1)."""
    w = W(robot, q, F)
    return q[:len(w)] + w / np.array([robot.k1, robot.k2])


def M(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Coefficient of q'''' in eq 20: Im K^-1 D(q)."""
    return (robot.Im @ np.linalg.inv(robot.K)) @ D(robot, q[:1])[0]


def N(robot: Robot) -> np.ndarray:
    """Coefficient of J^T F'' in eq 20: Im K^-1."""
    return robot.Im @ np.linalg.inv(robot.K)


def h_p_h_f(robot: Robot, q: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rest of eq 20: tau = M q'''' + N J^T F'' + h_p + h_f.

    ``q`` needs q .. q''' and ``F`` needs F, F' (higher entries are ignored).
    h_p is the torque of the motion alone, h_f what the contact force adds."""
    q4 = np.concatenate([q[:4], np.zeros((1, 2))])
    F2 = np.concatenate([F[:2], np.zeros((1, 2))])
    h_p = inverse_dynamics(robot, q4, np.zeros((3, 2)))
    return h_p, inverse_dynamics(robot, q4, F2) - h_p


def link_acceleration(robot: Robot, q: np.ndarray, qd: np.ndarray,
                      qm: np.ndarray, F: np.ndarray) -> np.ndarray:
    """q'' from eq 1: D^-1 (K (qm - q) - C - Bl q' - J^T F)."""
    qj = np.stack([q, qd])
    rhs = robot.K @ (qm - q) - C(robot, qj)[0] - robot.Bl @ qd - J(robot, qj)[0].T @ F
    return np.linalg.solve(D(robot, qj)[0], rhs)


def motor_acceleration(robot: Robot, q: np.ndarray, qm: np.ndarray,
                       qmd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """qm'' from eq 2: Im^-1 (tau - Bm qm' - K (qm - q))."""
    return (tau - robot.Bm @ qmd - robot.K @ (qm - q)) / np.array([robot.Im1, robot.Im2])


def joint_jet(robot: Robot, q: np.ndarray, X_jet: np.ndarray) -> np.ndarray:
    """Jet of the link angles that make the end effector follow ``X_jet``,
    starting from angles ``q`` with X(q) = X_jet[0]. Order by order,
    X^(k) = J q^(k) + a_k with a_k the part without q^(k) (a_4 is the a_q of
    eq 28), so q^(k) = J^-1 (X^(k) - a_k)."""
    jet = np.zeros((len(X_jet), 2))
    jet[0] = q
    Jinv = np.linalg.inv(J(robot, jet[:1])[0])
    for k in range(1, len(X_jet)):
        a_k = X(robot, jet[:k + 1])[k]          # with q^(k) still zero
        jet[k] = Jinv @ (X_jet[k] - a_k)
    return jet


def inverse_kinematics(robot: Robot, x: float, y: float) -> np.ndarray:
    """Link angles that put the end effector at (x, y), elbow up (q2 > 0)."""
    c2 = (x * x + y * y - robot.l1 ** 2 - robot.l2 ** 2) / (2 * robot.l1 * robot.l2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"point ({x:g}, {y:g}) m is out of reach of the arm")
    q2 = np.arccos(c2)
    q1 = np.arctan2(y, x) - np.arctan2(robot.l2 * np.sin(q2), robot.l1 + robot.l2 * c2)
    return np.array([q1, q2])


def energy(robot: Robot, q, qm, qd, qmd) -> float:
    """Kinetic energy of links and rotors plus the energy in the joint springs."""
    Dq = D(robot, np.asarray(q)[None])[0]
    dq = np.asarray(qm) - np.asarray(q)
    return 0.5 * (qd @ Dq @ qd + qmd @ robot.Im @ qmd + dq @ robot.K @ dq)
