"""The control law of one sample: zero-error torque, the sign of the
switching term, both directions in free motion, the integrals, the held
torque, the estimation-error term, the Kd of eq 52, what the compiled kernel
is given, bad input."""

import dataclasses

import numpy as np
import pytest
from scipy import integrate, optimize

from fjr_fmu.model import arm as model
from fjr_fmu.model.controller import (Controller, ControllerError, _estimation_error_term,
                                      desired_jets, linear_terms, sat, switching_gains,
                                      torque)
from fjr_fmu.model.estimator import transform
from fjr_fmu.model.parameters import Gains, Payload, Robot, Setup, Task, Wall
from fjr_fmu.model.sensors import Measurement
from fjr_fmu.model.trajectory import P_d, X_d, f_d, s9
from fjr_fmu.native import layout


def _controller(setup, gains=Gains()):
    return Controller(setup.plant_robot, setup.wall, setup.task, gains, 1e-3)


def _realised(robot, x, F, tau, wall):
    """What the arm ``robot`` at x = [q, q', q'', q'''], pressing with F =
    [F, F'], does under the motor torque tau: eq 20 solved for q'''' (and,
    on the rigid wall, f'' with the constraint n.X'''' = 0) by a root
    finder. Returns [P'''', f''] pressing, X'''' along [n, t] in free motion."""
    contact = wall.model != "none"

    def jets(u):
        return np.vstack([x[:4], u[:2]]), np.vstack([F[:2], wall.n * (u[2] if contact else 0.0)])

    def residual(u):
        q, Fj = jets(u)
        r = model.inverse_dynamics(robot, q, Fj) - tau
        return np.append(r, model.X(robot, q)[4] @ wall.n) if contact else r

    # full_output: no warning where the answer is ~0 (at rest) and xtol,
    # relative, cannot be met; converged is what the residual says.
    u = optimize.fsolve(residual, np.zeros(3 if contact else 2), xtol=1e-13, full_output=True)[0]
    assert np.abs(residual(u)).max() <= 1e-12 * (1.0 + np.abs(tau).max())
    X4 = model.X(robot, jets(u)[0])[4]
    return np.array([X4 @ wall.t, u[2]]) if contact else np.array([X4 @ wall.n, X4 @ wall.t])


def _surface_rate(z, kp):
    """S_p' = (d/dt + kp)^4 z of eq 33 from z .. z''''."""
    return z[4] + 4 * kp * z[3] + 6 * kp ** 2 * z[2] + 4 * kp ** 3 * z[1] + kp ** 4 * z[0]


# a state off the ideal one: position .. jerk errors of a few mm .. m/s^3
OFFSET = np.array([[1e-3, -2e-3], [0.01, 0.02], [0.1, -0.1], [1.0, 2.0]])


