"""The in-process closed loop against the paper's figures (section 6)."""

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from fjr_fmu.model import arm as model
from fjr_fmu.model import closedloop
from fjr_fmu.model.closedloop import simulate, tracking_errors
from fjr_fmu.model.controller import Controller
from fjr_fmu.model.estimator import Transform
from fjr_fmu.model.parameters import Integration, Noise, Task
from fjr_fmu.model.plant import Plant, advance, initial_state
from fjr_fmu.model.scenarios import SCENARIOS, scenario
from fjr_fmu.model.sensors import Measurement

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
    # about 8 %: an order of magnitude worse than the true state, still
    # inside the experiment's.
    # The misreading shows in S_p (eq 71): with the eq 52 gain the layer
    # holds (|S_p| 1.6 against phi_p = 2), at over four times the true
    # state's 0.35 (a factor 2 is far from either).
    true, nominal = errors("exp1-payload"), errors("exp1-payload-nominal")
    assert nominal["P"] <= EXP_P and nominal["V"] <= EXP_V, nominal
    assert nominal["P"] > 10 * true["P"] and nominal["V"] > 10 * true["V"], (true, nominal)
    late = run("exp1-payload-nominal")["time"] > 0.1
    S_p = {name: np.abs(run(name)["S_p"][late]).max()
           for name in ("exp1-payload", "exp1-payload-nominal")}
    assert S_p["exp1-payload-nominal"] > 2 * S_p["exp1-payload"], S_p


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
    # of those 20 are outside (docs/sweeps.md: 98 of 100 inside against 46).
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


# --- quick: the loop's wiring and its record, on a task of a few tens of samples

# 10 um along the wall and 0.05 N more in 20 ms, and back: 40 samples.
SHORT = Task(T_move=0.02, y_B=-0.19999, f_max=1.05)
# A little noise on every sensor (the transform amplifies it into q'' and
# q''', but the loop stays on the wall), and numerics other than the defaults.
LITTLE_NOISE = Noise(sigma_q=1e-7, sigma_qd=1e-6, sigma_qm=1e-7, sigma_qmd=1e-6, sigma_f=1e-3,
                     seed=7)


def short(name, task=SHORT, **changes):
    sc = SCENARIOS[name]
    return sc.replace(setup=dataclasses.replace(sc.setup, task=task), **changes)


# exp1-payload: the transform reads the plant through its true arm, the
# controller keeps the nominal one, so no two parts share a robot.
NOISY_SHORT = short("exp1-payload", noise=LITTLE_NOISE,
                    integration=Integration(substeps=3, alpha=20.0, beta=30.0))


@lru_cache(maxsize=None)
def short_run():
    return simulate(NOISY_SHORT)


def test_the_record_is_the_loop_of_section_6_replayed_part_by_part():
    # Notes 6's timing by hand: at t_k sense the plant, estimate, control,
    # then hold tau_k over [t_k, t_k+1). The noise is the documented stream
    # (numpy's default_rng(seed), nine normals a sample: q, q', qm, qm', f)
    # scaled by the sigmas. The same parts on the same inputs give the same
    # bits, so the record must equal the replay exactly.
    sc, r = NOISY_SHORT, short_run()
    h, n, wall = sc.sampling.h, sc.steps, sc.setup.wall
    s = sc.noise
    sigma = np.repeat([s.sigma_q, s.sigma_qd, s.sigma_qm, s.sigma_qmd, s.sigma_f], [2, 2, 2, 2, 1])
    noise = np.random.default_rng(s.seed).standard_normal((n + 1, 9)) * sigma
    plant = Plant.from_setup(sc.setup, sc.integration)
    estimator = Transform(sc.setup.plant_robot, wall)
    controller = Controller(sc.controller_robot, wall, sc.setup.task, sc.gains, h)
    state = initial_state(sc.setup)
    assert len(r["time"]) == n + 1
    for k in range(n + 1):
        f = plant.contact_force(state.Y, state.contact)
        y = Measurement(state.q + noise[k, 0:2], state.qd + noise[k, 2:4], state.qm + noise[k, 4:6],
                        state.qmd + noise[k, 6:8], f + noise[k, 8])
        est = estimator.update(y)
        out = controller.update(k * h, est.x, y.f, est.fd)
        (x, y_), (xd, yd) = plant.end_effector(state.Y)
        expected = {
            "time": k * h, "q": state.q, "qd": state.qd, "qm": state.qm, "qmd": state.qmd,
            "x": x, "y": y_, "xd": xd, "yd": yd, "f": f, "contact": float(state.contact),
            "q_meas": y.q, "qd_meas": y.qd, "qm_meas": y.qm, "qmd_meas": y.qmd, "f_meas": y.f,
            "q_hat": est.x[0], "qd_hat": est.x[1], "qdd_hat": est.x[2], "qddd_hat": est.x[3],
            "f_hat": est.f, "fd_hat": est.fd,
            "tau": out.tau, "v": out.v, "P_d": out.P_d, "f_d": out.f_d, "P_d_dot": out.P_d_dot,
            # S_p and e_P along the wall, the last position direction
            "S_p": out.S_p[-1], "S_f": out.S_f, "e_P": out.e_P[-1], "e_f": out.e_f}
        assert set(r) == set(expected)
        for key, value in expected.items():
            np.testing.assert_array_equal(r[key][k], value, err_msg=f"{key} at t_{k}")
        if k < n:
            state, _ = advance(plant, state, out.tau, h)


