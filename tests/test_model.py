"""Kinematics and dynamics: structure, and agreement with an independent
Lagrangian derivation (tests/lagrangian.py)."""

import math

import numpy as np
import pytest

import lagrangian
from fjr_fmu.model import arm as model
from fjr_fmu.model.jets import leibniz, sin_cos
from fjr_fmu.model.parameters import Payload, Robot, Wall
from fjr_fmu.model.plant import Plant

ROBOTS = [Robot.sine_sweep(), Robot.ideas(), Robot().with_payload(Payload())]
RNG = np.random.default_rng(20261212)


def _random_physical_robot(rng):
    """Random physical links, their eq-8 robot, and the sympy parameter tuples."""
    phys = (rng.uniform(1, 5), rng.uniform(0.1, 0.3), rng.uniform(0.01, 0.1),
            rng.uniform(0.5, 3), rng.uniform(0.05, 0.2), rng.uniform(0.005, 0.05),
            rng.uniform(0.1, 1), rng.uniform(0.3, 0.5), rng.uniform(0.2, 0.4))
    motor = tuple(rng.uniform(0.1, 1) * s for s in (150, 40, 0.12, 0.017, 2, 0.3, 1.2, 0.12))
    d1, d2, d3 = lagrangian.eq8(phys)
    robot = Robot(l1=phys[7], l2=phys[8], d1=d1, d2=d2, d3=d3,
                  k1=motor[0], k2=motor[1], Im1=motor[2], Im2=motor[3],
                  bl1=motor[4], bl2=motor[5], bm1=motor[6], bm2=motor[7])
    return robot, phys, motor


@pytest.mark.parametrize("robot", ROBOTS)
def test_D_symmetric_positive_definite_for_all_q2(robot):
    for q2 in np.linspace(-np.pi, np.pi, 721):
        Dq = model.D(robot, np.array([[0.3, q2]]))[0]
        assert np.array_equal(Dq, Dq.T)
        assert np.linalg.eigvalsh(Dq).min() > 0


@pytest.mark.parametrize("robot", ROBOTS)
def test_D_dot_minus_2C_is_skew(robot):
    for _ in range(50):
        q, qd = RNG.uniform(-np.pi, np.pi, 2), RNG.uniform(-5, 5, 2)
        D_dot = model.D(robot, np.stack([q, qd]))[1]
        S = D_dot - 2 * model.C_matrix(robot, q, qd)
        np.testing.assert_allclose(S, -S.T, atol=1e-13)
        np.testing.assert_allclose(model.C_matrix(robot, q, qd) @ qd,
                                   model.C(robot, np.stack([q, qd]))[0], atol=1e-13)


@pytest.mark.slow
def test_forward_dynamics_agree_with_the_lagrangian_on_100_random_states():
    # Same equations by independent routes: agreement to rounding (1e-10).
    fwd = lagrangian.forward_dynamics()
    for _ in range(100):
        robot, phys, motor = _random_physical_robot(RNG)
        Y = np.concatenate([RNG.uniform(-np.pi, np.pi, 4), RNG.uniform(-3, 3, 4)])
        tau, F = RNG.uniform(-10, 10, 2), RNG.uniform(-20, 20, 2)
        expected = fwd(Y, phys, motor, tau, F)
        qdd = model.link_acceleration(robot, Y[0:2], Y[4:6], Y[2:4], F)
        qmdd = model.motor_acceleration(robot, Y[0:2], Y[2:4], Y[6:8], tau)
        np.testing.assert_allclose(np.concatenate([qdd, qmdd]), expected, rtol=1e-10, atol=1e-10)
        # The plant's hand-written right-hand side (free motion: F = 0).
        free = Plant(robot, Wall(model="none"))
        expected_free = fwd(Y, phys, motor, tau, (0.0, 0.0))
        np.testing.assert_allclose(free.rhs(Y, tau, False)[4:], expected_free, rtol=1e-10, atol=1e-10)


