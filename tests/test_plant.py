"""The plant: statics, energy, constraint, events, accuracy, round trips."""

import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp

from open_loop import task_jets, task_torque
from fjr_fmu.model import arm as model
from fjr_fmu.model.parameters import Integration, Robot, Setup, Task, Wall
from fjr_fmu.model.plant import Plant, PlantError, PlantState, advance, initial_state

H = 1e-3                                   # communication step
UNDAMPED = Robot(bl1=0.0, bl2=0.0, bm1=0.0, bm2=0.0)


def run(plant, state, torque, steps, h=H):
    """States at every step boundary and all events, torque(k) held over step k."""
    states, events = [state], []
    for k in range(steps):
        state, ev = advance(plant, state, torque(k), h)
        states.append(state)
        events += [(k * h + e.t, e.contact) for e in ev]
    return states, events


def energy(robot, s):
    return model.energy(robot, s.q, s.qm, s.qd, s.qmd)


def reference(plant, Y0, torque, steps, contact, h=H, **kw):
    """scipy DOP853 at rtol 1e-10 over each interval, torque held."""
    Y, out = Y0, [Y0]
    for k in range(steps):
        tau = torque(k)
        sol = solve_ivp(lambda t, y: plant.rhs(y, tau, contact), (k * h, (k + 1) * h), Y,
                        method="DOP853", rtol=1e-10, atol=1e-12, **kw)
        Y = sol.y[:, -1]
        out.append(Y)
    return np.array(out)


# --- statics and consistency ---------------------------------------------------

def test_initial_state_at_rest_at_A_with_the_preload():
    setup = Setup()
    plant, state = Plant.from_setup(setup), initial_state(Setup())
    assert state.contact and np.all(state.Y[4:] == 0)
    np.testing.assert_allclose(model.X(plant.robot, state.q[None])[0], [0.5, -0.2], atol=1e-15)
    f = plant.contact_force(state.Y, True)
    assert f == pytest.approx(setup.task.f0, rel=1e-12)
    # The reported f balances the static spring torques: J^T n f = K (qm - q).
    JTn = model.J(plant.robot, state.q[None])[0].T @ plant.wall.n
    np.testing.assert_allclose(JTn * f, plant.robot.K @ (state.qm - state.q), rtol=1e-12)


def test_holding_torque_keeps_the_arm_at_rest_pressing():
    setup = Setup(task=Task(f0=7.0))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    hold = plant.robot.K @ (state.qm - state.q)
    states, events = run(plant, state, lambda k: hold, 500)
    assert not events
    np.testing.assert_allclose(states[-1].Y, state.Y, atol=1e-12)
    assert plant.contact_force(states[-1].Y, True) == pytest.approx(7.0, rel=1e-10)


def test_compliant_wall_initial_state_carries_the_preload():
    setup = Setup(wall=Wall(model="compliant"))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    assert state.contact
    assert plant.contact_force(state.Y, True) == pytest.approx(setup.task.f0, rel=1e-9)


# --- energy -------------------------------------------------------------------

@pytest.mark.parametrize("wall", ["none", "rigid"])
def test_energy_is_conserved_without_damping_and_torque(wall):
    # No damping, no torque, frictionless wall: nothing does work. "rigid"
    # starts pressing; the springs relax, the arm lifts off (a conservative
    # event) and flies free. RK4 drifts ~1e-9 relative over 3 s at 0.5 ms
    # sub-steps (the default 1 ms drifts 16x more, h^4, which would hide a
    # small non-conservative error in the contact force behind the numerics).
    setup = Setup(robot=UNDAMPED, wall=Wall(model=wall), task=Task(f0=10.0))
    plant, state = Plant.from_setup(setup, Integration(substeps=2)), initial_state(setup)
    if wall == "none":
        state = PlantState(state.Y + np.r_[0, 0, 0.02, -0.03, 0.5, -1.0, 0.3, 0.2], False)
    states, events = run(plant, state, lambda k: np.zeros(2), 3000)
    if wall == "rigid":
        assert [c for _, c in events] == [False]          # lift-off, no impact
    E = np.array([energy(plant.robot, s) for s in states])
    assert np.abs(E - E[0]).max() <= 1e-8 * E[0]


