"""plant.advance in C (plant.c's fjr_plant_advance, what the FMUs run)
against its Python reference: a whole communication step with the contact
events located (Brent's method on the RK4 step), switched (plastic impact,
lift-off, entering and leaving a compliant wall) and counted, and its
failures with the same messages."""

import ctypes
import dataclasses
import math
import re
from collections import Counter

import numpy as np
import pytest

from fjr_fmu import native
from fjr_fmu.model import arm as model
from fjr_fmu.model.parameters import Integration, Payload, Robot, Setup, Wall
from fjr_fmu.model.plant import (MAX_EVENTS_PER_STEP, SPEEDS, Plant, PlantError, PlantState,
                                 advance, initial_state)
from fjr_fmu.model.validated import ParameterError

pytestmark = pytest.mark.skipif(native.kernels() is None, reason="no C compiler here")

H = 1e-3


def _draw(rng, wall: str) -> tuple[Plant, PlantState]:
    """A plant with its parameters drawn inside their declared ranges (the
    dataclasses refuse any other value) and a state near its wall: the end
    effector within ~1 mm of it on either side, springs strained, moving."""
    while True:
        try:
            default = Robot()
            robot = Robot(**{f.name: getattr(default, f.name) * math.exp(rng.uniform(-0.7, 0.7))
                             for f in dataclasses.fields(Robot)})
            payload = Payload(m=rng.uniform(0.0, 3.0), a2=rng.uniform(*robot.a2_consistent_range()),
                              side=rng.uniform(0.0, 0.1))
            setup = Setup(robot=robot, payload=payload,
                          wall=Wall(model=wall, x_w=rng.uniform(0.3, 0.65),
                                    k_w=10.0 ** rng.uniform(3.0, 7.0), c_w=rng.uniform(0.0, 200.0)))
            plant = Plant.from_setup(setup, Integration(substeps=int(rng.integers(1, 4)),
                                                        alpha=rng.uniform(0.0, 100.0),
                                                        beta=rng.uniform(0.0, 100.0)))
            q = model.inverse_kinematics(plant.robot, setup.wall.x_w + rng.normal(0.0, 1e-3),
                                         rng.uniform(setup.task.y_A, setup.task.y_B))
        except (ParameterError, ValueError):    # D not positive definite, a wall out of reach
            continue
        Y = np.concatenate([q, q + rng.normal(0.0, 0.05, 2), rng.normal(0.0, 0.3, 2),
                            rng.normal(0.0, 3.0, 2)])
        return plant, PlantState(Y, bool(rng.integers(2)))


def _outcome(plant, state, tau, h):
    """(state, events) of the step, or the PlantError's message."""
    try:
        return advance(plant, state, tau, h)
    except PlantError as e:
        return str(e)


def _both(python_only, *args):
    """The outcome compiled, then the Python reference's."""
    outcomes = []
    for off in (False, True):
        python_only(off)
        outcomes.append(_outcome(*args))
    return outcomes


def _kinds(contact: bool, events) -> set[str]:
    """What happened in a step: an impact (the contact made), a lift-off
    (lost: the rigid force would pull, or the compliant wall left), an
    impact whose force would pull (free at once: False -> False), the
    contact lost and made again."""
    flags = [contact] + [e.contact for e in events]
    made = {(False, True): "impact", (True, False): "lift-off", (False, False): "impact, free at once"}
    kinds = {made[a, b] for a, b in zip(flags, flags[1:])}
    if any(a and not b and True in flags[i + 2:] for i, (a, b) in enumerate(zip(flags, flags[1:]))):
        kinds.add("lost and regained")
    return kinds


