"""Estimators: the inverse of T, the Kalman filters, the f' choice, noise."""

import numpy as np
import pytest
import scipy.linalg as sl
import scipy.signal as signal
from scipy.integrate import quad_vec
from scipy.optimize import brentq

from fjr_fmu.model import arm as model
from fjr_fmu.model.controller import desired_jets
from fjr_fmu.model.estimator import (LQE, ChainKF, Transform, _inverse, chain_matrices, make_estimator,
                                     transform)
from fjr_fmu.model.parameters import Estimation, Noise, Robot, Setup, Task, Wall
from fjr_fmu.model.sensors import Measurement, Sensors
from fjr_fmu.model.trajectory import f_d


def test_chain_discretisation_is_exact():
    h, q, n = 1e-3, 3.0, 4
    A, B, Qd = chain_matrices(n, h, q)
    Ac, G = np.eye(n, k=1), np.eye(n)[:, -1:]
    np.testing.assert_allclose(A, sl.expm(Ac * h), rtol=1e-14, atol=0)
    np.testing.assert_allclose(B, quad_vec(lambda s: sl.expm(Ac * s) @ G, 0, h, epsrel=1e-13)[0], rtol=1e-12)
    Q_ref = quad_vec(lambda s: sl.expm(Ac * s) @ G @ G.T @ sl.expm(Ac.T * s) * q, 0, h, epsrel=1e-13)[0]
    np.testing.assert_allclose(Qd, Q_ref, rtol=1e-10)


def test_chain_discretisation_composes_over_two_samples():
    # Two samples of h are one of 2h: A(2h) = A(h)^2, B(2h) = A(h) B(h) + B(h),
    # Qd(2h) = A(h) Qd(h) A(h)^T + Qd(h), for any order. A long chain, where
    # the factorials' products in Qd pass 2^63: they must be floats. All
    # entries are sums of positive terms: relative rounding, 1e-13.
    n, h, q = 14, 0.5, 2.0
    A, B, Qd = chain_matrices(n, h, q)
    A2, B2, Qd2 = chain_matrices(n, 2 * h, q)
    np.testing.assert_allclose(A @ A, A2, rtol=1e-13, atol=0)
    np.testing.assert_allclose(A @ B + B, B2, rtol=1e-13, atol=0)
    np.testing.assert_allclose(A @ Qd @ A.T + Qd, Qd2, rtol=1e-13, atol=0)


def _run_filter(kf, steps, rng):
    """Simulate the chain with its own process and measurement noise; the
    estimation errors after a burn-in."""
    m = kf.C.shape[0]
    Lq = np.linalg.cholesky(kf.Qd[0])
    x = np.zeros((len(kf.A), 1))
    errors = []
    for k in range(steps):
        x = kf.A @ x + Lq @ rng.standard_normal((len(kf.A), 1))
        y = kf.C @ x + np.sqrt(np.diag(kf.R))[:, None] * rng.standard_normal((m, 1))
        xh = kf.update(y, np.zeros(1))
        errors.append((x - xh)[:, 0])
    return np.array(errors)


def test_kalman_gain_converges_to_the_discrete_riccati_solution():
    # The time-varying gain does not depend on the data; its slowest mode
    # (q corrected by q, gain ~2e-4) shrinks ~55x per 10000 samples: after
    # 50000 the gain is within ~1e-8 of the limit.
    kf = LQE(Estimation(q_f2=0.3), 1e-3).arm
    y = np.zeros((2, 2))
    for _ in range(50000):
        kf.update(y, np.zeros(2))
    for joint in (0, 1):                 # each channel its own Riccati solution
        P_prior, L = kf.steady_state(joint)       # scipy's DARE
        np.testing.assert_allclose(kf.gain[joint], L, rtol=1e-6, atol=1e-12)
    assert not np.allclose(kf.gain[0], kf.gain[1], rtol=1e-3)


def _textbook_filter(A, B, Qd, R, x, P, ys, us):
    """One channel's Kalman filter as textbooks write it: predict with u,
    correct with y measuring the first len(y) orders, P = (I - K C) P."""
    C = np.eye(len(A))[:len(R)]
    for y, u in zip(ys, us):
        x, P = A @ x + B[:, 0] * u, A @ P @ A.T + Qd
        K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        x, P = x + K @ (y - C @ x), (np.eye(len(A)) - K @ C) @ P
    return x, P, K


