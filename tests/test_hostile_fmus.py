"""FMUs that do what no FMU should inside a step (issue 23, items 4 and
10): return fmi2Pending, never return, exit the process, crash it. Each
is tests/c_fmu/decay.c compiled with -DMISBEHAVE=<statement>: its fourth
step (from t = 0.03 s at h = 0.01 s) runs the statement. ``fjr-cosim run``
runs in a child process, as a user runs it."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from fjr_fmu.cosim.ssp_xml import NS

HERE = Path(__file__).parent
SRC = HERE.parent / "src"


def decay_variant(work: Path, statement: str) -> Path:
    """Decay.fmu whose fourth doStep runs ``statement``."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("the hostile FMU tests need a C compiler (cc)")
    work.mkdir(parents=True, exist_ok=True)
    library = work / "Decay.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-Wno-unused-parameter",
                    f"-DMISBEHAVE={statement}", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(HERE / "c_fmu" / "decay.c"), "-o", str(library)], check=True)
    fmu = work / "Decay.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(HERE / "c_fmu" / "modelDescription.xml", "modelDescription.xml")
        z.write(library, "binaries/linux64/Decay.so")
    return fmu


def decay_system(folder: Path, fmu: Path) -> Path:
    """A system of one Decay component, 1 s at 0.01 s steps."""
    (folder / "resources").mkdir(parents=True)
    shutil.copy(fmu, folder / "resources" / "Decay.fmu")
    (folder / "SystemStructure.ssd").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?><ssd:SystemStructureDescription '
        f'xmlns:ssd="{NS["ssd"]}" xmlns:ssc="{NS["ssc"]}" version="1.0" name="hostile">'
        f'<ssd:System name="s"><ssd:Elements><ssd:Component name="decay" '
        f'source="resources/Decay.fmu"><ssd:Connectors>'
        f'<ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>'
        f'</ssd:Connectors></ssd:Component></ssd:Elements></ssd:System>'
        f'<ssd:DefaultExperiment startTime="0" stopTime="1"/></ssd:SystemStructureDescription>')
    return folder


def start_run(tmp_path: Path, statement: str, *options: str) -> tuple[subprocess.Popen, Path]:
    """``fjr-cosim run`` of the system of the Decay variant, started; its
    results file (not written yet)."""
    system = decay_system(tmp_path / "system", decay_variant(tmp_path / "build", statement))
    out = tmp_path / "results.csv"
    env = dict(os.environ, PYTHONPATH=str(SRC), FJR_NO_CACHE="1")
    child = subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(system), "-o", str(out),
                              "--step-size", "0.01", *options], env=env, cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return child, out


class Rows:
    """An observer that counts rows."""

    def __init__(self):
        self.count = 0

    def rows(self, block):
        self.count += len(block)


def rows(path: Path) -> list[str]:
    return [line for line in path.read_text().splitlines() if line and not line.startswith("#")][1:]


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_fmi2pending_is_named_not_an_illegal_return_code(tmp_path, loop, monkeypatch):
    from fjr_fmu.cosim.execution import Execution
    from fjr_fmu.cosim.errors import MasterError
    from fjr_fmu.cosim.ssp_read import load
    system = decay_system(tmp_path / "system", decay_variant(tmp_path / "build", "return fmi2Pending"))
    config = load(system)
    execution = Execution(config, step_size=0.01, loop=loop, cache=False)
    try:
        with pytest.raises(MasterError) as e:
            execution.run(Rows())
    finally:
        execution.close()
        config.close()
    assert str(e.value).startswith("decay: fmi2DoStep returned fmi2Pending (the FMU would finish "
                                   "the step asynchronously"), e.value
    assert str(e.value).endswith(" and logged nothing (at doStep, t = 0.03 s)"), e.value
    assert "illegal" not in str(e.value), e.value


def wait_for_the_run(child: subprocess.Popen, out: Path, seconds: float = 30) -> None:
    """Until the run has begun (its .part file is there) and some more:
    the step that misbehaves comes microseconds after."""
    deadline = time.monotonic() + seconds
    while not list(out.parent.glob(f"{out.name}.*.part")):
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline, "the run did not begin"
        time.sleep(0.05)
    time.sleep(0.5)


