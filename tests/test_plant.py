"""The plant: statics, energy, constraint, events, accuracy, round trips."""

import re

import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp
from scipy.optimize import brentq as scipy_brentq

from open_loop import task_jets, task_torque
from fjr_fmu.model import arm as model
from fjr_fmu.model.parameters import Integration, Robot, Setup, Task, Wall
from fjr_fmu.model.plant import (Plant, PlantError, PlantState, advance, brentq, initial_state,
                                 rk4_guard)

H = 1e-3                                   # communication step
UNDAMPED = Robot(bl1=0.0, bl2=0.0, bm1=0.0, bm2=0.0)
EPS = np.finfo(float).eps


class TiltedWall(Wall):
    """A wall whose normal is not the x axis. The product's Wall has n = [1, 0],
    which zeroes every y term of the contact; the plant (and plant.c) read n
    from the wall, so a tilted one holds those terms to the geometry too."""
    n = np.array([np.cos(0.5), np.sin(0.5)])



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


def wall_distance(plant, q):
    """n.X(q) - x_w from the forward kinematics (model.X, not the plant's own)."""
    return model.X(plant.robot, np.asarray(q, dtype=float)[None])[0] @ plant.wall.n - plant.wall.x_w


def at_wall(plant, depth, y=-0.2, normal_speed=0.0):
    """Link angles and speeds with the end effector ``depth`` inside the
    wall (along n, ``y`` along it) moving into it at ``normal_speed``."""
    n = plant.wall.n
    point = (plant.wall.x_w + depth) * n + y * np.array([-n[1], n[0]])
    q = model.inverse_kinematics(plant.robot, *point)
    return q, np.linalg.solve(model.J(plant.robot, q[None])[0], normal_speed * n)


def moving_near_the_wall(plant, rng, depth):
    """A random state: end effector ``depth`` inside the wall, springs
    strained, links and motors moving."""
    q, _ = at_wall(plant, depth, y=rng.uniform(-0.2, 0.2))
    return np.concatenate([q, q + rng.normal(0, 0.05, 2), rng.normal(0, 1, 2), rng.normal(0, 3, 2)])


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


@pytest.mark.parametrize("wall, contact", [
    (Wall(model="none"), False), (Wall(), True), (TiltedWall(), True),
    (Wall(model="compliant"), True),
], ids=["none", "rigid", "tilted", "compliant"])
def test_energy_changes_at_the_power_of_torque_damping_and_wall(wall, contact):
    # dE/dt = tau.qm' - q'.Bl q' - qm'.Bm qm' - f n.X' at any state: the
    # motors' input, the joints' and rotors' viscous losses, and the wall's
    # push -n f on the end effector (the compliant wall's own spring energy
    # is not in E). dE/dt is a central difference of model.energy along
    # Y' = rhs, n.X' one of the forward kinematics along q'; step 1e-6:
    # truncation ~1e-12, rounding ~1e-16 / 1e-6 of the terms (measured
    # 2e-10 of the largest), bound 1e-7 of the largest.
    rng = np.random.default_rng(11)
    plant = Plant(wall=wall)
    r, e = plant.robot, 1e-6
    E = lambda Y: model.energy(r, Y[0:2], Y[2:4], Y[4:6], Y[6:8])
    for _ in range(10):
        Y, tau = moving_near_the_wall(plant, rng, rng.uniform(0.0, 2e-4)), rng.normal(0, 3, 2)
        Yd = plant.rhs(Y, tau, contact)
        dE = (E(Y + e * Yd) - E(Y - e * Yd)) / (2 * e)
        normal_speed = (wall_distance(plant, Y[0:2] + e * Y[4:6])
                        - wall_distance(plant, Y[0:2] - e * Y[4:6])) / (2 * e)
        power = [tau @ Y[6:8], -Y[4:6] @ r.Bl @ Y[4:6], -Y[6:8] @ r.Bm @ Y[6:8],
                 -plant.contact_force(Y, contact) * normal_speed]
        assert dE == pytest.approx(sum(power), abs=1e-7 * np.abs(power).max())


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


