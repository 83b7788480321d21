"""The FMUs at their edges, as a host sees them, on both flavours (the
pythonfmu FMUs and the standalone C ones): the FMU state saved during the
held start and right after a contact event, restored and stepped; the
handle after fmi2FreeFMUstate; the plant's contact lost and regained
through its FMU steps (issue 25). An impact followed at once by a lift-off
inside one step, and the divergence check per speed, are held against the
Python reference in test_plant_advance.py."""

import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2FMUstate

from fjr_fmu.fmu.components import LOOP
from fmu_host import Instance

DECLARATION = {d.identifier: d for d in LOOP}


class Flavour(dict):
    """identifier -> FMU, of one flavour."""
    flavour: str


@pytest.fixture(scope="module", params=["pythonfmu", "standalone"])
def fmus(request, system, standalone_system, tmp_path_factory):
    """identifier -> the FMU of one flavour, as its system.ssp carries it."""
    ssp = {"pythonfmu": system, "standalone": standalone_system}[request.param]
    folder = tmp_path_factory.mktemp(request.param)
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    out = Flavour({d.identifier: folder / "resources" / f"{d.identifier}.fmu" for d in LOOP})
    out.flavour = request.param
    return out


def _drive(name, k):
    """Inputs near the task's start pose that move each sampler from its start."""
    if name == "FjrEstimator":
        return {"q_meas[1]": -1.08 + 1e-3 * np.sin(k), "qd_meas[1]": 0.01 * k,
                "f_meas": 1 + 0.01 * k, "v[1]": 0.1 * k}
    return {"q_hat[1]": -1.08 + 1e-4 * k, "qd_hat[2]": 0.01 * np.cos(k), "f_meas": 1 + 0.005 * k}


OUTPUTS = {"FjrEstimator": ("q_hat[1]", "q_hat[2]", "qddd_hat[2]", "fd_hat"),
           "FjrController": ("tau[1]", "tau[2]", "S_p", "S_f")}


def _steps(inst, name, ks):
    rows = []
    for k in ks:
        inst.set(_drive(name, k))
        inst.step()
        rows.append(inst.get(OUTPUTS[name]))
    return np.array(rows)


@pytest.mark.parametrize("name", ["FjrEstimator", "FjrController"])
def test_a_state_saved_in_the_held_start_and_restored_steps_as_a_fresh_run(fmus, name):
    # at t0 a Gauss-Seidel host may pass the link angles after the step:
    # with q[2] = 0 (no arm pose) the sampler holds its start; a state saved
    # there, restored after other steps, must continue as if nothing ran
    angle = DECLARATION[name].inputs[1].name                      # q_meas[2] or q_hat[2]

    def held(inst):
        inst.initialize()
        pose = inst.get([angle])[0]
        inst.set({angle: 0.0})
        inst.step()                                               # held at t0
        inst.set({angle: pose})
        return inst

    fresh = held(Instance(fmus[name]))
    expected = _steps(fresh, name, range(1, 30))
    fresh.free()
    inst = held(Instance(fmus[name]))
    state = inst.fmu.getFMUstate()
    other = _steps(inst, name, range(100, 130))                   # other inputs, other outputs
    assert not np.array_equal(other, expected), "the detour shows nothing"
    for _ in range(2):                                            # a state is restored many times
        inst.fmu.setFMUstate(state)
        inst.k = 1
        np.testing.assert_array_equal(_steps(inst, name, range(1, 30)), expected)
    inst.fmu.freeFMUstate(state)
    inst.free()


# --- the plant: contact events at the edges of a step ---------------------------------

def _plant(fmus, **parameters):
    return Instance(fmus["FjrPlant"], parameters={"noise.sigma_q": 0.0, "noise.sigma_qd": 0.0,
                                                  "noise.sigma_qm": 0.0, "noise.sigma_qmd": 0.0,
                                                  **parameters}).initialize()


def _pull(inst, tau, steps):
    """steps steps with tau held: (contact, f, qd[1], qd[2]) after each."""
    rows = []
    for _ in range(steps):
        inst.set({"tau[1]": tau[0], "tau[2]": tau[1]})
        inst.step()
        rows.append(inst.get(("contact", "f", "qd[1]", "qd[2]")))
    return np.array(rows)


# the motor torques that keep the start pose pressing with f0 = 1 N are
# about K (qm0 - q0) = J^T n f0: pulling motor 1 back by 3 N m lifts the
# end effector off within a few ms, pushing by 3 N m brings it back.
AWAY, TOWARDS = (-3.0, 0.0), (3.0, 0.0)


