"""Each component's C description (fmu/description.py generates it,
native/description.h declares it) against the modelDescription.xml of the
pythonfmu FMU, and the C parameter checks (native/validate*.c) against the
messages the Python FMU logs.

The Python references: the slave classes of fmus/ run in this process
(``exit_initialization_mode``, the code the FMU runs), and for a sample
the built FMUs themselves through fmpy, their logger captured. The C is
compiled with the system cc into a shared library per component (its own
table) and called through ctypes; a probe file includes validate_classes.c
to reach its Python arithmetic (hypot, x ** 2) directly.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import random
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy.fmi1 import FMICallException

from fmu_host import Instance
from fjr_fmu import native
from fjr_fmu.fmu.build import slave_classes
from fjr_fmu.fmu.components import LOOP
from fjr_fmu.fmu.declaration import Declaration
from fjr_fmu.fmu.description import c_source, rows
from fjr_fmu.model.parameters import NO_PAYLOAD, Robot, Setup
from fjr_fmu.model.validated import ParameterError, Range, Validated

NATIVE = Path(native.__file__).parent
INT32 = (-2 ** 31, 2 ** 31 - 1)           # what an fmi2Integer can hold
# Where the slave's build (fmus/*.py) makes a Setup: the plant with its
# payload, the controller without (Controller -> hold_torque); the
# estimator's build makes none.
SETUP_IN_BUILD = {"plant": 1, "controller": 0, "estimator": None}
PREFIX = "x: initialisation failed: "     # fmi.Component._guard, instance "x"
SET_PREFIX = "x: setting variables failed: "
TYPES = {0: "Real", 1: "Integer", 2: "Boolean", 3: "String"}
CAUSALITIES = {0: "parameter", 1: "input", 2: "output", 3: "local"}

_c, _i, _d, _s = ctypes.c_char_p, ctypes.c_int, ctypes.c_double, ctypes.POINTER(ctypes.c_char_p)


class Variable(ctypes.Structure):        # fjr_variable_t of description.h
    _fields_ = [("name", _c), ("type", _i), ("causality", _i), ("tunable", _i), ("start", _d),
                ("start_string", _c), ("lo", _d), ("hi", _d), ("lo_open", _i), ("hi_open", _i),
                ("choices", _s), ("owner", _c), ("field", _c), ("doc", _c), ("group", _i),
                ("lo_int", _i), ("hi_int", _i)]


class Description(ctypes.Structure):     # fjr_description_t of description.h
    _fields_ = [("identifier", _c), ("name", _c), ("n_vars", _i),
                ("vars", ctypes.POINTER(Variable)), ("n_groups", _i), ("groups", _s),
                ("status_vr", _i), ("n_inputs", _i), ("n_outputs", _i),
                ("inputs", ctypes.POINTER(_i)), ("outputs", ctypes.POINTER(_i)), ("owners", _s)]


def _text(p) -> str | None:
    return None if p is None else p.decode()


def _strings(p) -> list[str]:
    out, i = [], 0
    while p[i] is not None:
        out.append(p[i].decode())
        i += 1
    return out


# the parameter checks' C files (standalone.SOURCES compiles them into each FMU)
VALIDATE = ("validate.c", "validate_text.c", "validate_classes.c")
PROBE = '#include "validate_classes.c"\n' \
        "double probe_hypot(double x, double y) { return py_hypot(x, y); }\n" \
        "double probe_squared(double x) { return squared(x); }\n"


def compile_component(declaration: Declaration, folder: Path) -> ctypes.CDLL:
    """The VALIDATE files with the declaration's generated table, as native.compile_to
    compiles the kernels (its flags), in strict C99."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        pytest.fail(f"the C description tests need a C compiler ({cc})")
    (folder / "description.c").write_text(c_source(declaration))
    (folder / "probe.c").write_text(PROBE)
    out = folder / f"{declaration.name}.so"
    others = [str(NATIVE / n) for n in VALIDATE if n != "validate_classes.c"]   # the probe's
    subprocess.run([cc, *native.CFLAGS, "-std=c99", "-pedantic", f"-I{NATIVE}",
                    str(folder / "probe.c"), *others, str(folder / "description.c"), "-o",
                    str(out), "-lm"],
                   check=True, capture_output=True, text=True)
    lib = ctypes.CDLL(str(out))
    for name in ("fjr_repr", "fjr_format_g"):
        getattr(lib, name).argtypes = [_d, _c, _i]
    lib.fjr_repr_string.argtypes = [_c, _c, _i]
    lib.fjr_check_groups.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, _c, _i]
    lib.fjr_check_setup.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, _i, _c, _i]
    lib.fjr_check_finite_parameters.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                                _i, _c, _i]
    lib.probe_hypot.argtypes, lib.probe_hypot.restype = [_d, _d], _d
    lib.probe_squared.argtypes = [_d]
    lib.probe_squared.restype = _d
    return lib


