"""The set-up in C (setup.c, arm.c's fjr_controller_held) against the Python
reference in model/, over seeded random parameters drawn inside each
parameter's declared range: a formula changed on one side only fails here.

The production path is the C (both FMU flavours run it); the reference
uses numpy's arccos, arctan2 and power, which differ from the C library's
in the last bit for some arguments, so the two agree to rounding, not to
the bit."""

import dataclasses
import math

import numpy as np
import pytest

from fjr_fmu import native
from fjr_fmu.model.controller import Controller
from fjr_fmu.model.estimator import chain_matrices
from fjr_fmu.model.parameters import Gains, Robot, Setup, Task, Wall
from fjr_fmu.model.plant import rest_state
from fjr_fmu.model.validated import ParameterError

pytestmark = pytest.mark.skipif(native.kernels() is None, reason="needs the compiled kernels")

# a few ulps of each quantity: the reference's arccos/arctan2 may differ by
# an ulp, and q1 = atan2 - atan2 can cancel to a smaller number than its terms
TIGHT = 1e-13


def _draw(rng, cls, **fixed):
    """A valid ``cls`` with every float field drawn around its default
    (0.5x - 2x), within its range; redrawn until the class accepts it."""
    for _ in range(100):
        values = {}
        for f in dataclasses.fields(cls):
            if f.name in fixed or not isinstance(f.default, float):
                continue
            allowed = f.metadata["allowed"]
            x = f.default * rng.uniform(0.5, 2.0) if f.default else rng.uniform(0.0, 1.0)
            values[f.name] = min(max(x, allowed.lo), allowed.hi)
        values.update(fixed)
        try:
            return cls(**values)
        except ParameterError:
            continue
    raise AssertionError(f"no valid {cls.__name__} drawn")


def _setups(n, seed=7):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        model = ("rigid", "compliant", "none")[len(out) % 3]
        robot = _draw(rng, Robot)
        wall = Wall(model=model, x_w=rng.uniform(0.3, 0.6), k_w=rng.uniform(1e3, 1e6),
                    c_w=rng.uniform(0, 100))
        task = Task(y_A=rng.uniform(-0.3, 0.0), y_B=rng.uniform(0.0, 0.3),
                    f0=rng.uniform(0, 5), f_max=rng.uniform(0, 20), T_move=rng.uniform(0.5, 3),
                    t_rest=rng.uniform(0, 0.5))
        try:
            Setup(robot=robot, wall=wall, task=task)
        except ParameterError:
            continue
        out.append((robot, wall, task))
    return out


@pytest.mark.parametrize("robot, wall, task", _setups(30))
def test_the_rest_state_is_the_reference(robot, wall, task):
    Y, contact = rest_state(robot, wall, task)
    Y_ref, contact_ref = rest_state.reference(robot, wall, task)
    assert contact == contact_ref
    np.testing.assert_allclose(Y, Y_ref, rtol=TIGHT, atol=TIGHT)
    assert np.all(Y[4:] == 0.0)


def test_an_unreachable_rest_point_is_refused_alike():
    # a compliant wall entered by f0 / k_w = 0.4 m puts A out of reach
    robot, wall, task = Robot(), Wall(model="compliant", k_w=2.5, x_w=0.5), Task(f0=1.0)
    messages = []
    for f in (rest_state, rest_state.reference):
        with pytest.raises(ValueError) as e:
            f(robot, wall, task)
        messages.append(str(e.value))
    assert messages[0] == messages[1] and "out of reach" in messages[0]


@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("h", [1e-4, 1e-3, 0.0123, 0.5])
def test_the_chain_matrices_are_the_reference(order, h):
    q = 0.37
    for got, want in zip(chain_matrices(order, h, q), chain_matrices.reference(order, h, q)):
        assert got.shape == want.shape
        # h^k / k! by pow in C, by numpy's power in the reference: an ulp or two
        np.testing.assert_allclose(got, want, rtol=4e-16 * 4, atol=0)


