"""Faults during a run: an FMU error or exception, a diverging loop, a
signal, a crash. The run stops at the step that failed with component,
time and message; the results hold every step before it and say the run
was incomplete; FMUs are terminated and temporary folders removed (the
``scratch`` fixture checks that nothing is left); a results file under the
final name is always complete (issue 7, "Faults")."""

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.model.closedloop import Loop
from fjr_fmu.model.plant import PlantError
from fjr_fmu.cosim.results import load_csv
from fjr_fmu.model.scenarios import DEFAULT, SCENARIOS
from systems import parameter_set, trivial_ssd

# gain: y = k u = 1.5; integrator: u = 2 y + 1 = 4, x = 4 t exactly (Euler,
# constant input), so x passes a threshold in a step known in advance.
DOUBLE_PLUS_ONE = '<ssc:LinearTransformation factor="2" offset="1"/>'


def run_trivial(tmp_path, trivial_fmus, values, *options):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus,
                         [("gain", "y", "integrator", "u", DOUBLE_PLUS_ONE)],
                         bindings=parameter_set("faulty", values))
    out = tmp_path / "r.csv"
    code = main(["run", str(folder), "--step-size", "0.01", "--record", "integrator.x",
                 "-o", str(out), *options])
    return code, out


def assert_incomplete_after(out: Path, rows: int, t_last: float) -> str:
    """The file holds rows t_0 .. t_last, every one, then the marker; no
    .part is left. Returns the marker line."""
    lines = out.read_text().splitlines()
    assert lines[-1].startswith("# incomplete: "), lines[-1]
    _, data = load_csv(out)
    assert len(data) == rows and data[-1, 0] == pytest.approx(t_last, abs=1e-12)
    np.testing.assert_allclose(np.diff(data[:, 0]), data[1, 0] - data[0, 0], rtol=1e-9)
    assert not list(out.parent.glob(out.name + "*.part"))
    return lines[-1]


@pytest.mark.parametrize("values, rows, where, why", [
    # fmi2Error: x = 4 t exceeds x_max = 2.02 in the step from 0.50 s
    ({"x_max": 2.02}, 51, "(at doStep, t = 0.5 s)", "exceeds x_max = 2.02"),
    # an exception inside do_step (pythonfmu reports fmi2Fatal) in the step from 0.25 s
    ({"x_raise": 1.01}, 26, "(at doStep, t = 0.25 s)", "ran past x_raise"),
    # fmi2GetReal fails: x passes x_unreadable in the step from 0.25 s, read at 0.26 s
    ({"x_unreadable": 1.01}, 26, "(at reading outputs, t = 0.26 s)", "sensor unreadable"),
])
def test_an_fmu_fault_stops_the_run_and_keeps_the_results(trivial_fmus, tmp_path, scratch, capsys,
                                                         values, rows, where, why):
    code, out = run_trivial(tmp_path, trivial_fmus, values)
    assert code == 1
    marker = assert_incomplete_after(out, rows, (rows - 1) * 0.01)
    assert marker.startswith("# incomplete: integrator: ") and marker.endswith(where), marker
    assert why in marker and "failed with status" not in marker, marker
    assert f"error: {marker.removeprefix('# incomplete: ')}\n" in capsys.readouterr().err


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_any_failure_inside_the_run_marks_the_results_incomplete(trivial_fmus, tmp_path, scratch,
                                                                 capsys, monkeypatch, loop):
    # Not an FMU's error but a bug of ours (here: the step from k = 30
    # raises, in the compiled loop or in the Python one): the rows so far
    # are kept and the file says the run did not finish.
    from fjr_fmu.cosim import execution
    from fjr_fmu.cosim.compiled import CompiledSteps
    if loop == "python":
        monkeypatch.setattr(execution, "compiled_steps", lambda *args: None)
        step = execution.Execution.step

        def failing(self, k):
            if k == 30:
                raise RuntimeError("a bug in the master")
            step(self, k)
        monkeypatch.setattr(execution.Execution, "step", failing)
    else:
        steps = CompiledSteps.steps

        def failing(self, k_end, block):
            if self.stop.k == 30:
                raise RuntimeError("a bug in the master")
            return steps(self, min(k_end, 30), block)
        monkeypatch.setattr(CompiledSteps, "steps", failing)
    code, out = run_trivial(tmp_path, trivial_fmus, {})
    assert code == 1
    assert assert_incomplete_after(out, 31, 0.30) == "# incomplete: a bug in the master"
    assert "a bug in the master" in capsys.readouterr().err


