"""Estimators: the inverse of T, the Kalman filters, the f' choice, noise."""

import numpy as np
import pytest
import scipy.linalg as sl
from scipy.integrate import quad_vec

from fjr_fmu.model import arm as model
from fjr_fmu.model.controller import desired_jets
from fjr_fmu.model.estimator import LQE, ChainKF, chain_matrices, transform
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


@pytest.mark.parametrize("robot", [Robot(), Robot.ideas()])
@pytest.mark.parametrize("t", [0.3, 1.1, 2.4])
def test_transform_inverts_T_on_the_exact_model(robot, t):
    # Noise-free link and motor readings of the ideal motion, read through
    # the exact model, give back q .. q''' and, pressing the rigid wall,
    # f' = f_d' (the exp-1 choice for f').
    setup = Setup(robot=robot)
    q, F = desired_jets(robot, setup, t)
    qm = model.motor_jet(robot, q, F)
    est = transform(robot, setup.wall, Measurement(q[0], q[1], qm[0], qm[1], F[0, 0]))
    np.testing.assert_allclose(est.x, q[:4], rtol=1e-9, atol=1e-9)
    assert est.fd == pytest.approx(f_d(setup.task, t)[1], rel=1e-8, abs=1e-9)


def test_transform_without_a_wall_has_no_force_rate():
    setup = Setup(wall=Wall(model="none"))
    q, F = desired_jets(Robot(), setup, 0.8)
    qm = model.motor_jet(Robot(), q, F)
    est = transform(Robot(), setup.wall, Measurement(q[0], q[1], qm[0], qm[1], 0.0))
    assert est.fd == 0.0
    np.testing.assert_allclose(est.x, q[:4], atol=1e-9)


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
