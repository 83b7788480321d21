"""Command-line mistakes: one clear line on stderr and a non-zero exit code,
never a traceback unless --debug asks for it (issue 7, "CLI")."""

import re
import subprocess
import sys

import pytest

from fjr_fmu.app.cli import main


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("argv, fragment", [
    (["run", "system.ssp", "--stop-tme", "1"], "unrecognized arguments: --stop-tme 1"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["run"], "the following arguments are required: ssp"),
    (["run", "system.ssp", "--stop-time", "soon"], "argument --stop-time: invalid float value: 'soon'"),
    (["run", "system.ssp", "--algorithm", "newton"], "argument --algorithm: invalid choice: 'newton'"),
])
def test_a_usage_mistake_is_one_line_and_exit_code_2(capsys, argv, fragment):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = one_line(capsys)
    assert fragment in err and re.search(r"\(see fjr-cosim( run)? --help\)", err)


@pytest.mark.parametrize("command", [["run"], ["validate"], ["plot"]])
def test_a_missing_file_is_named(tmp_path, scratch, capsys, command):
    missing = tmp_path / "none.ssp"
    code = main(command + [str(missing)])
    out = capsys.readouterr()
    text = out.err + out.out
    assert code >= 1 and f"{missing}" in text and ("no such file" in text or "No such file" in text), text
    assert "Traceback" not in text


@pytest.mark.parametrize("suffix", [".csv", ".mat"])
def test_an_unwritable_output_is_refused_and_nothing_is_left(system, tmp_path, scratch, capsys, suffix):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / f"results{suffix}"
    assert main(["run", str(system), "--stop-time", "0.01", "-o", str(out)]) == 1
    err = one_line(capsys)
    assert f"cannot write results to {out}" in err
    assert blocker.read_text() == "not a folder"


def test_an_unwritable_plot_folder_is_refused(system, tmp_path, scratch, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = tmp_path / "r.csv"
    assert main(["run", str(system), "--stop-time", "0.01", "-o", str(out),
                 "--plot", str(blocker / "figures")]) == 1
    assert "figures" in one_line(capsys)
    assert out.exists()              # the results computed are kept


def test_debug_shows_the_traceback(tmp_path):
    missing = str(tmp_path / "none.ssp")
    quiet = subprocess.run([sys.executable, "-m", "fjr_fmu", "run", missing],
                           capture_output=True, text=True)
    loud = subprocess.run([sys.executable, "-m", "fjr_fmu", "--debug", "run", missing],
                          capture_output=True, text=True)
    assert quiet.returncode == 1 and "Traceback" not in quiet.stderr
    assert loud.returncode == 1 and "Traceback" in loud.stderr and "SSPError" in loud.stderr