def test_contact_lost_and_regained_through_the_plant_fmu(fmus):
    inst = _plant(fmus)
    away = _pull(inst, AWAY, 40)
    back = _pull(inst, TOWARDS, 200)
    inst.free()
    assert away[0, 0] == 1.0 and away[-1, 0] == 0.0, away[:, 0]     # lifted off
    assert np.all(away[away[:, 0] == 0.0, 1] == 0.0)               # no force off the wall
    assert back[-1, 0] == 1.0, back[:, 0]                          # and back on it
    # at the impact the normal speed is removed (plastic): pressing again
    # the force is that of a constrained arm, positive and finite
    assert np.all(back[back[:, 0] == 1.0, 1] >= 0.0)


def test_a_state_saved_right_after_an_event_continues_as_the_run_did(fmus):
    inst = _plant(fmus)
    rows = _pull(inst, AWAY, 40)
    k = int(np.argmax(rows[:, 0] == 0.0))                          # the step of the lift-off
    assert 0 < k < 39, rows[:, 0]
    inst.free()
    inst = _plant(fmus)
    _pull(inst, AWAY, k + 1)                                       # up to just after the event
    state, at = inst.fmu.getFMUstate(), inst.k
    first = _pull(inst, TOWARDS, 150)
    assert len(set(first[:, 0])) == 2, "no impact after the save: the test shows nothing"
    _pull(inst, AWAY, 20)
    inst.fmu.setFMUstate(state)
    inst.k = at
    np.testing.assert_array_equal(_pull(inst, TOWARDS, 150), first)
    inst.fmu.freeFMUstate(state)
    inst.free()


@pytest.mark.parametrize("name", [d.identifier for d in LOOP])
def test_fmi2FreeFMUstate_sets_the_handle_to_null_and_a_null_one_is_ignored(fmus, name):
    # FMI 2.0, 2.1.8: "the function returns a null pointer in argument FMUstate";
    # a host that frees twice, or frees the null pointer, must not crash
    inst = Instance(fmus[name]).initialize()
    state = inst.fmu.getFMUstate()
    assert state.value is not None
    inst.fmu.freeFMUstate(state)
    assert state.value is None
    inst.fmu.freeFMUstate(state)                          # the null pointer: ignored, fmi2OK
    inst.step()                                           # and the instance goes on
    inst.free()


def test_a_freed_state_is_refused_by_the_standalone_fmus(fmus):
    # the standalone FMUs know their states: the address of a freed one is no
    # state of theirs (pythonfmu's would dereference it: undefined, not tested)
    if fmus.flavour != "standalone":
        pytest.skip("pythonfmu does not check a state's address")
    inst = Instance(fmus["FjrPlant"]).initialize()
    state = inst.fmu.getFMUstate()
    stale = fmi2FMUstate(state.value)
    inst.fmu.freeFMUstate(state)
    with pytest.raises(FMICallException):
        inst.fmu.setFMUstate(stale)
    assert any("fmi2SetFMUstate" in str(m) for m in inst.logs), inst.logs
    inst.step()
    inst.free()


INPUTS = [(d.identifier, v.name) for d in LOOP for v in d.inputs]


@pytest.mark.parametrize("name, variable", INPUTS)
def test_a_nan_in_any_input_is_fmi2_error_naming_it(fmus, name, variable):
    # every input of every component, on the compiled step's path as on the
    # reference's: a NaN is refused, never carried into the outputs
    inst = Instance(fmus[name]).initialize()
    inst.step()
    inst.set({variable: float("nan")})
    with pytest.raises(FMICallException):
        inst.step()
    assert any(f"input {variable} is not finite" in str(m) for m in inst.logs), inst.logs
    inst.free()


@pytest.mark.parametrize("name", ["FjrEstimator", "FjrController"])
def test_a_step_of_n_sample_times_is_n_samples_with_the_inputs_held(fmus, name):
    # a host stepping 3 ms gets what three 1 ms steps with the same inputs give
    inputs = _drive(name, 5)
    one = Instance(fmus[name]).initialize()
    one.h = 3e-3
    one.set(inputs)
    one.step()
    many = Instance(fmus[name]).initialize()
    for _ in range(3):
        many.set(inputs)
        many.step()
    assert one.get(OUTPUTS[name]) == many.get(OUTPUTS[name])
    one.free()
    many.free()