def test_a_non_finite_output_is_caught_at_the_first_step_that_makes_it(trivial_fmus, tmp_path,
                                                                        scratch, capsys):
    # The trivial FMUs check nothing. With u = 1e308 the gain gives
    # y = 5e307, the integrator gets 2 y + 1 = 1e308 and adds 1e306 per
    # 0.01 s step: x overflows to inf at the step k that Python's own sum
    # says. The master must stop there, keeping the rows t_0 .. t_k-1.
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus,
                         [("gain", "y", "integrator", "u", DOUBLE_PLUS_ONE)])
    out = tmp_path / "r.csv"
    code = main(["run", str(folder), "--step-size", "0.01", "--stop-time", "3",
                 "--set", "gain.u=1e308", "--set", "integrator.x_max=INF",
                 "--set", "integrator.x_raise=INF", "--set", "integrator.x_unreadable=INF",
                 "--record", "integrator.x",
                 "-o", str(out)])
    assert code == 1
    x, k, u = 0.0, 0, 2 * 0.5 * 1e308 + 1
    while np.isfinite(x):
        x, k = x + u * 0.01, k + 1
    assert 100 < k < 300
    marker = assert_incomplete_after(out, k, (k - 1) * 0.01)
    assert marker.endswith(f"integrator: x = inf is not finite: the system diverged "
                           f"(at reading outputs, t = {k * 0.01:.9g} s)"), marker


def _first_diverging_step(kp: float) -> tuple[int, str]:
    """The in-process loop of the default scenario with gain kp: the step
    whose plant integration fails, and the plant's message."""
    sc = SCENARIOS[DEFAULT]
    loop = Loop(sc.replace(gains=dataclasses.replace(sc.gains, kp=kp)))
    for k in range(sc.steps):
        out = loop.sample()
        try:
            loop.step(out["tau"])
        except PlantError as e:
            return k, str(e)
    raise AssertionError(f"kp = {kp} did not diverge")


@pytest.mark.slow
def test_a_diverging_loop_is_reported_at_its_first_bad_step(system, tmp_path, scratch, capsys):
    # kp = 100 instead of 25: the closed loop is unstable and a motor speed
    # passes Integration.omega_max (1000 rad/s; the task peaks at 1.4 rad/s)
    # in half a second. The co-simulation equals the in-process loop step
    # for step, so it must stop at the same step with the same message.
    k, message = _first_diverging_step(100.0)
    assert 10 < k < 1000 and "the loop diverged" in message
    out = tmp_path / "r.csv"
    code = main(["run", str(system), "--stop-time", "1", "--set", "controller.gains.kp=100",
                 "-o", str(out)])
    assert code == 1
    marker = assert_incomplete_after(out, k + 1, k * 1e-3)
    # the FMU names the parameter as its variable: integration.omega_max
    assert marker == (f"# incomplete: plant: PlantError: "
                      f"{message.replace('Integration.omega_max', 'integration.omega_max')} "
                      f"(at doStep, t = {k * 1e-3:.9g} s)")


def test_a_results_file_under_its_final_name_is_always_complete(unpacked, tmp_path):
    # A crash (SIGKILL: no handler runs) mid-run: the previous results stay
    # as they were, the rows so far are in r.csv.<random>.part. A kill in the
    # middle of a write leaves the kernel's copy of it up to a page boundary
    # (Linux checks for a fatal signal between pages), so the last line may
    # be cut short; every line before it is whole, and load_csv drops it.
    out = tmp_path / "r.csv"
    out.write_text("previous results\n")
    env = dict(os.environ, TMPDIR=str(tmp_path))        # the crash leaves its extraction here
    proc = subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(unpacked), "-o", str(out),
                             "--stop-time", "30"],            # long enough never to end first
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    part = _wait_for(tmp_path, proc)
    proc.kill()
    proc.wait(timeout=60)
    assert out.read_text() == "previous results\n"
    text = part.read_text()
    lines = text.split("\n")
    columns, data = load_csv(part)
    assert len(data) > 100 and data.shape[1] == len(columns)
    assert len(data) == len(lines) - 2       # all but the header and what follows the last newline


@pytest.mark.parametrize("tail, rows", [("2,5", 2), ("2,5,6\n", 3), ("# incomplete: x\n", 2), ("", 2)])
def test_reading_results_drops_only_a_last_line_cut_short(tmp_path, tail, rows):
    path = tmp_path / "r.csv.part"
    path.write_text("time,a,b\n0,1,2\n1,3,4\n" + tail)
    columns, data = load_csv(path)
    assert columns == ["time", "a", "b"] and data.shape == (rows, 3)
    assert data[-1].tolist() == ([2.0, 5.0, 6.0] if rows == 3 else [1.0, 3.0, 4.0])


