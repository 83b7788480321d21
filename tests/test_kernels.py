"""The compiled kernels against the Python reference they stand in for
(plant.rk4, Plant.guard, contact_force and end_effector, ChainKF.update,
estimator.transform, Controller.update: every function marked
@native.twin; plant.advance in tests/test_plant_advance.py), the one place that chooses between them, where the library
comes from, and what runs without it. The physics tests elsewhere run
whichever is in use (the compiled kernels wherever a C compiler is);
these hold the other to it."""

import importlib
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fjr_fmu import native
from fjr_fmu.native import compiled as adapters
from fjr_fmu.model import arm as model
from fjr_fmu.model.closedloop import Loop, simulate, tracking_errors
from fjr_fmu.model.controller import Controller, ControllerError, desired_jets
from fjr_fmu.model.estimator import ChainKF, Transform
from fjr_fmu.model.parameters import Gains, Payload, Robot, Setup, Task, Wall
from fjr_fmu.model.plant import Plant, initial_state, rk4, rk4_guard
from fjr_fmu.model.scenarios import SCENARIOS
from fjr_fmu.model.sensors import Measurement

pytestmark = pytest.mark.skipif(native.kernels() is None, reason="no C compiler here")


@pytest.mark.parametrize("wall", ["rigid", "compliant", "none"])
def test_the_plant_step_is_the_python_reference(wall, python_only, kernel_trig):
    # The same formulas in the same order with the same sin and cos (the
    # kernels' fjr_math, kernel_trig): equal to the last bit in practice;
    # 4 ulp of slack for another compiler's choices.
    plant = Plant(robot=Setup(payload=Payload()).plant_robot, wall=Wall(model=wall))
    rng = np.random.default_rng(3)
    Y0 = initial_state(Setup()).Y
    for _ in range(100):
        Y, tau = Y0 + rng.normal(0.0, 0.1, 8), rng.normal(0.0, 3.0, 2)
        contact, h = bool(rng.integers(2)), float(rng.uniform(1e-5, 2e-3))
        assert python_only(False) is not None
        Y1, g1 = rk4_guard(plant, Y, tau, contact, h)
        f = plant.contact_force(Y, contact)
        assert python_only() is None
        Y_ref = rk4(plant, Y, tau, contact, h)
        np.testing.assert_allclose(Y1, Y_ref, rtol=1e-15, atol=4 * np.spacing(np.abs(Y_ref).max()))
        assert g1 == pytest.approx(plant.guard(Y_ref, contact), rel=1e-13, abs=1e-15)
        assert f == pytest.approx(plant.contact_force(Y, contact), rel=1e-13, abs=1e-15)


def test_the_end_effector_is_the_jet_model(python_only):
    # The C multiplies (-l1 s1) q1' where model.X's sin/cos jet multiplies
    # l1 (-(s1 q1')), and numpy's sin, cos may round otherwise than libm's:
    # measured 3 ulp of the row's largest entry; 4 ulp allowed.
    plant = Plant(robot=Setup(payload=Payload()).plant_robot)
    rng = np.random.default_rng(3)
    Y0 = initial_state(Setup()).Y
    for _ in range(200):
        Y = Y0 + rng.normal(0.0, 0.5, 8) * np.repeat([1.0, 3.0], 4)
        assert python_only(False) is not None
        X = plant.end_effector(Y)
        reference = model.X(plant.robot, np.stack([Y[0:2], Y[4:6]]))
        ulp = np.spacing(np.abs(reference).max(axis=1, keepdims=True))
        assert np.all(np.abs(X - reference) <= 4 * ulp), (X, reference)
        assert python_only() is None
        np.testing.assert_array_equal(plant.end_effector(Y), reference)


def _filter_run(kf_args, y_shape, steps, seed):
    rng = np.random.default_rng(seed)
    kf = ChainKF(*kf_args)
    for k in range(steps):
        kf.update(rng.normal(0.0, 0.1, y_shape), None if k == 0 else rng.normal(0.0, 50.0, y_shape[1]))
    return kf