@pytest.mark.parametrize("wall", [Wall(), TiltedWall()], ids=["upright", "tilted"])
def test_the_contact_force_holds_the_wall_distance_to_baumgartes_law(wall):
    # In rigid contact f is the force that makes the end effector's distance
    # to the wall, pen = n.X - x_w, obey pen'' = -2 alpha pen' - beta^2 pen
    # (notes 2); penetration() reports pen and pen'. Here pen' and pen'' are
    # central differences of the forward kinematics along q + q' t + q'' t^2/2,
    # q'' from the right-hand side (|pen''| up to ~60 m/s^2). Step 3e-5 s:
    # truncation e^2 pen'''/6 ~1e-8 m/s and e^2 pen''''/12 ~4e-7 m/s^2
    # (measured), rounding 1e-16 m / e^2 ~1e-7 m/s^2.
    alpha, beta = 20.0, 70.0
    plant = Plant(wall=wall, integration=Integration(alpha=alpha, beta=beta))
    rng, e = np.random.default_rng(5), 3e-5
    for _ in range(10):
        Y = moving_near_the_wall(plant, rng, rng.uniform(-1e-3, 1e-3))
        q, qd, qdd = Y[0:2], Y[4:6], plant.rhs(Y, np.zeros(2), True)[4:6]
        before, now, after = (wall_distance(plant, q + qd * t + qdd * t * t / 2)
                              for t in (-e, 0.0, e))
        pen_d, pen_dd = (after - before) / (2 * e), (after - 2 * now + before) / (e * e)
        pen, rate = plant.penetration(Y)
        assert pen == pytest.approx(now, abs=1e-15)           # rounding of X (~0.5 m)
        assert rate == pytest.approx(pen_d, abs=5e-8)
        assert pen_dd == pytest.approx(-2 * alpha * pen_d - beta * beta * now, abs=2e-6)


@pytest.mark.parametrize("depth, speed", [
    (1e-4, 0.0),            # pressed in 0.1 mm: 10 N
    (5e-6, 0.0),            # a touch: 0.5 N
    (0.0, 0.01),            # at the surface moving in: 0.5 N, the damper's alone
    (1e-5, -0.1),           # leaving fast: 1 N - 5 N would pull, so 0
    (-1e-4, 0.0),           # outside: 0
])
def test_the_compliant_wall_pushes_as_spring_and_damper_and_never_pulls(depth, speed):
    # f = max(0, k_w pen + c_w pen') with k_w = 1e5 N/m and c_w = 50 N s/m,
    # pen from the forward kinematics and pen' its central difference along
    # q' (step 1e-6 s: ~1e-12 m/s). Bound 1e-9 N: k_w times pen's rounding
    # (1e-16 m), with room.
    plant = Plant(wall=Wall(model="compliant"))
    q, qd = at_wall(plant, depth, normal_speed=speed)
    e = 1e-6
    pen = wall_distance(plant, q)
    pen_d = (wall_distance(plant, q + e * qd) - wall_distance(plant, q - e * qd)) / (2 * e)
    expected = max(0.0, plant.wall.k_w * pen + plant.wall.c_w * pen_d)
    Y = np.concatenate([q, q, qd, np.zeros(2)])
    assert plant.contact_force(Y, True) == pytest.approx(expected, abs=1e-9)


def test_without_a_wall_nothing_pushes_whatever_the_contact_flag():
    # "No wall: free motion", even for a state flagged in contact 1 mm past
    # where the wall would be.
    plant = Plant(wall=Wall(model="none"))
    q, _ = at_wall(plant, 1e-3)
    Y = np.concatenate([q, q + 0.05, [0.3, -0.2, 0.1, 0.0]])
    assert plant.contact_force(Y, True) == 0.0
    np.testing.assert_array_equal(plant.rhs(Y, np.ones(2), True), plant.rhs(Y, np.ones(2), False))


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


