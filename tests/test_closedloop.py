"""The in-process closed loop against the paper's figures (section 6)."""

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from fjr_fmu.model import arm as model
from fjr_fmu.model.closedloop import simulate, tracking_errors
from fjr_fmu.model.parameters import Noise, Task
from fjr_fmu.model.scenarios import SCENARIOS, scenario

# The paper's simulation figures (Figs 6-8) and experimental bounds (6.2).
SIM_P, SIM_V, SIM_F = 0.25e-3, 1.25e-3, 0.006
EXP_P, EXP_V = 4e-3, 0.04


@lru_cache(maxsize=None)
def run(name):
    return simulate(SCENARIOS[name])


def errors(name):
    return tracking_errors(SCENARIOS[name], run(name))


def assert_inside_the_boundary_layer_after(name, t_start=0.1):
    sc, r = SCENARIOS[name], run(name)
    late = r["time"] > t_start
    assert np.abs(r["S_p"][late]).max() <= sc.gains.phi_p
    assert np.abs(r["S_f"][late]).max() <= sc.gains.phi_f


@pytest.mark.slow
def test_exp1_meets_the_paper_simulation_figures():
    e = errors("exp1")
    assert e["P"] <= SIM_P and e["V"] <= SIM_V and e["f"] <= SIM_F, e


@pytest.mark.slow
def test_exp1_stays_in_the_boundary_layer_after_the_first_tenth_of_a_second():
    assert_inside_the_boundary_layer_after("exp1")


@pytest.mark.slow
def test_free_motion_tracks_both_coordinates():
    e = errors("free")
    assert e["P"] <= SIM_P and e["V"] <= SIM_V, e
    assert e["x"] <= SIM_P and e["xd"] <= SIM_V, e
    assert np.all(run("free")["f"] == 0.0) and np.all(run("free")["contact"] == 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["exp1-payload", "exp1-mismatch"])
def test_model_error_with_the_true_state_meets_the_paper_simulation_figures(name):
    # Experiment 1's premise: the full state of the plant as it is (the
    # transform through the plant's true parameters); the controller keeps
    # its nominal model, and the switching term absorbs the difference.
    e = errors(name)
    assert e["P"] <= SIM_P and e["V"] <= SIM_V and e["f"] <= SIM_F, e
    assert_inside_the_boundary_layer_after(name)


@pytest.mark.slow
def test_the_transform_through_the_nominal_model_is_worse_but_within_the_experimental_bounds():
    # Under the block the nominal-model transform misreads q'' and q''' by
    # about 8 %, which by eq 71 widens the layer beyond phi_p: an order of
    # magnitude worse than the true state, still inside the experiment's.
    true, nominal = errors("exp1-payload"), errors("exp1-payload-nominal")
    assert nominal["P"] <= EXP_P and nominal["V"] <= EXP_V, nominal
    assert nominal["P"] > 10 * true["P"] and nominal["V"] > 10 * true["V"], (true, nominal)
    late = run("exp1-payload-nominal")["time"] > 0.1
    assert np.abs(run("exp1-payload-nominal")["S_p"][late]).max() > SCENARIOS["exp1"].gains.phi_p


@pytest.mark.slow
def test_the_stiffness_error_breaks_the_transform_through_the_nominal_model():
    # I-DEAS k1 is 58 % above the sine sweep's: read through it, the state
    # is so wrong that the arm is not controlled (exp1-mismatch-nominal).
    e = errors("exp1-mismatch-nominal")
    assert e["P"] > EXP_P and e["f"] > 1.0, e


@pytest.mark.slow
def test_payload_with_a_model_free_estimate_meets_the_simulation_figures():
    # The LQE on the noise-free q, q' uses no model at all: the same
    # controller holds S inside the layer with it too.
    e = errors("exp1-payload-lqe")
    assert e["P"] <= SIM_P and e["V"] <= SIM_V and e["f"] <= SIM_F, e
    assert_inside_the_boundary_layer_after("exp1-payload-lqe")


@pytest.mark.slow
@pytest.mark.parametrize("with_smc, without", [("exp1", "exp1-nosmc"),
                                               ("exp1-payload", "exp1-payload-nosmc")])