# the arm's, the force's, and chains beyond the compiled step's fixed arrays
# (n <= 4, p <= 2: they overran them, a wrong estimate or a crash; now the
# Python reference steps them)
@pytest.mark.parametrize("order, measured", [(4, 2), (2, 1), (4, 3), (5, 2)])
def test_chain_filter_is_the_textbook_kalman_filter(order, measured):
    # Two channels, each its own process noise; stds not 1 or 2, so that a
    # std and its variance differ (and std * 2 from std ** 2). The filter
    # starts from the first measurement: the measured orders from y with
    # the sensors' covariance R (the prior's first entries go unused), the
    # others 0 with the prior spread, and no gain applied yet (zero, as the
    # C FMU's start, component_step.c's kf_start, writes it). Then 30
    # samples of random y and u: its Joseph form and the textbook's
    # (I - K C) P agree in exact arithmetic; rounding on these sizes ~1e-13,
    # bound 1e-9.
    h, q_psd = 0.02, (0.4, 7.0)
    r_std = np.array([0.3, 0.05, 0.7][:measured])
    prior_std = [99.0] * measured + [0.6, 3.0, 1.5][:order - measured]
    kf = ChainKF(order, measured, h, list(q_psd), r_std, prior_std)
    rng = np.random.default_rng(3)
    ys, us = rng.normal(0.0, 1.0, (31, measured, 2)), rng.normal(0.0, 20.0, (31, 2))
    kf.update(ys[0], None)
    x0 = np.zeros(order)
    P0 = np.diag(np.square(prior_std))
    P0[:measured, :measured] = np.diag(r_std ** 2)
    for c in (0, 1):
        x0[:measured] = ys[0][:, c]
        np.testing.assert_array_equal(kf.x[:, c], x0)
        np.testing.assert_array_equal(kf.P[c], P0)
    np.testing.assert_array_equal(kf.gain, 0.0)
    for k in range(1, 31):
        kf.update(ys[k], us[k])
    for c in (0, 1):
        x0[:measured] = ys[0][:, c]
        A, B, Qd = chain_matrices(order, h, q_psd[c])
        x, P, K = _textbook_filter(A, B, Qd, np.diag(r_std ** 2), x0, P0, ys[1:, :, c], us[1:, c])
        np.testing.assert_allclose(kf.x[:, c], x, rtol=1e-9)
        np.testing.assert_allclose(kf.P[c], P, rtol=1e-9)
        np.testing.assert_allclose(kf.gain[c], K, rtol=1e-9)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_innovation_inverse_is_numpys(p):
    # 1x1 and 2x2 by formula, larger ones by numpy: a stack of symmetric
    # positive definite S with off-diagonal terms. Rounding: 1e-12.
    G = np.random.default_rng(p).normal(size=(5, p, p))
    S = G @ G.transpose(0, 2, 1) + 0.1 * np.eye(p)
    np.testing.assert_allclose(_inverse(S), np.linalg.inv(S), rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_error_covariance_matches_the_predicted_one():
    # A well-conditioned chain so the noise can be sampled exactly. Errors
    # are correlated over ~1/(cross-over) samples; with 100k samples the
    # relative sampling error of a variance is below ~3 %, bound 10 %.
    kf = ChainKF(4, 2, 0.05, 1.0, [0.5, 0.2], [0.5, 0.2, 1.0, 1.0])
    errors = _run_filter(kf, 100_000, np.random.default_rng(11))[1000:]
    P_prior, L = kf.steady_state()
    P_post = (np.eye(4) - L @ kf.C) @ P_prior
    np.testing.assert_allclose(np.cov(errors.T).diagonal(), P_post.diagonal(), rtol=0.10)
    np.testing.assert_allclose(errors.mean(axis=0), 0.0, atol=0.1 * np.sqrt(P_post.diagonal()).max())


def test_lqe_starts_from_the_first_noisy_measurement():
    lqe = LQE(Estimation(), 1e-3)
    y = Measurement(np.array([0.1, 1.2]), np.array([0.3, -0.2]), np.zeros(2), np.zeros(2), 2.5)
    est = lqe.update(y, None)
    np.testing.assert_array_equal(est.x, [[0.1, 1.2], [0.3, -0.2], [0, 0], [0, 0]])
    assert (est.f, est.fd) == (2.5, 0.0)


def _ideal_reading(robot, setup, t):
    """The ideal task motion at t (q .. q'''', F .. F'') and its noise-free reading."""
    q, F = desired_jets(robot, setup, t)
    qm = model.motor_jet(robot, q, F)
    return q, F, Measurement(q[0], q[1], qm[0], qm[1], F[0, 0])


@pytest.mark.parametrize("robot", [Robot(), Robot.ideas()])
@pytest.mark.parametrize("task", [Task(), Task(f0=0.2, f_max=0.8)], ids=["task", "light touch"])
@pytest.mark.parametrize("t", [0.3, 1.1, 2.4])
def test_transform_inverts_T_on_the_exact_model(robot, task, t):
    # Noise-free link and motor readings of the ideal motion, read through
    # the exact model, give back q .. q''' and, pressing the rigid wall (with
    # any force, also below 1 N), f' = f_d' (the exp-1 choice for f').
    setup = Setup(robot=robot, task=task)
    q, F, y = _ideal_reading(robot, setup, t)
    est = transform(robot, setup.wall, y)
    np.testing.assert_allclose(est.x, q[:4], rtol=1e-9, atol=1e-9)
    assert est.f == y.f
    assert est.fd == pytest.approx(f_d(setup.task, t)[1], rel=1e-8, abs=1e-9)


def test_transform_without_a_wall_has_no_force_rate():
    setup = Setup(wall=Wall(model="none"))
    q, F, y = _ideal_reading(Robot(), setup, 0.8)
    est = transform(Robot(), setup.wall, y)
    assert est.fd == 0.0
    np.testing.assert_allclose(est.x, q[:4], atol=1e-9)


@pytest.mark.parametrize("wall, f", [("rigid", 0.0), ("compliant", 0.0), ("none", 0.3)])
def test_transform_takes_no_force_rate_off_the_wall(wall, f):
    # Off the wall (f = 0 exactly, the plant's force there) or without one (a
    # noisy force reading may be > 0): f' = 0, whatever the motion. Here one
    # with a normal jerk, which pressing the wall would forbid (f' from the
    # constraint would then be far from 0). Under the constant force F = n f
    # the inverse of T gives back q .. q''' (rounding: 1e-9).
    robot = Robot()
    q = np.array([[0.4, 1.3], [0.8, -0.5], [-3.0, 2.0], [20.0, -15.0]])
    assert abs(model.X(robot, q)[3] @ Wall.n) > 1.0
    F = np.stack([Wall.n * f, np.zeros(2)])
    qm = model.motor_jet(robot, q, F)
    est = transform(robot, Wall(model=wall), Measurement(q[0], q[1], qm[0], qm[1], f))
    assert est.fd == 0.0
    np.testing.assert_allclose(est.x, q, rtol=1e-9, atol=1e-9)


def test_make_estimator_builds_the_mode_named():
    # "transform": the inverse of T through the robot given (the I-DEAS
    # model, not the default: another model would not give q back); "lqe":
    # the filters, which start from the reading's q, q' with q'' = q''' = 0.
    robot = Robot.ideas()
    setup = Setup(robot=robot)
    q, F, y = _ideal_reading(robot, setup, 1.1)
    exp1 = make_estimator(Estimation(mode="transform"), robot, setup.wall, 1e-3)
    assert isinstance(exp1, Transform)
    est = exp1.update(y)
    np.testing.assert_allclose(est.x, q[:4], rtol=1e-9, atol=1e-9)
    assert est.fd == pytest.approx(f_d(setup.task, 1.1)[1], rel=1e-8)
    exp2 = make_estimator(Estimation(mode="lqe"), robot, setup.wall, 1e-3)
    assert isinstance(exp2, LQE)
    np.testing.assert_array_equal(exp2.update(y, None).x, np.vstack([q[:2], np.zeros((2, 2))]))


def test_force_rate_filter_tracks_f_d_prime():
    # The exp-2 choice for f': a Kalman filter on f'' = w measuring f. Its
    # bandwidth ~ (Q_ff / R_f^2)^(1/4) ~ 300 rad/s against |f_d''| <= 40 N/s^2
    # gives a lag error ~ 40 / 300 ~ 0.15 N/s; bound 5 % of max |f_d'| ~ 0.9 N/s.
    task = Task()
    lqe = LQE(Estimation(), 1e-3)
    fds, est_fd = [], []
    for k in range(1500):
        f = f_d(task, k * 1e-3)
        y = Measurement(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), f[0])
        est = lqe.update(y, None if k == 0 else np.zeros(2))
        fds.append(f[1])
        est_fd.append(est.fd)
    fds, est_fd = np.array(fds), np.array(est_fd)
    assert np.abs(est_fd - fds)[50:].max() < 0.05 * np.abs(fds).max()


