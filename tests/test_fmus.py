"""The three FMUs: compliance, behaviour a host relies on, other hosts.

Every test here runs on both flavours, the pythonfmu FMUs and the
standalone C ones (``fmus.flavour``): they are one component to a host."""

import dataclasses
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmu_host import Instance
from fjr_fmu.fmu.build import build_all, source_hash
from fjr_fmu.fmu.standalone import build_all_standalone
from fjr_fmu.model.closedloop import simulate
from fjr_fmu.model.controller import Controller
from fjr_fmu.model.estimator import make_estimator
from fjr_fmu.fmu.components import BY_NAME, LOOP
from fjr_fmu.fmu.lifecycle import ComponentError, check_own_code
from fjr_fmu.model.scenarios import SCENARIOS
from fjr_fmu.app.system import parameter_values
from fjr_fmu.model.sensors import Measurement
from fjr_fmu.cosim.ssp_read import load

NAMES = ["FjrPlant", "FjrEstimator", "FjrController"]
COMPONENT = {d.identifier: d.name for d in LOOP}
H = 1e-3


BUILDERS = {"pythonfmu": build_all, "standalone": build_all_standalone}


class Built(dict):
    """The three FMUs of one flavour, by model identifier."""
    flavour: str


SYSTEMS = {"pythonfmu": "system", "standalone": "standalone_system"}


@pytest.fixture(scope="session", params=list(BUILDERS))
def fmus(request):
    """The FMUs of the session's build of a flavour (beside its system.ssp)."""
    ssp = request.getfixturevalue(SYSTEMS[request.param])
    built = Built({name: ssp.parent / f"{name}.fmu" for name in NAMES})
    built.flavour = request.param
    return built


