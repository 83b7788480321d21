"""Impossible parameters given to a run (``--set``, the step size, the stop
time): one line naming the parameter, the value and the allowed range; no
results file, nothing left behind (issue 7, "Parameters"). The parameter
module's own checks are in test_parameters.py."""

import csv

import pytest

import bounds
from fjr_fmu.app.cli import main


def refused(system, tmp_path, capsys, *options) -> str:
    out = tmp_path / "results.csv"
    code = main(["run", str(system), "-o", str(out), "--stop-time", "0.01", *options])
    err = capsys.readouterr().err
    assert code == 1, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not out.exists() and not list(tmp_path.glob("results.csv*.part"))
    return err


@pytest.mark.parametrize("setting, fragment", [
    ("plant.robot.k1=-1", "plant: robot.k1 = -1.0 is outside the allowed range (0, inf): "
                          "stiffness of joint 1 (at initialisation, t = 0 s)"),
    ("plant.robot.Im1=0", "robot.Im1 = 0.0 is outside the allowed range (0, inf)"),
    ("plant.wall.x_w=0.9", "wall.x_w = 0.9 is outside the allowed range"),
    ("plant.noise.sigma_q=-0.05", "noise.sigma_q = -0.05 is outside the allowed range [0, inf)"),
    ("estimator.estimation.q_f1=-0.1", "estimation.q_f1 = -0.1 is outside the allowed range (0, inf)"),
    ("estimator.estimation.r_q=0", "estimation.r_q = 0.0 is outside the allowed range (0, inf)"),
    ("controller.gains.phi_f=0", "gains.phi_f = 0.0 is outside the allowed range (0, inf)"),
])
def test_an_impossible_parameter_is_named_with_value_and_range(system, tmp_path, scratch, capsys,
                                                               setting, fragment):
    assert fragment in refused(system, tmp_path, capsys, "--set", setting)


KP_REFUSED = ("controller: gains.kp = -1.0 is outside the allowed range (0, 1e+76]: position "
              "sliding-surface gain (at initialisation, t = 0 s)")


@pytest.mark.slow
def test_an_out_of_range_gain_is_one_line_in_run_and_in_a_sweeps_row(system, tmp_path, scratch,
                                                                     capsys):
    # a new user's first hour: one line, not the message wrapped three times
    # (component, phase and status each twice): the component once, the
    # FMU's own words, where and when once, no fmi2 status (the FMU said why)
    err = refused(system, tmp_path, capsys, "--set", "controller.gains.kp=-1")
    assert err == f"fjr-cosim run: error: {KP_REFUSED}\n"
    out = tmp_path / "sweep.csv"           # a draw of normal(-1, 0) is -1.0: a failed row
    assert main(["sweep", str(system), "--stop-time", "0.01", "-o", str(out), "--workers", "1",
                 "--vary", "controller.gains.kp=normal(-1,0)", "--samples", "1"]) == 0
    with open(out, newline="") as f:
        (row,) = csv.DictReader(f)
    assert row["status"] == KP_REFUSED
    for line in (err, row["status"]):
        assert line.count("controller") == 1 and "gains.kp" in line, line
        assert "failed" not in line, line     # no "initialisation failed", no "failed with status"


def test_the_inertia_must_stay_positive_definite(system, tmp_path, scratch, capsys):
    # d1 d3 - d3^2 - d2^2 <= 0: D(q) singular at some q2
    err = refused(system, tmp_path, capsys, "--set", "plant.robot.d1=0.5")
    assert "robot.d1 = 0.5" in err and "positive definite" in err


@pytest.mark.parametrize("setting, fragment", [
    ("controller.gains.kp=fast", "cannot set 'controller.gains.kp' to 'fast': not a Real value"),
    ("plant.noise.seed=1.5", "cannot set 'plant.noise.seed' to '1.5': not an Integer value"),
    ("plant.q[1]=1", "cannot set 'plant.q[1]': it is an output, not a parameter or input"),
])
def test_a_setting_that_cannot_apply_is_refused(system, tmp_path, scratch, capsys, setting, fragment):
    assert fragment in refused(system, tmp_path, capsys, "--set", setting)