class Checks:
    """One component's compiled table and checks."""

    def __init__(self, lib: ctypes.CDLL):
        self.lib = lib
        self.d = Description.in_dll(lib, "fjr_description")
        self.vars = [self.d.vars[i] for i in range(self.d.n_vars)]
        self.vr = {v.name.decode(): i for i, v in enumerate(self.vars)}

    def _arrays(self, settings: dict):
        values = (_d * len(self.vars))(*[v.start for v in self.vars])
        strings = (_c * len(self.vars))(*[v.start_string for v in self.vars])
        for name, value in settings.items():
            if isinstance(value, str):
                strings[self.vr[name]] = value.encode()
            else:
                values[self.vr[name]] = float(value)
        return values, strings

    @staticmethod
    def _answer(failed: int, msg) -> str | None:
        return msg.value.decode() if failed else None

    def groups(self, settings: dict, size: int = 4096) -> str | None:
        values, strings = self._arrays(settings)
        msg = ctypes.create_string_buffer(max(size, 1))
        return self._answer(self.lib.fjr_check_groups(ctypes.byref(self.d), values, strings,
                                                      msg, size), msg)

    def setup(self, settings: dict, payload: int) -> str | None:
        values, strings = self._arrays(settings)
        msg = ctypes.create_string_buffer(4096)
        return self._answer(self.lib.fjr_check_setup(ctypes.byref(self.d), values, strings,
                                                     payload, msg, 4096), msg)

    def initialisation(self, component: str, settings: dict) -> str | None:
        """What the C says the FMU logs at exitInitializationMode (after
        the prefix), None if the parameters pass."""
        said = self.groups(settings)
        if said is None and SETUP_IN_BUILD[component] is not None:
            said = self.setup(settings, SETUP_IN_BUILD[component])
        return said

    def finite(self, settings: dict) -> str | None:
        vrs = (ctypes.c_uint * len(settings))(*[self.vr[n] for n in settings])
        values = (_d * len(settings))(*settings.values())
        msg = ctypes.create_string_buffer(4096)
        return self._answer(self.lib.fjr_check_finite_parameters(
            ctypes.byref(self.d), vrs, values, len(settings), msg, 4096), msg)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("x86_64-w64-mingw32-gcc") is None, reason="no mingw-w64 here")
def test_the_c_compiles_for_win64(tmp_path):
    for d in LOOP:
        (tmp_path / f"{d.name}.c").write_text(c_source(d))
        subprocess.run(["x86_64-w64-mingw32-gcc", "-c", "-std=c99", "-pedantic", "-O2",
                        "-ffp-contract=off", "-Wall", "-Werror", f"-I{NATIVE}",
                        str(tmp_path / f"{d.name}.c"), "-o", str(tmp_path / f"{d.name}.o")],
                       check=True)
    for name in VALIDATE:
        subprocess.run(["x86_64-w64-mingw32-gcc", "-c", "-std=c99", "-pedantic", "-O2",
                        "-ffp-contract=off", "-Wall", "-Werror", str(NATIVE / name), "-o",
                        str(tmp_path / (name[:-2] + ".o"))], check=True)


