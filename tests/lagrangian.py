"""An independent derivation of the arm's equations of motion with sympy.

Starts from physical links (masses, centres of mass, inertias, the elbow
rotor's mass), writes the Lagrangian and the generalised forces, and leaves
every differentiation to sympy. Nothing here uses fjr_fmu's formulas: only
eq 8 (d1, d2, d3 from the physical parameters) connects the two.
"""

from functools import lru_cache

import numpy as np
import sympy as sp

t = sp.Symbol("t")
PHYS = sp.symbols("m1 a1 I1 m2 a2 I2 mr2 l1 l2", positive=True)
MOTOR = sp.symbols("k1 k2 Im1 Im2 bl1 bl2 bm1 bm2", positive=True)
m1, a1, I1, m2, a2, I2, mr2, l1, l2 = PHYS
k1, k2, Im1, Im2, bl1, bl2, bm1, bm2 = MOTOR


def _planar(angle, length):
    return sp.Matrix([length * sp.cos(angle), length * sp.sin(angle)])


def _equations(q, qm, F, tau):
    """Euler-Lagrange residuals (links, motors) = 0 for trajectories q(t), qm(t)."""
    elbow = _planar(q[0], l1)
    X = elbow + _planar(q[0] + q[1], l2)
    com1, com2 = _planar(q[0], a1), elbow + _planar(q[0] + q[1], a2)
    sq = lambda v: (v.diff(t).T * v.diff(t))[0]
    T = (m1 * sq(com1) + I1 * q[0].diff(t) ** 2 + mr2 * sq(elbow) + m2 * sq(com2)
         + I2 * (q[0] + q[1]).diff(t) ** 2
         + Im1 * qm[0].diff(t) ** 2 + Im2 * qm[1].diff(t) ** 2) / 2
    V = (k1 * (qm[0] - q[0]) ** 2 + k2 * (qm[1] - q[1]) ** 2) / 2
    L = T - V
    Jac = X.jacobian(sp.Matrix(q))
    # The environment pushes on the end effector with -F.
    Q_link = -sp.Matrix([bl1 * q[0].diff(t), bl2 * q[1].diff(t)]) - Jac.T * F
    Q_motor = sp.Matrix([tau[0] - bm1 * qm[0].diff(t), tau[1] - bm2 * qm[1].diff(t)])
    el = lambda x: L.diff(x.diff(t)).diff(t) - L.diff(x)
    return (sp.Matrix([el(x) for x in q]) - Q_link,
            sp.Matrix([el(x) for x in qm]) - Q_motor, X)


def _functions(name):
    return [sp.Function(f"{name}{i}")(t) for i in (1, 2)]


@lru_cache(maxsize=None)
def forward_dynamics():
    """f(state, physical params, motor params, tau, F) -> [q'', qm'']."""
    q, qm, F, tau = _functions("q"), _functions("qm"), sp.symbols("F1 F2"), sp.symbols("tau1 tau2")
    links, motors, _ = _equations(q, qm, sp.Matrix(F), tau)
    state = sp.symbols("y1:9")
    acc = sp.symbols("a1:5")
    subs = {}
    for i, x in enumerate(q + qm):
        subs[x.diff(t, 2)] = acc[i]
        subs[x.diff(t)] = state[4 + i]
        subs[x] = state[i]
    eqs = [e.subs(subs) for e in list(links) + list(motors)]
    # Linear in the accelerations: A(state) acc = b(state); solved numerically.
    A, b = sp.linear_eq_to_matrix(eqs, acc)
    fn = sp.lambdify((state, PHYS, MOTOR, tau, F), (A, b), "numpy", cse=True)

    def accelerations(*args):
        A_, b_ = fn(*args)
        return np.linalg.solve(np.array(A_, dtype=float), np.array(b_, dtype=float).ravel())
    return accelerations


@lru_cache(maxsize=None)
def inverse_dynamics():
    """f(q jet (5x2), F jet (3x2), physical, motor params) -> tau."""
    q, F_fun = _functions("q"), _functions("F")
    qm_sym = sp.symbols("qm1 qm2")
    # Eq 1 is linear in qm: solve the link equations for the motor angles.
    links, _, _ = _equations(q, [sp.Function("u1")(t), sp.Function("u2")(t)],
                             sp.Matrix(F_fun), (0, 0))
    links = links.subs({sp.Function(f"u{i}")(t): qm_sym[i - 1] for i in (1, 2)})
    # Each link equation holds k_i (qm_i - q_i) and no other qm: solve by hand.
    A, b = sp.linear_eq_to_matrix(list(links), qm_sym)
    assert A.is_diagonal()
    qm = [b[i] / A[i, i] for i in range(2)]
    tau = [Im1 * qm[0].diff(t, 2) + bm1 * qm[0].diff(t) + k1 * (qm[0] - q[0]),
           Im2 * qm[1].diff(t, 2) + bm2 * qm[1].diff(t) + k2 * (qm[1] - q[1])]
    qj = sp.symbols("qj0:5_0:2")
    Fj = sp.symbols("Fj0:3_0:2")
    subs = {}
    for k in reversed(range(5)):
        for i in range(2):
            subs[q[i].diff(t, k) if k else q[i]] = qj[2 * k + i]
    for k in reversed(range(3)):
        for i in range(2):
            subs[F_fun[i].diff(t, k) if k else F_fun[i]] = Fj[2 * k + i]
    tau = [x.subs(subs) for x in tau]
    fn = sp.lambdify((qj, Fj, PHYS, MOTOR), tau, "numpy", cse=True)
    return lambda qjet, Fjet, phys, motor: np.array(
        fn(np.ravel(qjet), np.ravel(Fjet), phys, motor), dtype=float)


def eq8(phys):
    """d1, d2, d3 from physical parameters (eq 8)."""
    m1_, a1_, I1_, m2_, a2_, I2_, mr2_, l1_, _ = phys
    return (I1_ + I2_ + m1_ * a1_ ** 2 + m2_ * (l1_ ** 2 + a2_ ** 2) + mr2_ * l1_ ** 2,
            m2_ * l1_ * a2_, I2_ + m2_ * a2_ ** 2)
