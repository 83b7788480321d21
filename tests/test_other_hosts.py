"""The FMUs in hosts that are not our master (issue 15): fmpy's own loops,
a host that passes nothing through initialisation, DefaultExperiment,
errors with logging off, serialised states a host may hand back."""

import dataclasses
import pickle
import random
import subprocess
import sys
import urllib.parse
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fmu_host import Instance
from fjr_fmu.model import arm as model
from fjr_fmu.cosim.fmu import callbacks_logging_to
from fjr_fmu.model.parameters import Robot, Sampling, Task, Wall
from fjr_fmu.model.scenarios import SCENARIOS
from fjr_fmu.app.system import parameter_values
from fjr_fmu.fmu.components import LOOP
from fjr_fmu.fmu.declaration import connections
from fjr_fmu.app.summary import robot_summary
from systems import cosim

H = Sampling().h
COMPONENTS = {d.name: d.identifier for d in LOOP}
NAMES = list(COMPONENTS.values())
PEAK_SPEED = 0.4 / 1.5 * 315 / 128          # max |P_d'| of the task (as test_cosim)


class Built(dict):
    """The three FMUs of one flavour (pythonfmu or standalone C), by identifier."""
    flavour: str


@pytest.fixture(scope="module", params=["pythonfmu", "standalone"])
def fmus(request, tmp_path_factory):
    system = request.getfixturevalue("system" if request.param == "pythonfmu"
                                     else "standalone_system")
    out = tmp_path_factory.mktemp("fmus_from_ssp")
    with zipfile.ZipFile(system) as z:
        z.extractall(out)
    built = Built({name: out / "resources" / f"{name}.fmu" for name in NAMES})
    built.flavour = request.param
    return built


def _pythonfmu_only(fmus, why: str) -> None:
    if fmus.flavour != "pythonfmu":
        pytest.skip(f"the pythonfmu flavour's: {why}")


def _bound(system, name, tmp_path):
    """Our own Jacobi bound (test_cosim.test_jacobi_stays_stable): the
    Gauss-Seidel error plus 2 h max|P_d'|, the lag of one more delay."""
    columns, data = cosim(system, name, tmp_path)
    return robot_summary(columns, data)["max |P_d - P| (m)"] + 2 * H * PEAK_SPEED


def _check_run(columns, data, bound, scenario):
    assert len(data) == round(Task().duration / H) + 1
    assert np.all(np.isfinite(data))
    summary = robot_summary(columns, data)
    assert summary["max |P_d - P| (m)"] <= bound
    if SCENARIOS[scenario].setup.wall.model != "none":
        assert summary["min f (N)"] > 0


# --- fmpy's simulate_ssp ------------------------------------------------------------

class _Parameter:
    def __init__(self, name, value):
        self.name, self.value = name, value


class _ParameterSet:                          # what simulate_ssp reads of an ssv:ParameterSet
    def __init__(self, scenario):
        self.parameters = [_Parameter(f"{component}.{name}", value)
                           for component, values in parameter_values(SCENARIOS[scenario]).items()
                           for name, value in values.items()]


@pytest.mark.slow
@pytest.mark.parametrize("flavour", ["system", "standalone_system"])
@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
def test_fmpy_simulate_ssp_runs_the_task(flavour, scenario, tmp_path, monkeypatch, request):
    system = request.getfixturevalue(flavour)
    # simulate_ssp starts every connector at 0.0, passes no value through
    # initialisation and its first doStep, and never applies the SSP's
    # bindings: exp2 is the FMUs' defaults, exp1 goes in as its parameter
    # set. Its set_value knows no Strings (estimation.mode, wall.model):
    # those three lines are added here, the loop is fmpy's own.
    import fmpy.ssp.simulation as sim
    plain = sim.set_value

    def set_value(component, name, value):
        if component.variables[name].type == "String":
            component.fmu.setString([component.variables[name].valueReference], [value])
        else:
            plain(component, name, value)
    monkeypatch.setattr(sim, "set_value", set_value)
    result = sim.simulate_ssp(str(system), stop_time=Task().duration, step_size=H,
                              parameter_set=_ParameterSet(scenario))
    columns = list(result.dtype.names)
    data = np.column_stack([result[c] for c in columns])
    _check_run(columns, data[: round(Task().duration / H) + 1], _bound(system, scenario, tmp_path),
               scenario)