@pytest.mark.slow
def test_inverse_dynamics_agree_with_the_lagrangian_on_100_random_jets():
    inv = lagrangian.inverse_dynamics()
    for _ in range(100):
        robot, phys, motor = _random_physical_robot(RNG)
        q = RNG.uniform(-2, 2, (5, 2)) * [[np.pi / 2], [1], [5], [20], [100]]
        F = RNG.uniform(-20, 20, (3, 2)) * [[1], [10], [100]]
        expected = inv(q, F, phys, motor)
        np.testing.assert_allclose(model.inverse_dynamics(robot, q, F), expected,
                                   rtol=1e-10, atol=1e-10 * np.abs(expected).max())


@pytest.mark.parametrize("robot", ROBOTS)
def test_eq20_decomposition(robot):
    # tau = M q'''' + N J^T F'' + h_p + h_f for any q'''' and F'' (linearity).
    for _ in range(20):
        q, F = RNG.normal(size=(5, 2)), RNG.normal(size=(3, 2))
        h_p, h_f = model.h_p_h_f(robot, q, F)
        JT = model.J(robot, q[:1])[0].T
        rebuilt = model.M(robot, q) @ q[4] + model.N(robot) @ JT @ F[2] + h_p + h_f
        np.testing.assert_allclose(rebuilt, model.inverse_dynamics(robot, q, F), atol=1e-11)
        np.testing.assert_allclose(model.h_p_h_f(robot, q, 0 * F)[1], 0.0, atol=1e-15)


def test_kinematic_jets_agree_with_the_jacobian():
    robot = Robot()
    for _ in range(20):
        q = RNG.normal(size=(5, 2))
        Xj, Jj = model.X(robot, q), model.J(robot, q)
        np.testing.assert_allclose(Xj[1], Jj[0] @ q[1], atol=1e-13)
        np.testing.assert_allclose(Xj[2], Jj[0] @ q[2] + Jj[1] @ q[1], atol=1e-13)
        np.testing.assert_allclose(Xj[3], leibniz(Jj, q[1:], np.matmul)[2], atol=1e-12)


def test_sin_cos_jets_of_a_known_function():
    # u = t^2 at t = 0.7: (sin u)' = 2t cos u, (sin u)'' = 2 cos u - 4t^2 sin u.
    t = 0.7
    u = np.array([t * t, 2 * t, 2.0, 0.0])
    s, c = sin_cos(u)
    assert s[1] == pytest.approx(2 * t * np.cos(t * t))
    assert s[2] == pytest.approx(2 * np.cos(t * t) - 4 * t * t * np.sin(t * t))
    assert c[2] == pytest.approx(-2 * np.sin(t * t) - 4 * t * t * np.cos(t * t))


def test_inverse_kinematics_elbow_up_at_A():
    robot = Robot()
    q = model.inverse_kinematics(robot, 0.5, -0.2)
    np.testing.assert_allclose(np.degrees(q), [-62.3, 88.5], atol=0.05)   # notes 3
    np.testing.assert_allclose(model.X(robot, q[None])[0], [0.5, -0.2], atol=1e-15)
    with pytest.raises(ValueError, match="out of reach"):
        model.inverse_kinematics(robot, 0.8, 0.0)


def test_motor_jet_inverts_eq1():
    # qm from q through eq 1 makes eq 1 hold: D q'' + C + Bl q' + J^T F = K (qm - q).
    robot = Robot()
    q, F = RNG.normal(size=(5, 2)), RNG.normal(size=(3, 2))
    qm = model.motor_jet(robot, q, F)
    qdd = model.link_acceleration(robot, q[0], q[1], qm[0], F[0])
    np.testing.assert_allclose(qdd, q[2], atol=1e-12)


def test_joint_jet_reproduces_the_cartesian_jet():
    robot = Robot()
    X_jet = np.array([[0.5, -0.1], [0.1, 0.6], [-2.0, 3.0], [10.0, -5.0], [100.0, 40.0]])
    q0 = model.inverse_kinematics(robot, *X_jet[0])
    np.testing.assert_allclose(model.X(robot, model.joint_jet(robot, q0, X_jet)), X_jet, atol=1e-11)