@pytest.mark.slow
def test_energy_balance_in_contact_without_damping():
    # The task's torques, held per step: the input work over a step is
    # exactly tau_k . (qm(t_k+1) - qm(t_k)); the wall does none.
    setup = Setup(robot=UNDAMPED)
    plant, state = Plant.from_setup(setup), initial_state(setup)
    taus = [task_torque(setup, k * H) for k in range(3000)]
    states, events = run(plant, state, lambda k: taus[k], 3000)
    assert not events and states[-1].contact
    work = sum(tau @ (b.qm - a.qm) for tau, a, b in zip(taus, states, states[1:]))
    change = energy(plant.robot, states[-1]) - energy(plant.robot, states[0])
    assert change == pytest.approx(work, rel=1e-8, abs=1e-10)


@pytest.mark.slow
def test_energy_decreases_at_the_dissipated_power():
    # dE/dt = qm'.tau - q'.Bl q' - qm'.Bm qm'. The torque still changes
    # every 1 ms, but the state is sampled every 0.25 ms so that Simpson's
    # panels end on the torque steps (where qm'' jumps); within a panel the
    # integrand is smooth and below ~20 Hz: relative error
    # ~ (2 pi 20 Hz * 0.25 ms)^4 / 180 ~ 1e-8, bound 1e-6.
    setup = Setup()
    plant, state = Plant.from_setup(setup), initial_state(setup)
    taus = [task_torque(setup, k * H) for k in range(3000)]
    per = 4
    states, _ = run(plant, state, lambda k: taus[k // per], 3000 * per, h=H / per)
    r = plant.robot
    work = sum(taus[k // per] @ (b.qm - a.qm) for k, (a, b) in enumerate(zip(states, states[1:])))
    loss = simpson([s.qd @ r.Bl @ s.qd + s.qmd @ r.Bm @ s.qmd for s in states], dx=H / per)
    change = energy(r, states[-1]) - energy(r, states[0])
    assert loss > 0.1 * abs(work)                       # damping matters here
    assert change == pytest.approx(work - loss, abs=1e-6 * loss)


# --- the rigid contact -------------------------------------------------------

@pytest.mark.slow
def test_accuracy_against_scipy_over_the_task():
    # Task torques (smooth, held per 1 ms step), rigid contact throughout:
    # the default sub-steps keep the state within 1e-8 rad of DOP853 at
    # rtol 1e-10 over 3 s, and the constraint within 1e-9 m.
    setup = Setup()
    plant, state = Plant.from_setup(setup), initial_state(setup)
    taus = [task_torque(setup, k * H) for k in range(3000)]
    states, events = run(plant, state, lambda k: taus[k], 3000)
    assert not events
    ref = reference(plant, state.Y, lambda k: taus[k], 3000, True)
    ours = np.array([s.Y for s in states])
    assert np.abs(ours[:, :4] - ref[:, :4]).max() < 1e-8
    assert max(abs(plant.penetration(s.Y)[0]) for s in states) < 1e-9


def test_constraint_error_is_pulled_back_to_the_wall():
    # Baumgarte: pen'' + 2 alpha pen' + beta^2 pen = 0 with alpha = beta =
    # 50/s is critically damped, pen(t) = pen0 (1 + 50 t) e^(-50 t): from
    # 1 um to (1 + 25) e^-25 um ~ 4e-16 m in 0.5 s. Without it the error
    # would stay at 1 um for ever (pen'' = 0 on the constraint).
    setup = Setup(task=Task(f0=5.0))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    q_off = model.inverse_kinematics(plant.robot, 0.5 + 1e-6, -0.2)
    Y = state.Y.copy()
    Y[0:2], Y[2:4] = q_off, state.qm + (q_off - state.q)
    hold = plant.robot.K @ (state.qm - state.q)
    states, _ = run(plant, PlantState(Y, True), lambda k: hold, 500)
    pens = [plant.penetration(s.Y)[0] for s in states]
    assert pens[0] == pytest.approx(1e-6, rel=1e-6)
    for k in (100, 200, 500):      # follows the critically damped decay
        t = k * H
        assert abs(pens[k]) <= 1e-6 * (1 + 50 * t) * np.exp(-50 * t) * 1.01 + 1e-13


@pytest.mark.parametrize("wall", ["rigid", "none"])
def test_one_interval_accuracy_from_many_states(wall):
    rng = np.random.default_rng(7)
    setup = Setup(wall=Wall(model=wall))
    plant = Plant.from_setup(setup)
    for _ in range(20):
        t = rng.uniform(0, 3)
        q, F = task_jets(setup, t)
        qm = model.motor_jet(plant.robot, q, F)
        Y = np.concatenate([q[0], qm[0], q[1], qm[1]])
        tau = task_torque(setup, t) + rng.normal(0, 2, 2)
        contact = wall == "rigid"
        ours, _ = advance(plant, PlantState(Y, contact), tau, H)
        ref = reference(plant, Y, lambda k: tau, 1, contact)[-1]
        assert np.abs(ours.Y[:4] - ref[:4]).max() < 1e-8


def test_lift_off_is_located_inside_the_step():
    # Zero torque: the relaxing springs pull the arm off the wall. The
    # lift-off time must match scipy's event location on the same ODE.
    setup = Setup(task=Task(f0=5.0))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    states, events = run(plant, state, lambda k: np.zeros(2), 200)
    (t_off, contact), = events
    assert not contact
    lift = lambda t, y: plant.contact_force(y, True)
    lift.terminal, lift.direction = True, -1
    ref = solve_ivp(lambda t, y: plant.rhs(y, np.zeros(2), True), (0, 0.2), state.Y,
                    method="DOP853", rtol=1e-12, atol=1e-14, events=lift)
    assert abs(t_off - ref.t_events[0][0]) < 1e-6
    assert round(t_off / H) * H != pytest.approx(t_off, abs=1e-6)    # not on the grid
    last = states[-1]
    assert not last.contact and plant.contact_force(last.Y, last.contact) == 0.0
    assert plant.penetration(last.Y)[0] < -1e-4                  # it left the wall


def _approach(setup, gap=0.01):
    """At rest, ``gap`` away from the wall, motors relaxed."""
    robot = setup.plant_robot
    q = model.inverse_kinematics(robot, setup.wall.x_w - gap, setup.task.y_A)
    return PlantState(np.concatenate([q, q, np.zeros(4)]), False)


def test_recontact_is_a_located_plastic_impact():
    setup = Setup()
    plant = Plant.from_setup(setup)
    state = _approach(setup)
    push = model.J(plant.robot, state.q[None])[0].T @ plant.wall.n * 5.0   # 5 N towards it
    states, events = run(plant, state, lambda k: push, 400)
    assert events and events[0][1] is True, events
    t_hit = events[0][0]
    hit = lambda t, y: plant.penetration(y)[0]
    hit.terminal, hit.direction = True, 1
    ref = solve_ivp(lambda t, y: plant.rhs(y, push, False), (0, 0.4), state.Y,
                    method="DOP853", rtol=1e-12, atol=1e-14, events=hit)
    assert abs(t_hit - ref.t_events[0][0]) < 1e-6
    # The impact removed the normal velocity: a run just after the hit shows
    # the end effector on the wall with zero normal velocity, pressing.
    k_hit = int(t_hit / H)
    after = states[k_hit + 1]
    assert after.contact
    pen, pen_d = plant.penetration(after.Y)
    assert abs(pen) < 1e-9 and abs(pen_d) < 1e-6
    normal_speed_before = ref.y_events[0][0]
    assert abs(plant.penetration(normal_speed_before)[1]) > 1e-3   # there was a velocity to remove
    assert states[-1].contact and plant.contact_force(states[-1].Y, True) > 0


def test_plastic_impact_removes_exactly_the_normal_velocity():
    plant = Plant()
    q = model.inverse_kinematics(plant.robot, 0.5, 0.1)
    Y = np.concatenate([q, q, [0.7, -0.4, 0.1, 0.2]])
    after = plant.plastic_impact(Y)
    assert abs(plant.penetration(after)[1]) < 1e-14
    np.testing.assert_array_equal(after[6:], Y[6:])                 # motors untouched
    # The impulse acts along J^T n only: D (q'+ - q'-) is parallel to J^T n.
    Dq = model.D(plant.robot, q[None])[0]
    JTn = model.J(plant.robot, q[None])[0].T @ plant.wall.n
    impulse = Dq @ (after[4:6] - Y[4:6])
    assert abs(impulse[0] * JTn[1] - impulse[1] * JTn[0]) < 1e-14
    assert energy(plant.robot, PlantState(after, True)) < energy(plant.robot, PlantState(Y, False))


def test_pull_away_then_push_back_lifts_off_and_recontacts():
    setup = Setup(task=Task(f0=5.0))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    JTn = model.J(plant.robot, state.q[None])[0].T @ plant.wall.n
    torque = lambda k: -2.0 * JTn if k < 100 else 8.0 * JTn
    states, events = run(plant, state, torque, 600)
    assert [c for _, c in events][:2] == [False, True]
    assert states[-1].contact and plant.contact_force(states[-1].Y, True) > 0


# --- round trips ----------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("wall", ["none", "rigid"])
def test_inverse_dynamics_round_trip(wall):
    # Torques from a smooth q(t), F(t) (the task), fed open loop as a
    # continuous input, reproduce q(t) and f(t). Integrated by scipy at
    # rtol 1e-10, so the bound is the open-loop growth of that error.
    setup = Setup(wall=Wall(model=wall))
    plant = Plant.from_setup(setup)
    q0, F0 = task_jets(setup, 0.0)
    qm0 = model.motor_jet(plant.robot, q0, F0)
    Y0 = np.concatenate([q0[0], qm0[0], q0[1], qm0[1]])
    contact = wall == "rigid"
    times = np.linspace(0, 1.5, 31)
    sol = solve_ivp(lambda t, y: plant.rhs(y, task_torque(setup, t), contact), (0, 1.5), Y0,
                    method="DOP853", rtol=1e-10, atol=1e-12, t_eval=times)
    for t, Y in zip(times, sol.y.T):
        q, F = task_jets(setup, t)
        np.testing.assert_allclose(Y[0:2], q[0], atol=1e-7)
        np.testing.assert_allclose(Y[4:6], q[1], atol=1e-6)
        assert plant.contact_force(Y, contact) == pytest.approx(F[0] @ plant.wall.n, abs=1e-6)


# --- compliant wall and failures --------------------------------------------------

@pytest.mark.slow
def test_compliant_wall_reproduces_the_rigid_one_closely():
    # k_w = 1e5 N/m: the wall yields f / k_w <= 12 N / 1e5 N/m = 0.12 mm, so
    # the same torques give end-effector paths within a few times that.
    results = {}
    for model_name in ("rigid", "compliant"):
        setup = Setup(wall=Wall(model=model_name))
        plant, state = Plant.from_setup(setup), initial_state(setup)
        states, _ = run(plant, state, lambda k: task_torque(Setup(), k * H), 1500)
        results[model_name] = np.array([model.X(plant.robot, s.q[None])[0] for s in states])
    gap = np.abs(results["rigid"] - results["compliant"]).max()
    assert gap < 3 * 12.0 / 1e5


def test_non_finite_torque_is_an_error_not_a_nan_state():
    plant, state = Plant(), initial_state(Setup())
    with pytest.raises(PlantError, match=r"torque must be two finite numbers, got \[nan, 0.0\]"):
        advance(plant, state, [np.nan, 0.0], H)


def test_more_substeps_converge_at_fourth_order():
    setup = Setup()
    state = initial_state(setup)
    taus = [task_torque(setup, k * H) for k in range(300)]
    finals = []
    for n in (1, 2, 16):
        plant = Plant.from_setup(setup, Integration(substeps=n))
        finals.append(run(plant, state, lambda k: taus[k], 300)[0][-1].Y)
    e1, e2 = (np.abs(f - finals[2]).max() for f in finals[:2])
    assert 10 < e1 / e2 < 22            # 2^4 = 16 for a 4th-order method


def test_a_diverging_state_is_an_error_not_a_nan_state():
    plant, state = Plant(wall=Wall(model="none")), initial_state(Setup(wall=Wall(model="none")))
    with pytest.raises(PlantError, match="no longer finite"):
        advance(plant, state, [1e200, 0.0], H)


@pytest.mark.parametrize("f, a, b", [
    (lambda x: x ** 3 - 2 * x - 5, 2.0, 3.0),
    (lambda x: np.cos(x) - x, 0.0, 1.0),
    (lambda x: np.exp(x) - 10.0, 0.0, 5.0),
    (lambda x: np.tanh(50 * (x - 0.3)) + 1e-3, 0.0, 1.0),
    (lambda x: (x - 1e-3) * (1 + x ** 2), 0.0, 1e-3 * 1.7),
])
def test_event_root_finder_equals_scipys_brentq_bit_for_bit(f, a, b):
    # The FMUs' run time has no scipy: plant.brentq is its algorithm in
    # Python; the same iterates give the same root, not just a close one.
    from scipy.optimize import brentq as scipy_brentq
    from fjr_fmu.model.plant import brentq
    for xtol, rtol in ((1e-14, 4 * np.finfo(float).eps), (1e-6, 1e-10)):
        assert brentq(f, a, b, xtol, rtol) == scipy_brentq(f, a, b, xtol=xtol, rtol=rtol)