@pytest.mark.parametrize("options, fragment", [
    (["--set", "robot.k1=1"], "cannot set 'robot.k1': no such component.variable; "
                              "did you mean controller.robot.k1 or estimator.robot.k1 or plant.robot.k1?"),
    (["--set", "controller.gains.kpp=30"], "no such component.variable; did you mean controller.gains.kp"),
    (["--set", "plant.robot.k1"], "--set 'plant.robot.k1': expected COMPONENT.VARIABLE=VALUE "
                                  "(--set plant.robot.k1=VALUE"),
    (["--record", "plant.yy"], "cannot record 'plant.yy': no such component.variable; did you mean plant.y"),
    (["--parameter-set", "exp1-paylod"], "did you mean exp1-payload"),
])
def test_a_misspelt_name_is_a_usage_mistake_with_a_suggestion(system, tmp_path, scratch, capsys,
                                                               options, fragment):
    # exit code 2 in run as in sweep (test_bad_sweep), one line, no results
    out = tmp_path / "results.csv"
    assert main(["run", str(system), "-o", str(out), "--stop-time", "0.01", *options]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and fragment in err, err
    assert not out.exists()


def test_a_set_value_after_a_space_gets_the_equals_hint(system, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", str(system), "--set", "plant.payload.m", "0"])
    assert stop.value.code == 2
    assert "--set takes COMPONENT.VARIABLE=VALUE: write --set plant.payload.m=..." in capsys.readouterr().err


@pytest.mark.parametrize("options, fragment", [
    (["--step-size", "0"], "step size 0.0 s: must be a positive number"),
    (["--step-size", "-0.001"], "step size -0.001 s: must be a positive number"),
    (["--step-size", "nan"], "step size nan s: must be a positive number"),
    (["--step-size", "0.0007"], "step size 0.0007 s does not divide the run from 0.0 s to 0.01 s"),
    (["--stop-time", "-1"], "stop time -1.0 s must be after the start time 0.0 s"),
])
def test_a_bad_step_or_stop_time(system, tmp_path, scratch, capsys, options, fragment):
    assert fragment in refused(system, tmp_path, capsys, *options)


def test_a_sampler_refuses_a_step_size_it_was_not_designed_for(system, tmp_path, scratch, capsys):
    # 0.0025 s divides the run but is no whole multiple of sampling.h =
    # 0.001 s, at which the estimator's and controller's maths are
    # discretised (2 ms would be two samples a step): the first doStep says so.
    out = tmp_path / "results.csv"
    assert main(["run", str(system), "-o", str(out), "--stop-time", "0.01",
                 "--step-size", "0.0025"]) == 1
    err = capsys.readouterr().err
    assert "sampling.h = 0.001 s" in err and err.endswith(" (at doStep, t = 0 s)\n"), err
    assert out.read_text().splitlines()[-1].startswith("# incomplete:")    # the row at t = 0 kept


@pytest.mark.slow
@pytest.mark.parametrize("case", bounds.CASES, ids=str)
def test_each_bound_accepted_where_closed_and_the_next_value_refused_by_run_set(
        system, tmp_path, scratch, capsys, case):
    setting = f"{bounds.COMPONENT[case.identifier]}.{case.parameter}={case.value!r}"
    if not case.accepted:
        err = refused(system, tmp_path, capsys, "--set", setting)
        if case.value == 2 ** 31:      # past the top of an Integer: no fmi2Integer holds it
            assert f"cannot set '{setting.split('=')[0]}' to {case.value}: outside fmi2Integer" in err
        else:
            assert f": {case.parameter} = " in err and "(at initialisation, t = 0 s)" in err, err
            assert "is outside the allowed range" in err, err
        return
    out = tmp_path / "results.csv"
    code = main(["run", str(system), "-o", str(out), "--stop-time", "0.002", "--set", setting])
    err = capsys.readouterr().err
    # accepted at initialisation; a bound may still make no sense with the
    # rest of the run (sampling.h = 1 s against a 1 ms step, kp = 1e76 whose
    # torques overflow the plant): then the first doStep says so, not the set-up
    assert "at initialisation" not in err and "allowed range" not in err, err
    assert code == 0 or "(at doStep, t = 0 s)" in err, err