@pytest.mark.parametrize("wall, expected", [
    ("rigid", {"impact", "lift-off", "impact, free at once", "lost and regained", "contact chatters"}),
    ("compliant", {"impact", "lift-off", "lost and regained", "contact chatters"}),
    ("none", set()),
])
def test_a_step_is_the_python_reference(wall, expected, python_only, kernel_trig):
    # Without a plastic impact the C does the Python's float operations in
    # its order with the same sin and cos (the kernels' fjr_math,
    # kernel_trig): equal to the last bit in practice, 4 ulp
    # of the state's largest entry allowed for another compiler's choices.
    # The impact solves D by small.h's Cramer rule where plant.py uses the
    # jets' J and numpy's LU: q'+ differs by a few ulp, which the rest of
    # the step (<= 20 ms of damped dynamics) carries on: measured 3 ulp of
    # the largest entry, 1e-14 of it (~45 ulp) allowed. The events then land
    # on the same iterates or within Brent's xtol (1e-14 s) of them
    # (measured 5e-17 s).
    rng = np.random.default_rng(["rigid", "compliant", "none"].index(wall))
    seen = Counter()
    for _ in range(400):
        plant, state = _draw(rng, wall)
        tau, h = rng.normal(0.0, 3.0, 2), float(rng.choice([1e-3, 5e-3, 2e-2]))
        compiled, reference = _both(python_only, plant, state, tau, h)
        if isinstance(reference, str):
            assert compiled == reference
            seen[reference.split(":")[0]] += 1
            continue
        (Y, events), (Y_ref, events_ref) = compiled, reference
        assert [e.contact for e in events] == [e.contact for e in events_ref]
        assert Y.contact == Y_ref.contact
        kinds = _kinds(state.contact, events)
        impact = wall == "rigid" and kinds & {"impact", "impact, free at once"}
        scale = np.abs(Y_ref.Y).max()
        np.testing.assert_allclose(Y.Y, Y_ref.Y, rtol=0,
                                   atol=1e-14 * scale if impact else 4 * np.spacing(scale))
        np.testing.assert_allclose([e.t for e in events], [e.t for e in events_ref], rtol=0,
                                   atol=1e-14 if impact else 0.0)
        seen.update(kinds)
    assert all(seen[kind] >= 5 for kind in expected), seen   # each many times, not by luck
    assert wall != "none" or not seen, seen


def test_more_events_than_the_first_buffer_holds(python_only, kernel_trig):
    # An elastic wall (c_w = 0) under a steady push: the arm bounces, ~40
    # events over 0.5 s (500 sub-steps) in one call, where the compiled
    # twin's buffer has room for MAX_EVENTS_PER_STEP: it asks again with room.
    robot = Robot(bl1=0.0, bl2=0.0, bm1=0.0, bm2=0.0)
    setup = Setup(robot=robot, wall=Wall(model="compliant", k_w=1e7, c_w=0.0))
    plant = Plant.from_setup(setup, Integration(substeps=500))
    q = model.inverse_kinematics(robot, setup.wall.x_w - 1e-3, setup.task.y_A)
    JTn = model.J(robot, q[None])[0].T @ setup.wall.n
    push = 8.0 * JTn                                     # 8 N on the wall at rest
    state = PlantState(np.concatenate([q, q + push / [robot.k1, robot.k2], np.zeros(4)]), False)
    (Y, events), (Y_ref, events_ref) = _both(python_only, plant, state, push, 0.5)
    assert len(events) > MAX_EVENTS_PER_STEP
    assert events == events_ref                                 # no impact: the same bits
    np.testing.assert_array_equal(Y.Y, Y_ref.Y)
    assert [e.contact for e in events[:4]] == [True, False, True, False]


def _inside_pulled_away(plant: Plant) -> PlantState:
    """0.1 mm inside a rigid wall, out of contact, at rest, the joint
    springs pulling the arm away from it."""
    q = model.inverse_kinematics(plant.robot, plant.wall.x_w + 1e-4, -0.2)
    JTn = model.J(plant.robot, q[None])[0].T @ plant.wall.n
    return PlantState(np.concatenate([q, q - 0.05 * JTn / np.abs(JTn).max(), np.zeros(4)]), False)


def test_chatter_is_refused_alike(python_only):
    # Every impact there finds a force that would pull (f < 0), so the arm
    # is free at once, still inside the wall: another event at once, 20
    # times at t = 0.
    plant = Plant()
    messages = _both(python_only, plant, _inside_pulled_away(plant), np.zeros(2), H)
    assert messages == [f"contact chatters: {MAX_EVENTS_PER_STEP} events within 0.001 s near "
                        f"t = 0 s"] * 2


@pytest.mark.parametrize("tau, shown", [
    ([np.nan, 0.0], "[nan, 0.0]"), ([1e-05, np.inf], "[1e-05, inf]"),
    ([-np.inf, 1e16], "[-inf, 1e+16]"), ([0.0001, np.nan], "[0.0001, nan]"),
    ([np.nan, -0.0], "[nan, -0.0]"), ([123456.0, np.nan], "[123456.0, nan]"),
    ([np.nan, 5e-324], "[nan, 5e-324]"), ([1.5e300, np.nan], "[1.5e+300, nan]"),
    ([np.nan, 0.1], "[nan, 0.1]"), ([np.nan, 1234567890123456.8], "[nan, 1234567890123456.8]"),
])
def test_a_non_finite_torque_is_refused_alike(tau, shown, python_only):
    plant, state = Plant(), initial_state(Setup())
    assert _both(python_only, plant, state, tau, H) == [f"torque must be two finite numbers, got {shown}"] * 2