# --- a plain Jacobi loop of fmpy FMU2Slaves -----------------------------------------

def _slave(path, name):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    return fmu, {v.name: v for v in md.modelVariables}, md


def _initialise_with_no_transfer(slaves, scenario, logs=None):
    """instantiate, setupExperiment, the parameter set, enter and exit
    initialisation with no input passed. Logging off."""
    values = parameter_values(SCENARIOS[scenario])
    for component, (fmu, variables, md) in slaves.items():
        if logs is None:
            fmu.instantiate(loggingOn=False)
        else:
            fmu.instantiate(loggingOn=False, callbacks=callbacks_logging_to(logs))
        fmu.setupExperiment(startTime=0.0)
        for name, value in values[component].items():
            vr = [variables[name].valueReference]
            {"Real": fmu.setReal, "Integer": fmu.setInteger, "String": fmu.setString}[
                variables[name].type](vr, [value])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
def test_a_plain_fmpy_jacobi_loop_runs_the_task(system, fmus, scenario, tmp_path):
    # instantiate, setupExperiment, the parameter set, enter and exit
    # initialisation with no input passed; then per step: get every
    # output, set every input, doStep every FMU. Logging off.
    slaves = {c: _slave(fmus[i], c) for c, i in COMPONENTS.items()}
    _initialise_with_no_transfer(slaves, scenario)
    recorded = [("controller", "P_d"), ("controller", "f_d"), ("controller", "tau[1]"),
                ("controller", "tau[2]"), ("plant", "y"), ("plant", "yd"), ("plant", "f")]
    get = {c: (lambda n, c=c: slaves[c][0].getReal([slaves[c][1][n].valueReference])[0])
           for c in slaves}
    rows = []
    steps = round(Task().duration / H)
    for k in range(steps + 1):
        rows.append([k * H] + [get[c](n) for c, n in recorded])
        if k == steps:
            break
        feed = [(b, inp, get[a](out)) for a, out, b, inp in connections(LOOP)]
        for b, inp, value in feed:
            slaves[b][0].setReal([slaves[b][1][inp].valueReference], [value])
        for fmu, _, _ in slaves.values():
            fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    for fmu, _, _ in slaves.values():
        fmu.terminate()
        fmu.freeInstance()
    columns = ["time"] + [f"{c}.{n}" for c, n in recorded]
    _check_run(columns, np.array(rows), _bound(system, scenario, tmp_path), scenario)


# --- initialisation from the parameters alone -----------------------------------------

def _inputs(md):
    return [v for v in md.modelVariables if v.causality == "input"]


def _rest_at_A():
    robot, wall, task = Robot(), Wall(), Task()
    q0 = model.inverse_kinematics(robot, wall.x_w, task.y_A)
    tau = model.J(robot, q0[None])[0].T @ wall.n * task.f0     # K (qm - q) = J^T n f0 at rest
    return q0, tau


def test_with_every_input_at_zero_the_samplers_start_from_their_hold_values(fmus):
    q0, tau = _rest_at_A()
    expected = {"FjrController": {"tau[1]": tau[0], "tau[2]": tau[1], "v[1]": 0.0, "v[2]": 0.0,
                                  "P_d": Task().y_A, "f_d": Task().f0, "S_p": 0.0, "e_f": 0.0},
                "FjrEstimator": {"q_hat[1]": q0[0], "q_hat[2]": q0[1], "qd_hat[1]": 0.0,
                                 "qdd_hat[2]": 0.0, "f_hat": Task().f0, "fd_hat": 0.0}}
    for name, want in expected.items():
        inst = Instance(fmus[name])
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.set({v.name: 0.0 for v in _inputs(inst.md)})
        inst.fmu.exitInitializationMode()
        got = dict(zip(want, inst.get(list(want))))
        inst.step()                   # every input still 0.0: the first step holds them
        held = dict(zip(want, inst.get(list(want))))
        inst.free()
        for key in want:              # IK and J from the model module: 1e-12 of rounding
            assert got[key] == pytest.approx(want[key], abs=1e-12), (name, key)
            assert held[key] == got[key], (name, key)