@pytest.mark.parametrize("wall, substeps", [("rigid", 1), ("rigid", 3), ("compliant", 1)])
def test_leaving_the_wall_is_located_inside_the_step(wall, substeps):
    # Zero torque: the relaxing springs pull the arm off the wall, where the
    # rigid wall's force or the compliant wall's depth crosses zero. The time
    # must match scipy's event location on the same ODE, whichever RK4
    # sub-step of the step it falls in.
    setup = Setup(wall=Wall(model=wall), task=Task(f0=5.0))
    plant, state = Plant.from_setup(setup, Integration(substeps=substeps)), initial_state(setup)
    states, events = run(plant, state, lambda k: np.zeros(2), 200)
    (t_off, contact), = events
    assert not contact
    if wall == "rigid":
        off = lambda t, y: plant.contact_force(y, True)
    else:
        off = lambda t, y: plant.penetration(y)[0]
    off.terminal, off.direction = True, -1
    ref = solve_ivp(lambda t, y: plant.rhs(y, np.zeros(2), True), (0, 0.2), state.Y,
                    method="DOP853", rtol=1e-12, atol=1e-14, events=off)
    assert abs(t_off - ref.t_events[0][0]) < 1e-6
    assert round(t_off / H) * H != pytest.approx(t_off, abs=1e-6)    # not on the grid
    last = states[-1]
    assert not last.contact and plant.contact_force(last.Y, last.contact) == 0.0
    assert plant.penetration(last.Y)[0] < -1e-4                  # it left the wall


def test_entering_the_compliant_wall_is_no_impact():
    # The compliant wall is a spring and damper: entering it changes the
    # mode, not the velocity.
    plant = Plant(wall=Wall(model="compliant"))
    q, qd = at_wall(plant, 0.0, normal_speed=0.1)
    Y = np.concatenate([q, q, qd, np.zeros(2)])
    after = plant.switch(Y, False)
    assert after.contact
    np.testing.assert_array_equal(after.Y, Y)


@pytest.mark.parametrize("f0, contact", [(0.5, True), (-0.5, False)])
def test_an_impact_keeps_the_contact_unless_the_wall_would_have_to_pull(f0, contact):
    # Arriving at the rigid wall along the impulse direction D^-1 J^T n, the
    # plastic impact stops the links. With qm - q = K^-1 J^T n f0 the springs
    # then need f0 from the wall (at rest J^T n f = K (qm - q)): 0.5 N is
    # contact, -0.5 N would pull, so the arm is free at once.
    plant = Plant()
    q, _ = at_wall(plant, 0.0)
    JTn = model.J(plant.robot, q[None])[0].T @ plant.wall.n
    qd = 0.1 * np.linalg.solve(model.D(plant.robot, q[None])[0], JTn)
    Y = np.concatenate([q, q + JTn * f0 / [plant.robot.k1, plant.robot.k2], qd, np.zeros(2)])
    after = plant.switch(Y, False)
    assert after.contact is contact
    np.testing.assert_allclose(after.Y[4:6], 0.0, atol=1e-15)     # rounding of |q'| = 0.1


def test_a_contact_force_of_exactly_zero_is_still_contact():
    # The rigid contact holds while its guard -f <= 0. At rest on the wall
    # with relaxed springs f = 0 exactly (Baumgarte off, so pen's rounding
    # adds nothing): touching the wall is contact, and a step there no event.
    plant = Plant(integration=Integration(alpha=0.0, beta=0.0))
    q, _ = at_wall(plant, 0.0)
    Y = np.concatenate([q, q, np.zeros(4)])
    assert plant.contact_force(Y, True) == 0.0
    assert plant.switch(Y, False).contact
    state, events = advance(plant, PlantState(Y, True), np.zeros(2), H)
    assert not events and state.contact
    np.testing.assert_array_equal(state.Y, Y)


