"""The controller's per-sample arm maths in plain floats.

:mod:`fjr_fmu.model` writes each formula once over jets (numpy arrays of a
quantity and its derivatives) and stays the reference. At 1 kHz the
controller needs one thing of it, again and again: from x = [q, q', q'', q''']
the end-effector jet X .. X''' and a_q (eq 28), then q'''' = J^-1 (X'''' - a_q)
(eq 27) and the motor torque of eq 20. For 2-vectors and jets of order 4
numpy's per-call overhead is most of the cost, so this module spells the
same formulas out in floats (``bench/controller_sample.py`` measures both;
``tests/test_controller.py`` asserts they agree to rounding).

Notation as in :mod:`fjr_fmu.model`: s1, c1 = sin/cos q1, s12, c12 of
q1 + q2, s2, c2 of q2; a trailing digit list is a jet (s1[k] = d^k sin q1 / dt^k).
"""

from __future__ import annotations

from math import cos, sin

from .parameters import Robot

_BINOMIAL = (((0, 1.0),), ((0, 1.0), (1, 1.0)), ((0, 1.0), (1, 2.0), (2, 1.0)))   # (j, C(k, j))


def sin_cos_jet(u: tuple[float, ...]) -> tuple[list[float], list[float]]:
    """Jets of sin u and cos u, order len(u) - 1 <= 4, from
    s^(k) = sum_{j<k} C(k-1, j) c^(j) u^(k-j) and its twin for c."""
    s, c = [sin(u[0])], [cos(u[0])]
    n = len(u)
    if n > 1:
        s.append(c[0] * u[1])
        c.append(-s[0] * u[1])
    if n > 2:
        s.append(c[1] * u[1] + c[0] * u[2])
        c.append(-(s[1] * u[1] + s[0] * u[2]))
    if n > 3:
        s.append(c[2] * u[1] + 2.0 * c[1] * u[2] + c[0] * u[3])
        c.append(-(s[2] * u[1] + 2.0 * s[1] * u[2] + s[0] * u[3]))
    if n > 4:
        s.append(c[3] * u[1] + 3.0 * c[2] * u[2] + 3.0 * c[1] * u[3] + c[0] * u[4])
        c.append(-(s[3] * u[1] + 3.0 * s[2] * u[2] + 3.0 * s[1] * u[3] + s[0] * u[4]))
    return s, c