@pytest.mark.parametrize("extra", [0, 1], ids=["at-the-limit", "one-byte-over"])
def test_a_header_line_of_up_to_header_limit_bytes_is_read(tmp_path, extra):
    # HEADER_LIMIT is the longest header line load_csv reads, its newline
    # counted; columns of 999 bytes (csv's own field limit is 128 KiB)
    from fjr_fmu.cosim.results import HEADER_LIMIT
    size = HEADER_LIMIT + extra - len("time\n")         # of the ",name" parts
    names = [f"{i:04d}".ljust(999, "c") for i in range(size // 1000)]
    names.append("r" * (size - 1000 * len(names) - 1))
    header = ",".join(["time", *names]) + "\n"
    assert len(header) == HEADER_LIMIT + extra
    path = tmp_path / "r.csv"
    path.write_text(header + ",".join(["0"] * len(header.split(","))) + "\n")
    if extra:
        with pytest.raises(ValueError, match=f"first line longer than {HEADER_LIMIT} bytes"):
            load_csv(path)
    else:
        columns, data = load_csv(path)
        assert columns == ["time", *names] and data.shape == (1, 1 + len(names))


def _wait_for(folder: Path, proc, size: int = 200_000) -> Path:
    """The run's r.csv.<random>.part in ``folder`` once it holds ``size`` bytes."""
    deadline = time.time() + 120
    while time.time() < deadline:
        parts = list(folder.glob("r.csv.*.part"))
        if parts and parts[0].stat().st_size > size:
            return parts[0]
        assert proc.poll() is None, "the run ended before it could be interrupted"
        time.sleep(0.05)
    raise AssertionError("the run never started writing")


@pytest.mark.parametrize("signum", ["SIGTERM", "SIGINT"])
def test_an_interrupted_run_keeps_valid_results_and_cleans_up(unpacked, tmp_path, signum):
    out = tmp_path / "r.csv"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    ssp = tmp_path / "system.ssp"
    shutil.make_archive(str(ssp.with_suffix("")), "zip", unpacked)
    shutil.move(str(ssp.with_suffix(".zip")), ssp)
    # 30 s of simulated time: the 3 s task runs in about 0.1 s, often over
    # before the poll below sees the .part file grow
    proc = subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(ssp), "-o", str(out),
                             "--stop-time", "30"],
                            env=dict(os.environ, TMPDIR=str(scratch)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = _wait_for(tmp_path, proc)
    proc.send_signal(getattr(signal, signum))
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "interrupted" in stderr and "Traceback" not in stderr
    lines = out.read_text().splitlines()
    assert lines[-1] == "# incomplete: interrupted"
    _, data = load_csv(out)
    assert 10 < len(data) < 30001
    np.testing.assert_allclose(np.diff(data[:, 0]), 1e-3, rtol=1e-9)      # every step kept
    assert not part.exists()
    assert not list(scratch.iterdir()), "extraction folders left behind"


def test_a_results_write_that_fails_is_an_error_not_a_silent_gap(tmp_path, monkeypatch):
    # /dev/full fails every write with ENOSPC, as a full disk does; the
    # writer thread's failure must reach the run.
    from fjr_fmu.cosim import results
    observer = results.CSVObserver("/dev/full", ["time", "x"])     # written through
    observer.rows(np.zeros((3, 2)))
    with pytest.raises(OSError, match="cannot write results to .*No space left"):
        for _ in range(10):                     # the failure shows at a later call
            time.sleep(0.05)
            observer.rows(np.zeros((3, 2)))
    with pytest.raises(OSError):
        observer.close()


@pytest.mark.parametrize("call", ["setReal", "getReal"])
def test_a_failed_initial_value_transfer_names_the_component_that_failed(
        tmp_path, trivial_fmus, monkeypatch, capsys, call):
    # gain -> integrator: the transfer gets gain.y, then gets and sets
    # integrator.u; the integrator's call fails (as fmpy reports an
    # fmi2Error): the error names the integrator, not the first component
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    real = getattr(FMU2Slave, call)

    def failing(self, *args):
        if self.instanceName == "integrator":
            raise FMICallException(f"fmi2{call[0].upper()}{call[1:]}", 3)
        return real(self, *args)
    monkeypatch.setattr(FMU2Slave, call, failing)
    code, out = run_trivial(tmp_path, trivial_fmus, {})
    err = capsys.readouterr().err
    assert code == 1 and not out.exists()
    assert "error: integrator: " in err and "gain" not in err, err
    assert "(at initial value transfer, t = 0 s)" in err, err