def test_a_step_started_inside_the_wall_switches_at_its_start():
    # Flagged free but 0.1 mm inside the rigid wall (a state set from
    # outside): the guard is violated from the start, so the impact is at
    # t = 0. Springs pushing with 2 N keep the contact; pulling with 2 N,
    # every impact frees the arm at once still inside the wall, and the
    # events pile up at t = 0 until the step is refused.
    plant = Plant()
    q, _ = at_wall(plant, 1e-4)
    JTn_K = model.J(plant.robot, q[None])[0].T @ plant.wall.n / [plant.robot.k1, plant.robot.k2]
    pushing = PlantState(np.concatenate([q, q + 2.0 * JTn_K, np.zeros(4)]), False)
    state, events = advance(plant, pushing, np.zeros(2), H)
    assert events == [(0.0, True)] and state.contact
    pulling = PlantState(np.concatenate([q, q - 2.0 * JTn_K, np.zeros(4)]), False)
    with pytest.raises(PlantError,
                       match=r"^contact chatters: 20 events within 0\.001 s near t = 0 s$"):
        advance(plant, pulling, np.zeros(2), H)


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


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("h", [H, 0.05])
def test_the_event_time_is_scipys_brentq_root_of_the_steps_guard(h):
    # plant.brentq stands in for scipy.optimize.brentq, which the FMUs
    # called on the guard at the end of an RK4 step of length s, with
    # xtol = 1e-14 s and scipy's default rtol (4 eps): the lift-off lands on
    # the same bits, in a 1 ms step or a 50 ms one (where rtol counts). No
    # warnings on the way.
    setup = Setup(task=Task(f0=5.0))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    events = []
    while not events:
        start = state
        state, events = advance(plant, start, np.zeros(2), h)
    g = lambda s: rk4_guard(plant, start.Y, np.zeros(2), True, s)[1]
    assert events[0].t == scipy_brentq(g, 0.0, h, xtol=1e-14, rtol=4 * EPS)


def test_an_event_at_the_very_end_of_a_step_ends_it_in_the_new_mode():
    # A 50 ms step from rest pressing with 5 N, zero torque, locates the
    # lift-off at s; a step of length s then has it within Brent's xtol of
    # its end, where it is located: the step ends there, free, on the state
    # of its RK4 step, and the next step goes on free.
    setup = Setup(task=Task(f0=5.0))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    (s, _), = advance(plant, state, np.zeros(2), 0.05)[1]
    end, events = advance(plant, state, np.zeros(2), s)
    assert events == [(s, False)] and end.contact is False
    np.testing.assert_array_equal(end.Y, rk4_guard(plant, state.Y, np.zeros(2), True, s)[0])
    assert advance(plant, end, np.zeros(2), H)[1] == []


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


def test_an_infinite_angle_is_a_plant_error():
    # math.sin(inf) raises; the plant makes it NaN (as C's sin gives), so
    # the step fails on its state, at the guard of the step's end.
    Y = initial_state(Setup()).Y.copy()
    Y[0] = np.inf
    with pytest.raises(PlantError, match=r"^plant state is no longer finite near t = 0 s$"), \
            np.errstate(invalid="ignore"):               # inf - inf on the way
        advance(Plant(), PlantState(Y, True), np.zeros(2), H)