def test_every_input_starts_at_the_rest_state_at_A(fmus):
    q0, tau = _rest_at_A()
    expected = {"tau[1]": tau[0], "tau[2]": tau[1], "q_meas[1]": q0[0], "q_meas[2]": q0[1],
                "q_hat[1]": q0[0], "q_hat[2]": q0[1], "qd_hat[1]": 0.0, "qd_meas[2]": 0.0,
                "f_meas": Task().f0, "fd_hat": 0.0, "v[1]": 0.0}
    for name in NAMES:
        md = read_model_description(str(fmus[name]))
        for v in _inputs(md):
            if v.name in expected:
                assert float(v.start) == pytest.approx(expected[v.name], abs=1e-12), (name, v.name)


@pytest.mark.parametrize("name, variable", [("FjrController", "q_hat"), ("FjrEstimator", "q_meas")])
def test_a_stretched_arm_at_a_step_is_fmi2_error_naming_the_input(fmus, name, variable):
    logs = []
    inst = Instance(fmus[name], logs=logs).initialize()
    inst.step()
    inst.set({f"{variable}[1]": 0.0, f"{variable}[2]": 0.0})
    with pytest.raises(FMICallException) as e:
        inst.step()
    assert e.value.status == 3
    assert any(f"input {variable}[1], {variable}[2] = 0.0, 0.0 rad" in m and "unconnected" in m
               for _, m in logs), logs
    inst.free()


def test_inputs_at_zero_after_the_first_step_are_refused(fmus):
    logs = []
    inst = Instance(fmus["FjrController"], logs=logs)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set({v.name: 0.0 for v in _inputs(inst.md)})
    inst.fmu.exitInitializationMode()
    inst.step()                                    # held: the host passes values after it
    with pytest.raises(FMICallException):
        inst.step()                                # still nothing passed: unconnected
    assert any("is q_hat unconnected" in m for _, m in logs)
    inst.free()


# --- DefaultExperiment ----------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_default_experiment_is_the_task_at_the_sample_time(fmus, name):
    with zipfile.ZipFile(fmus[name]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    experiment = root.find("DefaultExperiment")
    assert experiment is not None
    assert float(experiment.get("startTime")) == 0.0
    assert float(experiment.get("stopTime")) == Task().duration == 3.0
    assert float(experiment.get("stepSize")) == Sampling().h == 0.001
    tags = [c.tag for c in root]                    # FMI 2.0 order: before ModelVariables
    assert tags.index("DefaultExperiment") < tags.index("ModelVariables")


# --- errors reach the log with logging off ------------------------------------------

@pytest.mark.parametrize("name, parameter, value, fragment", [
    ("FjrPlant", "robot.l1", -1.0, "robot.l1 = -1.0 is outside the allowed range (0, inf)"),
    ("FjrController", "gains.kp", 0.0, "gains.kp = 0.0 is outside the allowed range (0, 1e+76]"),
    ("FjrEstimator", "sampling.h", 2.0, "sampling.h = 2.0 is outside the allowed range (0, 1]"),
])
def test_errors_reach_the_logger_with_logging_off_naming_the_fmu_variable(
        fmus, name, parameter, value, fragment):
    md = read_model_description(str(fmus[name]))
    fmu, variables, _ = _slave(fmus[name], "quiet")
    logs = []
    fmu.instantiate(loggingOn=False, callbacks=callbacks_logging_to(logs))
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([variables[parameter].valueReference], [value])
    with pytest.raises(FMICallException) as e:
        fmu.exitInitializationMode()
    assert e.value.status == 3
    assert [m for s, m in logs if s == 3 and fragment in m], logs
    assert not [m for s, m in logs if s < 3], "logging off: only errors"
    fmu.freeInstance()
    assert md.guid


# --- serialised states -------------------------------------------------------------

class _Canary:
    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):                     # unpickling this creates the file
        return open, (self.path, "w")