def finished(child: subprocess.Popen, seconds: float) -> tuple[int, str]:
    try:
        _, err = child.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        child.kill()
        child.communicate()
        pytest.fail(f"the run did not end within {seconds} s")
    return child.returncode, err


def kept_rows(out: Path, why: str) -> None:
    """The results are the rows before the fourth step (t = 0, 0.01, 0.02,
    0.03), marked incomplete for ``why``."""
    text = out.read_text()
    assert [float(r.split(",")[0]) for r in rows(out)] == [0, 0.01, 0.02, 0.03], text
    assert text.splitlines()[-1].startswith("# incomplete: ") and why in text.splitlines()[-1], text


HANG = "for (;;) pause()"


@pytest.mark.slow
def test_a_second_ctrl_c_ends_a_run_whose_step_never_returns(tmp_path):
    child, out = start_run(tmp_path, HANG)
    wait_for_the_run(child, out)
    child.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert child.poll() is None          # the first asks the run to stop after the step
    child.send_signal(signal.SIGINT)
    code, err = finished(child, 10)
    assert code == 130, err
    assert "a second Ctrl-C: ending at once" in err, err
    kept_rows(out, "a second Ctrl-C")


@pytest.mark.slow
def test_sigterm_ends_a_run_whose_step_never_returns_after_the_grace(tmp_path):
    from fjr_fmu.app.guard import GRACE
    child, out = start_run(tmp_path, HANG)
    wait_for_the_run(child, out)
    began = time.monotonic()
    child.send_signal(signal.SIGTERM)
    code, err = finished(child, GRACE + 10)
    assert code == 130 and time.monotonic() - began >= GRACE, err
    kept_rows(out, "SIGTERM")


@pytest.mark.slow
def test_an_fmu_that_exits_in_a_step_fails_the_run_and_replaces_no_file_silently(tmp_path):
    (tmp_path / "results.csv").write_text("time,decay.x\n0,1\n")       # an earlier run's
    child, out = start_run(tmp_path, "exit(0)")
    code, err = finished(child, 60)
    assert code == 70, err
    assert "error: component 'decay' ended the process (exit) in the step from t = 0.03 s" in err, err
    kept_rows(out, "an FMU ended the process (exit)")


def test_an_fmu_that_crashes_leaves_a_line_naming_component_and_time(tmp_path):
    child, out = start_run(tmp_path, "*(volatile int *)0 = 0")
    code, err = finished(child, 60)
    # the null write is a SIGSEGV (a compiler may make it a trap: SIGILL)
    assert code in (-signal.SIGSEGV, -signal.SIGILL), (code, err)
    assert "error: component 'decay' crashed (SIG" in err and "the step from t = 0.03 s" in err, err


PYTHON_LOOP = """
import sys
from pathlib import Path
from fjr_fmu.app.guard import RunGuard
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.ssp_read import load

class Rows:
    def rows(self, block):
        pass

execution = Execution(load(Path(sys.argv[1])), step_size=0.01, loop="python", cache=False)
guard = RunGuard(lambda line: print(line, file=sys.stderr))
kept = lambda why: print(f"kept {len(execution.rows_so_far())} rows: {why}", file=sys.stderr)
with guard.watching(execution, kept):
    execution.run(Rows())
"""


@pytest.mark.parametrize("statement, code, said", [
    ("exit(0)", 70, "component 'decay' ended the process (exit) in the step from t = 0.03 s"),
    ("*(volatile int *)0 = 0", -signal.SIGSEGV, "component 'decay' crashed (SIGSEGV"),
])
def test_the_python_loop_names_component_and_time_too(tmp_path, statement, code, said):
    system = decay_system(tmp_path / "system", decay_variant(tmp_path / "build", statement))
    child = subprocess.run([sys.executable, "-c", PYTHON_LOOP, str(system)], capture_output=True,
                           text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(SRC)))
    assert child.returncode in (code, -signal.SIGILL if code < 0 else code), child.stderr
    assert said.partition(" (")[0] in child.stderr and "t = 0.03 s" in child.stderr, child.stderr
    if code == 70:
        assert "kept 4 rows: an FMU ended the process (exit)" in child.stderr, child.stderr
