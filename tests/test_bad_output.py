"""Results files that are never clobbered or mixed (issue 16, "Results
files"): special files written through, symlinks never replaced, a unique
exclusive temporary file, concurrent runs, a stop before the first step,
outputs refused before the run, MAT memory."""

import os
import signal
import socket
import stat
import subprocess
import sys
import threading
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.output import OutputClash
from fjr_fmu.cosim.results import CSVObserver, MATObserver, load_csv
from refusals import one_line
from systems import trivial_ssd


def no_part_files(folder: Path) -> None:
    assert not list(folder.glob("*.part")), list(folder.iterdir())


def ramp(tmp_path, trivial_fmus, name="sys"):
    """The trivial system x' = u, u = k * 3 (the gain's start input 3):
    x(t) = 3 k t exactly (Euler on a constant)."""
    return trivial_ssd(tmp_path / name, trivial_fmus, [("gain", "y", "integrator", "u", "")])


RAMP = ["--step-size", "0.01", "--stop-time", "0.2"]          # 21 rows


def test_dev_null_is_written_through_not_replaced(trivial_fmus, tmp_path, scratch, capsys):
    before = os.stat("/dev/null")
    assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", "/dev/null"]) == 0
    after = os.stat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev
    assert "results: /dev/null (21 rows)" in capsys.readouterr().out
    assert not [p for p in Path("/dev").glob("null*.part")]


def test_a_fifo_is_streamed_through(trivial_fmus, tmp_path, scratch):
    fifo = tmp_path / "results.csv"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(fifo)]) == 0
    reader.join(timeout=60)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    lines = got[0].decode().splitlines()
    assert lines[0] == "time,gain.y" and len(lines) == 22
    no_part_files(tmp_path)


def test_a_fifo_nobody_reads_is_refused_not_waited_on(trivial_fmus, tmp_path, scratch, capsys):
    fifo = tmp_path / "results.csv"
    os.mkfifo(fifo)
    assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(fifo)]) == 1
    assert one_line(capsys) == (f"fjr-cosim run: error: cannot write results to {fifo}: "
                                "no process reads the FIFO\n")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    no_part_files(tmp_path)


def test_a_symlink_is_written_through_to_its_target_and_stays(trivial_fmus, tmp_path, scratch):
    target = tmp_path / "elsewhere" / "target.csv"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "results.csv"
    link.symlink_to(target)
    assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(target)
    columns, data = load_csv(target)
    assert columns == ["time", "gain.y"] and len(data) == 21
    no_part_files(tmp_path)
    no_part_files(target.parent)


def test_a_symlink_planted_at_the_old_part_name_is_not_followed(trivial_fmus, tmp_path, scratch):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "r.csv"
    (tmp_path / "r.csv.part").symlink_to(victim)
    assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(out)]) == 0
    assert victim.read_text() == "precious\n"
    assert len(load_csv(out)[1]) == 21


def test_a_socket_is_refused_before_the_run(trivial_fmus, tmp_path, scratch, capsys):
    path = tmp_path / "r.csv"
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(path))
    try:
        assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(path)]) == 1
        assert "not a regular file, FIFO or character device" in one_line(capsys)
        assert stat.S_ISSOCK(os.lstat(path).st_mode)
    finally:
        server.close()


# --- refused before the run ---------------------------------------------------------

def _refused(capsys, argv, fragment):
    assert main(argv) == 1
    out = capsys.readouterr()
    assert fragment in out.err and len(out.err.strip().splitlines()) == 1, out.err
    assert "results:" not in out.out and "max |" not in out.out      # no run took place


def test_a_folder_as_output_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = tmp_path / "out.csv"
    folder.mkdir()
    _refused(capsys, ["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(folder)],
             f"cannot write results to {folder}: it is a folder")
    assert list(folder.iterdir()) == []


def test_the_input_ssp_as_output_is_refused(system, tmp_path, scratch, capsys):
    ssp = tmp_path / "system.csv"             # an .ssp of any name: -o must not destroy it
    ssp.write_bytes(system.read_bytes())
    _refused(capsys, ["run", str(ssp), "--stop-time", "0.01", "-o", str(ssp)], "it is the system")
    assert ssp.read_bytes() == system.read_bytes()
    no_part_files(tmp_path)


def test_a_file_inside_the_unpacked_system_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus)
    fmu = folder / "resources" / "TrivialGain.fmu"
    before = fmu.read_bytes()
    for out in (folder / "results.csv", folder / "resources" / "TrivialGain.csv"):
        _refused(capsys, ["run", str(folder), *RAMP, "-o", str(out)], "inside the system folder")
        assert not out.exists()
    assert fmu.read_bytes() == before