class ArmJets:
    """What one sample needs of the arm at x = [q, q', q'', q''']
    (x[k][i]: k-th derivative of q_i): the end-effector jet X[0..3], a_q and
    the trig jets that J, D and C are made of."""

    __slots__ = ("robot", "q", "s1", "c1", "s12", "c12", "s2", "c2", "X", "a_q")

    def __init__(self, robot: Robot, x):
        self.robot = robot
        self.q = q = [(float(x[k][0]), float(x[k][1])) for k in range(4)]
        # q'''' = 0 here: the 4th entries give a_q, X'''' without the q'''' term
        u1 = tuple(q[k][0] for k in range(4)) + (0.0,)
        u12 = tuple(q[k][0] + q[k][1] for k in range(4)) + (0.0,)
        self.s1, self.c1 = sin_cos_jet(u1)
        self.s12, self.c12 = sin_cos_jet(u12)
        self.s2, self.c2 = sin_cos_jet(tuple(q[k][1] for k in range(3)))
        l1, l2 = robot.l1, robot.l2
        X = [(l1 * self.c1[k] + l2 * self.c12[k], l1 * self.s1[k] + l2 * self.s12[k])
             for k in range(5)]
        self.X, self.a_q = X[:4], X[4]

    def J(self, k: int = 0) -> tuple[float, float, float, float]:
        """k-th derivative of the Jacobian (eq 6), row-major J11, J12, J21, J22."""
        l1, l2 = self.robot.l1, self.robot.l2
        s1, c1, s12, c12 = self.s1[k], self.c1[k], self.s12[k], self.c12[k]
        return (-l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12)

    def q4(self, X4) -> tuple[float, float]:
        """q'''' that gives end-effector X'''' = X4: J^-1 (X4 - a_q) (eq 27)."""
        J11, J12, J21, J22 = self.J()
        b1, b2 = X4[0] - self.a_q[0], X4[1] - self.a_q[1]
        det = J11 * J22 - J12 * J21
        return ((J22 * b1 - J12 * b2) / det, (J11 * b2 - J21 * b1) / det)

    def W(self, F, q4=(0.0, 0.0), order: int = 2) -> list[tuple[float, float]]:
        """W .. W^(order) (order <= 2) of W = D q'' + C + Bl q' + J^T F
        (= K (qm - q), eq 1) for q'''' = q4 and the force jet F = (F, F', F'')."""
        q = self.q + [q4]
        J = [self.J(j) for j in range(order + 1)]
        w = self._w(q)
        return [self._W(k, q, F, J, w) for k in range(order + 1)]

    def D(self) -> tuple[float, float, float]:
        """D11, D12, D22 of the inertia matrix (eq 5)."""
        r, e = self.robot, self.robot.d2 * self.c2[0]
        return r.d1 + 2.0 * e, r.d3 + e, r.d3

    def torque(self, q4, F) -> tuple[float, float]:
        """Motor torque of eq 20 (model.inverse_dynamics) for q'''' = q4 and
        end-effector force jet F = (F, F', F'') of 2-vectors:
        tau = Im (q'' + K^-1 W'') + Bm (q' + K^-1 W') + W."""
        r, q = self.robot, self.q
        W = self.W(F, q4)
        return (r.Im1 * (q[2][0] + W[2][0] / r.k1) + r.bm1 * (q[1][0] + W[1][0] / r.k1) + W[0][0],
                r.Im2 * (q[2][1] + W[2][1] / r.k2) + r.bm2 * (q[1][1] + W[1][1] / r.k2) + W[0][1])

    def _W(self, k: int, q, F, J, w) -> tuple[float, float]:
        """k-th derivative (k <= 2) of W = D q'' + C + Bl q' + J^T F, each
        product by Leibniz, (ab)^(k) = sum_j C(k, j) a^(j) b^(k-j), with
        D = D0 + d2 c2 E, E = [[2, 1], [1, 0]], C = d2 s2 w; J, w: their jets."""
        r = self.robot
        d2, c2, s2 = r.d2, self.c2, self.s2
        a, b = q[2 + k]
        e = d2 * c2[0]
        W1 = (r.d1 + 2.0 * e) * a + (r.d3 + e) * b + r.bl1 * q[1 + k][0]
        W2 = (r.d3 + e) * a + r.d3 * b + r.bl2 * q[1 + k][1]
        for j, m in _BINOMIAL[k]:
            if j:
                a, b = q[2 + k - j]
                e = m * d2 * c2[j]
                W1 += e * (2.0 * a + b)
                W2 += e * a
            ds = m * d2 * s2[j]
            W1 += ds * w[k - j][0]
            W2 += ds * w[k - j][1]
            J11, J12, J21, J22 = J[j]
            fx, fy = F[k - j]
            W1 += m * (J11 * fx + J21 * fy)
            W2 += m * (J12 * fx + J22 * fy)
        return W1, W2

    @staticmethod
    def _w(q):
        """Jet (order 2) of w = [-(2 q1' q2' + q2'^2), q1'^2]."""
        (a1, b1), (a2, b2), (a3, b3) = q[1], q[2], q[3]
        return ((-(2.0 * a1 * b1 + b1 * b1), a1 * a1),
                (-(2.0 * (a2 * b1 + a1 * b2) + 2.0 * b1 * b2), 2.0 * a1 * a2),
                (-(2.0 * (a3 * b1 + 2.0 * a2 * b2 + a1 * b3) + 2.0 * (b2 * b2 + b1 * b3)),
                 2.0 * (a2 * a2 + a1 * a3)))


def cond_2x2(J11: float, J12: float, J21: float, J22: float) -> float:
    """2-norm condition number of a 2x2 matrix, from its singular values
    s^2 = (T +- sqrt(T^2 - 4 det^2)) / 2, T = |J|_F^2."""
    T = J11 * J11 + J12 * J12 + J21 * J21 + J22 * J22
    det = abs(J11 * J22 - J12 * J21)
    if det == 0.0:
        return float("inf")
    root = (max(T * T - 4.0 * det * det, 0.0)) ** 0.5
    s_max2 = 0.5 * (T + root)
    return s_max2 / det          # s_max / s_min = s_max^2 / (s_max s_min) = s_max^2 / det


def end_effector(robot: Robot, q, qd) -> tuple[float, float, float, float]:
    """x, y and x', y' = J q' of the end effector (model.X to order 1)."""
    q1, q12 = float(q[0]), float(q[0] + q[1])
    w1, w12 = float(qd[0]), float(qd[0] + qd[1])
    l1, l2 = robot.l1, robot.l2
    s1, c1, s12, c12 = sin(q1), cos(q1), sin(q12), cos(q12)
    return (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12,
            -l1 * s1 * w1 - l2 * s12 * w12, l1 * c1 * w1 + l2 * c12 * w12)


def solve_D(D: tuple[float, float, float], b) -> tuple[float, float]:
    """D^-1 b for the symmetric 2x2 D = (D11, D12, D22)."""
    D11, D12, D22 = D
    det = D11 * D22 - D12 * D12
    return ((D22 * b[0] - D12 * b[1]) / det, (D11 * b[1] - D12 * b[0]) / det)