@pytest.fixture(scope="module")
def checks(tmp_path_factory) -> dict[str, Checks]:
    out = {}
    for d in LOOP:
        out[d.name] = Checks(compile_component(d, tmp_path_factory.mktemp(f"c_{d.name}")))
    return out


@pytest.fixture(scope="module")
def fmus(system) -> dict[str, Path]:
    """The session's pythonfmu FMUs (beside its system.ssp), by component."""
    return {d.name: system.parent / f"{d.identifier}.fmu" for d in LOOP}


SLAVES = {}


def slave(component: str, settings: dict | None = None):
    """An in-process instance of the component's slave class, its values set."""
    if not SLAVES:
        SLAVES.update({d.name: slave_classes()[d.identifier] for d in LOOP})
    inst = SLAVES[component](instance_name="x")
    for name, value in (settings or {}).items():
        inst.values[name] = value
    return inst


def python_initialisation(component: str, settings: dict) -> str | None:
    """What the Python slave logs at exitInitializationMode, after the prefix."""
    inst = slave(component, settings)
    inst.exit_initialization_mode()
    said = [m.msg for m in inst.log_queue if m.msg.startswith(PREFIX)]
    assert len(said) <= 1, said
    return said[0][len(PREFIX):] if said else None


def _md(path: Path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# --- the table against the built FMUs -----------------------------------------------

@pytest.mark.parametrize("component", [d.name for d in LOOP])
def test_the_table_is_the_model_description_of_the_pythonfmu_fmu(checks, fmus, component):
    c = checks[component]
    root = _md(fmus[component])
    svs = list(root.iter("ScalarVariable"))
    assert c.d.identifier.decode() == root.get("modelName") and c.d.name.decode() == component
    assert len(svs) == c.d.n_vars
    for sv in svs:
        vr = int(sv.get("valueReference"))
        v = c.vars[vr]
        kind = sv[0]
        assert (v.name.decode(), CAUSALITIES[v.causality], TYPES[v.type]) == \
            (sv.get("name"), sv.get("causality"), kind.tag), sv.get("name")
        variability = {0: "tunable" if v.tunable else "fixed", 1: "continuous", 2: "continuous",
                       3: "discrete"}[v.causality]
        assert sv.get("variability") == variability, sv.get("name")
        start = kind.get("start")
        if v.causality in (0, 1):
            # pythonfmu writes a start as f"{value:.16g}" (not always the
            # exact double: the exact one is checked against the slave below)
            text = {"Real": lambda: f"{v.start:.16g}", "Integer": lambda: str(int(v.start)),
                    "String": lambda: v.start_string.decode()}[kind.tag]()
            assert start == text, sv.get("name")
        else:
            assert start is None and v.start == 0.0 and v.start_string is None, sv.get("name")
        if v.doc is not None:
            assert sv.get("description").startswith(v.doc.decode() + " ["), sv.get("name")
    by_causality = {k: [int(sv.get("valueReference")) for sv in svs if sv.get("causality") == k]
                    for k in ("input", "output", "local")}
    assert [c.d.inputs[i] for i in range(c.d.n_inputs)] == by_causality["input"]
    assert [c.d.outputs[i] for i in range(c.d.n_outputs)] == by_causality["output"]
    assert [c.d.status_vr] == by_causality["local"]
    assert c.vars[c.d.status_vr].name == b"status"


@pytest.mark.parametrize("component", [d.name for d in LOOP])
def test_the_start_values_are_the_slaves_exactly(checks, component):
    c, inst = checks[component], slave(component)
    for vr, v in enumerate(c.vars):
        held = inst.values[v.name.decode()]
        if v.type == 3:
            assert v.start_string.decode() == held, v.name
        else:
            assert v.start == held and type(held) is (float if v.type == 0 else int), v.name


@pytest.mark.parametrize("declaration", LOOP, ids=[d.name for d in LOOP])
def test_the_table_carries_each_fields_metadata(checks, declaration):
    c = checks[declaration.name]
    assert _strings(c.d.groups) == [g for g, _ in declaration.groups]
    assert _strings(c.d.owners) == [cls.__name__ for _, cls in declaration.groups]
    fields = [(g, index, cls, f) for index, (g, cls) in enumerate(declaration.groups)
              for f in dataclasses.fields(cls)]
    for vr, (g, index, cls, f) in enumerate(fields):
        v, allowed = c.vars[vr], f.metadata["allowed"]
        assert (v.owner.decode(), v.field.decode(), v.doc.decode(), v.group) == \
            (cls.__name__, f.name, f.metadata["doc"], index)
        assert v.tunable == (g in declaration.tunable)
        if isinstance(allowed, Range):
            assert (v.lo, v.hi, v.lo_open, v.hi_open) == \
                (allowed.lo, allowed.hi, allowed.lo_open, allowed.hi_open), v.name
            assert (v.lo_int, v.hi_int) == (type(allowed.lo) is int, type(allowed.hi) is int)
            assert not v.choices
        else:
            assert _strings(v.choices) == list(allowed), v.name
    assert all(v.group == -1 and v.owner is None for v in c.vars[len(fields):])


# --- every declared parameter, just outside ------------------------------------------

def _outside(row) -> list:
    """Values just outside ``row``'s allowed set: past an inclusive bound by
    one double (math.nextafter) or one integer, an open bound itself, the
    non-finite ones; for a String an unknown choice."""
    allowed = row.allowed
    if isinstance(allowed, tuple):
        return ["foo"]
    out = []
    if row.type == "FJR_T_INTEGER":
        for bound, step in ((allowed.lo, -1), (allowed.hi, 1)):
            if math.isfinite(bound):
                value = int(bound) + (0 if (allowed.lo_open if step < 0 else allowed.hi_open)
                                      else step)
                if INT32[0] <= value <= INT32[1]:
                    out.append(value)
        return out
    for bound, is_open, away in ((allowed.lo, allowed.lo_open, -math.inf),
                                 (allowed.hi, allowed.hi_open, math.inf)):
        if math.isfinite(bound):
            out.append(float(bound) if is_open else math.nextafter(float(bound), away))
    return out + [math.nan, math.inf, -math.inf]


CASES = [(d.name, r.name, value) for d in LOOP for r in rows(d)
         if r.causality == "FJR_C_PARAMETER" for value in _outside(r)]


def test_every_declared_parameter_has_cases(fmus):
    declared = {(name, sv.get("name")) for name, path in fmus.items()
                for sv in _md(path).iter("ScalarVariable") if sv.get("causality") == "parameter"}
    fields = sum(len(dataclasses.fields(cls)) for d in LOOP for _, cls in d.groups)
    assert len(declared) == fields == 100
    assert {(c, name) for c, name, _ in CASES} == declared


@pytest.mark.parametrize("component, name, value", CASES,
                         ids=[f"{c}:{n}={v!r}" for c, n, v in CASES])
def test_a_value_outside_its_range_is_named_as_the_python_names_it(checks, component, name, value):
    expected = python_initialisation(component, {name: value})
    assert expected is not None and name in expected
    assert checks[component].initialisation(component, {name: value}) == expected


REAL_PARAMETERS = [(d.name, r.name) for d in LOOP for r in rows(d)
                   if r.causality == "FJR_C_PARAMETER" and r.type == "FJR_T_REAL"]


@pytest.mark.parametrize("component, name", REAL_PARAMETERS,
                         ids=[f"{c}:{n}" for c, n in REAL_PARAMETERS])
def test_setting_a_non_finite_parameter_is_refused_as_the_python_refuses_it(checks, component,
                                                                            name):
    c = checks[component]
    for value in (math.nan, math.inf, -math.inf):
        inst = slave(component)
        inst.set_real([c.vr[name]], [value])
        said = [m.msg for m in inst.log_queue]
        assert len(said) == 1 and said[0].startswith(SET_PREFIX), said
        assert c.finite({name: value}) == said[0][len(SET_PREFIX):]


def test_a_non_finite_input_passes_and_the_first_bad_parameter_is_named(checks):
    c = checks["plant"]
    assert c.finite({"tau[1]": math.nan, "robot.l1": 0.5}) is None
    assert c.finite({"tau[1]": math.nan, "robot.k1": math.inf, "robot.l1": math.nan}) == \
        "robot.k1 = inf: not a finite number"


# --- the checks of more than one field -------------------------------------------------

_D = Robot()
_DET_EDGE = (_D.d3 * _D.d3 + _D.d2 * _D.d2) / _D.d3         # d1 where d1 d3 - d3^2 - d2^2 crosses 0
_A2_LO, _A2_HI = _D.a2_consistent_range()
_X_EDGE = math.sqrt((_D.l1 + _D.l2) ** 2 - 0.2 ** 2)   # x_w where A = (x_w, -0.2) leaves the reach

CROSS = [   # (the rule, the values that break it)
    # D(q) singular at some q2
    ("Robot.check", {"robot.d1": 0.5}),
    ("Robot.check", {"robot.d1": 0.05, "robot.d2": 0.0}),
    # its d3 * d3 or d2 * d2 overflows to inf
    ("Robot.check", {"robot.d3": 1e200}),
    ("Robot.check", {"robot.d2": 1e160}),
    # a2 outside its consistent range (the plant's payload)
    ("Robot.with_payload", {"payload.a2": 0.2}),
    ("Robot.with_payload", {"payload.a2": 0.04}),
    ("Robot.with_payload", {"payload.a2": 0.35, "robot.d2": 0.1}),
    # the arm with the payload: its d1 overflows, the replaced Robot refuses it
    ("Robot.with_payload", {"robot.d1": 1.7976931348623157e308, "robot.d3": 1e150,
                            "payload.m": 50.0, "payload.a2": 1e150}),
    # side * side, a2 * a2 overflow to inf
    ("Payload.inertia_increments", {"payload.side": 1e200}),
    ("Payload.inertia_increments", {"robot.d2": 0.0, "payload.a2": 1e300}),
    # A or B out of reach
    ("Setup.check", {"wall.x_w": 0.9}),
    ("Setup.check", {"wall.x_w": 0.0, "task.y_A": 0.0}),
    ("Setup.check", {"task.y_B": 0.8}),
    ("Setup.check", {"robot.l2": 0.1}),
]
CROSS_CASES = [(d.name, rule, settings) for d in LOOP for rule, settings in CROSS
               if all(n in {r.name for r in rows(d)} for n in settings)]


@pytest.mark.parametrize("component, rule, settings", CROSS_CASES,
                         ids=[f"{c}:{r}:{s}" for c, r, s in CROSS_CASES])
def test_a_rule_of_several_fields_fails_as_the_python_fails(checks, component, rule, settings):
    expected = python_initialisation(component, settings)
    said = checks[component].initialisation(component, settings)
    assert said == expected
    if not (component == "estimator" and rule == "Setup.check"):   # it builds no Setup
        assert said is not None


def test_every_class_with_a_rule_of_several_fields_has_cases():
    overriding = {cls.__name__ for d in LOOP for _, cls in d.groups
                  if cls.check is not Validated.check}
    assert overriding == {rule.split(".")[0] for rule, _ in CROSS
                          if rule.endswith(".check") and rule != "Setup.check"}


def _python_setup(component: str, settings: dict) -> str | None:
    """Up to the Setup the slave's build makes: the groups as _built makes
    them and then Setup, the error as _guard and _fmu_names write it."""
    inst = slave(component, settings)
    try:
        groups = {g: inst.group(g) for g, _ in inst.groups}
        payload = SETUP_IN_BUILD[component]
        Setup(robot=groups["robot"], wall=groups["wall"], task=groups["task"],
              payload=groups["payload"] if payload else NO_PAYLOAD)
    except (ParameterError, OverflowError) as e:
        kind = "" if isinstance(e, ParameterError) else f"{type(e).__name__}: "
        return inst._fmu_names(f"{kind}{e}")
    return None


def _around(x: float, n: int = 3) -> list[float]:
    out, lo, hi = [x], x, x
    for _ in range(n):
        lo, hi = math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)
        out += [lo, hi]
    return sorted(out)