def _blobs(fmus):
    """A serialised state of each FMU after 50 steps."""
    blobs = {}
    for name in NAMES:
        inst = Instance(fmus[name]).initialize()
        for _ in range(50):
            inst.step()
        state = inst.fmu.getFMUstate()
        blobs[name] = inst.fmu.serializeFMUstate(state)
        inst.fmu.freeFMUstate(state)
        inst.free()
    return blobs


def _mutations(blob, others, canary, rng):
    """500 states this FMU must refuse: flipped bits, cut, extended, another
    FMU's, a pickle that would write the canary."""
    yield pickle.dumps(_Canary(canary))
    yield pickle.dumps({"values": _Canary(canary)}, protocol=2)
    for other in others:
        yield other
        yield other[:len(blob)]
    while True:
        kind = rng.randrange(3)
        if kind == 0:
            bad = bytearray(blob)
            for _ in range(rng.randint(1, 4)):
                bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
            yield bytes(bad)
        elif kind == 1:
            yield blob[:rng.randrange(len(blob))]
        else:
            yield blob + bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))


@pytest.mark.parametrize("name", NAMES)
def test_mutated_states_are_refused_and_a_valid_one_still_taken(fmus, name, tmp_path):
    blobs = _blobs(fmus)
    canary = tmp_path / "canary"
    logs = []
    inst = Instance(fmus[name], logs=logs).initialize()
    rng = random.Random(15)
    mutations = _mutations(blobs[name], [b for n, b in blobs.items() if n != name], canary, rng)
    for i in range(500):
        bad = next(mutations)
        before = len(logs)
        with pytest.raises(FMICallException) as e:
            inst.fmu.deSerializeFMUstate(bad)
        assert e.value.status == 3, i                          # fmi2Error, not fmi2Fatal
        assert [m for s, m in logs[before:] if s == 3 and "serialised FMU state failed" in m], i
    assert not canary.exists()
    # the instance goes on: a valid state is taken and continues as the original
    outputs = [v.name for v in inst.md.modelVariables if v.causality == "output"]
    reference = Instance(fmus[name]).initialize()
    for _ in range(60):
        reference.step()
    expected = reference.get(outputs)
    reference.free()
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blobs[name]))
    inst.k = 50
    for _ in range(10):
        inst.step()
    assert inst.get(outputs) == expected
    inst.free()


def test_a_serialised_state_continues_as_the_saved_one_after_a_gain_change(fmus):
    # gains.kp set after a step and before the state is saved: the next step
    # packs the new gains, restored from memory or from bytes alike.
    inst = Instance(fmus["FjrController"]).initialize()
    for _ in range(20):
        inst.step()
    inst.set({"gains.kp": 30.0})
    state = inst.fmu.getFMUstate()
    blob = inst.fmu.serializeFMUstate(state)

    def run():
        inst.k = 20
        rows = []
        for _ in range(20):
            inst.step()
            rows.append(inst.get(["tau[1]", "tau[2]", "S_p"]))
        return rows
    from_memory = run()
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
    from_bytes = run()
    inst.fmu.setFMUstate(state)
    assert from_bytes == from_memory == run()
    inst.fmu.freeFMUstate(state)
    inst.free()


def test_a_freed_state_or_another_fmus_is_refused_and_the_instance_goes_on(fmus):
    logs = []
    plant = Instance(fmus["FjrPlant"], name="plant", logs=logs).initialize()
    controller = Instance(fmus["FjrController"], name="controller").initialize()
    foreign = controller.fmu.getFMUstate()
    with pytest.raises(FMICallException) as e:
        plant.fmu.setFMUstate(foreign)
    assert e.value.status == 3
    state = plant.fmu.getFMUstate()
    plant.fmu.freeFMUstate(state)
    for _ in range(3):                           # refused again and again, never a crash
        with pytest.raises(FMICallException):
            plant.fmu.setFMUstate(state)
    assert sum("not a live FMU state of this instance" in m for _, m in logs) == 4
    good = plant.fmu.getFMUstate()
    y = plant.get(["y"])
    plant.step()
    plant.fmu.setFMUstate(good)
    assert plant.get(["y"]) == y
    controller.fmu.freeFMUstate(foreign)
    plant.fmu.freeFMUstate(good)
    plant.free()
    controller.free()