def test_the_switching_term_buys_accuracy(with_smc, without):
    # Kd = 0 leaves the surfaces to the linear terms alone: even without
    # model error (exp1) the sampled loop's own error is not pushed back.
    a, b = errors(with_smc), errors(without)
    assert b["P"] > 10 * a["P"] and b["V"] > 10 * a["V"] and b["f"] > 5 * a["f"], (a, b)
    sc = SCENARIOS[without]
    assert sc.gains.Kd_p == sc.gains.Kd_f == 0.0 and SCENARIOS[with_smc].gains.Kd_p > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_no_lift_off_in_any_scenario(name):
    r = run(name)
    assert np.all(np.isfinite(r["tau"]))
    if SCENARIOS[name].setup.wall.model != "none":
        assert r["f"].min() > 0 and np.all(r["contact"] == 1.0)


@pytest.mark.slow
def test_exp2_tracks_within_the_experimental_bounds_from_a_noisy_start():
    r = run("exp2")
    np.testing.assert_array_equal(r["q_hat"][0], r["q_meas"][0])   # starts from y(t_0)
    assert abs(r["q_hat"][0] - r["q"][0]).max() > 1e-3               # which is wrong
    e = errors("exp2")
    assert e["P"] <= EXP_P and e["V"] <= EXP_V, e


@pytest.mark.slow
def test_exp2_motor_estimates_converge_within_a_second():
    # Figs 14-15: qm, qm' reconstructed from x_hat through eq 1 with the
    # controller's model; within 5 % of the signal's range after 1 s.
    sc, r = SCENARIOS["exp2"], run("exp2")
    n = sc.setup.wall.n
    jets = [model.motor_jet(sc.controller_robot,
                            np.stack([r["q_hat"][k], r["qd_hat"][k], r["qdd_hat"][k], r["qddd_hat"][k]]),
                            np.stack([n * r["f_meas"][k], n * r["fd_hat"][k]]))
            for k in range(len(r["time"]))]
    late = r["time"] >= 1.0
    for i, name in enumerate(("qm", "qmd")):
        estimate = np.array([j[i] for j in jets])
        spread = np.ptp(r[name], axis=0)
        assert np.all(np.abs(estimate - r[name])[late] <= 0.05 * spread), name


def test_same_seed_same_run_other_seed_other_run():
    exp2 = scenario("exp2")
    short = exp2.replace(setup=dataclasses.replace(exp2.setup, task=Task(T_move=0.05, y_B=-0.19)))
    a, b = simulate(short), simulate(short)
    c = simulate(short.replace(noise=Noise(seed=2)))
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["q_meas"], c["q_meas"])


@pytest.mark.slow
def test_a_rest_with_the_preload_held_brings_exp2_inside_the_experimental_bounds():
    # exp2's worst seeds break the paper's < 4 mm, < 0.04 m/s in the first
    # 0.3 s, the controller acting on a filter still converging from its
    # first noisy samples. Holding the preload open loop for 0.5 s first
    # (exp2-rest) brings every one of seeds 1-20 inside; without the rest 7
    # of those 20 are outside (docs/sweeps.md: 98 of 100 inside against 55).
    def inside(name, seed):
        sc = SCENARIOS[name].replace(noise=Noise(seed=seed))
        e = tracking_errors(sc, simulate(sc))
        return e["P"] < EXP_P and e["V"] < EXP_V
    seeds = range(1, 21)
    assert all(inside("exp2-rest", s) for s in seeds)
    assert sum(inside("exp2", s) for s in seeds) <= 15


def test_during_the_rest_the_controller_holds_the_preload_open_loop():
    sc = SCENARIOS["exp2-rest"]
    short = Task(t_rest=0.5, T_move=0.05, y_B=-0.19)
    r = simulate(sc.replace(setup=dataclasses.replace(sc.setup, task=short)))
    rest = r["time"] < 0.5
    hold = r["tau"][0]
    assert np.all(r["tau"][rest] == hold) and np.all(r["v"][rest] == 0.0)
    # the torque that balances the preload at A (K (qm0 - q0) = J^T n f0)
    q0 = model.inverse_kinematics(sc.controller_robot, sc.setup.wall.x_w, sc.setup.task.y_A)
    np.testing.assert_allclose(hold, model.J(sc.controller_robot, q0[None])[0].T @ [1.0, 0.0]
                               * sc.setup.task.f0, rtol=1e-12)
    assert not np.all(r["tau"][~rest] == hold)
