"""The FMUs' fast path (fast.h): the C shim serves fmi2GetReal, fmi2SetReal
of inputs and fmi2DoStep from the compiled step, and Python takes every
step the C declines. It must change nothing but the speed."""

import sys

import numpy as np
import pytest

from fmu_host import Instance
from fjr_fmu.fmu.build import source_hash
from fjr_fmu.model.sensors import BLOCK
from systems import cosim

H = 1e-3


def _fmu_module(name: str):
    """A module of the package copy the FMUs of this build carry (loaded
    into this process by the first instance)."""
    return sys.modules[f"fjr_fmu_{source_hash()}.{name}"]


@pytest.fixture
def python_steps(system, monkeypatch):
    """Counts, per FMU class, the steps Python takes (Component._step)."""
    _run(system, "exp1", 0.002)                  # loads the FMUs' package
    component = _fmu_module("fmu.fmi").Component
    counts = {}
    step = component._step

    def counted(self, t, h):
        counts[type(self).__name__] = counts.get(type(self).__name__, 0) + 1
        return step(self, t, h)
    monkeypatch.setattr(component, "_step", counted)
    return counts


def _run(ssp, scenario, stop):
    return cosim(ssp, scenario, stop_time=stop)[1]


def test_after_the_first_step_the_shim_takes_the_steps(system, python_steps):
    steps = 1200                                # crosses one block of noise draws
    _run(system, "exp2", steps * H)
    # The first step is Python's in each FMU (it arms the fast path; the
    # estimator's first sample starts the Kalman filters). The plant's
    # compiled step draws each new block of noise itself (noise.c): the
    # first block is drawn at initialisation, one sample per step after it,
    # the second by the C at step 1000. exp2 presses the wall throughout:
    # no contact event sends a step to Python.
    assert steps > BLOCK
    assert python_steps == {"FjrEstimator": 1, "FjrController": 1, "FjrPlant": 1}


@pytest.mark.parametrize("scenario", ["exp2", "exp1-payload", "free"])
def test_the_fast_path_gives_the_python_steps_bit_for_bit(system, scenario, monkeypatch):
    # The C step calls the kernels the Python steps call, in the same order,
    # and spells out the rest (sensors, end effector) in the same order of
    # operations: nothing may differ, not even in the last bit.
    fast = _run(system, scenario, 0.6)
    monkeypatch.setattr(_fmu_module("fmu.fmi").Component, "_arm", lambda self: None)
    np.testing.assert_array_equal(_run(system, scenario, 0.6), fast)


def _lift_off_and_back(fmus):
    """The plant FMU pulled off the wall, then pushed back: a lift-off and
    an impact (contact 1 -> 0 -> 1)."""
    p = Instance(fmus["FjrPlant"]).initialize()
    hold = p.get(("tau[1]", "tau[2]"))
    rows = []
    for k in range(600):
        d = 3.0 if k < 150 else -3.0
        p.set({"tau[1]": hold[0] + d, "tau[2]": hold[1] + d})
        p.step()
        rows.append(p.get(("q[1]", "q[2]", "qd[1]", "qd[2]", "f", "contact", "q_meas[1]")))
    p.free()
    return np.array(rows)


def test_contact_events_are_taken_in_c_and_agree_bit_for_bit(fmus, python_steps, monkeypatch):
    fast = _lift_off_and_back(fmus)
    contact = fast[:, 5]
    assert contact[0] == 1 and contact[-1] == 1 and (contact == 0).any()
    assert int(np.count_nonzero(np.diff(contact))) == 2
    # Python takes only the first step: the steps with a contact event in
    # them are the C's too (the 601 noise samples fit in the first block)
    assert python_steps["FjrPlant"] == 1
    monkeypatch.setattr(_fmu_module("fmu.fmi").Component, "_arm", lambda self: None)
    np.testing.assert_array_equal(_lift_off_and_back(fmus), fast)


def _controller_run(fmus, change_at=None, steps=40):
    c = Instance(fmus["FjrController"]).initialize()
    rows = []
    for k in range(steps):
        if k == change_at:
            c.set({"gains.kp": 35.0, "gains.Kd_f": 90.0})
        c.set({"q_hat[1]": -1.08 + 1e-4 * k, "f_meas": 1.0 + 0.01 * k})
        c.step()
        rows.append(c.get(("tau[1]", "tau[2]", "S_p", "S_f")))
    c.free()
    return np.array(rows)


@pytest.fixture(scope="module")
def fmus(system, tmp_path_factory):
    import zipfile
    out = tmp_path_factory.mktemp("fast_fmus")
    with zipfile.ZipFile(system) as z:
        names = [n for n in z.namelist() if n.endswith(".fmu")]
        z.extractall(out, names)
    return {n.rsplit("/", 1)[-1][:-4]: out / n for n in names}