def _controller_and_its_state():
    """An initialised controller run in this process, its serialised
    state and that state's fields by name."""
    from fjr_fmu.fmu import build
    from fjr_fmu.fmu import state
    cls = build.slave_classes()["FjrController"]
    inst = cls(instance_name="fit", resources=None)
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    snapshot = inst._get_fmu_state()
    good = cls._fmu_state_to_bytes(snapshot)
    fields = state.decode(good, "FjrController", snapshot["guid"])
    return cls, inst, snapshot["guid"], good, {n: v for n, (_, v) in fields.items()}


def _resigned(body: bytes) -> bytes:
    """A serialised state's body with its checksum (SHA-256) recomputed."""
    from fjr_fmu.fmu import state
    return body + state.hashlib.sha256(body).digest()


def _refused_saying(cls, inst, data, fragment, stage="reading a serialised FMU state"):
    """fmi2SetFMUstate of ``data`` (bytes as fmi2DeSerializeFMUstate gets
    them, or a live state) fails (fmi2Error), logging which step failed and why."""
    snapshot = cls._fmu_state_from_bytes(data) if isinstance(data, bytes) else data
    inst.log_queue.clear()
    inst._set_fmu_state(snapshot)
    assert inst.values["status"] == 3, fragment
    message = inst.log_queue[-1].msg
    assert message.startswith(f"fit: {stage} failed: ") and fragment in message, (fragment, message)
    if isinstance(data, bytes):
        assert snapshot.snapshot is None


def test_the_state_format_refuses_well_formed_states_that_do_not_fit():
    # A re-signed state (the checksum recomputed) gets past the checksum:
    # the fields themselves are checked against the instance.
    from fjr_fmu.fmu import state
    cls, inst, guid, good, items = _controller_and_its_state()

    def signed(items, fmu="FjrController", guid=guid):
        return state.encode(fmu, guid, items)
    cases = {
        "a state of FjrPlant": signed(items, fmu="FjrPlant"),
        "with GUID {x}": signed(items, guid="{x}"),
        "field k is missing": signed({n: v for n, v in items.items() if n != "k"}),
        "field values.reals has shape (3,)": signed({**items, "values.reals": np.zeros(3)}),
        "field t0 is a str": signed({**items, "t0": "0"}),
        "unexpected fields ['evil']": signed({**items, "evil": 1}),
        "model.kernel.state has shape (2,)": signed({**items, "model.kernel.state": np.zeros(2)}),
        "format version 3": _resigned(good[:8] + b"\x03\x00" + good[10:-32]),
        "format version 1": _resigned(good[:8] + b"\x01\x00" + good[10:-32]),  # had numpy generators
    }
    for fragment, data in cases.items():
        _refused_saying(cls, inst, data, fragment)
    inst._set_fmu_state(cls._fmu_state_from_bytes(good))
    assert inst.values["status"] == 0
    assert dataclasses.is_dataclass(inst.group("gains"))


