"""Desired trajectories of the task (engineering notes section 3).

P_d: position along the wall (the tangential coordinate y), A -> B -> A.
f_d: normal force, f0 -> f_max during the first move, then held.
Both use the 9th-order rest-to-rest profile

    s9(u) = 126 u^5 - 420 u^6 + 540 u^7 - 315 u^8 + 70 u^9,

whose first four derivatives vanish at u = 0 and u = 1, so every junction is
C4-smooth: the controller needs P_d'''' (relative degree 4).

Each function returns a jet: entry k is the k-th time derivative.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import Polynomial

from .parameters import Task

S9 = Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
# coefficients of each derivative, highest power first (for Horner's rule)
S9_DERIVATIVES = [[float(a) for a in S9.deriv(k).coef[::-1]] for k in range(10)]


def _horner(coefficients: list[float], u: float) -> float:
    value = 0.0
    for a in coefficients:
        value = value * u + a
    return value


def s9(u: float, order: int = 4) -> np.ndarray:
    """Jet of s9 in u (entries d^k s9 / du^k), flat 0 before 0 and 1 after 1."""
    if u >= 1.0:
        return np.array([1.0] + [0.0] * order)
    if u > 0.0:
        return np.array([_horner(S9_DERIVATIVES[k], u) for k in range(order + 1)])
    return np.zeros(order + 1)


def _move(t: float, T: float, start: float, end: float, order: int) -> np.ndarray:
    """Rest-to-rest move from ``start`` to ``end`` over [0, T] in time t."""
    jet = (end - start) * s9(t / T, order) / T ** np.arange(order + 1)
    jet[0] += start
    return jet


def P_d(task: Task, t: float, order: int = 4) -> np.ndarray:
    """Jet of the desired tangential position y: at A for t_rest, then A -> B
    in T, back in T."""
    t = t - task.t_rest
    if t < task.T_move:
        return _move(t, task.T_move, task.y_A, task.y_B, order)
    return _move(t - task.T_move, task.T_move, task.y_B, task.y_A, order)


def f_d(task: Task, t: float, order: int = 2) -> np.ndarray:
    """Jet of the desired normal force: f0 -> f_max over the first move."""
    return _move(t - task.t_rest, task.T_move, task.f0, task.f_max, order)


def X_d(task: Task, x_w: float, t: float, order: int = 4) -> np.ndarray:
    """Jet of the desired end-effector position (x_w, P_d), shape (order+1, 2),
    for free motion along the line of the wall."""
    x = np.zeros(order + 1)
    x[0] = x_w
    return np.stack([x, P_d(task, t, order)], axis=1)