def _md_root(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# --- compliance -------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validation_reports_nothing(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_is_valid_against_the_fmi2_xsd(fmus, name):
    from lxml import etree
    import fmpy
    xsd = Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    with zipfile.ZipFile(fmus[name]) as z:
        doc = etree.fromstring(z.read("modelDescription.xml"))
    assert schema.validate(doc), schema.error_log


@pytest.mark.parametrize("name", NAMES)
def test_model_structure_lists_real_dependencies(fmus, name):
    root = _md_root(fmus[name])
    variables = list(root.find("ModelVariables"))
    outputs = {str(i + 1) for i, v in enumerate(variables) if v.get("causality") == "output"}
    inputs = {str(i + 1) for i, v in enumerate(variables) if v.get("causality") == "input"}
    listed = root.find("ModelStructure/Outputs")
    assert {u.get("index") for u in listed} == outputs
    # No output depends directly on an input: no algebraic loop in the closed loop.
    assert all(u.get("dependencies") == "" for u in listed)
    initial = root.find("ModelStructure/InitialUnknowns")
    assert {u.get("index") for u in initial} == outputs
    deps = {d for u in initial for d in u.get("dependencies").split()}
    index = {v.get("name"): str(i + 1) for i, v in enumerate(variables)}
    # the estimator's start estimate is its first sample's, which has no last v
    ignored = (inputs if name == "FjrPlant" else
               {index["v[1]"], index["v[2]"]} if name == "FjrEstimator" else set())
    assert deps == inputs - ignored


@pytest.mark.parametrize("name", NAMES)
def test_start_outputs_depend_on_the_inputs_initial_unknowns_list_and_no_other(fmus, name):
    """A host may order its initial transfers by InitialUnknowns (our master
    does): an input left out must leave every start output as it was; each
    one listed must move some output, in one estimation mode at least (the
    list is one for all parameter values: the LQE reads no motor angle)."""
    md = read_model_description(str(fmus[name]))
    listed = {d.name for u in md.initialUnknowns for d in u.dependencies}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    moving = set()
    for mode in ("transform", "lqe") if name == "FjrEstimator" else (None,):
        parameters = {"estimation.mode": mode} if mode else {}
        inst = Instance(fmus[name], parameters=parameters)
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.set(parameters)
        baseline = inst.get(outputs)
        for v in (v for v in md.modelVariables if v.causality == "input"):
            start, = inst.get([v.name])          # the FMU's own (the XML has 16 digits)
            inst.set({v.name: start + 1e-2 * (1 + abs(start))})   # well beyond round-off
            if inst.get(outputs) != baseline:
                moving.add(v.name)
            inst.set({v.name: start})
            assert inst.get(outputs) == baseline, v.name
        inst.fmu.exitInitializationMode()
        inst.free()
    assert moving == listed


@pytest.mark.parametrize("name", NAMES)
def test_every_parameter_starts_at_the_parameter_module_default(fmus, name):
    md = read_model_description(str(fmus[name]))
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    # each group's dataclass defaults (not a scenario's values)
    component = COMPONENT[name]
    groups = {g: SCENARIOS["exp1"].group(g, component) for g, _ in BY_NAME[component].groups}
    expected = {f"{g}.{f.name}": f.default for g, obj in groups.items()
                for f in dataclasses.fields(obj)}
    assert set(starts) == set(expected)
    for key, value in expected.items():
        if isinstance(value, str):
            assert starts[key] == value, key
        else:   # pythonfmu writes 16 significant digits
            assert float(starts[key]) == pytest.approx(value, rel=1e-15, abs=0), key


@pytest.mark.parametrize("name", NAMES)
def test_reals_carry_units_defined_in_unit_definitions(fmus, name):
    root = _md_root(fmus[name])
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    used = {sv.find("Real").get("unit") for sv in root.iter("ScalarVariable")
            if sv.find("Real") is not None and sv.find("Real").get("unit")}
    assert used and used <= defined
    units = {sv.get("name"): sv.find("Real").get("unit") for sv in root.iter("ScalarVariable")
             if sv.find("Real") is not None}
    assert units["robot.l1"] == "m" and units["robot.k1"] == "N m/rad"
    signal, unit = {"FjrPlant": ("tau[1]", "N m"), "FjrEstimator": ("qddd_hat[1]", "rad/s3"),
                    "FjrController": ("S_f", "N/s")}[name]
    assert units[signal] == unit


@pytest.mark.slow
def test_builds_are_reproducible(fmus, tmp_path):
    again = {p.stem: p for p in BUILDERS[fmus.flavour](tmp_path)}
    for name in NAMES:
        assert again[name].read_bytes() == fmus[name].read_bytes(), name


@pytest.mark.parametrize("name", NAMES)
def test_each_fmu_carries_the_code_it_runs(fmus, name, tmp_path):
    with zipfile.ZipFile(fmus[name]) as z:
        names = z.namelist()
    if fmus.flavour == "standalone":            # its binaries and nothing to interpret
        assert "modelDescription.xml" in names and f"binaries/linux64/{name}.so" in names
        assert set(names) <= {"modelDescription.xml", f"binaries/linux64/{name}.so",
                              f"binaries/win64/{name}.dll"}, names
        return
    vendored = f"resources/fjr_fmu_{source_hash()}/"
    assert vendored + "model/plant.py" in names and vendored + "fmu/fmi.py" in names
    assert not any(n.startswith((vendored + "app/", vendored + "cosim/")) for n in names)
    assert f"binaries/linux64/{name}.so" in names and f"binaries/linux64/{name}_pythonfmu.so" in names
    # the compiled kernels once, where the carried package loads them (native.SHIPPED):
    # no other shared library of the source tree (a developer's build) rides along
    libraries = [n for n in names if n.endswith((".so", ".dll")) and n.startswith("resources/")]
    assert libraries == [vendored + "native/fjr_kernels.so"], libraries
    with zipfile.ZipFile(fmus[name]) as z:
        z.extractall(tmp_path)
    check_own_code(f"fjr_fmu_{source_hash()}", str(tmp_path / "resources"))
    with pytest.raises(ComponentError, match="runs the package 'fjr_fmu', but carries fjr_fmu_"):
        check_own_code("fjr_fmu", str(tmp_path / "resources"))      # an installed copy


@pytest.mark.parametrize("name", NAMES)
def test_the_default_experiment_is_the_default_scenarios_task_at_its_sample_time(fmus, name):
    # what a host that honours DefaultExperiment runs (exp2: 3 s at h = 1 ms)
    from fjr_fmu.model.scenarios import DEFAULT, SCENARIOS
    experiment = _md_root(fmus[name]).find("DefaultExperiment")
    assert experiment is not None
    assert {k: float(v) for k, v in experiment.attrib.items()} == {
        "startTime": 0.0, "stopTime": SCENARIOS[DEFAULT].setup.task.duration,
        "stepSize": SCENARIOS[DEFAULT].sampling.h}


# --- standalone and behaviour -------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_standalone_three_seconds_with_input_start_values(fmus, name):
    result = simulate_fmu(str(fmus[name]), stop_time=3.0, step_size=H, output_interval=H)
    assert len(result) == 3001
    for column in result.dtype.names[1:]:
        assert np.all(np.isfinite(result[column])), column
    if name == "FjrPlant":      # the input start value holds the arm at rest at A
        np.testing.assert_allclose(result["y"], -0.2, atol=1e-12)
        np.testing.assert_allclose(result["f"], 1.0, atol=1e-9)


def _run(instance, steps, inputs=None, outputs=("q[1]", "q[2]", "f", "q_meas[1]")):
    rows = []
    for k in range(steps):
        if inputs:
            instance.set(inputs(k))
        instance.step()
        rows.append(instance.get(outputs))
    return np.array(rows)


def _push(k):
    return {"tau[1]": 0.5 + 2.0 * np.sin(0.01 * k), "tau[2]": -0.1}


# Inputs that move each FMU away from its start, and outputs that show it.
DRIVE = {
    "FjrPlant": (_push, ("q[1]", "q[2]", "f", "q_meas[1]")),
    "FjrEstimator": (lambda k: {"q_meas[1]": -1.08 + 1e-3 * np.sin(k), "qd_meas[1]": 0.01 * k,
                                "f_meas": 1 + 0.01 * k, "v[1]": 0.1 * k},
                     ("q_hat[1]", "qddd_hat[2]", "fd_hat")),
    "FjrController": (lambda k: {"q_hat[1]": -1.08 + 1e-4 * k, "qd_hat[2]": 0.01 * np.cos(k),
                                 "f_meas": 1 + 0.005 * k},
                      ("tau[1]", "tau[2]", "S_p", "S_f")),
}
LQE = {"FjrEstimator": {"estimation.mode": "lqe"}}


# a parameter of each FMU and two values of it (the controller's is tunable)
OTHER_VALUE = {"FjrPlant": ("noise.seed", 3, 4), "FjrEstimator": ("estimation.q_f1", 0.1, 10.0),
               "FjrController": ("gains.kp", 30.0, 40.0)}


@pytest.mark.parametrize("name", NAMES)
def test_runs_from_a_restored_state_equal_fresh_instances_whatever_ran_before(fmus, name):
    """A sweep's worker restores its instances to their state as
    instantiated before each run, and the FMU builds its model from a copy
    of the last one built for the same parameters: a run must not see what
    the runs before it did to their models (steps, a gain changed while
    running) nor the model of other parameters."""
    inputs, outputs = DRIVE[name]
    parameter, one, other = OTHER_VALUE[name]

    def run(inst, value, mid_run=None):
        inst.k = 0
        inst.parameters = {parameter: value}
        inst.initialize()
        first = _run(inst, 100, inputs, outputs)
        if mid_run is not None:
            inst.set({parameter: mid_run})
        return np.vstack([first, _run(inst, 100, lambda k: inputs(k + 100), outputs)])
    fresh = {}
    for value in (one, other):
        inst = Instance(fmus[name])
        fresh[value] = run(inst, value)
        inst.free()
    inst = Instance(fmus[name])
    instantiated = inst.fmu.getFMUstate()
    tunable = name == "FjrController"
    # the same parameters 4 times (the model is built, built with a twin,
    # then copied twice), others, the first again
    for value, mid_run in [(one, None), (one, 50.0 if tunable else None), (one, None),
                           (one, None), (other, None), (one, None)]:
        inst.fmu.setFMUstate(instantiated)
        got = run(inst, value, mid_run)
        if mid_run is None:
            np.testing.assert_array_equal(got, fresh[value])
        else:
            np.testing.assert_array_equal(got[:100], fresh[value][:100])
            assert not np.array_equal(got[100:], fresh[value][100:])
    assert not np.array_equal(fresh[one], fresh[other])
    inst.fmu.freeFMUstate(instantiated)
    inst.free()


@pytest.mark.parametrize("name", NAMES)
def test_reset_gives_a_fresh_run_that_reproduces_the_first(fmus, name):
    inputs, outputs = DRIVE[name]
    inst = Instance(fmus[name], parameters=LQE.get(name, {})).initialize()
    first = _run(inst, 200, inputs, outputs)
    inst.fmu.reset()
    inst.k = 0
    inst.initialize()
    np.testing.assert_array_equal(_run(inst, 200, inputs, outputs), first)
    inst.free()


@pytest.mark.parametrize("name", NAMES)
def test_the_state_saved_as_instantiated_gives_a_fresh_run_as_reset_does(fmus, name):
    """The sweep's reset (Execution.reset with fresh states): fmi2SetFMUstate
    of the state fmi2GetFMUstate gave right after instantiation, then other
    parameters, equals a fresh instance with those parameters."""
    inputs, outputs = DRIVE[name]
    parameter, first, last = START[name][0]
    inst = Instance(fmus[name])
    fresh = inst.fmu.getFMUstate()
    inst.parameters = {parameter: first}
    inst.initialize()
    _run(inst, 100, inputs, outputs)
    inst.fmu.setFMUstate(fresh)
    inst.k, inst.parameters = 0, {parameter: last}
    again = _run(inst.initialize(), 200, inputs, outputs)
    new = Instance(fmus[name], name="new", parameters={parameter: last}).initialize()
    np.testing.assert_array_equal(again, _run(new, 200, inputs, outputs))
    inst.fmu.freeFMUstate(fresh)
    inst.free()
    new.free()


# A parameter and an input each FMU's start outputs depend on (the plant's
# do not depend on its inputs), their values at a first read and at the end.
START = {
    "FjrPlant": (("noise.seed", 7, 3), ("tau[1]", 0.0, 0.5), ("q_meas[1]", "q_meas[2]")),
    "FjrEstimator": (("estimation.mode", "transform", "lqe"), ("q_meas[1]", -1.0, -1.1), ("q_hat[1]", "qdd_hat[1]")),
    "FjrController": (("gains.kp", 30.0, 40.0), ("q_hat[1]", -1.0, -1.1), ("tau[1]", "tau[2]")),
}


@pytest.mark.parametrize("name", NAMES)
def test_outputs_read_in_initialisation_follow_the_values_and_leave_no_trace(fmus, name):
    """Start outputs are computed again only when a value they use changed
    (fmi.Component._initialise): reads must follow every change, and a
    host that read them before the last change gets the run of one that
    never read."""
    (parameter, first, last), (put, before, after), shown = START[name]
    inputs, outputs = DRIVE[name]

    def started(reads: bool):
        inst = Instance(fmus[name])
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        seen = []
        if reads:
            inst.set({parameter: first, put: before})
            seen.append(inst.get(shown))
            inst.set({parameter: last})
            seen.append(inst.get(shown))
        inst.set({parameter: last, put: after})
        seen.append(inst.get(shown))
        inst.fmu.exitInitializationMode()
        return inst, seen
    quiet, (unread,) = started(reads=False)
    busy, (at_first, at_last, at_end) = started(reads=True)
    assert at_first != at_last, "a read missed a parameter change"
    if name != "FjrPlant":
        assert at_last != at_end, "a read missed an input change"
    assert at_end == unread
    np.testing.assert_array_equal(_run(busy, 50, inputs, outputs), _run(quiet, 50, inputs, outputs))
    busy.free()
    quiet.free()


@pytest.mark.parametrize("name", NAMES)
def test_state_save_and_restore_is_bit_identical(fmus, name):
    inputs, outputs = DRIVE[name]
    parameters = LQE.get(name, {})
    inst = Instance(fmus[name], parameters=parameters).initialize()
    _run(inst, 100, inputs, outputs)
    state = inst.fmu.getFMUstate()
    blob = inst.fmu.serializeFMUstate(state)
    k_saved = inst.k
    ahead = _run(inst, 100, lambda k: inputs(k + k_saved), outputs)
    inst.fmu.setFMUstate(state)
    inst.k = k_saved
    np.testing.assert_array_equal(_run(inst, 100, lambda k: inputs(k + k_saved), outputs), ahead)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
    inst.k = k_saved
    np.testing.assert_array_equal(_run(inst, 100, lambda k: inputs(k + k_saved), outputs), ahead)
    inst.fmu.freeFMUstate(state)
    inst.free()


def test_instances_in_one_process_are_independent(fmus):
    solo = Instance(fmus["FjrPlant"], name="solo").initialize()
    alone = _run(solo, 100, _push)
    a = Instance(fmus["FjrPlant"], name="a").initialize()
    b = Instance(fmus["FjrPlant"], name="b", parameters={"noise.seed": 7}).initialize()
    rows_a, rows_b = [], []
    for k in range(100):
        a.set(_push(k))
        b.set({"tau[1]": -1.0, "tau[2]": 0.3})
        a.step()
        b.step()
        rows_a.append(a.get(("q[1]", "q[2]", "f", "q_meas[1]")))
        rows_b.append(b.get(("q[1]", "q[2]", "f", "q_meas[1]")))
    np.testing.assert_array_equal(np.array(rows_a), alone)
    assert not np.allclose(np.array(rows_b), alone)
    for inst in (solo, a, b):
        inst.free()


def test_nan_input_is_fmi2_error_with_a_message(fmus):
    logs = []
    c = Instance(fmus["FjrController"], logs=logs).initialize()
    c.step()
    c.set({"qdd_hat[2]": float("nan")})
    with pytest.raises(FMICallException, match="status 3"):
        c.step()
    assert any(status == 3 and "qdd_hat[2] is not finite" in msg for status, msg in logs), logs


@pytest.mark.parametrize("name", NAMES)
def test_a_read_of_a_wrong_value_reference_is_fmi2_error_and_the_instance_goes_on(fmus, name):
    # pythonfmu's own getters raise, which its library reports as fmi2Fatal:
    # the host would have to drop the instance for a typo
    logs = []
    inst = Instance(fmus[name], logs=logs).initialize()
    real = next(v for v in inst.md.modelVariables if v.type == "Real")
    string = next(v for v in inst.md.modelVariables if v.type == "String")
    reads = [(inst.fmu.getReal, [99999], "Real", "99999"),
             (inst.fmu.getReal, [real.valueReference, string.valueReference], "Real",
              str(string.valueReference)),
             (inst.fmu.getInteger, [real.valueReference], "Integer", str(real.valueReference)),
             (inst.fmu.getBoolean, [real.valueReference], "Boolean", str(real.valueReference)),
             (inst.fmu.getString, [real.valueReference], "String", str(real.valueReference))]
    for read, vrs, kind, named in reads:
        logs.clear()
        with pytest.raises(FMICallException, match="status 3"):
            read(vrs)
        assert any(status == 3 and f"no {kind} variable has the value reference {named}" in m
                   for status, m in logs), logs
    for vr in (2 ** 31, 2 ** 32 - 1):             # unsigned, named as such
        logs.clear()
        with pytest.raises(FMICallException, match="status 3"):
            inst.fmu.getReal([real.valueReference, vr])
        assert any(f"no Real variable has the value reference {vr}" in m for _, m in logs), logs
    before = inst.fmu.getReal([real.valueReference])
    inst.step()                                            # the instance is still usable
    assert inst.fmu.getReal([real.valueReference]) == before   # a parameter: unchanged
    assert inst.fmu.getString([string.valueReference])[0]
    inst.free()


@pytest.mark.parametrize("name", NAMES)
def test_a_set_of_a_wrong_value_reference_is_fmi2_error_and_the_instance_goes_on(fmus, name):
    # pythonfmu's own setters raise on another type or an unknown reference,
    # which its library reports as fmi2Fatal, its interpreter left unstable:
    # the host crashed at a later call (as the standalone FMUs, which say the same)
    logs = []
    inst = Instance(fmus[name], logs=logs).initialize()
    real = next(v for v in inst.md.modelVariables if v.type == "Real" and v.causality == "input")
    before = inst.fmu.getReal([real.valueReference])
    sets = [(inst.fmu.setReal, [99999], [1.0], "Real", "99999"),
            (inst.fmu.setReal, [real.valueReference, 2 ** 32 - 1], [1.0, 1.0], "Real", str(2 ** 32 - 1)),
            (inst.fmu.setInteger, [real.valueReference], [1], "Integer", str(real.valueReference)),
            (inst.fmu.setBoolean, [real.valueReference], [True], "Boolean", str(real.valueReference)),
            (inst.fmu.setString, [real.valueReference], ["1"], "String", str(real.valueReference))]
    for set_, vrs, values, kind, named in sets:
        logs.clear()
        with pytest.raises(FMICallException, match="status 3"):
            set_(vrs, values)
        assert [m for s, m in logs if s == 3] == [
            f"instance: setting variables failed: no {kind} variable has the value reference {named}"], logs
    assert inst.fmu.getReal([real.valueReference]) == before      # nothing of a refused set landed
    for _ in range(3):
        inst.step()                                                # the instance is still usable
    inst.free()


def test_the_status_variable_reads_the_last_failed_call_whatever_is_read_with_it(fmus):
    # after a failed doStep the host may still read (FMI 2.0's error state);
    # a read, good or refused, is not the call the status variable reports
    logs = []
    inst = Instance(fmus["FjrPlant"], logs=logs).initialize()
    status, seed = inst.vr["status"], inst.vr["noise.seed"]
    assert inst.fmu.getInteger([status]) == [0]
    inst.set({"tau[1]": float("nan")})
    with pytest.raises(FMICallException, match="status 3"):
        inst.step()
    assert inst.fmu.getInteger([status]) == [3]
    assert inst.fmu.getInteger([status, seed]) == [3, 1]
    with pytest.raises(FMICallException, match="status 3"):
        inst.fmu.getInteger([99999])
    assert inst.fmu.getInteger([seed, status]) == [1, 3]
    assert np.isnan(inst.get(["tau[1]"])[0])              # a Real read: fmi2OK too
    inst.free()


def test_unexpected_communication_point_is_fmi2_error(fmus):
    logs = []
    e = Instance(fmus["FjrEstimator"], logs=logs).initialize()
    e.step()
    with pytest.raises(FMICallException, match="status 3"):
        e.fmu.doStep(currentCommunicationPoint=0.5, communicationStepSize=H)
    assert any("unexpected communication point t = 0.5" in msg for _, msg in logs), logs
    logs.clear()
    e2 = Instance(fmus["FjrEstimator"], logs=logs).initialize()
    with pytest.raises(FMICallException, match="status 3"):
        e2.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=2.5e-3)
    assert any("sampling.h = 0.001" in msg for _, msg in logs), logs    # no whole multiple