def test_a_state_that_is_no_fjr_state_or_has_more_or_fewer_fields_is_refused_saying_so():
    # What a host that hands back the wrong bytes reads in the log: which
    # check failed, not only that one did.
    from fjr_fmu.fmu import state
    cls, inst, guid, good, items = _controller_and_its_state()
    body = good[:-32]

    model = sorted(n for n in items if n.startswith("model."))
    header = "not an fjr-cosim FMU state (no FJRSTATE header)"
    cases = [
        (b"", header),
        (state.MAGIC + b"\x02\x00", header),                 # the header, but shorter than a checksum
        (b"x" * len(good), header),                           # as long as a state, another format
        (_resigned(body + b"\0\0\0"), "3 bytes after the last field"),
        (_resigned(state.MAGIC + b"\x02"), "truncated: the format version needs 2 bytes at offset 8"),
        (state.encode("FjrController", guid, {n: v for n, v in items.items() if n != model[0]}),
         f"fields do not match this FMU's state: missing {[model[0]]}, unexpected []"),
        (state.encode("FjrController", guid, {**items, "model.evil": 1.0}),
         "fields do not match this FMU's state: missing [], unexpected ['model.evil']"),
    ]
    for data, fragment in cases:
        _refused_saying(cls, inst, data, fragment)
    # a live state of another FMU (the shim refuses its handle before Python sees it)
    from fjr_fmu.fmu import build
    plant = build.slave_classes()["FjrPlant"](instance_name="other", resources=None)
    _refused_saying(cls, inst, plant._get_fmu_state(), "not a state of this FMU",
                    stage="restoring an FMU state")
    inst._set_fmu_state(cls._fmu_state_from_bytes(good))
    assert inst.values["status"] == 0                           # and the instance still takes its own


# --- a C host: what its machine and its paths are -------------------------------------

def _c_host_run(c_host, fmu, folder, uri, env, steps=3):
    md = read_model_description(str(fmu))
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    outputs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output"][:3]
    binary = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    return subprocess.run([str(c_host), str(binary), uri(folder / "resources"), md.guid,
                           str(steps), repr(H)] + outputs,
                          capture_output=True, text=True, env=env, timeout=300)


def test_a_python3_without_numpy_gets_null_and_one_logged_line(fmus, c_host, tmp_path):
    _pythonfmu_only(fmus, "the standalone FMUs run no python3")
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    python3 = bare / "bin" / "python3"
    assert subprocess.run([str(python3), "-c", "import numpy"], capture_output=True).returncode
    done = _c_host_run(c_host, fmus["FjrPlant"], tmp_path / "fmu", lambda p: p.as_uri(),
                       {"PATH": str(python3.parent)})
    assert done.returncode == 3 and "instantiate failed" in done.stderr, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if "numpy" in line]
    assert len(lines) == 1, done.stderr
    assert f"{python3} (Python 3." in lines[0]
    assert "cannot import numpy" in lines[0] and f"'{python3} -m pip install numpy'" in lines[0]
    assert lines[0].startswith("[c_host 3]")                 # fmi2Error, logging on or off


AWKWARD = "t%25x=1 #y?z ä"                    # %, =, #, ?, a space and a non-ASCII letter