def _along(jet, t):
    """The jet of the path sum_k jet[k] s^k / k! at s = t (a Taylor shift)."""
    return np.array([sum(jet[j] * t ** (j - k) / math.factorial(j - k)
                         for j in range(k, len(jet))) for k in range(len(jet))])


def test_C_and_W_jets_are_time_derivatives_along_the_path():
    # Along q(t) = sum_k q^(k) t^k / k! (and F(t) likewise) the first and
    # second entries of the jets of C and W are the time derivatives of
    # their values: central differences, step 1e-4. Truncation e^2 x'''/6
    # and e^2 x''''/12 (measured up to 2.4e-7 with these draws), rounding
    # 1e-16 / e^2 ~1e-8: bound 1e-6.
    robot, rng, e = Robot(), np.random.default_rng(4), 1e-4
    for _ in range(10):
        q, F = rng.normal(size=(5, 2)), rng.normal(size=(3, 2))
        C, W = model.C(robot, q), model.W(robot, q, F)
        assert (len(C), len(W)) == (4, 3)        # one order less than q; min(4 - 2, 2)
        values = {name: [f(t) for t in (-e, 0.0, e)] for name, f in (
            ("C", lambda t: model.C(robot, _along(q, t)[:2])[0]),
            ("W", lambda t: model.W(robot, _along(q, t)[:3], _along(F, t)[:1])[0]))}
        for name, jet in (("C", C), ("W", W)):
            before, now, after = values[name]
            np.testing.assert_allclose(jet[0], now, atol=1e-15)
            np.testing.assert_allclose(jet[1], (after - before) / (2 * e), atol=1e-6)
            np.testing.assert_allclose(jet[2], (after - 2 * now + before) / (e * e), atol=1e-6)
        # F's orders beyond q's (n - 2) change nothing: W's order is min(n - 2, m)
        longer = np.concatenate([F, rng.normal(size=(2, 2))])
        np.testing.assert_array_equal(model.W(robot, q, longer), W)


def test_angles_given_as_integers_are_angles():
    # The jets convert the angles to floats before their bytes key the
    # cache of sines and cosines: q = [0, 1] rad as Python ints.
    robot = Robot()
    expected = [robot.l1 + robot.l2 * np.cos(1.0), robot.l2 * np.sin(1.0)]
    np.testing.assert_allclose(model.X(robot, [[0, 1]])[0], expected, rtol=1e-15)   # rounding


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_inverse_dynamics_torque_drives_the_motors_by_eq2(robot):
    # tau = Im qm'' + Bm qm' + K (qm - q) with qm = q + K^-1 W (eq 20 as
    # written): eq 2 solved forward for qm'' (motor_acceleration) must give
    # back the motor jet's qm''. To rounding of |tau| ~ 10.
    rng = np.random.default_rng(8)
    for _ in range(10):
        q, F = rng.normal(size=(5, 2)), rng.normal(size=(3, 2))
        tau, qm = model.inverse_dynamics(robot, q, F), model.motor_jet(robot, q, F)
        np.testing.assert_allclose(model.motor_acceleration(robot, q[0], qm[0], qm[1], tau), qm[2],
                                   atol=1e-11)


def test_inverse_kinematics_reaches_the_whole_workspace_and_no_further():
    # l1 = 0.5 m and l2 = 0.25 m (exact in binary): stretched the arm
    # reaches 0.75 m and folded 0.25 m, cos q2 = +1 and -1 exactly, both
    # in reach; a point just outside either circle is not.
    robot = Robot(l1=0.5, l2=0.25)
    for r, q2 in ((0.75, 0.0), (0.25, np.pi)):
        q = model.inverse_kinematics(robot, r, 0.0)
        assert q[1] == q2
        np.testing.assert_allclose(model.X(robot, q[None])[0], [r, 0.0], atol=1e-15)   # a few ulp
    for r in (0.76, 0.24):
        with pytest.raises(ValueError, match="out of reach"):
            model.inverse_kinematics(robot, r, 0.0)