def test_omega_max_is_the_fastest_speed_allowed():
    # The loop has diverged when a speed *exceeds* Integration.omega_max.
    # Link 1 spinning at 60 rad/s (no wall) ends the step at some w: with
    # omega_max = w the step passes, with one ulp less it is refused,
    # naming that speed.
    q = model.inverse_kinematics(Robot(), 0.5, -0.2)
    spinning = PlantState(np.concatenate([q, q, [60.0, 0.0, 0.0, 0.0]]), False)

    def step(omega_max):
        plant = Plant(wall=Wall(model="none"), integration=Integration(omega_max=omega_max))
        return advance(plant, spinning, np.zeros(2), H)[0].Y

    w = step(1000.0)[4]
    assert np.abs(step(w)[4:]).argmax() == 0           # link 1 still the fastest
    with pytest.raises(PlantError) as refused:
        step(np.nextafter(w, 0.0))
    shown = re.fullmatch(r"the loop diverged: qd\[1\] = (\S+) rad/s exceeds "
                         r"Integration\.omega_max = (\S+) rad/s", str(refused.value))
    assert shown and [float(x) for x in shown.groups()] == pytest.approx([w, w], rel=1e-3)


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
    with pytest.raises(PlantError, match=r"^plant state is no longer finite$"):
        advance(plant, state, [1e200, 0.0], H)


@pytest.mark.parametrize("f, a, b", [
    (lambda x: x ** 3 - 2 * x - 5, 2.0, 3.0),
    (lambda x: np.cos(x) - x, 0.0, 1.0),
    (lambda x: np.exp(x) - 10.0, 0.0, 5.0),
    (lambda x: np.tanh(50 * (x - 0.3)) + 1e-3, 0.0, 1.0),
    (lambda x: (x - 1e-3) * (1 + x ** 2), 0.0, 1e-3 * 1.7),
    (lambda x: x, 0.0, 1.0),                                 # the root at a
    (lambda x: 1.0 - x, 0.0, 1.0),                           # at b, from above
    (lambda x: 0.5 - x, 0.0, 1.0),                           # falling from below 1
    (lambda x: x - 0.25, -1.0, 1.25),                        # f(b) = 1 exactly
    (lambda x: 1.0 if x >= -0.25 else -1.0, -1.0, 1.0),      # a step: |f| never shrinks
    (lambda x: np.cbrt(x - 0.4), -0.3, 1.5),                 # infinitely steep at the root
    (lambda x: np.arctan(1e4 * (x - 0.123)), -2.0, 3.0),     # flat far from it
    (lambda x: np.tanh(10 * (x - 0.3)) + 0.3 * np.sin(3 * x) * (x - 0.3), 0.0, 1.0),  # rippled
])
def test_event_root_finder_equals_scipys_brentq_bit_for_bit(f, a, b):
    # The FMUs' run time has no scipy: plant.brentq is its algorithm in
    # Python; the same iterates give the same root, not just a close one.
    # The coarse tolerances (1/16, 1) end after a few iterations, on the
    # tests that accept a step and that stop.
    for xtol, rtol in ((1e-14, 4 * EPS), (1e-6, 1e-10), (1 / 16, 4 * EPS), (1.0, 4 * EPS)):
        assert brentq(f, a, b, xtol, rtol) == scipy_brentq(f, a, b, xtol=xtol, rtol=rtol)


def test_event_root_finder_gives_up_where_scipy_does():
    # scipy's budget of 100 iterations: (x - 0.4)^9 is so flat at its root
    # that xtol = 2^-36 takes 101. Both give up; allowed 101, both find it.
    f, xtol, rtol = (lambda x: (x - 0.4) ** 9), 2.0 ** -36, 4 * EPS
    with pytest.raises(RuntimeError, match="Failed to converge after 100 iterations"):
        scipy_brentq(f, 0.0, 1.0, xtol=xtol, rtol=rtol)
    with pytest.raises(PlantError, match=r"^event location did not converge in 100 iterations$"):
        brentq(f, 0.0, 1.0, xtol, rtol)
    assert (brentq(f, 0.0, 1.0, xtol, rtol, maxiter=101)
            == scipy_brentq(f, 0.0, 1.0, xtol=xtol, rtol=rtol, maxiter=101))


def test_event_root_finder_needs_a_sign_change():
    with pytest.raises(PlantError, match=r"^event location: the guard has the same sign at both "
                                         r"ends of the step$"):
        brentq(lambda x: x * x + 0.5, -1.0, 1.0, 1e-14, 4 * EPS)