EDGES = ([(c, {"robot.d1": v}) for c in ("estimator", "controller") for v in _around(_DET_EDGE)]
         + [("plant", {"payload.a2": v}) for v in _around(_A2_LO) + _around(_A2_HI)]
         + [(c, {"wall.x_w": v}) for c in ("plant", "controller") for v in _around(_X_EDGE)])


@pytest.mark.parametrize("component, settings", EDGES, ids=[f"{c}:{s}" for c, s in EDGES])
def test_at_the_edge_of_a_rule_the_c_decides_as_the_python(checks, component, settings):
    # one double either side of the edge: the C must compute the same
    # doubles (pow, not x * x; a correctly rounded hypot) to decide the same
    assert checks[component].initialisation(component, settings) == \
        _python_setup(component, settings)


def test_the_edges_are_edges(checks):
    # both answers occur around each edge: the cases above test a boundary
    for component, key, edge in (("controller", "robot.d1", _DET_EDGE), ("plant", "payload.a2", _A2_LO),
                                 ("plant", "payload.a2", _A2_HI), ("plant", "wall.x_w", _X_EDGE)):
        said = {checks[component].initialisation(component, {key: v}) is None
                for v in _around(edge, 30)}
        assert said == {True, False}, (key, edge)


# --- strings in messages ---------------------------------------------------------------