@pytest.mark.parametrize("kf_args, y_shape", [
    ((4, 2, 1e-3, [0.1, 0.3], [0.05, 0.01], [0.05, 0.01, 10.0, 100.0]), (2, 2)),   # the arm
    ((2, 1, 1e-3, 1e6, [0.01], [0.01, 10.0]), (1, 1)),                            # f, f'
])
def test_the_kalman_step_is_the_python_reference(kf_args, y_shape, python_only):
    # numpy's matrix products may sum in another order (or fuse) than the C
    # loops: the two differ by rounding, and the filter does not amplify it
    # (its error dynamics I - LC are contractive). Covariances span 1e-10 ..
    # 1e4: relative 1e-10 per entry.
    python_only(False)
    compiled = _filter_run(kf_args, y_shape, 500, 5)
    python_only()
    reference = _filter_run(kf_args, y_shape, 500, 5)
    np.testing.assert_allclose(compiled.x, reference.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(compiled.P, reference.P, rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(compiled.gain, reference.gain, rtol=1e-10, atol=1e-15)


def transformed_both_ways(estimator, Y0, rng, python_only):
    """A reading perturbed around the state ``Y0`` (f drawn about 2 N),
    through ``estimator`` compiled, then the Python reference: (compiled,
    reference, the reading)."""
    Y = Y0 + rng.normal(0.0, 0.05, 8)
    y = Measurement(Y[0:2], Y[4:6], Y[2:4], Y[6:8], float(rng.normal(2.0, 3.0)))
    python_only(False)
    compiled = estimator.update(y)
    python_only()
    return compiled, estimator.update(y), y


@pytest.mark.parametrize("wall", ["rigid", "none"])
def test_the_transform_estimator_is_the_python_reference(wall, python_only):
    # Perturbed readings around the task, pressing (f > 0, f' from the
    # constraint) and not (f <= 0: f' = 0). The C sums W's Leibniz terms in
    # its own order, numpy's einsum and solve in theirs: measured 2e-14 of
    # each order's largest entry (q''' up to ~100 rad/s^3: atol 1e-12),
    # f' relative 1.2e-15.
    setup = Setup(payload=Payload(), wall=Wall(model=wall))
    estimator = Transform(Robot(), setup.wall)
    rng = np.random.default_rng(4)
    for k in range(200):
        compiled, reference, y = transformed_both_ways(estimator, initial_state(setup).Y, rng,
                                                       python_only)
        np.testing.assert_allclose(compiled.x, reference.x, rtol=1e-13, atol=1e-12)
        assert compiled.fd == pytest.approx(reference.fd, rel=1e-12, abs=1e-12)
        assert (compiled.fd == 0.0) == (wall == "none" or y.f <= 0)


@pytest.mark.parametrize("wall, t_rest", [("rigid", 0.0), ("none", 0.0), ("rigid", 0.7)])
def test_the_controller_sample_is_the_python_reference(wall, t_rest, python_only, kernel_trig):
    # 300 samples of a perturbed task state (so S leaves the boundary layer
    # and sat() saturates), integrals running. The C sums the jets' Leibniz
    # terms in its own order, numpy's einsum, matmul and solve in theirs:
    # measured relative 1.7e-13 in v (kp^4 = 3.9e5 multiplies ulp-level
    # differences of z), 1.3e-14 in tau; 1e-12 allowed. Both with the same
    # sin and cos (kernel_trig): numpy's last bit, not the formulas, moved v
    # by 7e-12 relative when the C's were fjr_math's. With a rest at A
    # first (t_rest), both shift the task by it.
    setup = Setup(wall=Wall(model=wall), task=Task(t_rest=t_rest))
    gains = Gains()
    rng = np.random.default_rng(8)
    made = [Controller(setup.plant_robot, setup.wall, setup.task, gains, 1e-3) for _ in range(2)]
    outputs = [[], []]
    for k in range(300):
        t = k * 1e-2
        q, F = desired_jets(setup.plant_robot, setup, t)
        x = q[:4] + rng.normal(0.0, 1.0, (4, 2)) * np.array([[1e-3], [1e-2], [0.1], [1.0]])
        f, fd = F[0, 0] + rng.normal(0.0, 0.5), F[1, 0] + rng.normal(0.0, 5.0)
        for i, controller in enumerate(made):
            python_only(i == 1)
            outputs[i].append(controller.update(t, x, f, fd))
    for compiled, reference in zip(*outputs):
        _assert_same_output(compiled, reference)
    saturated = [abs(o.S_p[-1]) > gains.phi_p for o in outputs[0]]
    assert any(saturated) and not all(saturated)
    np.testing.assert_allclose(made[0].kernel.state, made[1].kernel.state, rtol=1e-12, atol=1e-15)


def _assert_same_output(a, b):
    for field, u, v in zip(a._fields, a, b):
        np.testing.assert_allclose(u, v, rtol=1e-12, atol=1e-12, err_msg=field)


def test_a_singular_jacobian_is_refused_alike_and_leaves_the_state(python_only):
    setup = Setup()
    x = np.zeros((4, 2))                       # q2 = 0: the arm stretched out
    for off in (False, True):
        python_only(off)
        controller = Controller(setup.plant_robot, setup.wall, setup.task, Gains(), 1e-3)
        with pytest.raises(ControllerError, match=r"Jacobian is singular at q = \[0.0, 0.0\]"):
            controller.update(0.0, x, 1.0, 0.0)
        assert not controller.kernel.state.any()


def test_a_nearly_singular_jacobian_is_refused_with_the_same_condition_number(python_only):
    # The C's closed form s_max^2 / det and numpy's SVD both lose about
    # cond * eps (5e-9 at cond ~ 5e7): the message's 3 digits are equal.
    setup = Setup()
    x = np.zeros((4, 2))
    x[0] = [0.3, 1e-7]
    messages = []
    for off in (False, True):
        python_only(off)
        controller = Controller(setup.plant_robot, setup.wall, setup.task, Gains(), 1e-3)
        with pytest.raises(ControllerError, match=r"cond\(J\) = \d\.\d\de\+07 > 1e\+06") as refused:
            controller.update(0.0, x, 1.0, 0.0)
        messages.append(str(refused.value))
    assert messages[0] == messages[1]


def _twins() -> dict:
    """Every function marked @native.twin in the maths modules, by its twin's name."""
    found = {}
    for name in ("plant", "estimator", "controller", "sensors"):
        module = importlib.import_module(f"fjr_fmu.model.{name}")
        for owner in [module] + [v for v in vars(module).values() if isinstance(v, type)]:
            for value in vars(owner).values():
                if getattr(value, "__module__", None) == module.__name__ and hasattr(value, "twin"):
                    found[value.twin] = value
    return found


def test_every_reference_has_its_adapter_and_every_adapter_a_reference():
    made_here = {name for name, value in vars(adapters).items()
                 if callable(value) and not name.startswith("_")
                 and getattr(value, "__module__", None) == adapters.__name__}
    assert set(_twins()) == made_here
    assert made_here == {"advance", "rk4_guard", "contact_force", "end_effector", "kf_step",
                         "transform", "controller_update", "rest_state", "chain_matrices",
                         "controller_held", "seeded", "draw"}
    for name in ("plant", "estimator", "controller", "closedloop", "sensors", "arm"):
        source = Path(importlib.import_module(f"fjr_fmu.model.{name}").__file__).read_text()
        assert "kernels()" not in source, f"{name}.py chooses between C and Python itself"


def test_the_switch_is_read_at_every_call(python_only, monkeypatch):
    # The dispatcher chooses, at each call: with the kernels on, the
    # adapter (given the library first); off, the reference.
    calls = []
    monkeypatch.setattr(adapters, "contact_force", lambda lib, *args: calls.append(lib) or -1.0)
    plant, Y = Plant(), initial_state(Setup()).Y
    lib = python_only(False)
    assert plant.contact_force(Y, True) == -1.0 and calls == [lib]
    python_only(True)
    assert plant.contact_force(Y, True) == pytest.approx(Setup().task.f0, rel=1e-12)
    assert calls == [lib]


@pytest.mark.slow
def test_the_closed_loop_is_the_same_either_way(python_only):
    # exp2 (LQE, noise, payload) over the whole task: the rounding-level
    # differences of the Kalman step, the controller's sample and the end
    # effector stay at rounding level in the loop.
    sc = SCENARIOS["exp2"]
    python_only(False)
    compiled = tracking_errors(sc, simulate(sc))
    python_only()
    reference = tracking_errors(sc, simulate(sc))
    for key in compiled:      # x: the constraint error, ~3e-11 m, is itself rounding-level
        np.testing.assert_allclose(compiled[key], reference[key], rtol=1e-9, atol=1e-15, err_msg=key)


def test_gains_changed_while_running_reach_the_compiled_controller():
    setup = Setup()
    q, F = desired_jets(setup.plant_robot, setup, 0.5)
    x = q[:4] + np.array([[1e-3, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    a = Controller(setup.plant_robot, setup.wall, setup.task, Gains(), 1e-3)
    b = Controller(setup.plant_robot, setup.wall, setup.task, Gains(kp=30.0), 1e-3)
    a.gains = Gains(kp=30.0)                   # what FjrController does for gains.*
    _assert_same_output(a.update(0.5, x, F[0, 0], F[1, 0]), b.update(0.5, x, F[0, 0], F[1, 0]))


def test_the_fmus_carry_the_kernels_and_run_them(system, tmp_path):
    from fjr_fmu.fmu.build import source_hash
    from fjr_fmu.cosim.execution import Execution
    from fjr_fmu.cosim.ssp_read import load
    package = f"fjr_fmu_{source_hash()}"
    with zipfile.ZipFile(system) as ssp:
        for name in ssp.namelist():
            if name.endswith(".fmu"):
                (tmp_path / "f.fmu").write_bytes(ssp.read(name))
                with zipfile.ZipFile(tmp_path / "f.fmu") as fmu:
                    assert f"resources/{package}/native/{native.SHIPPED.name}" in fmu.namelist(), name
    config = load(system)
    execution = Execution(config, stop_time=0.002)
    try:
        execution.run(type("Rows", (), {"rows": lambda self, block: None})())
    finally:
        execution.close()
        config.close()
    assert sys.modules[f"{package}.native"].kernels() is not None


@pytest.mark.slow
def test_compiled_on_first_use_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(native, "_loaded", {})
    assert native.kernels() is not None
    # the library and its SHA-256, which a later process checks before loading it
    assert sorted(p.suffix for p in (tmp_path / "fjr-cosim").iterdir()) == [".sha256", ".so"]


def test_without_a_compiler_the_python_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(native, "_loaded", {})
    assert native.kernels() is None
    assert not (tmp_path / "fjr-cosim").exists() or not any((tmp_path / "fjr-cosim").iterdir())
    loop = Loop(SCENARIOS["exp2"])            # and the loop runs, in Python
    for _ in range(20):
        loop.step(loop.sample()["tau"])
    assert loop.k == 20 and np.isfinite(loop.state.Y).all()


@pytest.mark.slow
def test_a_kernel_that_does_not_compile_fails_loudly_with_the_compilers_message(tmp_path,
                                                                               monkeypatch):
    # a failed compile is not "no compiler here": the tests and the FMU
    # build must fail, not pass on the Python reference
    broken = tmp_path / "src"
    broken.mkdir()
    for source in native.SOURCE.parent.glob("*.[ch]"):
        (broken / source.name).write_text(source.read_text())
    (broken / "kernels.c").write_text((broken / "kernels.c").read_text()
                                      + "\nint fjr_broken(void) { return undeclared_name; }\n")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(native, "_loaded", {})
    monkeypatch.setattr(native, "SOURCE", broken / "kernels.c")
    monkeypatch.setattr(native, "SOURCES", tuple(broken / p.name for p in native.SOURCES))
    with pytest.raises(RuntimeError, match="undeclared_name"):
        native.kernels()


def test_FJR_KERNELS_python_switches_them_off():
    code = "from fjr_fmu import native; print(native.kernels() is None)"
    for env, expected in (({"FJR_KERNELS": "python"}, "True"), ({}, "False")):
        out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **env},
                             capture_output=True, text=True)
        assert out.stdout.strip() == expected, out.stderr


def test_csv_rows_are_written_as_python_writes_them(python_only):
    # awkward doubles: signed zero, subnormal, extremes, long mantissas, integers
    rng = np.random.default_rng(3)
    block = np.concatenate([
        [[0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1e-5, 1 / 3]],
        [[1.0, -2.0, 1e16, 123456789012345678.0, 0.1, 1e-300, np.pi]],
        rng.standard_normal((50, 7)) * 10.0 ** rng.integers(-20, 20, (50, 7))])
    assert python_only(False) is not None
    compiled = native.format_rows(block)
    python_only(True)
    assert native.format_rows(block) == compiled
    back = np.loadtxt(compiled.splitlines(), delimiter=",")
    np.testing.assert_array_equal(back, block)                  # 17 digits read back exactly
    assert np.signbit(back[0, 1])


def test_csv_lines_are_the_shortest_text_that_reads_back_exactly():
    from fjr_fmu.cosim.results import csv_lines
    rng = np.random.default_rng(4)
    block = np.concatenate([
        [[0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1e-5, 1 / 3]],
        [[1.0, -2.0, 1e16, 123456789012345678.0, 0.1, 1e-300, np.pi]],
        rng.standard_normal((500, 7)) * 10.0 ** rng.integers(-20, 20, (500, 7))])
    text = csv_lines(block)
    back = np.loadtxt(text.splitlines(), delimiter=",")
    np.testing.assert_array_equal(back, block)                  # every double read back exactly
    assert np.signbit(back[0, 1])
    # shortest: as Python's repr (the shortest text that reads back), but for the
    # spelling of exponents (1e+16)
    line = text.split("\n")[1]
    assert line == "1.0,-2.0,1e+16,1.2345678901234568e+17,0.1,1e-300,3.141592653589793"
    assert len(text) < len(native.format_rows(block))
    # inf and nan: JSON has none, so the 17-digit formatter writes the block
    odd = block[:2].copy()
    odd[0, 0], odd[1, 1] = np.inf, np.nan
    assert csv_lines(odd) == native.format_rows(odd)
    assert csv_lines(block[:0]) == ""
