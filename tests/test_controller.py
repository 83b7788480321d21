"""The control law of one sample: zero-error torque, the sign of the
switching term, the Kd default, bad input."""

import numpy as np
import pytest

from fjr_fmu.model import arm as model
from fjr_fmu.model.controller import (Controller, ControllerError, desired_jets, sat,
                                switching_gains)
from fjr_fmu.model.parameters import Gains, Payload, Robot, Setup, Wall


def _controller(setup, gains=Gains()):
    return Controller(setup.plant_robot, setup.wall, setup.task, gains, 1e-3)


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


def test_switching_term_drives_S_towards_zero():
    # With a position error, a plant that obeys the command exactly has
    # S_p' = z'''' + 4kp z''' + 6kp^2 z'' + 4kp^3 z' + kp^4 z = -Kd sat(S/phi)
    # (eq 43 with the corrected sign), and likewise S_f' for the force.
    setup = Setup()
    robot, t = setup.plant_robot, 0.6
    q, F = desired_jets(robot, setup, t)
    x = q[:4] + np.array([[1e-3, -2e-3], [0.01, 0.02], [0.1, -0.1], [1.0, 2.0]])
    f, fd = F[0, 0] + 0.3, F[1, 0] - 2.0
    g = Gains()
    out = _controller(setup, g).update(t, x, f, fd)
    kp, kf = g.kp, g.kf
    X = model.X(robot, np.concatenate([x, out.v[None]]))
    from fjr_fmu.model.trajectory import P_d, f_d
    z = P_d(setup.task, t) - X[:, 1]
    S_p_rate = z[4] + 4 * kp * z[3] + 6 * kp ** 2 * z[2] + 4 * kp ** 3 * z[1] + kp ** 4 * z[0]
    assert abs(out.S_p[0]) > g.phi_p                       # outside the layer: full switch
    assert S_p_rate == pytest.approx(-g.Kd_p * np.sign(out.S_p[0]), rel=1e-6)
    # The force: the commanded f'' makes S_f' = -Kd_f sat(S_f / phi_f).
    fdj = f_d(setup.task, t)
    z_f, z_fd = fdj[0] - f, fdj[1] - fd
    # recover the commanded f'' from tau: tau = H [P'''', f''] + g
    from fjr_fmu.model.controller import directions, linear_terms
    H, g0 = linear_terms(robot, x, np.stack([setup.wall.n * f, setup.wall.n * fd]),
                         directions(setup.wall), setup.wall.n, True)
    f2 = np.linalg.solve(H, out.tau - g0)[1]
    S_f_rate = (fdj[2] - f2) + 2 * kf * z_fd + kf ** 2 * z_f
    assert S_f_rate == pytest.approx(-g.Kd_f * sat(out.S_f / g.phi_f), rel=1e-6)


@pytest.mark.slow
def test_default_switching_gains_are_the_eq52_bound_for_the_payload():
    # Gains' defaults are the bound for the paper's uncertainty (0.98 kg
    # block, controller nominal), reaching rates 5 m/s^4 and 30 N/s^2,
    # rounded up by at most 5 %.
    setup = Setup(payload=Payload())
    Kd_p, Kd_f = switching_gains(Robot(), setup.plant_robot, setup, Gains(), 5.0, 30.0)
    assert Kd_p <= Gains().Kd_p <= 1.05 * Kd_p
    assert Kd_f <= Gains().Kd_f <= 1.05 * Kd_f
    # No uncertainty, no disturbance: the bound is the reaching rate alone.
    exact = switching_gains(Robot(), Robot(), Setup(), Gains(), 5.0, 30.0)
    np.testing.assert_allclose(exact, (5.0, 30.0), rtol=1e-6)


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
    with pytest.raises(ControllerError, match="singular"):
        _controller(setup).update(0.0, x, 1.0, 0.0)