@pytest.mark.parametrize("form", ["file:///", "file:/", "file://localhost/"])
def test_resource_uris_are_decoded_with_awkward_characters(fmus, c_host, tmp_path, form):
    # pythonfmu alone strips only file:// and decodes only %20: this
    # crashed fmi2Instantiate (SIGSEGV) for the last two forms and for any
    # other escape.
    folder = tmp_path / AWKWARD
    folder.mkdir()
    env = {"PATH": str(Path(sys.executable).parent), "TMPDIR": str(folder)}
    done = _c_host_run(c_host, fmus["FjrPlant"], folder / "fmu",
                       lambda p: form + urllib.parse.quote(str(p).lstrip("/")), env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(done.stdout.splitlines()) == 3 and "host: done" in done.stderr


@pytest.mark.parametrize("uri, fragment", [
    ("http://example.invalid/resources", "is not a local file URI"),
    ("file:///tmp/a%2", "has a % not followed by two hex digits"),
    ("file:///tmp/%FF", "is not UTF-8 once decoded"),
    ("-", "(NULL) is missing"),                                  # the C host passes NULL
])
def test_a_resource_uri_the_fmu_cannot_use_is_null_and_a_logged_line(fmus, c_host, tmp_path,
                                                                      uri, fragment):
    _pythonfmu_only(fmus, "the standalone FMUs read no resources")
    env = {"PATH": str(Path(sys.executable).parent)}
    done = _c_host_run(c_host, fmus["FjrPlant"], tmp_path / "fmu", lambda p: uri, env)
    assert done.returncode == 3
    assert fragment in done.stderr and "[c_host 3]" in done.stderr, done.stderr


def test_the_fmus_run_time_needs_no_scipy(fmus, tmp_path):
    # Each FMU through a run (the plant with no torque, so it lifts off the
    # wall: the event location runs) in a fresh process; no scipy module
    # may be loaded by then.
    script = f"""
import sys
from fmpy import simulate_fmu
assert not [m for m in sys.modules if m.startswith("scipy")]
for name in {NAMES!r}:
    start = {{"tau[1]": 0.0, "tau[2]": 0.0}} if name == "FjrPlant" else {{}}
    r = simulate_fmu(str({str(fmus["FjrPlant"].parent)!r}) + "/" + name + ".fmu", stop_time=0.2,
                     step_size={H!r}, output_interval={H!r}, start_values=start)
    if name == "FjrPlant":
        print("contact", r["contact"][0], r["contact"][-1])
print("scipy", sorted(m for m in sys.modules if m.split(".")[0] == "scipy"))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "contact 1.0 0.0" in done.stdout                # it did lift off
    assert "scipy []" in done.stdout


# --- the standards, not our master's habits (n x h steps, any first-step order) -------

@pytest.mark.parametrize("name", NAMES)
def test_fmpy_simulate_fmu_with_no_arguments_runs_each_fmu(fmus, name):
    # fmpy caps a run at 1000 steps: it may pick a step that is a whole
    # multiple of sampling.h, which a sampler takes as that many samples
    result = fmpy_simulate(fmus[name])
    assert len(result) >= 2
    for column in result.dtype.names[1:]:
        assert np.all(np.isfinite(result[column])), column


def fmpy_simulate(path, **kwargs):
    from fmpy import simulate_fmu
    return simulate_fmu(str(path), **kwargs)


@pytest.mark.parametrize("n", [2, 5, 40])
@pytest.mark.parametrize("name", ["FjrEstimator", "FjrController"])
def test_a_step_of_n_sample_times_is_n_samples_with_the_inputs_held(fmus, name, n):
    inputs = {"FjrEstimator": lambda j: {"q_meas[1]": -1.08 + 1e-3 * np.sin(j), "v[1]": 0.1 * j,
                                        "f_meas": 1 + 0.01 * j},
              "FjrController": lambda j: {"q_hat[1]": -1.08 + 1e-4 * j, "f_meas": 1 + 0.005 * j}}[name]
    parameters = {"estimation.mode": "lqe"} if name == "FjrEstimator" else {}
    outputs = [v.name for v in next(d for d in LOOP if d.identifier == name).outputs]
    one = Instance(fmus[name], parameters=parameters).initialize()
    many = Instance(fmus[name], parameters=parameters).initialize()
    for j in range(4):                       # 4 communication steps of n samples
        for inst in (one, many):
            inst.set(inputs(j))
        for _ in range(n):
            one.step()
        many.fmu.doStep(currentCommunicationPoint=j * n * H, communicationStepSize=n * H)
        assert many.get(outputs) == one.get(outputs), j      # bit for bit
    one.free()
    many.free()


@pytest.mark.parametrize("name", ["FjrEstimator", "FjrController"])
def test_a_step_that_is_no_whole_multiple_of_the_sample_time_is_refused(fmus, name):
    logs = []
    inst = Instance(fmus[name], logs=logs).initialize()
    with pytest.raises(FMICallException, match="status 3"):
        inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=2.5 * H)
    assert any("step size 0.0025 s differs from the sample time sampling.h = 0.001 s" in m
               for _, m in logs), logs
    inst.free()


@pytest.mark.parametrize("flavour", ["system", "standalone_system"])
def test_fmpy_simulate_ssp_at_steps_of_several_samples_runs_the_closed_loop(flavour, request,
                                                                           monkeypatch):
    # simulate_ssp's default step, 0.01 s, is 10 samples: the FMUs take it.
    # The loop is then a 100 Hz one (the controller sees the plant every
    # 10 ms): it diverges after about 0.5 s, which is the physics of a
    # 1 kHz design run at 100 Hz, not a refusal. At 2 ms it tracks the task
    # within a few mm (the two samples' lag at the task's 0.66 m/s peak).
    import fmpy.ssp.simulation as sim
    plain = sim.set_value

    def set_value(component, name, value):          # simulate_ssp knows no Strings
        if component.variables[name].type == "String":
            component.fmu.setString([component.variables[name].valueReference], [value])
        else:
            plain(component, name, value)
    monkeypatch.setattr(sim, "set_value", set_value)
    ssp = str(request.getfixturevalue(flavour))
    coarse = sim.simulate_ssp(ssp, stop_time=0.4, step_size=0.01)
    assert len(coarse) >= 40
    assert all(np.all(np.isfinite(coarse[c])) for c in coarse.dtype.names[1:])
    fine = sim.simulate_ssp(ssp, stop_time=1.0, step_size=0.002)
    assert np.max(np.abs(fine["controller.P_d"] - fine["plant.y"])) < 5e-3


ORDERS = [("estimator", "controller", "plant"), ("estimator", "plant", "controller"),
          ("controller", "estimator", "plant"), ("controller", "plant", "estimator"),
          ("plant", "estimator", "controller"), ("plant", "controller", "estimator")]


@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
@pytest.mark.parametrize("order", ORDERS, ids="-".join)
def test_gauss_seidel_in_any_order_with_no_initial_transfer_runs(fmus, scenario, order):
    # a host that passes no value through initialisation and steps the FMUs
    # one after the other, each getting what the ones before it just gave:
    # at t0 some inputs hold values and others their start or 0.0
    slaves = {c: _slave(fmus[COMPONENTS[c]], c) for c in order}
    logs = []
    _initialise_with_no_transfer(slaves, scenario, logs)
    feeds = connections(LOOP)
    steps = 300
    for k in range(steps):
        for component in order:
            fmu, variables, _ = slaves[component]
            for a, out, b, inp in feeds:
                if b == component:
                    src = slaves[a]
                    value = src[0].getReal([src[1][out].valueReference])[0]
                    fmu.setReal([variables[inp].valueReference], [value])
            fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    plant, controller = slaves["plant"], slaves["controller"]
    y = plant[0].getReal([plant[1]["y"].valueReference])[0]
    P_d = controller[0].getReal([controller[1]["P_d"].valueReference])[0]
    assert not [m for s, m in logs if s >= 3], logs
    # the loop tracks: the lag of an order against the notes' (one sample,
    # 1 ms at the task's 0.66 m/s peak) and a first step from the start
    # values are a few mm at most
    assert abs(P_d - y) < 5e-3
    for fmu, _, _ in slaves.values():
        fmu.terminate()
        fmu.freeInstance()


def test_a_host_without_the_shim_reading_or_setting_a_boolean_gets_an_error_and_goes_on():
    # The FMUs have no Boolean variable. A host that loads pythonfmu's
    # library itself (the win64 binaries) reaches the slave's getter and
    # setter: an error logged naming the reference and the status variable
    # at 3, never pythonfmu's fmi2Fatal of a getter or setter that raises.
    cls, inst, _, _, _ = _controller_and_its_state()
    real = inst.values.vr["gains.Kd_p"]
    inst.log_queue.clear()
    assert inst.get_boolean([real, real]) == [False, False]
    assert inst.values["status"] == 3
    assert inst.log_queue[-1].msg == (f"fit: reading variables failed: no Boolean variable has "
                                      f"the value reference {real}, {real}")
    inst.values["status"] = 0
    inst.set_boolean([real], [True])
    assert inst.values["status"] == 3
    assert inst.log_queue[-1].msg == (f"fit: setting variables failed: no Boolean variable has "
                                      f"the value reference {real}")
    assert inst.group("gains").Kd_p == 1050.0                  # unchanged: the default