@pytest.mark.parametrize("robot, wall, task", _setups(12, seed=11))
def test_the_held_outputs_are_the_reference(robot, wall, task):
    c = Controller(robot, wall, task, Gains(), 1e-3)
    for t in (0.0, task.t_rest * 0.5, task.t_rest + 0.3 * task.T_move, 5.0):
        got, want = c.held(t), Controller.held.reference(c, t)
        for a, b in zip(got, want):
            # the same formulas; the reference's T ** k is numpy's power
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
        assert got.tau.tolist() == c.hold.tolist()
        assert not np.any(got.v) and got.S_f == 0.0 and got.e_f == 0.0


# --- the per-sample kernels over random parameters (test_kernels.py holds them at the
# --- defaults, with the tolerances' reasons)

from fjr_fmu.model.controller import desired_jets          # noqa: E402
from fjr_fmu.model.estimator import ChainKF, Transform     # noqa: E402
from test_kernels import transformed_both_ways             # noqa: E402


@pytest.mark.parametrize("robot, wall, task", _setups(10, seed=21))
def test_the_controller_sample_over_random_parameters_is_the_reference(robot, wall, task,
                                                                      python_only):
    rng = np.random.default_rng(5)
    gains = _draw(rng, Gains)
    setup = Setup(robot=robot, wall=wall, task=task)
    made = [Controller(robot, wall, task, gains, 1e-3) for _ in range(2)]
    for k in range(60):
        t = task.t_rest + k * task.duration / 60
        q, F = desired_jets(robot, setup, t)
        x = q[:4] + rng.normal(0.0, 1.0, (4, 2)) * np.array([[1e-3], [1e-2], [0.1], [1.0]])
        f, fd = F[0, 0] + rng.normal(0.0, 0.5), F[1, 0] + rng.normal(0.0, 5.0)
        out = []
        for i, c in enumerate(made):
            python_only(i == 1)
            out.append(c.update(t, x, f, fd))
        for field, a, b in zip(out[0]._fields, *out):
            # as test_kernels: the jets' sums in another order, times kp^4 (up
            # to 16x the default's): a few 1e-12 relative
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10, err_msg=field)


@pytest.mark.parametrize("robot, wall, task", _setups(10, seed=23))
def test_the_transform_over_random_parameters_is_the_reference(robot, wall, task, python_only):
    rng = np.random.default_rng(6)
    estimator = Transform(robot, wall)
    Y0, _ = rest_state(robot, wall, task)
    for k in range(40):
        compiled, reference, _ = transformed_both_ways(estimator, Y0, rng, python_only)
        # as test_kernels: W's Leibniz sums in another order, q''' ~ 100 rad/s3
        np.testing.assert_allclose(compiled.x, reference.x, rtol=1e-12, atol=1e-11)
        assert compiled.fd == pytest.approx(reference.fd, rel=1e-11, abs=1e-11)


@pytest.mark.parametrize("seed", range(6))
def test_the_kalman_step_over_random_filters_is_the_reference(seed, python_only):
    rng = np.random.default_rng(seed)
    h = 10 ** rng.uniform(-4, -2)
    q, r, prior = 10 ** rng.uniform(-3, 1, 2), 10 ** rng.uniform(-3, -1, 2), 10 ** rng.uniform(-2, 2, 4)
    filters = [ChainKF(4, 2, h, q, r, prior) for _ in range(2)]
    ys = rng.normal(0.0, 0.1, (50, 2, 2))
    us = rng.normal(0.0, 10.0, (50, 2))
    for i, kf in enumerate(filters):
        python_only(i == 1)
        for y, u in zip(ys, us):
            kf.update(y, u)
    # the Riccati recursion in another association order: 1e-10 relative
    # (test_kernels measures the same filter at the defaults)
    np.testing.assert_allclose(filters[0].x, filters[1].x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(filters[0].P, filters[1].P, rtol=1e-9, atol=1e-18)