def test_the_torque_in_the_message_is_pythons_repr(python_only):
    # C's "%g" is not Python's repr: the C finds the shortest digits that
    # read back and lays them out by repr's rules; any double, any size.
    rng = np.random.default_rng(9)
    plant, state = Plant(), initial_state(Setup())
    values = np.concatenate([rng.standard_normal(300) * 10.0 ** rng.integers(-320, 308, 300),
                             np.round(rng.standard_normal(100) * 10.0 ** rng.integers(0, 18, 100)),
                             10.0 ** np.arange(-6, 18), [2.0 ** -1074, 2.2250738585072014e-308]])
    for x in values.tolist():
        compiled, reference = _both(python_only, plant, state, [x, np.nan], H)
        assert compiled == reference == f"torque must be two finite numbers, got [{x!r}, nan]"


@pytest.mark.parametrize("i", range(4))
def test_a_diverged_speed_is_named_alike(i, python_only):
    # No wall, omega_max = 50 rad/s; speed i starts at 60 rad/s, the others
    # at 0: in 1 ms these gain at most a few rad/s (d2 w^2 / D ~ 1e4 rad/s^2)
    # while speed i stays near 60, so the message must name speed i.
    setup = Setup(wall=Wall(model="none"))
    plant = Plant.from_setup(setup, Integration(omega_max=50.0))
    Y = initial_state(setup).Y.copy()
    Y[4 + i] = 60.0
    compiled, reference = _both(python_only, plant, PlantState(Y, False), np.zeros(2), H)
    assert compiled == reference
    shown = re.fullmatch(rf"the loop diverged: {re.escape(SPEEDS[i])} = (\S+) rad/s exceeds "
                         r"Integration.omega_max = 50 rad/s", compiled)
    assert shown and abs(float(shown.group(1)) - 60.0) < 10.0, compiled


@pytest.mark.parametrize("wall, message", [
    ("rigid", "plant state is no longer finite near t = 0 s"),      # the guard at the step's end
    ("compliant", "plant state is no longer finite near t = 0 s"),
    ("none", "plant state is no longer finite"),                   # no guard: the step's end
])
def test_a_state_that_overflows_is_refused_alike(wall, message, python_only):
    # 1e308 N m on a rotor of 0.12 kg m^2 overflows within the first RK4 stage.
    setup = Setup(wall=Wall(model=wall))
    plant, state = Plant.from_setup(setup), initial_state(setup)
    with np.errstate(all="ignore"):
        assert _both(python_only, plant, state, [1e308, 0.0], H) == [message] * 2


@pytest.mark.parametrize("make, tau", [
    (lambda plant: initial_state(Setup()), [np.nan, 0.0]),    # refused before any step
    (_inside_pulled_away, [0.0, 0.0]),                       # refused after 20 events
])
def test_a_failed_step_leaves_the_state_alone(make, tau, python_only):
    lib = python_only(False)
    plant = Plant()
    state = make(plant)
    Y, contact, events = state.Y.copy(), np.array([float(state.contact)]), np.zeros((4, 2))
    n, msg = ctypes.c_int(-1), ctypes.create_string_buffer(200)
    failed = lib.fjr_plant_advance(plant.kernel_buffers.at["params"], Y.ctypes.data,
                                   contact.ctypes.data, np.asarray(tau, float).ctypes.data, H,
                                   events.ctypes.data, len(events), ctypes.byref(n), msg, len(msg))
    assert failed and msg.value.decode() == _both(python_only, plant, state, tau, H)[1]
    np.testing.assert_array_equal(Y, state.Y)
    assert contact[0] == state.contact and n.value == -1
    # and a message cut to the room given, still a C string
    python_only(False)
    short = ctypes.create_string_buffer(b"x" * 10)
    assert lib.fjr_plant_advance(plant.kernel_buffers.at["params"], Y.ctypes.data,
                                 contact.ctypes.data, np.asarray(tau, float).ctypes.data, H,
                                 None, 0, None, short, 8)
    assert short.raw[:8] == msg.raw[:7] + b"\0"


def test_a_torque_of_another_shape_is_the_references_error(python_only):
    python_only(False)
    with pytest.raises(PlantError, match=r"torque must be two finite numbers, got \[1.0, 2.0, 3.0\]"):
        advance(Plant(), initial_state(Setup()), [1.0, 2.0, 3.0], H)