def test_noise_is_seeded_and_has_the_given_std():
    Y = np.arange(8.0)
    a, b, c = Sensors(Noise(seed=5)), Sensors(Noise(seed=5)), Sensors(Noise(seed=6))
    ra = [a.measure(Y, 3.0) for _ in range(20000)]
    rb = [b.measure(Y, 3.0) for _ in range(3)]
    assert all(np.array_equal(x.q, y.q) and x.f == y.f for x, y in zip(ra, rb))
    assert not np.array_equal(c.measure(Y, 3.0).q, ra[0].q)
    q = np.array([m.q for m in ra])
    # 20000 samples: the std of a sample std is sigma / sqrt(2 N) = 0.5 %.
    np.testing.assert_allclose(q.std(axis=0), 0.05, rtol=0.03)
    np.testing.assert_allclose(q.mean(axis=0), Y[0:2], atol=5 * 0.05 / np.sqrt(20000))
    assert all(m.f == 3.0 for m in ra)       # force noise defaults to 0
    np.testing.assert_allclose(np.array([m.qmd for m in ra]).std(axis=0), 0.01, rtol=0.03)


def test_filter_defaults_assume_the_default_noise():
    assert (Estimation().r_q, Estimation().r_qd) == (Noise().sigma_q, Noise().sigma_qd)