def test_extensions_ignore_case_and_unknown_ones_are_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus)
    mat = tmp_path / "R.MAT"
    assert main(["run", str(folder), *RAMP, "-o", str(mat)]) == 0
    from scipy.io import loadmat
    assert loadmat(str(mat))["gain_y"].size == 21                # a MATLAB file, not CSV
    capsys.readouterr()
    for out in (tmp_path / "r.txt", tmp_path / "results"):
        _refused(capsys, ["run", str(folder), *RAMP, "-o", str(out)], "unknown results format")
        assert not out.exists()


def test_plot_with_a_mat_output_is_refused_before_the_run(trivial_fmus, tmp_path, scratch, capsys):
    out = tmp_path / "r.mat"
    _refused(capsys, ["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(out),
                      "--plot", str(tmp_path / "figures")], "--plot draws from a CSV")
    assert not out.exists() and not (tmp_path / "figures").exists()


# --- a stop before the first step ---------------------------------------------------

@pytest.mark.parametrize("when", ["set-up", "initialisation"])
def test_a_stop_before_the_first_step_leaves_an_existing_file_untouched(
        trivial_fmus, tmp_path, scratch, capsys, monkeypatch, when):
    from fjr_fmu.cosim import execution as master
    out = tmp_path / "r.csv"
    out.write_text("previous complete results\n")
    if when == "set-up":
        real = master.instantiate

        def instantiate(*args):                   # SIGTERM while the FMUs load
            os.kill(os.getpid(), signal.SIGTERM)
            return real(*args)
        monkeypatch.setattr(master, "instantiate", instantiate)
    else:
        real = master.Execution.initialise

        def initialise(self):                     # Ctrl-C during initialisation
            real(self)
            os.kill(os.getpid(), signal.SIGINT)
        monkeypatch.setattr(master.Execution, "initialise", initialise)
    assert main(["run", str(ramp(tmp_path, trivial_fmus)), *RAMP, "-o", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert out.read_text() == "previous complete results\n"
    no_part_files(tmp_path)


# --- concurrent runs ----------------------------------------------------------------

@pytest.mark.slow
def test_concurrent_runs_to_one_path_leave_one_whole_result(trivial_fmus, tmp_path):
    # 8 runs at once, each with its own gain k = 1 .. 8, so x = 3 k t tells
    # the runs apart: the final file must be one run's, whole, every round;
    # a run that lost says so, and its rows are in the .part file it names.
    folder = ramp(tmp_path, trivial_fmus)
    out = tmp_path / "r.csv"
    for round_ in range(3):
        procs = [subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(folder), *RAMP,
                                   "--set", f"gain.k={k}", "--record", "integrator.x", "-o", str(out)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for k in range(1, 9)]
        ended = [(p.communicate(timeout=300), p.returncode) for p in procs]
        assert any(code == 0 for _, code in ended), ended
        for (_, err), code in ended:
            assert code == 0 or ("was written by another run while this one ran" in err
                                 and "this run's results are in" in err), err
        columns, data = load_csv(out)
        assert "# incomplete" not in out.read_text()
        assert columns == ["time", "gain.y", "integrator.x"] and len(data) == 21
        t = np.arange(21) * 0.01
        k = data[0, 1] / 3                           # y = k u with u = 3
        assert k in range(1, 9)
        # tolerance: x sums 3 k h twenty times, t is k h computed once
        np.testing.assert_allclose(data[:, 2], 3 * k * t, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(data[:, 1], 3 * k)             # every row from one run
        for part in tmp_path.glob("r.csv.*.part"):                   # the losers' rows, whole
            _, kept = load_csv(part)
            assert len(kept) == 21 and np.all(kept[:, 1] == kept[0, 1])
            part.unlink()


def test_a_file_another_run_wrote_meanwhile_is_kept_and_the_message_names_both(tmp_path):
    out = tmp_path / "r.csv"
    observer = CSVObserver(out, ["time", "x"])
    observer.rows(np.array([[0.0, 1.0], [0.5, 2.0]]))
    out.write_text("the other run's results\n")
    with pytest.raises(OutputClash) as e:
        observer.close()
    (part,) = tmp_path.glob("r.csv.*.part")
    assert str(e.value) == (f"{out} was written by another run while this one ran: not replaced; "
                            f"this run's results are in {part}")
    assert out.read_text() == "the other run's results\n"
    assert load_csv(part)[1].tolist() == [[0.0, 1.0], [0.5, 2.0]]        # nothing lost


# --- MAT memory ----------------------------------------------------------------------

def test_the_mat_writer_keeps_memory_flat(tmp_path, scratch):
    # 200 000 rows of 8 columns are 12.8 MB; the writer may hold a few
    # blocks of them (SPILL_ROWS rows, 0.5 MB), not all.
    columns = ["time"] + [f"c.v[{i}]" for i in range(7)]
    observer = MATObserver(tmp_path / "r.mat", columns)
    block = np.empty((500, 8))
    tracemalloc.start()
    for b in range(400):
        block[:] = np.arange(b * 500, (b + 1) * 500)[:, None] * np.arange(1, 9)
        observer.rows(block)
    peak = tracemalloc.get_traced_memory()[1]
    observer.close()
    tracemalloc.stop()
    assert peak < 3e6, peak
    from scipy.io import loadmat
    content = loadmat(str(tmp_path / "r.mat"))
    rows = np.arange(200_000)
    np.testing.assert_array_equal(content["time"].ravel(), rows)
    np.testing.assert_array_equal(content["c_v_6"].ravel(), 8 * rows)
    assert [str(c[0]) for c in content["columns"].ravel()] == columns
    # read back as the rows written: row r is r * (1 .. 8)
    np.testing.assert_array_equal(observer.array(), rows[:, None] * np.arange(1, 9))


def test_a_run_ended_mid_way_keeps_the_rows_not_yet_handed_over_and_its_record(tmp_path, capsys):
    # What fjr_fmu.app.guard calls when the process ends inside a run
    # (a second Ctrl-C, SIGTERM past the grace, an FMU calling exit): the
    # rows the stepper holds in its block are still to be written, then the
    # file is closed as incomplete, and the run's record is beside it.
    import json
    from fjr_fmu.app.cli import _keeper
    from fjr_fmu.app.sidecar import RUN_FORMAT, sidecar

    class Running:                                # an execution inside its run
        def rows_so_far(self):
            return np.array([[0.2, 3.0], [0.3, 4.0]])
    out = tmp_path / "r.csv"
    observer = CSVObserver(out, ["time", "x"])
    observer.rows(np.array([[0.0, 1.0], [0.1, 2.0]]))            # handed over before
    record = {"format": RUN_FORMAT, "variant": "exp2", "set": {"plant.payload.m": "0.5"}}
    _keeper(Running(), observer, record)("SIGTERM")
    _, data = load_csv(out)
    np.testing.assert_array_equal(data, [[0.0, 1.0], [0.1, 2.0], [0.2, 3.0], [0.3, 4.0]])
    assert out.read_text().splitlines()[-1] == "# incomplete: SIGTERM"
    assert json.loads(sidecar(out).read_text()) == record
    assert f"the rows so far are in {out} (4 rows, incomplete)" in capsys.readouterr().err


def test_a_run_record_that_cannot_be_written_is_a_warning_and_the_older_one_goes(tmp_path,
                                                                               monkeypatch):
    # The results are there; the record beside them names another run (an
    # earlier one of the same output) and would title its figures wrongly.
    from fjr_fmu.app import sidecar
    out = tmp_path / "r.csv"
    out.write_text("time,x\n0,1\n")
    sidecar.sidecar(out).write_text('{"format": "fjr-cosim run settings 1", "variant": "old"}')

    def full_disk(output, record):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(sidecar, "write", full_disk)
    said = []
    sidecar.keep_run_record(out, {"variant": "new"}, said.append)
    assert not sidecar.sidecar(out).exists()
    assert said == [f"cannot write {sidecar.sidecar(out)} (the run's settings, which fjr-cosim plot "
                    f"titles the figures from): No space left on device"]
    assert out.read_text() == "time,x\n0,1\n"                     # the results untouched