@pytest.mark.parametrize("name, parameter, value", [
    ("FjrPlant", "robot.k1", 50.0), ("FjrPlant", "noise.seed", 3),
    ("FjrEstimator", "estimation.mode", "transform"), ("FjrController", "wall.x_w", 0.6)])
def test_a_fixed_parameter_set_after_initialisation_is_refused(fmus, name, parameter, value):
    # FMI 2.0 allows it only before initialisation ends: the maths built
    # from it would not follow. Inputs and tunable parameters still change.
    logs = []
    inst = Instance(fmus[name], logs=logs).initialize()
    inst.step()
    inputs, outputs = DRIVE[name]
    before = inst.get(outputs)
    with pytest.raises(FMICallException, match="status 3"):
        inst.set({parameter: value})
    assert any(status == 3 and f"{parameter} cannot change after initialisation" in msg
               for status, msg in logs), logs
    inst.set(inputs(1))                          # the instance goes on as before
    if name == "FjrController":
        inst.set({"gains.kp": 30.0})
    inst.step()
    assert inst.get(outputs) != before
    inst.free()


@pytest.mark.parametrize("name, parameter, value, fragment", [
    ("FjrPlant", "robot.k1", -5.0, "robot.k1 = -5.0 is outside the allowed range (0, inf)"),
    ("FjrPlant", "wall.x_w", 0.9, "wall.x_w = 0.9 is outside the allowed range"),
    ("FjrEstimator", "estimation.mode", "kalman", "estimation.mode = 'kalman'"),
    ("FjrController", "gains.phi_p", 0.0, "gains.phi_p = 0.0"),
])
def test_bad_parameters_fail_initialisation_naming_the_parameter(fmus, name, parameter, value, fragment):
    logs = []
    inst = Instance(fmus[name], parameters={parameter: value}, logs=logs)
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 3"):
        inst.initialize()
    assert any(fragment in msg for _, msg in logs), logs