def test_lqe_crossover_is_below_the_position_bandwidth():
    # Criterion b of section 5.3: the return ratio crosses over below the
    # bandwidth w_b; the position loop's (d/dt + kp)^4 puts it at kp = 25 rad/s.
    from fjr_fmu.model.parameters import Gains
    arm = LQE(Estimation(), 1e-3).arm
    for joint in (0, 1):
        w_c = arm.crossover_frequency(joint)
        assert 5.0 < w_c < Gains().kp, w_c
    # and a filter tuned for speed (large Qf) crosses over above it
    fast = LQE(Estimation(q_f1=1e4, q_f2=1e4), 1e-3).arm
    assert fast.crossover_frequency() > Gains().kp


def _riccati(A, C, Qd, R):
    """Steady-state prior covariance and gain of a filter on (A, C, Qd, R):
    scipy's discrete Riccati solution, K = P C^T (C P C^T + R)^-1."""
    P = sl.solve_discrete_are(A.T, C.T, Qd, R)
    return P, P @ C.T @ np.linalg.inv(C @ P @ C.T + R)


def _crossover(A, C, K, h):
    """Where the largest singular value of the return ratio
    C (zI - A)^-1 A K, z = e^(j w h), falls through 1: from its transfer
    functions (scipy.signal, one per input), by a root finder."""
    tfs = [signal.ss2tf(A, A @ K, C, np.zeros((len(C), K.shape[1])), input=i) for i in range(K.shape[1])]

    def excess(log_w):
        z = np.exp(1j * np.exp(log_w) * h)
        G = np.array([[np.polyval(num[o], z) / np.polyval(den, z) for num, den in tfs]
                      for o in range(len(C))])
        return np.linalg.svd(G, compute_uv=False)[0] - 1.0

    scan = np.log(np.logspace(-2, np.log10(np.pi / h), 300))
    k = next(i for i, lw in enumerate(scan) if excess(lw) < 0)
    return float(np.exp(brentq(excess, scan[k - 1], scan[k], xtol=1e-12)))


@pytest.mark.parametrize("part, channel", [("arm", 0), ("arm", 1), ("force", 0)])
def test_steady_state_and_crossover_follow_from_the_filter_model(part, channel):
    # A channel's steady state and cross-over from its model, built here
    # from the Estimation (the arm's two channels differ 300x in Qf; channel
    # 0 is the default). The Riccati solutions are the same scipy call on
    # matrices equal to rounding: 1e-9. The cross-over is searched on 4000
    # log-spaced frequencies from 0.01 rad/s to Nyquist: the first one past
    # the crossing, at most one grid step above it.
    h, est = 1e-3, Estimation(q_f1=0.1, q_f2=30.0)
    if part == "arm":
        order, measured, q_f, r_std = 4, 2, (est.q_f1, est.q_f2)[channel], [est.r_q, est.r_qd]
    else:
        order, measured, q_f, r_std = 2, 1, est.q_force, [est.r_f]
    A, _, Qd = chain_matrices(order, h, q_f)
    C = np.eye(order)[:measured]
    P_ref, K_ref = _riccati(A, C, Qd, np.diag(np.square(r_std)))
    kf = getattr(LQE(est, h), part)
    args = () if channel == 0 else (channel,)
    P, K = kf.steady_state(*args)
    np.testing.assert_allclose(P, P_ref, rtol=1e-9)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    w_ref, step = _crossover(A, C, K_ref, h), (np.pi / h / 0.01) ** (1 / 3999)
    assert w_ref <= kf.crossover_frequency(*args) <= w_ref * step, (w_ref, step)


def test_crossover_beyond_the_search_is_infinite():
    # The arm filter crosses over at 5 .. 25 rad/s (above): searched up to
    # 1 rad/s only, its return ratio never falls through 1.
    assert LQE(Estimation(), 1e-3).arm.crossover_frequency(w_max=1.0) == float("inf")
