"""Command-line mistakes: one clear line on stderr and a non-zero exit code,
never a traceback unless --debug asks for it (issue 7, "CLI")."""

import os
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


# --- issue 23, item 10 ---------------------------------------------------------------------

@pytest.mark.parametrize("item", ["plant.noise.seed=\u0661", "plant.noise.seed=1_2",
                                  "plant.noise.seed= 12 ", "plant.noise.seed=12 ",
                                  "plant.payload.m=0_5", "plant.payload.m=\u0660.5",
                                  "plant.payload.m= 0.5", "plant.payload.m=infinity",
                                  "plant.payload.m=inf", "plant.payload.m=nan"])
def test_set_takes_the_number_texts_of_ssv_and_fmi_xml_only(system, tmp_path, scratch, capsys,
                                                            item):
    """Python's int and float take an Arabic-Indic digit, underscores,
    spaces around, "infinity"; xs:int and xs:double (SSV, FMI 2.0) do not."""
    name, _, text = item.partition("=")
    assert main(["run", str(system), "--stop-time", "0.01", "-o", str(tmp_path / "r.csv"),
                 "--set", item]) == 1
    assert f"cannot set {name!r} to {text!r}: not a" in one_line(capsys)


@pytest.mark.parametrize("kind, text, value", [
    ("Real", "0.98", 0.98), ("Real", "+.5", 0.5), ("Real", "5.", 5.0), ("Real", "-1.5E-3", -1.5e-3),
    ("Real", "1e400", float("inf")), ("Real", "INF", float("inf")), ("Real", "-INF", float("-inf")),
    ("Integer", "+12", 12), ("Integer", "-007", -7), ("Integer", "2147483647", 2 ** 31 - 1),
])
def test_set_takes_every_xs_double_and_xs_int_text(kind, text, value):
    from fjr_fmu.cosim.values import typed
    assert typed(kind, text, "c.v") == value


def test_run_into_a_closed_pipe_ends_quietly_with_its_results_whole(system, tmp_path):
    """`fjr-cosim run ... | head`: the reader's choice, not an error (it
    said "error: [Errno 32] Broken pipe", exit 1)."""
    from fjr_fmu.cosim.results import load_csv
    out = tmp_path / "r.csv"
    reader, writer = os.pipe()
    os.close(reader)                          # the reader is gone before the first line
    try:
        done = subprocess.run([sys.executable, "-m", "fjr_fmu", "run", str(system), "--stop-time",
                               "0.05", "-o", str(out)], stdout=writer, stderr=subprocess.PIPE,
                              text=True, timeout=300)
    finally:
        os.close(writer)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert len(load_csv(out)[1]) == 51          # 0.05 s at the SSD's 1 ms, both ends


@pytest.mark.slow
def test_a_sweep_takes_an_upper_case_csv_suffix(system, tmp_path, scratch, capsys):
    """`run -o R.CSV` is a CSV; so is `sweep -o SW.CSV` (it was refused)."""
    out = tmp_path / "SW.CSV"
    assert main(["sweep", str(system), "-o", str(out), "--stop-time", "0.01",
                 "--vary", "plant.noise.seed=1", "--workers", "1"]) == 0
    assert out.read_text().count("\n") == 2            # the header and the run's row


def test_keep_runs_never_overwrites_a_run_file(system, tmp_path, scratch, capsys):
    kept = tmp_path / "runs"
    kept.mkdir()
    (kept / "run-00000.csv").write_text("an earlier sweep's run\n")
    out = tmp_path / "sweep.csv"
    assert main(["sweep", str(system), "-o", str(out), "--stop-time", "0.01",
                 "--vary", "plant.noise.seed=1:2", "--keep-runs", str(kept)]) == 2
    assert "it holds run-NNNNN.csv files already, which are never overwritten" in one_line(capsys)
    assert (kept / "run-00000.csv").read_text() == "an earlier sweep's run\n"
    assert not out.exists()


def test_a_kept_run_file_that_exists_is_not_replaced_by_the_worker(tmp_path):
    """Under --resume the folder may hold files; a worker's CSV never
    replaces one (the run fails, saying so)."""
    from fjr_fmu.cosim.results import CSVObserver
    path = tmp_path / "run-00003.csv"
    path.write_text("kept\n")
    with pytest.raises(OSError, match="cannot write results to .*run-00003.csv: it exists"):
        CSVObserver(path, ["time"], replace=False)
    assert path.read_text() == "kept\n" and list(tmp_path.iterdir()) == [path]


def test_an_unwritable_keep_runs_folder_is_refused_up_front(system, tmp_path, scratch, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = tmp_path / "sweep.csv"
    assert main(["sweep", str(system), "-o", str(out), "--stop-time", "0.01",
                 "--vary", "plant.noise.seed=1:2", "--keep-runs", str(blocker / "runs")]) == 2
    assert f"--keep-runs {blocker / 'runs'}: cannot write there" in one_line(capsys)
    assert not out.exists() and blocker.read_text() == "not a folder"


def test_the_task_warning_reads_the_parameter_sets_task_and_set(system, capsys):
    # exp2-rest rests 0.5 s before its two 1.5 s moves and stops at 3.5 s,
    # the end of its task; --set task.t_rest=0 ends the task at 3 s
    from fjr_fmu.app.cli import _warn_if_the_task_is_cut
    from fjr_fmu.cosim.ssp_read import load
    from fjr_fmu.cosim.values import parse_overrides
    config = load(str(system), variant="exp2-rest")
    try:
        _warn_if_the_task_is_cut(config, "exp2-rest", {})
        assert capsys.readouterr().err == ""
        _warn_if_the_task_is_cut(config, "exp2-rest", parse_overrides(["controller.task.t_rest=0"]))
        assert capsys.readouterr().err == (
            "fjr-cosim run: warning: the task of exp2-rest lasts 3 s (task.t_rest + 2 task.T_move), "
            "the system stops at 3.5 s: pass --stop-time 3 to run all of it\n")
    finally:
        config.close()


@pytest.mark.parametrize("argv, standalone", [(["build", "DEST"], False),
                                              (["build", "--standalone", "DEST"], True)])
def test_build_builds_into_dest_saying_each_file_and_warnings_apart(monkeypatch, capsys, argv,
                                                                    standalone):
    # the builder stood in for (a real build takes 30 s: test_cosim's slow
    # test): what fjr-cosim build hands it and says of what it reports
    from fjr_fmu.app import system
    asked = []

    def build_system(dest, standalone=False, progress=None, notice=None):
        asked.append((dest, standalone))
        progress(f"{dest}/plant.fmu")
        if notice:
            notice("win64: left out")
        return f"{dest}/system.ssp"
    monkeypatch.setattr(system, "build_system", build_system)
    assert main(argv) == 0
    assert asked == [("DEST", standalone)]
    said = capsys.readouterr()
    assert said.out == "DEST/plant.fmu\nDEST/system.ssp\n"
    assert said.err == ("fjr-cosim build: warning: win64: left out\n" if standalone else "")