# no NUL (an fmi2String ends there) and no unassigned code point (Python
# escapes those, fjr_repr_string does not: description.h)
ODD_STRINGS = ["", "Rigid", "it's", 'say "hi"', "both ' and \"", "back\\slash", "tab\tnew\nret\r",
               "\x01\x1f\x7f", "caf\u00e9 \u00fc", "nb\u00a0sp\u00ad", "\u2028\u200b\ufeff",
               "\ue000 private", "\U0001f600 smile", "Robot.x Wall.x_w", "xRobot.l1", "Robot.",
               "Robot.1", "Task._"]


@pytest.mark.parametrize("component, name", [("plant", "wall.model"),
                                             ("estimator", "estimation.mode")])
def test_an_unknown_choice_is_quoted_as_python_quotes_it(checks, component, name):
    for text in ODD_STRINGS:
        assert checks[component].groups({name: text}) == \
            python_initialisation(component, {name: text}), text


def test_repr_of_a_string_is_pythons(lib):
    out = ctypes.create_string_buffer(256)
    for text in ODD_STRINGS:
        lib.fjr_repr_string(text.encode(), out, 256)
        assert out.value.decode() == repr(text), text


def test_a_message_is_cut_to_the_buffer(checks):
    full = checks["plant"].groups({"robot.l1": -1.0})
    assert full == "robot.l1 = -1.0 is outside the allowed range (0, inf): length of link 1"
    assert checks["plant"].groups({"robot.l1": -1.0}, size=11) == full[:10]
    assert checks["plant"].groups({"robot.l1": -1.0}, size=1) == ""