@pytest.mark.parametrize("wall", ["rigid", "none"])
@pytest.mark.parametrize("t", [0.0, 0.6, 1.7])
def test_on_the_ideal_motion_the_torque_is_the_inverse_dynamics(wall, t):
    # Exact state, exact model, no error: S = 0, Gamma = desired, and tau is
    # the torque of eq 20 for the desired q'''' and F''.
    setup = Setup(wall=Wall(model=wall))
    q, F = desired_jets(setup.plant_robot, setup, t)
    out = _controller(setup).update(t, q[:4], F[0] @ setup.wall.n, F[1] @ setup.wall.n)
    np.testing.assert_allclose(out.tau, model.inverse_dynamics(setup.plant_robot, q, F), atol=1e-9)
    # Rounding of X (~1e-15 m) reaches v through kp^4 = 3.9e5 and J^-1 (~3).
    np.testing.assert_allclose(out.v, q[4], rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(out.S_p, 0.0, atol=1e-9)
    assert out.S_f == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("wall", ["rigid", "none"])
def test_the_ideal_motion_is_the_desired_path_and_force(wall):
    # Forward kinematics of the joint jet gives back X_d to the 4th
    # derivative (joint_jet solves order by order: rounding of ~1e-12 of
    # X'''' ~ 10 m/s^4); the force jet is f_d along n, none without a wall.
    setup = Setup(wall=Wall(model=wall))
    q, F = desired_jets(setup.plant_robot, setup, 0.8)
    np.testing.assert_allclose(model.X(setup.plant_robot, q), X_d(setup.task, 0.5, 0.8),
                               rtol=1e-12, atol=1e-10)
    expected = np.outer(f_d(setup.task, 0.8), [1.0, 0.0]) if wall == "rigid" else np.zeros((3, 2))
    np.testing.assert_array_equal(F, expected)


def test_switching_term_drives_S_towards_zero():
    # With a position error, a plant that obeys the command exactly has
    # S_p' = z'''' + 4kp z''' + 6kp^2 z'' + 4kp^3 z' + kp^4 z = -Kd sat(S/phi)
    # (eq 43 with the corrected sign), and likewise S_f' for the force.
    setup = Setup()
    robot, t = setup.plant_robot, 0.6
    q, F = desired_jets(robot, setup, t)
    x = q[:4] + OFFSET
    f, fd = F[0, 0] + 0.3, F[1, 0] - 2.0
    g = Gains()
    out = _controller(setup, g).update(t, x, f, fd)
    kp, kf = g.kp, g.kf
    X = model.X(robot, np.concatenate([x, out.v[None]]))
    S_p_rate = _surface_rate(P_d(setup.task, t) - X[:, 1], kp)
    assert abs(out.S_p[0]) > g.phi_p                       # outside the layer: full switch
    assert S_p_rate == pytest.approx(-g.Kd_p * np.sign(out.S_p[0]), rel=1e-6)
    # The force: the commanded f'' makes S_f' = -Kd_f sat(S_f / phi_f).
    fdj = f_d(setup.task, t)
    z_f, z_fd = fdj[0] - f, fdj[1] - fd
    f2 = _realised(robot, x, np.outer([f, fd], setup.wall.n), out.tau, setup.wall)[1]
    S_f_rate = (fdj[2] - f2) + 2 * kf * z_fd + kf ** 2 * z_f
    assert S_f_rate == pytest.approx(-g.Kd_f * sat(out.S_f / g.phi_f), rel=1e-6)


def test_in_free_motion_both_coordinates_are_position_controlled():
    # No wall: x and y both have a surface S_p (eq 25's E = [n, t]), each
    # driven by its own switching term: S_p' = -Kd sat(S_p/phi) along n
    # and along t, with the errors reported along the same two axes.
    setup = Setup(wall=Wall(model="none"))
    robot, t, g = setup.plant_robot, 0.6, Gains()
    q, _ = desired_jets(robot, setup, t)
    x = q[:4] + OFFSET
    out = _controller(setup, g).update(t, x, 0.0, 0.0)
    z = X_d(setup.task, setup.wall.x_w, t) - model.X(robot, np.concatenate([x, out.v[None]]))
    np.testing.assert_allclose(out.e_P, z[0], rtol=1e-12)      # [n, t] = [x, y]
    assert out.S_p.shape == (2,)
    np.testing.assert_allclose(_surface_rate(z, g.kp), -g.Kd_p * sat(out.S_p / g.phi_p), rtol=1e-6)


def test_sat_is_x_inside_the_layer_and_its_sign_outside():
    x = np.array([-7.0, -1.0, -0.4, 0.0, 0.3, 1.0, 1.5, 40.0])
    np.testing.assert_array_equal(sat(x), np.where(np.abs(x) <= 1.0, x, np.sign(x)))


def test_the_surfaces_integrate_the_errors_by_the_trapezoid_rule():
    # Errors that change from sample to sample, 1 ms apart: S_p and S_f
    # (eqs 33, 34) hold the integrals of z_p and z_f since the first sample,
    # the trapezoid rule of scipy on the same samples. kp^4 I_p ~ 3.9e5 *
    # 1e-5 m s: rounding ~1e-10 of S ~ 10.
    setup, g, h = Setup(), Gains(), 1e-3
    robot, task, n = setup.plant_robot, setup.task, setup.wall.n
    controller = _controller(setup, g)
    z_p, z_f = [], []
    for k in range(6):
        t = 0.4 + k * h
        q, F = desired_jets(robot, setup, t)
        x = q[:4] + (1 + k) * OFFSET
        f, fd = F[0] @ n + 0.3 * k, F[1] @ n - 1.0 + 0.5 * k ** 2
        out = controller.update(t, x, f, fd)
        z = P_d(task, t, 3) - model.X(robot, x)[:, 1]
        fdj = f_d(task, t)
        z_p.append(z[0])
        z_f.append(fdj[0] - f)
        I_p, I_f = integrate.trapezoid(z_p, dx=h), integrate.trapezoid(z_f, dx=h)
        S_p = z[3] + 4 * g.kp * z[2] + 6 * g.kp ** 2 * z[1] + 4 * g.kp ** 3 * z[0] + g.kp ** 4 * I_p
        assert out.S_p[0] == pytest.approx(S_p, rel=1e-9)
        assert out.S_f == pytest.approx((fdj[1] - fd) + 2 * g.kf * z_f[-1] + g.kf ** 2 * I_f, rel=1e-9)


def test_a_restored_started_flag_must_be_0_or_1():
    # FMU state restore checks the controller's state: 0 before the first
    # sample, 1 after it; anything else is refused with the field named.
    setup = Setup()
    controller = _controller(setup)
    controller.check_state()
    q, F = desired_jets(setup.plant_robot, setup, 0.3)
    controller.update(0.3, q[:4], F[0, 0], F[1, 0])
    controller.check_state()
    layout.View("fjr_controller_state_t", controller.kernel.state).started = 0.5
    with pytest.raises(ValueError, match=r"model\.kernel\.state holds started = 0\.5: "
                                         r"a flag must be 0 or 1"):
        controller.check_state()


@pytest.mark.parametrize("wall", ["rigid", "none"])
def test_before_the_move_the_torque_holds_the_preload(wall):
    # At rest at A (notes 2) the joints carry only the preload f0 pressed
    # along n: K (qm0 - q0) = J(q_A)^T n f0 for the controller's own arm;
    # nothing without a wall. A robot, wall and task all off their defaults.
    robot = Robot(l1=0.42, k1=150.0)
    task = Task(f0=3.0, y_A=-0.15, t_rest=0.5)
    setup = Setup(robot=robot, wall=Wall(model=wall, x_w=0.52), task=task)
    controller = _controller(setup)
    q_A = model.inverse_kinematics(robot, 0.52, -0.15)
    expected = model.J(robot, q_A[None])[0].T @ [3.0, 0.0] if wall == "rigid" else np.zeros(2)
    # rounding of the rest state's qm0 - q0 (~0.03 rad) times K (~150)
    np.testing.assert_allclose(controller.held(0.0).tau, expected, rtol=1e-12, atol=1e-13)
    q, F = desired_jets(robot, setup, 0.2)
    out = controller.update(0.2, q[:4] + OFFSET, F[0, 0], F[1, 0])   # during the rest: open loop
    np.testing.assert_allclose(out.tau, expected, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("wall", ["rigid", "none"])
def test_linear_terms_give_the_torque_that_realises_a_command(wall):
    # tau = H Gamma + g (eq 40): the arm driven by it does P'''' (and f'')
    # = Gamma, found by solving eq 20 with a root finder (its xtol 1e-13
    # on q'''' ~ 100 rad/s^4, f'' ~ 100 N/s^2). F as switching_gains
    # passes it: F, F', F''.
    setup = Setup(wall=Wall(model=wall))
    robot, contact = setup.plant_robot, wall != "none"
    q, F = desired_jets(robot, setup, 0.9)
    x = q[:4] + OFFSET
    E = setup.wall.t[:, None] if contact else np.eye(2)
    H, g = linear_terms(robot, x, F, E, setup.wall.n, contact)
    Gamma = np.array([37.0, -120.0])
    np.testing.assert_allclose(_realised(robot, x, F, H @ Gamma + g, setup.wall), Gamma,
                               rtol=1e-9, atol=1e-9)


def _command_offset(hat, true, setup, t):
    """delta of eq 48 and what the estimate adds to the command (Gamma_hat
    - Gamma of eq 46): the controller (model hat, no switching term) fed
    the transform estimate of the true arm on its ideal motion, its torque
    read back through hat at that estimate."""
    wall, g = setup.wall, Gains(Kd_p=0.0, Kd_f=0.0)
    q, F = desired_jets(true, setup, t)
    qm = model.motor_jet(true, q, F)
    est = transform(hat, wall, Measurement(q[0], q[1], qm[0], qm[1], float(F[0, 0])))
    out = Controller(hat, wall, setup.task, g, 1e-3).update(t, est.x, F[0, 0], est.fd)
    Gamma_hat = _realised(hat, est.x, np.outer([F[0, 0], est.fd], wall.n), out.tau, wall)
    Gamma = np.array([P_d(setup.task, t)[4], f_d(setup.task, t)[2]])
    return _estimation_error_term(hat, true, wall, g, q, F, wall.t[:, None]), Gamma_hat - Gamma


PAYLOAD = Setup(payload=Payload())    # the paper's uncertainty: the plant carries the block


@pytest.mark.parametrize("t", [0.4, 1.1])
def test_estimation_error_term_is_what_the_estimate_adds_to_the_command(t):
    # Read through the controller's nominal model, the block's arm has q'',
    # q''' and f' misread (notes 5): the command moves by
    # [4kp dz''' + 6kp^2 dz'', 2kf dz_f'] (eq 48; q, q', f are measured).
    # delta ~ 400 m/s^4 and 40 N/s^2, read back to ~1e-9 of that.
    delta, offset = _command_offset(Robot(), PAYLOAD.plant_robot, PAYLOAD, t)
    assert abs(delta[0]) > 100 and abs(delta[1]) > 10           # a real misreading
    assert delta[1] == pytest.approx(offset[1], rel=1e-7)
    # (The position row had the opposite sign, and the default Kd_p, 730,
    # was eq 52's bound with it: 722 m/s^4 where it is 1041.)
    assert delta[0] == pytest.approx(offset[0], rel=1e-7)


@pytest.mark.parametrize("wall", ["rigid", "none"])
def test_without_uncertainty_the_switching_gains_are_the_reaching_rates(wall):
    # No uncertainty, no disturbance: Delta = 0 and pi = 0 (to rounding
    # amplified by kp: ~1e-10 m/s^4), so Kd = mu, and no Kd_f without a wall.
    setup = Setup(wall=Wall(model=wall))
    Kd = switching_gains(Robot(), Robot(), setup, Gains(), 0.5, 30.0, samples=4)
    np.testing.assert_allclose(Kd, (0.5, 30.0 if wall == "rigid" else 0.0), rtol=1e-6)


def test_switching_gains_meet_eq52_along_the_task():
    # Eq 52 row by row for the block: with the gains returned,
    # Kd_i (1 + min_t Delta_ii) - sum_j max_t |Delta_ij| Kd_j = mu_i + max_t |pi_i|
    # at the same samples, where I + Delta and pi come from what the true
    # arm does (root finder) under the nominal controller's torque for a
    # command Gamma + delta (delta: the estimation-error term above).
    # Root finding to ~1e-10 of Gamma ~ 100: rel 1e-6. 6 samples: t = 0.6 s
    # apart, mid-move (with 5, every sample is a rest or the middle of a
    # move, where the even derivatives of s9 vanish: Gamma = 0). The task
    # from B to A and back: the largest inertia error is then mid-task.
    setup = Setup(payload=Payload(), task=Task(y_A=0.2, y_B=-0.2))
    hat, gains, mu, samples = Robot(), Gains(), np.array([5.0, 30.0]), 6
    true, wall = setup.plant_robot, setup.wall
    Kd = np.array(switching_gains(hat, true, setup, gains, *mu, samples=samples))
    pis, deltas, moving = [], [], []
    for t in np.linspace(0.0, setup.task.duration, samples):
        q, F = desired_jets(true, setup, t)
        Gamma = np.array([P_d(setup.task, t)[4], f_d(setup.task, t)[2]])
        command = Gamma + _estimation_error_term(hat, true, wall, gains, q, F, wall.t[:, None])
        moving.append(np.abs(Gamma).max() > 1.0)

        def done(c):
            tau = torque(hat, q[:4], F, wall.t * c[0], c[1], wall.n)[0]
            return _realised(true, q[:4], F, tau, wall)

        pis.append(done(command) - Gamma)
        deltas.append(np.stack([done(command + e) - done(command) for e in np.eye(2)], axis=1)
                      - np.eye(2))
    pis, deltas = np.abs(pis), np.array(deltas)
    assert sum(moving) >= 3 and deltas.std(axis=0).max() > 1e-3   # Gamma, Delta vary
    for i, j in ((0, 1), (1, 0)):
        lhs = Kd[i] * (1 + deltas[:, i, i].min()) - np.abs(deltas[:, i, j]).max() * Kd[j]
        assert lhs == pytest.approx(mu[i] + pis[:, i].max(), rel=1e-6)


def test_too_much_uncertainty_is_refused_by_eq52():
    # Free motion, a model with a tenth of motor 1's rotor inertia: the two
    # position directions couple more than they are controlled, and no
    # positive Kd meets eq 52.
    hat = dataclasses.replace(Robot(), Im1=Robot().Im1 / 10)
    with pytest.raises(ValueError, match=r"^the uncertainty is too large for eq 52: "
                                         r"\(I \+ Delta\) is not diagonally dominant "
                                         r"along the task$"):
        switching_gains(hat, Robot(), Setup(wall=Wall(model="none")), Gains(), 5.0, 30.0,
                        samples=3)


@pytest.mark.slow
def test_default_switching_gains_are_the_eq52_bound_for_the_payload():
    # Gains' defaults are the bound for the paper's uncertainty (0.98 kg
    # block, controller nominal), reaching rates 5 m/s^4 and 30 N/s^2,
    # rounded up by at most 5 %.
    setup = Setup(payload=Payload())
    Kd_p, Kd_f = switching_gains(Robot(), setup.plant_robot, setup, Gains(), 5.0, 30.0)
    assert Kd_p <= Gains().Kd_p <= 1.05 * Kd_p
    assert Kd_f <= Gains().Kd_f <= 1.05 * Kd_f


def test_the_compiled_kernels_buffers_are_what_kernels_h_declares():
    # The C reads params, state and x and writes out through bare pointers:
    # each as large as its struct (layout's check of kernels.h), x the
    # (4, 2) jet; the packed s9 rows are the trajectory's s9 and its
    # derivatives (Horner, zeros in front: same sums, ~1e-13 of ~1e3).
    buffers = _controller(Setup()).kernel
    layout.pointers("fjr_controller_args_t", buffers.arrays)
    assert buffers.x.shape == (4, 2)
    rows = layout.View("fjr_controller_t", buffers.params).s9.reshape(5, 10)
    for u in (0.2, 0.55, 0.9):
        np.testing.assert_allclose([np.polyval(r, u) for r in rows], s9(u, 4), rtol=1e-12)


def test_non_finite_state_is_refused():
    setup = Setup()
    q, F = desired_jets(setup.plant_robot, setup, 0.0)
    x = q[:4].copy()
    x[2, 1] = np.nan
    with pytest.raises(ControllerError, match="not finite"):
        _controller(setup).update(0.0, x, 1.0, 0.0)
    with pytest.raises(ControllerError, match="not finite"):
        _controller(setup).update(0.0, q[:4], float("inf"), 0.0)


def test_singular_jacobian_is_refused():
    setup = Setup()
    x = np.zeros((4, 2))          # q2 = 0: arm stretched, J singular
    x[0, 0], x[1] = 0.3, [1.0, 2.0]
    with pytest.raises(ControllerError, match=r"singular at q = \[0\.3, 0\.0\] rad"):
        _controller(setup).update(0.0, x, 1.0, 0.0)
