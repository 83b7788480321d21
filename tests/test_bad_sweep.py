"""Bad sweep specs are refused before any run: one line on stderr, exit
code 2, no output file (issue 14, item 3; issue 23, items 6 and 7); the
rows of two sweeps never mix, and --resume reads damaged files (issue 23,
items 3 and 5); a silent scheduler times out (item 8)."""

import contextlib
import itertools

import pytest

from fjr_fmu.app.cli import main


@pytest.mark.parametrize("options, fragment", [
    (["--vary", "plant.nope=1,2"], "--vary plant.nope: no such component.variable"),
    (["--vary", "plant.noise.sed=1:2"], "no such component.variable; did you mean plant.noise.seed"),
    # the same mistake as in run (test_bad_parameters): the same exit code
    (["--vary", "plant.payload.m=0,1", "--set", "controller.gains.kpp=3"],
     "cannot set 'controller.gains.kpp': no such component.variable; did you mean controller.gains.kp"),
    (["--vary", "plant.payload.m=0,1", "--parameter-set", "exp1-paylod"], "did you mean exp1-payload"),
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
    (["--vary", "plant.noise.seed=1,2.5"], "'2.5' is not an Integer value"),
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


# --- issue 23: sweeps that never mix, damaged files, bad specs, huge sweeps -------------

import collections
import shutil
import signal
import socket
import threading
import time
import tracemalloc
from pathlib import Path

from fjr_fmu.app.sweep import command, engine
from fjr_fmu.app.sweep.engine import Progress
from fjr_fmu.app.sweep.record import sidecar
from fjr_fmu.app.sweep.rows import RowFile, done_runs, read_rows
from fjr_fmu.app.sweep.spec import SpecError, parse_vary, points

FINISHED = ["--stop-time", "0.01", "--vary", "plant.noise.seed=1:2"]


@pytest.fixture(scope="module")
def finished(system, tmp_path_factory):
    """A sweep of two runs, finished: its CSV and its settings record."""
    out = tmp_path_factory.mktemp("finished") / "done.csv"
    assert main(["sweep", str(system), *FINISHED, "--workers", "1", "-o", str(out)]) == 0
    return out


def copy_of(finished, folder: Path, name: str = "sweep.csv") -> Path:
    out = folder / name
    shutil.copyfile(finished, out)
    shutil.copyfile(sidecar(finished), sidecar(out))
    return out


def resume(system, out, *options) -> int:
    return main(["sweep", str(system), "-o", str(out), "--resume", *options])


@pytest.mark.slow
@pytest.mark.parametrize("options, fragment", [
    (["--stop-time", "0.02", "--vary", "plant.noise.seed=1:2"], "--stop-time: 0.01 there, 0.02 here"),
    (FINISHED + ["--set", "plant.payload.m=0.5"], "--set: none there, plant.payload.m=0.5 here"),
    (FINISHED + ["--parameter-set", "exp1"], "--parameter-set: the default there, exp1 here"),
    (FINISHED + ["--algorithm", "jacobi"], "--algorithm: gauss-seidel there, jacobi here"),
    (FINISHED + ["--step-size", "0.0005"], "--step-size: 0.001 there, 0.0005 here"),
])
def test_resume_of_another_sweeps_file_is_refused_naming_the_difference(
        system, finished, tmp_path, scratch, capsys, options, fragment):
    """Issue 23, item 3: the rows of two sweeps never mix. (Every point is
    done: without the check, --resume counted them and ended, exit 0.)"""
    out = copy_of(finished, tmp_path)
    before = out.read_bytes()
    assert resume(system, out, *options) == 2
    err = capsys.readouterr().err
    assert "is not this sweep's, its rows would mix" in err and fragment in err, err
    assert out.read_bytes() == before


def test_resume_of_the_same_sweep_on_another_system_is_refused(unpacked, finished, tmp_path,
                                                               scratch, capsys):
    folder = tmp_path / "other"
    shutil.copytree(unpacked, folder)
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text() + "\n")                 # one byte more: another system
    out = copy_of(finished, tmp_path)
    assert resume(folder, out, *FINISHED) == 2
    assert "the system (its sha256): " in capsys.readouterr().err


def test_resume_of_the_same_sweep_completes_it_and_may_extend_it(system, finished, tmp_path,
                                                                 scratch, capsys):
    out = copy_of(finished, tmp_path)
    # --stop-time 0.01 given, or the SSD's step size given as it is: the same settings
    assert resume(system, out, *FINISHED, "--step-size", "0.001") == 0
    assert "(2 of 2 runs; this time 0 run, 0 failed)" in capsys.readouterr().out


def test_a_file_without_its_settings_record_is_not_resumed(system, finished, tmp_path, scratch,
                                                          capsys):
    out = copy_of(finished, tmp_path)
    sidecar(out).unlink()
    assert resume(system, out, *FINISHED) == 2
    assert "it has no sweep.csv.json" in capsys.readouterr().err


def test_the_exists_hint_suggests_resume_only_for_this_sweeps_file(system, finished, tmp_path,
                                                                  scratch, capsys):
    out = copy_of(finished, tmp_path)
    base = ["sweep", str(system), "-o", str(out)]
    assert main(base + FINISHED) == 2
    assert f"{out} exists: --resume completes it, or remove it" in capsys.readouterr().err
    assert main(base + ["--stop-time", "0.5", "--vary", "plant.noise.seed=1:2"]) == 2
    err = capsys.readouterr().err
    assert "exists and is another sweep's (--stop-time: 0.01 there, 0.5 here)" in err
    assert "--resume" not in err


def test_a_sweep_writing_a_file_holds_it_against_a_second(system, finished, tmp_path, scratch,
                                                          capsys):
    out = copy_of(finished, tmp_path)
    first = RowFile.resume(out)              # a session at work on it (its lock)
    try:
        assert resume(system, out, *FINISHED) == 2
        assert "another sweep is writing it" in capsys.readouterr().err
    finally:
        first.close()
    with pytest.raises(FileExistsError):
        RowFile.create(out)                  # O_EXCL: never two new sweeps in one file


def test_the_output_is_claimed_before_the_set_up_and_left_to_no_one_after_a_failure(
        system, tmp_path, scratch, capsys, monkeypatch):
    out = tmp_path / "sweep.csv"
    seen = []

    def failing_set_up(args, varies):
        seen.append(out.exists())
        raise SpecError("the set-up failed")
    monkeypatch.setattr(command, "prepare", failing_set_up)
    assert main(["sweep", str(system), "-o", str(out), *FINISHED]) == 2
    assert seen == [True]                    # a second sweep to -o would have failed at once
    assert list(tmp_path.iterdir()) == [scratch]


class Silent:
    """A TCP listener that accepts connections and never says a word."""

    def __init__(self):
        self.socket = socket.create_server(("127.0.0.1", 0))
        self.address = f"tcp://127.0.0.1:{self.socket.getsockname()[1]}"
        self.held = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        with contextlib.suppress(OSError):
            while True:
                self.held.append(self.socket.accept()[0])

    def close(self):
        for s in self.held + [self.socket]:
            s.close()


@pytest.mark.slow
def test_a_scheduler_that_never_answers_times_out_and_leaves_no_file(system, tmp_path, scratch,
                                                                      capsys, monkeypatch):
    """Issue 23, items 8 and 3: dask's Client waited for the handshake for
    ever; a failed connection must not leave a header-only file."""
    monkeypatch.setattr(engine, "SCHEDULER_TIMEOUT", 1.0)
    out, silent = tmp_path / "sweep.csv", Silent()

    def waits_for_ever(signum, frame):
        raise AssertionError("the sweep still waits for the scheduler after 60 s")
    previous = signal.signal(signal.SIGALRM, waits_for_ever)
    signal.alarm(60)                         # set-up about 1 s, the timeout 1 s
    try:
        assert main(["sweep", str(system), "-o", str(out), *FINISHED,
                     "--scheduler", silent.address]) == 1
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        silent.close()
    err = capsys.readouterr().err
    assert f"--scheduler {silent.address}: no dask scheduler answered in 1 s" in err, err
    assert list(tmp_path.iterdir()) == [scratch]


# --- item 5: --resume on damaged files --------------------------------------------------

def _damaged(finished, folder: Path, tail: bytes) -> tuple[Path, bytes]:
    out = copy_of(finished, folder)
    whole = out.read_bytes()
    out.write_bytes(whole + tail)
    return out, whole


@pytest.mark.parametrize("tail", [
    "2,0.001,ok,é".encode()[:-1],            # cut inside a UTF-8 character
    b"3," + b"9" * 100_000,                    # an unfinished line of 100 kB (> 64 KiB)
    b"3,,,,,,,0," + b"x" * 70_000 + b",0.1\n" + b"4," + b"5" * 70_000,   # a long row, a long cut one
], ids=["utf8-cut", "long-cut", "long-row-then-cut"])
def test_resume_cuts_a_damaged_file_at_its_last_complete_line(system, finished, tmp_path,
                                                              scratch, capsys, tail):
    out, whole = _damaged(finished, tmp_path, tail)
    kept = whole + tail[:tail.rfind(b"\n") + 1]
    assert resume(system, out, *FINISHED) == 0, capsys.readouterr().err
    assert out.read_bytes() == kept            # nothing after the last complete line
    header, rows = read_rows(out)
    assert header[0] == "plant.noise.seed" and len(list(rows)) == whole.count(b"\n") - 1 + (
        tail.count(b"\n"))


def test_the_rows_of_a_file_cut_in_a_character_are_read(finished, tmp_path):
    out, _ = _damaged(finished, tmp_path, "7,é".encode()[:-1])
    header, _ = read_rows(out)
    done = done_runs(out, header, ("plant.noise.seed",))
    assert done == collections.Counter({("1",): 1, ("2",): 1})


# --- items 6 and 7: bad and huge --vary specs --------------------------------------------

@pytest.mark.parametrize("options, fragment", [
    (["--vary", "plant.payload.m=0.5,nan"], "'nan' is not a Real value"),
    (["--vary", "plant.payload.m=0.5,NaN"], "'NaN' is not a finite Real value"),
    (["--vary", "plant.payload.m=0.5,INF"], "'INF' is not a finite Real value"),
    (["--vary", "plant.payload.m=0.5,1e400"], "'1e400' is not a finite Real value"),
    (["--vary", "plant.noise.seed=1,2147483648"], "'2147483648' is not an Integer in [-2147483648, 2147483647]"),
    (["--vary", "plant.noise.seed=2147483640:2147483650"], "not an Integer in [-2147483648, 2147483647]"),
    (["--vary", "plant.payload.m=1:1:5"], "START = STOP gives one value 5 times"),
    (["--vary", "plant.payload.m=0:2:1"], "a COUNT of 1 gives START alone"),
    (["--vary", "plant.noise.seed=1_2,3"], "'1_2' is not an Integer value"),
    (["--vary", "plant.payload.m=-0.5,0.98"],
     "--vary plant.payload.m=-0.5 is refused: plant: payload.m = -0.5 is outside the allowed range"),
    (["--vary", "plant.noise.seed=-1:3"], "--vary plant.noise.seed=-1 is refused: plant: "),
    (["--vary", "plant.payload.m=uniform(-1,1)", "--samples", "3"],
     "--vary plant.payload.m=-1.0 is refused: plant: "),
    (["--vary", "plant.noise.seed=1:2", "--set", "plant.payload.m=60"],
     "the fixed settings (--parameter-set, --set) are refused: plant: "),
    (["--vary", "plant.noise.seed=1:100000000"],
     "the sweep has 100000000 runs, more than --max-runs 10000000 allows"),
    (["--vary", "plant.payload.m=0,1", "--samples", "20000000"], "more than --max-runs 10000000"),
    (["--vary", "plant.noise.seed=1:3", "--max-runs", "2"], "the sweep has 3 runs, more than --max-runs 2"),
])
def test_a_bad_or_huge_spec_is_refused_before_any_run(system, tmp_path, scratch, capsys, options,
                                                      fragment):
    """Issue 23, items 6 and 7: exit 2, one line, no file (today a failed
    row per run and exit 0, or minutes of building every point)."""
    out = tmp_path / "sweep.csv"
    start = time.perf_counter()
    code = main(["sweep", str(system), "--stop-time", "0.01", "-o", str(out)] + options)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert fragment in err, err
    assert list(tmp_path.iterdir()) == [scratch]
    assert time.perf_counter() - start < 30            # the set-up, about 1 s: no walk of the points


def test_a_refused_value_below_its_range_names_the_fmus_reason(system, tmp_path, scratch, capsys):
    out = tmp_path / "sweep.csv"
    assert main(["sweep", str(system), "--stop-time", "0.01", "-o", str(out),
                 "--vary", "plant.payload.m=-0.5,0.98"]) == 2
    assert "payload.m = -0.5 is outside the allowed range [0, 50]" in capsys.readouterr().err


def test_points_of_a_huge_grid_come_lazily():
    """A range is its ends and count: 10^12 x 10^12 points, the first
    ones at once, in a few kB (a tuple of every value took 790 MB for 10^7)."""
    tracemalloc.start()
    try:
        varies = [parse_vary("plant.noise.seed=1:1000000000000"),
                  parse_vary("plant.payload.m=0:1:1000000000001")]
        first = list(itertools.islice(points(varies, None, 0), 3))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert first == [("1", "0.0"), ("1", "1e-12"), ("1", "2e-12")]
    assert peak < 100_000
    seeds, masses = (v.values for v in varies)
    assert len(seeds) == 10 ** 12 and seeds[-1] == "1000000000000" and "999999999999" in seeds
    assert masses[-1] == "1.0" and "1e-12" in masses and "1.5e-12" not in masses
    assert "0" not in seeds and "01" not in seeds          # only the texts a run is given


def test_resume_skips_the_points_done_as_it_walks_counting_repeats():
    progress = Progress(6)
    done = collections.Counter({("2",): 1, ("3",): 2})          # draws may repeat a point
    todo = command._todo(iter([("1",), ("2",), ("3",), ("3",), ("3",), ("2",)]), done, progress)
    assert next(todo) == (0, ("1",)) and progress.skipped == 0   # nothing walked ahead
    assert list(todo) == [(4, ("3",)), (5, ("2",))]
    assert (progress.skipped, progress.done) == (3, 3)


def test_the_time_left_waits_for_rows_past_the_start(monkeypatch):
    # the first rows carry the cluster's start and the workers' first runs
    # (extraction, instantiation): no estimate until ESTIMATE_AFTER s of rows
    progress = Progress(100)
    progress.done = 1
    assert progress.time_left(50.0) == "time left: estimating"      # the first row, at 50 s
    progress.done = 10
    assert progress.time_left(51.0) == "time left: estimating"      # 1 s of rows: too soon
    progress.done = 21                                              # 20 runs in 2 s after the first
    assert progress.time_left(52.0) == "8 s left"                   # 10 runs/s, 79 runs to go
    progress.done = 100
    assert progress.time_left(53.0) == "0 s left"
