"""Desired trajectories: derivatives, rest-to-rest boundaries, C4 junctions."""

import numpy as np
import pytest

from fjr_fmu.model.parameters import Task
from fjr_fmu.model.trajectory import P_d, X_d, f_d, s9

TASK = Task()


def _central_difference(fn, t, k, h=1e-4):
    """k-th derivative of the scalar entry 0 of fn(t) from derivative k-1."""
    return (fn(t + h)[k - 1] - fn(t - h)[k - 1]) / (2 * h)


@pytest.mark.parametrize("t", [0.1, 0.7, 1.2, 1.9, 2.6])
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_position_derivatives_agree_with_finite_differences(t, k):
    # Central difference error ~ h^2 / 6 * (k+1)-th derivative; the k-th
    # derivative of s9 scaled by 0.4 m / 1.5 s^k stays below ~1e4, so
    # 1e-8 * 1e4 = 1e-4 relative is a safe bound.
    exact = P_d(TASK, t)[k]
    assert _central_difference(lambda s: P_d(TASK, s), t, k) == pytest.approx(exact, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("t", [0.2, 0.9, 1.4])
@pytest.mark.parametrize("k", [1, 2])
def test_force_derivatives_agree_with_finite_differences(t, k):
    exact = f_d(TASK, t)[k]
    assert _central_difference(lambda s: f_d(TASK, s), t, k) == pytest.approx(exact, rel=1e-5, abs=1e-6)


# (0.9 - 0.3) + 0.3 != 0.9 in doubles: there A + (B - A) s9(1) misses B by a bit
@pytest.mark.parametrize("task", [TASK, Task(y_A=0.3, y_B=0.9)])
def test_rest_to_rest_boundaries(task):
    # Each move starts from its rest point exactly (start + 0); the last one
    # arrives at A as B + (A - B), to rounding.
    start, turn, end = P_d(task, 0.0), P_d(task, 1.5), P_d(task, 3.0)
    assert start[0] == task.y_A and turn[0] == task.y_B and end[0] == pytest.approx(task.y_A, abs=1e-15)
    for jet in (start, turn, end):
        np.testing.assert_array_equal(jet[1:], 0.0)
    assert np.all(X_d(task, 0.5, 0.7)[:, 0] == [0.5, 0, 0, 0, 0])


@pytest.mark.parametrize("order", [2, 4, 5])
def test_the_desired_end_effector_jet_is_the_wall_line_and_P_d_at_any_order(order):
    Xd = X_d(TASK, 0.5, 0.7, order)
    np.testing.assert_array_equal(Xd[:, 0], [0.5] + [0.0] * order)
    np.testing.assert_array_equal(Xd[:, 1], P_d(TASK, 0.7, order))


def test_the_jets_default_to_the_fourth_derivative_the_controller_needs():
    # relative degree 4 (module doc): value and four derivatives, alike for all
    assert len(s9(0.5)) == len(P_d(TASK, 0.7)) == len(X_d(TASK, 0.5, 0.7)) == 5


def test_peak_speed_is_the_notes_figure():
    t = np.linspace(0.0, 3.0, 30001)
    speed = max(abs(P_d(TASK, ti)[1]) for ti in t)
    assert speed == pytest.approx(0.4 / 1.5 * 315 / 128, rel=1e-6)   # s9'(1/2) = 315/128
    assert speed == pytest.approx(0.66, abs=0.005)


@pytest.mark.parametrize("t_junction", [0.0, 1.5, 3.0])
def test_position_is_c4_smooth_at_every_junction(t_junction):
    # Across a junction each derivative k <= 4 may differ by at most
    # 2 eps max|P^(k+1)| (mean value theorem) if it is continuous; a jump
    # would stay finite as eps shrinks.
    eps = 1e-7
    u = np.linspace(0, 1, 2001)
    bound = [2 * eps * 0.4 / 1.5 ** (k + 1) * max(abs(s9(x, 5)[k + 1]) for x in u)
             for k in range(5)]
    jump = np.abs(P_d(TASK, t_junction - eps) - P_d(TASK, t_junction + eps))
    assert np.all(jump <= np.array(bound) * 1.01), (jump, bound)


def test_force_starts_at_the_preload_and_ends_at_12_newton():
    assert f_d(TASK, 0.0)[0] == TASK.f0 == 1.0
    assert f_d(TASK, 1.5)[0] == f_d(TASK, 3.0)[0] == 12.0


def test_profile_is_monotone_between_zero_and_one():
    u = np.linspace(0, 1, 1001)
    values = np.array([s9(x)[0] for x in u])
    assert values[0] == 0.0 and values[-1] == 1.0 and np.all(np.diff(values) >= 0)


def test_a_rest_holds_at_A_with_the_preload_then_the_task_runs_as_without_it():
    # t_rest shifts the whole task: during it, P_d = y_A and f_d = f0 with
    # every derivative zero; after it, the jets of the task without a rest
    # at t - t_rest, to the last bit (t - t_rest is formed exactly here).
    import dataclasses
    rest = dataclasses.replace(Task(), t_rest=0.5)
    assert rest.duration == Task().duration + 0.5
    for t in (0.0, 0.2, 0.4999):
        np.testing.assert_array_equal(P_d(rest, t), [Task().y_A, 0, 0, 0, 0])
        np.testing.assert_array_equal(f_d(rest, t), [Task().f0, 0, 0])
    for t in (0.75, 1.5, 2.25, 3.5):
        np.testing.assert_array_equal(P_d(rest, t), P_d(Task(), t - 0.5))
        np.testing.assert_array_equal(f_d(rest, t), f_d(Task(), t - 0.5))
