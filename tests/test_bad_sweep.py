"""Bad sweep specs are refused before any run: one line on stderr, exit
code 2, no output file (issue 14, item 3)."""

import pytest

from fjr_fmu.app.cli import main


@pytest.mark.parametrize("options, fragment", [
    (["--vary", "plant.nope=1,2"], "--vary plant.nope: no such component.variable"),
    (["--vary", "plant.y=0,1"], "--vary plant.y: it is an output, not a parameter or input"),
    (["--vary", "plant.noise.seed=5:1"], "--vary plant.noise.seed=5:1: the range is empty"),
    (["--vary", "plant.payload.m=0:2:0"], "--vary plant.payload.m=0:2:0: the range is empty"),
    (["--vary", "plant.payload.m=normal(1,-0.5)", "--samples", "3"],
     "the standard deviation -0.5 is negative"),
    (["--vary", "plant.payload.m=uniform(2,1)", "--samples", "3"],
     "the upper end 1 is below the lower end 2"),
    (["--vary", "plant.payload.m=normal(1,0.1)"], "a distribution needs --samples N"),
    (["--vary", "plant.noise.seed=normal(1,0.1)", "--samples", "3"],
     "a distribution draws Real values; it is Integer"),
    (["--vary", "plant.noise.seed=1,2.5"], "'2.5' is not a Integer value"),
    (["--vary", "plant.payload.m=0,,1"], "an empty value in the list"),
    (["--vary", "plant.payload.m=0,1,0"], "a value is listed twice"),
    (["--vary", "plant.payload.m=a:b:3"], "is not a list of numbers"),
    (["--vary", "plant.payload.m"], "expected COMPONENT.VARIABLE=SPEC"),
    ([], "give at least one --vary"),
    (["--vary", "plant.payload.m=0,1", "--vary", "plant.payload.m=2"], "a variable is varied twice"),
    (["--vary", "plant.payload.m=0,1", "--set", "plant.payload.m=2"], "also fixed by --set"),
    (["--vary", "plant.payload.m=0,1", "--samples", "0"], "--samples 0: give at least one run"),
    (["--vary", "plant.payload.m=0,1", "--workers", "0"], "--workers 0: give at least one worker"),
    (["--vary", "plant.payload.m=0,1", "--set", "plant.payload"], "expected COMPONENT.VARIABLE=VALUE"),
])
def test_a_bad_spec_is_one_line_exit_2_and_no_file(system, tmp_path, scratch, capsys, options, fragment):
    out = tmp_path / "sweep.csv"
    code = main(["sweep", str(system), "--stop-time", "0.01", "-o", str(out)] + options)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert fragment in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == [scratch]


def test_parquet_is_refused_and_says_why(system, tmp_path, scratch, capsys):
    out = tmp_path / "sweep.parquet"
    assert main(["sweep", str(system), "--vary", "plant.payload.m=0,1", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert ".parquet needs pyarrow" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_an_existing_output_is_never_overwritten(system, tmp_path, scratch, capsys):
    out = tmp_path / "sweep.csv"
    out.write_text("finished work\n")
    assert main(["sweep", str(system), "--vary", "plant.payload.m=0,1", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{out} exists and is another sweep's (other columns)" in err
    assert "--resume" not in err               # the hint is for a file of this sweep only
    assert out.read_text() == "finished work\n"


def test_resume_refuses_an_output_of_another_sweep(system, tmp_path, scratch, capsys):
    out = tmp_path / "sweep.csv"
    out.write_text("plant.payload.m,status\n0,ok\n")
    assert main(["sweep", str(system), "--vary", "plant.noise.seed=1:2", "--stop-time", "0.01",
                 "-o", str(out), "--resume"]) == 2
    assert "has other columns than this sweep" in capsys.readouterr().err
    assert out.read_text() == "plant.payload.m,status\n0,ok\n"