# --- Python's numbers ------------------------------------------------------------------

@pytest.fixture(scope="module")
def lib(checks):
    return checks["plant"].lib


def _doubles(n: int) -> list[float]:
    rng = random.Random(20261219)
    bits = [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(n)]
    subnormal = [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(52)))[0] for _ in range(n // 10)]
    return (bits + subnormal + [float(2 ** k) for k in range(-1074, 1024)]
            + [10.0 ** k for k in range(-323, 309)] + [float(i) for i in range(-1000, 1001)]
            + [rng.uniform(-1e6, 1e6) for _ in range(n // 10)]
            + [5e-324, -0.0, math.inf, -math.inf, math.nan, 1e16, 1e15, 1e-4, 1e-5, 0.1 + 0.2,
               2 ** 53 + 0.0, 1.7976931348623157e308, 2.2250738585072014e-308])


@pytest.mark.slow
def test_repr_of_a_float_is_pythons_for_every_kind_of_double(lib):
    out = ctypes.create_string_buffer(64)
    wrong = []
    for x in _doubles(30_000):
        lib.fjr_repr(x, out, 64)
        if out.value.decode() != repr(x):
            wrong.append((repr(x), out.value))
    assert not wrong, wrong[:5]


def test_format_g_is_pythons(lib):
    out = ctypes.create_string_buffer(64)
    wrong = []
    for x in _doubles(50_000) + [-math.nan, 0.0001, 0.00001, 123456.5, 1234567.0, 0.05]:
        lib.fjr_format_g(x, out, 64)
        if out.value.decode() != f"{x:g}":
            wrong.append((repr(x), out.value))
    assert not wrong, wrong[:5]


def test_hypot_is_pythons_math_hypot(lib):
    rng = random.Random(7)
    pairs = [(rng.uniform(-1, 1) * 10 ** rng.uniform(-3, 2), rng.uniform(-1, 1) * 10 ** rng.uniform(-3, 2))
             for _ in range(100_000)]
    pairs += [(x, y) for x, y in zip(_doubles(20_000), _doubles(20_000)[::-1])
              if math.isfinite(x) and math.isfinite(y)]
    pairs += [(x, x * rng.uniform(0.999, 1.001)) for x in (rng.random() for _ in range(20_000))]
    pairs += [(5e-324, 5e-324), (1e-310, 3e-310), (1.7e308, 1.7e308), (3.0, 4.0), (0.0, 0.0),
              (-0.0, 5.0), (0.5, -0.2)]
    wrong = [(x, y) for x, y in pairs if lib.probe_hypot(x, y) != math.hypot(x, y)]
    assert not wrong, wrong[:5]


def test_a_square_is_the_product_the_python_spells(lib):
    # parameters.py squares as x * x (x ** 2 is the platform's pow, whose last
    # bit differs between C libraries): so does validate_classes.c, overflow and all
    rng = random.Random(11)
    xs = [rng.uniform(0.5, 2) * 10 ** rng.uniform(-3, 3) for _ in range(100_000)]
    xs += [x for x in _doubles(20_000) if math.isfinite(x)] + [1e-160, 1e-170, 1e154, 1.4e154]
    wrong = [x for x in xs if lib.probe_squared(x) != x * x]
    assert not wrong, wrong[:5]


# --- through the built FMUs (the real reference) -------------------------------------

FMU_CASES = [
    ("plant", {"robot.k1": -1.0}), ("plant", {"noise.seed": -1}), ("plant", {"wall.model": "foo"}),
    ("plant", {"robot.d1": 0.5}), ("plant", {"payload.a2": 0.2}), ("plant", {"wall.x_w": 0.9}),
    ("plant", {"integration.substeps": 10001}), ("plant", {"robot.d3": 1e200}),
    ("controller", {"gains.kp": math.nextafter(1e76, math.inf)}), ("controller", {"wall.x_w": 0.9}),
    ("controller", {"sampling.h": math.nextafter(1.0, 2.0)}),
    ("estimator", {"estimation.mode": "kalman"}), ("estimator", {"estimation.r_q": 0.0}),
    ("estimator", {"wall.x_w": 0.9}),
]


@pytest.mark.parametrize("component, settings", FMU_CASES, ids=[f"{c}:{s}" for c, s in FMU_CASES])
def test_the_fmu_logs_what_the_c_says(checks, fmus, component, settings):
    logs = []
    inst = Instance(fmus[component], name="x", parameters=settings, logs=logs)
    try:
        said = checks[component].initialisation(component, settings)
        if said is None:
            inst.initialize()              # passes: the estimator builds no Setup
            assert not [m for _, m in logs if "failed" in m], logs
        else:
            with pytest.raises(FMICallException, match="status 3"):
                inst.initialize()
            assert [m for _, m in logs if "failed" in m] == [PREFIX + said]
    finally:
        inst.free()


def test_the_fmu_refuses_a_non_finite_parameter_as_the_c_says(checks, fmus):
    logs = []
    inst = Instance(fmus["plant"], name="x", logs=logs)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        with pytest.raises(FMICallException, match="status 3"):
            inst.set({"robot.l1": math.nan})
        assert [m for _, m in logs if "failed" in m] == \
            [SET_PREFIX + checks["plant"].finite({"robot.l1": math.nan})]
    finally:
        inst.free()