def test_a_gain_set_between_fast_steps_reaches_the_controller(fmus, system, monkeypatch):
    changed = _controller_run(fmus, change_at=20)
    unchanged = _controller_run(fmus)
    np.testing.assert_array_equal(changed[:20], unchanged[:20])
    assert np.abs(changed[21:] - unchanged[21:]).max() > 1e-3       # the new gains act
    monkeypatch.setattr(_fmu_module("fmu.fmi").Component, "_arm", lambda self: None)
    np.testing.assert_array_equal(_controller_run(fmus, change_at=20), changed)


def test_an_output_read_between_fast_steps_is_the_step_just_taken(fmus):
    # The shim answers fmi2GetReal from the values the C step wrote; an
    # input set in C is what the next step reads.
    p = Instance(fmus["FjrPlant"]).initialize()
    p.step()
    seen = []
    for k in range(5):
        p.set({"tau[1]": 2.0 * k, "tau[2]": -1.0})
        p.step()
        seen.append(p.get(("tau[1]", "qmd[1]")))
    p.free()
    assert [s[0] for s in seen] == [0.0, 2.0, 4.0, 6.0, 8.0]
    assert len({s[1] for s in seen}) == 5                 # the motor answers every new torque


def _apart(system, tmp_path, identifier="FjrPlant", logs=None, probe=None):
    """FjrPlant instantiated by fmpy through the binary ``identifier`` with
    the resources in a folder of their own: the resource location is no
    way to the binary; ``probe(fmu)`` after the steps."""
    import zipfile
    from ctypes import byref

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CoSimulation

    from fjr_fmu.cosim.fmu import callbacks_logging_to
    fmu_path = tmp_path / "FjrPlant.fmu"
    with zipfile.ZipFile(system) as z:
        fmu_path.write_bytes(z.read("resources/FjrPlant.fmu"))
    with zipfile.ZipFile(fmu_path) as z:
        z.extractall(tmp_path / "unzip")
    (tmp_path / "apart").mkdir()
    (tmp_path / "unzip" / "resources").rename(tmp_path / "apart" / "resources")
    md = read_model_description(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(tmp_path / "unzip"),
                    modelIdentifier=identifier, instanceName="apart")
    fmu.callbacks = callbacks_logging_to(logs if logs is not None else [])
    fmu.component = fmu.fmi2Instantiate(b"apart", fmi2CoSimulation, md.guid.encode(),
                                        (tmp_path / "apart" / "resources").as_uri().encode(),
                                        byref(fmu.callbacks), False, True)
    assert fmu.component is not None
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(50):
        fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    if probe is not None:
        probe(fmu)
    fmu.terminate()
    fmu.freeInstance()


def test_the_instantiating_shim_takes_the_fast_path_wherever_its_binary_is(system, python_steps,
                                                                           tmp_path):
    # The shim takes its instance's fjr_fast_t by thread, not by a path
    # derived from the resource location: Python takes only the first step.
    _apart(system, tmp_path)
    assert python_steps == {"FjrPlant": 1}


def test_a_host_that_bypasses_the_shim_is_told_every_step_runs_in_python(system, python_steps,
                                                                         tmp_path):
    logs = []
    _apart(system, tmp_path, "FjrPlant_pythonfmu", logs)
    assert python_steps == {"FjrPlant": 50}
    assert [m for s, m in logs if s == 1 and "every step runs in Python" in m], logs


def test_without_the_shim_a_wrong_read_is_an_error_logged_and_no_made_up_value(
        system, python_steps, tmp_path):
    # pythonfmu's library alone (as the win64 binaries are): its status is
    # fmi2OK whatever the slave does short of raising (which it answers
    # with fmi2Fatal and an unstable interpreter), so the error is in the
    # log and the status variable, and the Reals read are NaN, not zeros
    logs, seen = [], {}

    def probe(fmu):
        from fmpy import read_model_description
        vr = {v.name: v.valueReference
              for v in read_model_description(fmu.unzipDirectory).modelVariables}
        seen["real"] = fmu.getReal([99999, vr["q[1]"]])
        seen["status"] = fmu.getInteger([vr["status"]])
        seen["integer"] = fmu.getInteger([vr["q[1]"]])
    _apart(system, tmp_path, "FjrPlant_pythonfmu", logs, probe)
    assert np.isnan(seen["real"]).all() and seen["status"] == [3] and seen["integer"] == [0]
    assert [m for s, m in logs if s == 3 and "no Real variable has the value reference 99999" in m]
    assert [m for s, m in logs if s == 3 and "no Integer variable has the value reference" in m]