# --- the wrapper adds nothing ---------------------------------------------------

@pytest.mark.slow
def test_plant_fmu_in_the_in_process_loop_equals_the_in_process_loop(fmus):
    # exp2: payload, sensor noise, LQE. The plant FMU replaces the plant and
    # its sensors; estimator and controller are the in-process ones. 1e-12
    # leaves room for nothing but rounding.
    sc = SCENARIOS["exp2"]
    reference = simulate(sc)
    plant = Instance(fmus["FjrPlant"], parameters=parameter_values(sc)["plant"]).initialize()
    estimator = make_estimator(sc.estimation, sc.controller_robot, sc.setup.wall, sc.sampling.h)
    controller = Controller(sc.controller_robot, sc.setup.wall, sc.setup.task, sc.gains, sc.sampling.h)
    names = ["q[1]", "q[2]", "f", "q_meas[1]", "q_meas[2]", "qd_meas[1]", "qd_meas[2]", "f_meas"]
    v, rows, taus = None, [], []
    for k in range(sc.steps + 1):
        q1, q2, f, m1, m2, md1, md2, fm = plant.get(names)
        y = Measurement(np.array([m1, m2]), np.array([md1, md2]), np.zeros(2), np.zeros(2), fm)
        est = estimator.update(y, v)
        out = controller.update(k * sc.sampling.h, est.x, fm, est.fd)
        v = out.v
        rows.append([q1, q2, f])
        taus.append(out.tau)
        if k < sc.steps:
            plant.set({"tau[1]": out.tau[0], "tau[2]": out.tau[1]})
            plant.step()
    plant.free()
    np.testing.assert_allclose(np.array(rows)[:, :2], reference["q"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(rows)[:, 2], reference["f"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(taus), reference["tau"], rtol=0, atol=1e-12)


# --- other hosts ------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_a_c_host_runs_each_fmu_and_matches_fmpy(fmus, name, c_host, tmp_path):
    # Without the shim this fails with "undefined symbol: _Py_NoneStruct".
    md = read_model_description(str(fmus[name]))
    outputs = [v for v in md.modelVariables if v.causality == "output"][:6]
    with zipfile.ZipFile(fmus[name]) as z:
        z.extractall(tmp_path)
    # a clean environment: the pythonfmu FMUs need a python3 on PATH, the standalone none
    env = {"PATH": str(Path(sys.executable).parent)} if fmus.flavour == "pythonfmu" else {}
    done = subprocess.run([str(c_host), str(tmp_path / "binaries" / "linux64" / f"{name}.so"),
                           (tmp_path / "resources").as_uri(), md.guid, "3000", repr(H)]
                          + [str(v.valueReference) for v in outputs],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    from_c = np.loadtxt(done.stdout.splitlines(), delimiter=",")
    inst = Instance(fmus[name]).initialize()
    from_fmpy = _run(inst, 3000, outputs=[v.name for v in outputs])
    inst.free()
    assert from_c.shape == (3000, len(outputs))
    np.testing.assert_array_equal(from_c, from_fmpy)


@pytest.mark.parametrize("name", NAMES)
def test_libcosim_steps_each_fmu(fmus, name):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_size=int(H * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[name]), instance_name="x"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    first_output = next(v.name for v in read_model_description(str(fmus[name])).modelVariables
                        if v.causality == "output")
    assert execution.simulate_until(target_time=int(0.5e9))
    value = observer.last_real_values(index, [refs[first_output]])[0]
    assert execution.status().current_time == int(0.5e9) and np.isfinite(value)


def test_docs_interface_table_is_generated_from_the_slaves():
    from fjr_fmu.fmu.build import interface_table
    page = (Path(__file__).resolve().parents[1] / "docs" / "fmus-in-other-tools.md").read_text()
    assert interface_table() in page, "docs/fmus-in-other-tools.md's FMU table is stale: paste fjr_fmu.fmu.build.interface_table()"


# --- each component declared once (fjr_fmu.fmu.components) -------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_each_fmu_carries_exactly_its_declaration(fmus, name):
    md = read_model_description(str(fmus[name]))
    d = BY_NAME[COMPONENT[name]]
    for causality, declared in (("input", d.inputs), ("output", d.outputs)):
        got = [(v.name, v.unit or "-", v.description) for v in md.modelVariables
               if v.causality == causality]
        assert got == [(v.name, v.unit, f"{v.doc} [{v.unit}]") for v in declared], causality
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    assert starts == {v.name: pytest.approx(v.start, rel=1e-15) for v in d.inputs}
    assert md.description == d.description


def test_the_declarations_make_the_documented_closed_loop(system):
    # ssp/README.md's table of the loop, written out by hand
    meas = [f"{s}[{i}]" for s in ("q_meas", "qd_meas", "qm_meas", "qmd_meas") for i in (1, 2)]
    hats = [f"{s}[{i}]" for s in ("q_hat", "qd_hat", "qdd_hat", "qddd_hat") for i in (1, 2)]
    loop = ({("plant", m, "estimator", m) for m in meas + ["f_meas"]}
            | {("plant", "f_meas", "controller", "f_meas")}
            | {("estimator", h, "controller", h) for h in hats + ["fd_hat"]}
            | {("controller", f"v[{i}]", "estimator", f"v[{i}]") for i in (1, 2)}
            | {("controller", f"tau[{i}]", "plant", f"tau[{i}]") for i in (1, 2)})
    config = load(system)
    try:
        got = {(c.start_element, c.start_connector, c.end_element, c.end_connector)
               for c in config.connections}
        assert got == loop
        assert list(config.components) == ["estimator", "controller", "plant"]
    finally:
        config.close()


BUILD_AFTER_A_RUN = """
import sys
from pathlib import Path
import fjr_fmu
from fjr_fmu.fmu.build import build_one
fjr_fmu.run(sys.argv[1], stop_time=0.002)       # a pythonfmu FMU in this process first
fmu = build_one("FjrPlant", Path(sys.argv[2]))
print(fmu)
"""


def test_a_build_after_a_run_in_the_same_process_gives_whole_fmus(system, tmp_path):
    # a pythonfmu FMU run in-process puts its own copy of pythonfmu (which
    # has no binaries) first on sys.path; a build after it (a notebook: run,
    # then build) must still take pythonfmu's binaries
    done = subprocess.run([sys.executable, "-c", BUILD_AFTER_A_RUN, str(system), str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    # the FMU a build in a fresh process wrote, byte for byte (builds are reproducible)
    assert Path(done.stdout.strip()).read_bytes() == (system.parent / "FjrPlant.fmu").read_bytes()