def test_the_record_starts_at_rest_at_A_pressing_with_the_preload():
    # Independent of the parts: the sample times k h, the end effector of
    # the recorded q, q' by the arm's closed-form kinematics, and the state
    # of notes 2 at t_0 (at A on the wall, at rest, f = f0).
    sc, r = NOISY_SHORT, short_run()
    task, robot = sc.setup.task, sc.setup.plant_robot
    np.testing.assert_array_equal(r["time"], np.arange(sc.steps + 1) * sc.sampling.h)
    assert r["time"][-1] == pytest.approx(task.duration, rel=1e-12)   # k h, rounded once
    q1, q12 = r["q"][:, 0], r["q"].sum(axis=1)
    w1, w12 = r["qd"][:, 0], r["qd"].sum(axis=1)
    # the kernels' sin and cos may round the last bit their own way
    np.testing.assert_allclose(r["x"], robot.l1 * np.cos(q1) + robot.l2 * np.cos(q12), rtol=1e-13)
    np.testing.assert_allclose(r["y"], robot.l1 * np.sin(q1) + robot.l2 * np.sin(q12), rtol=1e-13)
    np.testing.assert_allclose(r["xd"], -robot.l1 * np.sin(q1) * w1 - robot.l2 * np.sin(q12) * w12,
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r["yd"], robot.l1 * np.cos(q1) * w1 + robot.l2 * np.cos(q12) * w12,
                               rtol=1e-12, atol=1e-15)
    # inverse kinematics and the rest force's solve, each a few roundings
    assert (r["x"][0], r["y"][0]) == pytest.approx((sc.setup.wall.x_w, task.y_A), rel=1e-12)
    assert r["xd"][0] == r["yd"][0] == 0.0 and np.all(r["qd"][0] == 0.0)
    assert r["f"][0] == pytest.approx(task.f0, rel=1e-12)
    assert np.all(r["contact"] == 1.0) and r["f"].min() > 0


@pytest.mark.parametrize("task", [SHORT, Task(T_move=1e-16)], ids=["40 samples", "no whole sample"])
def test_simulate_samples_t0_to_tN_and_applies_the_torques_of_t0_to_tN_minus_1(monkeypatch, task):
    # The controller also runs at t_N, its torque is not applied; progress
    # is told (k, N) once a sample is done. A task shorter than the steps'
    # rounding (1e-9 h) has N = 0: t_0 alone.
    sc = short("exp2", task)
    applied, told = [], []

    def spy(plant, state, tau, h):
        applied.append(np.array(tau))
        return advance(plant, state, tau, h)

    monkeypatch.setattr(closedloop, "advance", spy)
    r = simulate(sc, progress=lambda k, n: told.append((k, n)))
    n = sc.steps
    assert told == [(k, n) for k in range(n + 1)]
    assert all(len(v) == n + 1 for v in r.values())
    np.testing.assert_array_equal(np.reshape(applied, (-1, 2)), r["tau"][:n])


def test_tracking_errors_are_the_largest_deviations_from_the_desired_motion():
    # A record made by hand at the profile's known points: A during the
    # rest, the middle of each move (s9(1/2) = 1/2, s9'(1/2) = 630/2^8),
    # B, and A again; the deviations, each largest at another sample and
    # with either sign, are the errors by construction.
    task = Task(t_rest=0.1, T_move=0.4, y_A=-0.2, y_B=0.2)
    sc = short("exp1", task)
    x_w, speed = sc.setup.wall.x_w, 630 / 2 ** 8 * (task.y_B - task.y_A) / task.T_move
    dy, dyd = np.array([1e-4, -3e-4, 2e-4, 0.0, -1e-4]), np.array([0.0, 1e-3, -4e-3, 2e-3, 0.0])
    dx, dxd = np.array([0.0, 5e-5, 0.0, -7e-5, 0.0]), np.array([0.0, 2e-4, -6e-4, 0.0, 1e-4])
    f_d, df = np.array([1.0, 6.5, 12.0, 12.0, 12.0]), np.array([0.0, 0.01, -0.02, 0.005, 0.0])
    tau = np.array([[0.1, -0.2], [-0.5, 0.3], [0.2, 0.1], [0.0, -0.9], [0.4, 0.2]])
    r = {"time": np.array([0.0, 0.3, 0.5, 0.7, 0.9]),
         "y": np.array([task.y_A, 0.0, task.y_B, 0.0, task.y_A]) + dy,
         "yd": np.array([0.0, speed, 0.0, -speed, 0.0]) + dyd,
         "x": x_w + dx, "xd": dxd, "f_d": f_d, "f": f_d + df, "tau": tau}
    e = tracking_errors(sc, r)
    assert set(e) == {"P", "V", "f", "x", "xd", "tau"}
    # 0.3 s and 0.7 s are a rounding off the middle of a move: the desired
    # motion there is off by ~1e-16 m, m/s, against deviations >= 5e-5
    expected = {"P": 3e-4, "V": 4e-3, "f": 0.02, "x": 7e-5, "xd": 6e-4}
    assert {k: e[k] for k in expected} == pytest.approx(expected, rel=1e-9)
    np.testing.assert_array_equal(e["tau"], [0.5, 0.9])     # max |tau| of each joint
