"""The standalone C FMUs (fjr-cosim build --standalone) against the pythonfmu
ones: the same model description, the same results byte for byte, the same
messages for every failure, and nothing on the host but the C runtime.
(tests/test_fmus.py and tests/test_other_hosts.py run their tests on both
flavours too; tests/test_c_host.py runs them with no Python at all.)"""

import math
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

import bounds
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fjr_fmu.cosim.fmu import callbacks_logging_to
from fjr_fmu.fmu import standalone
from fjr_fmu.fmu.build import BuildError
from fjr_fmu.fmu.components import LOOP
from fjr_fmu.fmu.description import rows
from fjr_fmu.model.scenarios import SCENARIOS
from fjr_fmu.model.sensors import BLOCK
from fjr_fmu.model.validated import Range

NAMES = [d.identifier for d in LOOP]
DECLARATION = {d.identifier: d for d in LOOP}
H = 1e-3


@pytest.fixture(scope="module")
def pair(system, standalone_system, tmp_path_factory):
    """flavour -> identifier -> the FMU, as each system.ssp carries it."""
    out = {}
    for flavour, ssp in (("pythonfmu", system), ("standalone", standalone_system)):
        folder = tmp_path_factory.mktemp(flavour)
        with zipfile.ZipFile(ssp) as z:
            z.extractall(folder)
        out[flavour] = {n: folder / "resources" / f"{n}.fmu" for n in NAMES}
    return out


@pytest.fixture(scope="module")
def unzipped(pair):
    """Each FMU extracted once (instances are made from the folders)."""
    folders = {(f, n): extract(str(p)) for f, fmus in pair.items() for n, p in fmus.items()}
    yield folders
    for folder in folders.values():
        shutil.rmtree(folder, ignore_errors=True)


def _root(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# --- what a host reads ------------------------------------------------------------------

def _same_tree(a, b, where):
    assert a.tag == b.tag, where
    ignore = {"guid", "generationTool"} if a.tag == "fmiModelDescription" else set()
    attributes = lambda e: {k: v for k, v in e.attrib.items() if k not in ignore}   # noqa: E731
    assert attributes(a) == attributes(b), f"{where}/{a.tag}"
    assert (a.text or "").strip() == (b.text or "").strip(), f"{where}/{a.tag}"
    assert len(a) == len(b), f"{where}/{a.tag}: {len(a)} children against {len(b)}"
    for i, (x, y) in enumerate(zip(a, b)):
        _same_tree(x, y, f"{where}/{a.tag}[{i}]")


@pytest.mark.parametrize("name", NAMES)
def test_the_model_descriptions_agree_field_by_field(pair, name):
    # variables, value references, units, ranges, starts, DefaultExperiment,
    # ModelStructure and InitialUnknowns, capability flags: all of it
    python, c = _root(pair["pythonfmu"][name]), _root(pair["standalone"][name])
    _same_tree(python, c, name)
    assert c.get("generationTool") == standalone.GENERATION_TOOL
    assert c.get("guid") != python.get("guid")


def _needed_linux(binary: Path) -> set[str]:
    done = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True)
    return {line.split("[")[1].split("]")[0] for line in done.stdout.splitlines() if "(NEEDED)" in line}


@pytest.mark.parametrize("name", NAMES)
def test_the_linux64_binaries_need_only_libc_and_libm_and_export_only_fmi2(pair, name, tmp_path):
    if shutil.which("readelf") is None:
        pytest.skip("needs readelf (Debian package binutils)")
    with zipfile.ZipFile(pair["standalone"][name]) as z:
        binary = Path(z.extract(f"binaries/linux64/{name}.so", tmp_path))
    assert _needed_linux(binary) <= {"libc.so.6", "libm.so.6"}
    done = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True,
                          text=True, check=True)
    exported = [line.split()[-1] for line in done.stdout.splitlines() if line.split()[1] == "T"]
    assert exported and all(s.startswith("fmi2") for s in exported), exported


@pytest.mark.parametrize("name", NAMES)
def test_the_win64_binaries_need_only_the_c_runtime_and_kernel32(pair, name, tmp_path):
    objdump = "x86_64-w64-mingw32-objdump"
    if shutil.which(objdump) is None:
        pytest.skip("needs x86_64-w64-mingw32-objdump (Debian package binutils-mingw-w64-x86-64)")
    with zipfile.ZipFile(pair["standalone"][name]) as z:
        if f"binaries/win64/{name}.dll" not in z.namelist():
            pytest.skip("built without win64 (Debian package gcc-mingw-w64-x86-64)")
        binary = Path(z.extract(f"binaries/win64/{name}.dll", tmp_path))
    done = subprocess.run([objdump, "-p", str(binary)], capture_output=True, text=True, check=True)
    dlls = {line.split(":")[1].strip().lower() for line in done.stdout.splitlines()
            if "DLL Name:" in line}
    assert dlls and dlls <= {"kernel32.dll", "msvcrt.dll"}, dlls


def test_a_missing_cross_compiler_leaves_win64_out_with_a_line_naming_its_package(monkeypatch):
    monkeypatch.setitem(standalone.PLATFORMS, "win64",
                        ("no-such-mingw-gcc",) + standalone.PLATFORMS["win64"][1:])
    assert "win64" not in standalone.compilers()
    assert standalone.missing_platforms() == [
        "win64: no no-such-mingw-gcc (Debian package gcc-mingw-w64-x86-64): left out"]


@pytest.mark.slow
def test_a_kernel_that_does_not_compile_fails_the_build_with_the_compilers_message(tmp_path,
                                                                                  monkeypatch):
    broken = tmp_path / "native"
    shutil.copytree(standalone.NATIVE, broken, ignore=shutil.ignore_patterns("*.so", "__pycache__"))
    source = broken / "plant.c"
    source.write_text(source.read_text() + "\nint fjr_broken(void) { return undeclared_name; }\n")
    monkeypatch.setattr(standalone, "NATIVE", broken)
    with pytest.raises(BuildError, match="undeclared_name"):
        standalone.compile_binary(LOOP[2], "linux64")


# --- the same results -----------------------------------------------------------------

def _run(ssp, out, *args):
    done = subprocess.run([sys.executable, "-m", "fjr_fmu", "run", str(ssp), "-o", str(out),
                           *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out.read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_every_scenario_gives_the_pythonfmu_csv_byte_for_byte(system, standalone_system, scenario,
                                                             algorithm, tmp_path):
    args = ("--parameter-set", scenario, "--algorithm", algorithm)
    python = _run(system, tmp_path / "python.csv", *args)
    assert _run(standalone_system, tmp_path / "c.csv", *args) == python


@pytest.mark.slow
def test_contact_events_and_a_tunable_gain_give_the_same_csv(system, standalone_system, tmp_path):
    # a compliant wall: contact lost and regained, events inside the step;
    # a gain other than the parameter set's
    args = ("--stop-time", "0.6", "--set", "plant.wall.model=compliant", "--set",
            "controller.wall.model=compliant", "--set", "controller.gains.kp=30")
    python = _run(system, tmp_path / "python.csv", *args)
    assert _run(standalone_system, tmp_path / "c.csv", *args) == python
    contact = np.genfromtxt(python.decode().splitlines(), delimiter=",", names=True)["plantcontact"]
    assert len(set(contact)) == 2, "no contact event: the test shows nothing"


# --- the same messages ------------------------------------------------------------------

class Host:
    """One instance through fmpy's FMU2Slave, its log and each call's status."""

    def __init__(self, unzipped, flavour, name):
        path_md = read_model_description(str(unzipped[flavour, name]))
        self.vr = {v.name: v.valueReference for v in path_md.modelVariables}
        self.type = {v.name: v.type for v in path_md.modelVariables}
        self.name, self.logs, self.statuses = name, [], []
        self.fmu = FMU2Slave(guid=path_md.guid, unzipDirectory=unzipped[flavour, name],
                             modelIdentifier=name, instanceName="x")
        self.fmu.instantiate(loggingOn=False, callbacks=callbacks_logging_to(self.logs))

    def call(self, method, *args):
        try:
            result = getattr(self.fmu, method)(*args)
            self.statuses.append(0)
            return result
        except FMICallException as e:
            self.statuses.append(e.status)

    def set(self, name, value):
        setter = {"Real": "setReal", "Integer": "setInteger", "String": "setString"}[self.type[name]]
        self.call(setter, [self.vr[name]], [value])

    def start(self, **values):
        self.call("setupExperiment", None, 0.0)
        self.call("enterInitializationMode")
        for name, value in values.items():
            self.set(name.replace("__", "."), value)
        self.call("exitInitializationMode")

    def step(self, k, h=H):
        self.call("doStep", k * h, h)

    def free(self):
        self.fmu.freeInstance()


def _outside(allowed, value):
    """A value just outside ``allowed`` (a Range or choices), or None."""
    if isinstance(allowed, tuple):
        return "bogus"
    if isinstance(allowed, Range):
        if allowed.lo != -math.inf:
            lo = allowed.lo if allowed.lo_open else math.nextafter(allowed.lo, -math.inf)
            return int(allowed.lo) - 1 if isinstance(value, int) else lo
        if allowed.hi != math.inf:
            hi = allowed.hi if allowed.hi_open else math.nextafter(allowed.hi, math.inf)
            return int(allowed.hi) + 1 if isinstance(value, int) else hi
    return None


def _parameter_cases():
    cases = []
    for d in LOOP:
        for row in rows(d):
            if row.causality != "FJR_C_PARAMETER":
                continue
            bad = _outside(row.allowed, row.start)
            cases.append((d.identifier, row.name, bad if bad is not None else math.inf))
    return cases


PARAMETERS = _parameter_cases()


def test_every_declared_parameter_has_its_case():
    declared = sum(1 for d in LOOP for r in rows(d) if r.causality == "FJR_C_PARAMETER")
    assert len(PARAMETERS) == declared > 90


def _both(unzipped, name, script):
    out = []
    for flavour in ("pythonfmu", "standalone"):
        host = Host(unzipped, flavour, name)
        script(host)
        out.append((host.statuses, host.logs))
        host.free()
    return out


@pytest.mark.parametrize("name, parameter, value", PARAMETERS)
def test_a_parameter_outside_its_range_fails_initialisation_alike(unzipped, name, parameter, value):
    (s_py, log_py), (s_c, log_c) = _both(unzipped, name, lambda h: h.start(**{
        parameter.replace(".", "__"): value}))
    assert 3 in s_py, log_py
    assert (s_c, log_c) == (s_py, log_py)


@pytest.mark.parametrize("case", bounds.CASES, ids=str)
def test_each_bound_accepted_where_closed_and_the_next_value_refused_alike(unzipped, case):
    (s_py, log_py), (s_c, log_c) = _both(unzipped, case.identifier, lambda h: h.start(**{
        case.parameter.replace(".", "__"): case.value}))
    if case.accepted:
        assert s_py == [0, 0, 0, 0], log_py
    else:
        assert 3 in s_py and f"{case.parameter} = " in str(log_py), log_py
    assert (s_c, log_c) == (s_py, log_py)


def test_the_bound_cases_cover_every_declared_parameter():
    # each parameter with a Range has two cases per finite end; the rest
    # (choices, or no finite end) are covered by the cases above
    for identifier, row in bounds.parameters():
        finite = [b for b in (getattr(row.allowed, "lo", -math.inf),
                              getattr(row.allowed, "hi", math.inf)) if not math.isinf(b)]
        mine = [c for c in bounds.CASES if (c.identifier, c.parameter) == (identifier, row.name)]
        assert len(mine) == 2 * len(finite), (identifier, row.name)
    assert len(bounds.parameters()) == len(PARAMETERS) == 100
    # 100 parameters: 87 with a finite end; 13 without one, 4 choices (wall.model
    # three times, estimation.mode) and 9 any real (wall.x_w, task.y_A, task.y_B
    # in each FMU), refused as "bogus" and as inf by the test above
    assert len({(c.identifier, c.parameter) for c in bounds.CASES}) == 87


def _stretched(h):
    h.start()
    h.set(DECLARATION[h.name].inputs[1].name, 0.0)       # q_meas[2] or q_hat[2]
    h.step(0)                                             # held at t0: values may come later
    h.step(1)


def _fixed_after_start(h):
    h.start()
    h.step(0)
    h.set(next(n for n in h.vr if n.startswith("robot.")), 2.0)


SCRIPTS = {
    "a NaN input": lambda h: (h.start(), h.step(0),
                              h.set(DECLARATION[h.name].inputs[-1].name, float("nan")), h.step(1)),
    "a wrong communication point": lambda h: (h.start(), h.step(0), h.step(5)),
    "a wrong step size": lambda h: (h.start(), h.step(0, h=2.5e-3)),
    "reads of wrong value references": lambda h: (
        h.start(), h.call("getReal", [99999]), h.call("getInteger", [0]),
        h.call("getString", [h.vr["status"]]), h.call("getBoolean", [2 ** 32 - 1])),
    "a fixed parameter after initialisation": _fixed_after_start,
    "a stretched arm": _stretched,
    "a step before initialisation": lambda h: h.step(0),
    "a non-finite parameter set": lambda h: h.set(next(n for n in h.vr if n.startswith("task.")),
                                                 float("inf")),
}


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case", list(SCRIPTS))
def test_each_failure_is_reported_alike(unzipped, name, case):
    if case in ("a stretched arm", "a wrong step size") and name == "FjrPlant":
        pytest.skip("the plant has no link-angle inputs and integrates any step")
    (s_py, log_py), (s_c, log_c) = _both(unzipped, name, SCRIPTS[case])
    assert 3 in s_py and log_py, (s_py, log_py)
    assert s_c == s_py
    assert log_c == log_py


def test_a_diverging_plant_and_a_singular_controller_are_reported_alike(unzipped):
    def diverge(h):
        h.start()
        h.set("tau[1]", 1e9)
        for k in range(50):
            h.step(k)

    def singular(h):
        h.start()
        h.set("q_hat[2]", 1e-300)       # sin q2 != 0, and yet cond(J) is astronomic
        h.step(0)
    for name, script in (("FjrPlant", diverge), ("FjrController", singular)):
        (s_py, log_py), (s_c, log_c) = _both(unzipped, name, script)
        assert 3 in s_py, log_py
        assert (s_c, log_c) == (s_py, log_py)


# --- hostile states -------------------------------------------------------------------

OFFSETS_C = r"""
#include <stddef.h>
#include <stdio.h>
#include "instance.h"
#define O(f) printf(#f " %zu\n", offsetof(fjr_core_t, f))
int main(void) {
    O(kind); O(t0); O(h); O(k); O(held); O(m.plant.cursor); O(m.plant.contact); O(m.plant.rng);
    O(m.lqe.started); O(m.controller.state.started);
    printf("size %zu\n", sizeof(fjr_core_t));
    return 0;
}
"""


@pytest.fixture(scope="module")
def offsets(tmp_path_factory):
    """Where each field a step uses as an index, count or flag lies in a
    serialised core (the C's own layout)."""
    folder = tmp_path_factory.mktemp("offsets")
    (folder / "o.c").write_text(OFFSETS_C)
    subprocess.run(["cc", f"-I{standalone.NATIVE}", f"-DFJR_NOISE_BLOCK={BLOCK}", "-o",
                    str(folder / "o"), str(folder / "o.c")], check=True)
    out = subprocess.run([str(folder / "o")], capture_output=True, text=True, check=True).stdout
    return {line.split()[0]: int(line.split()[1]) for line in out.splitlines()}


def _core_at(blob: bytes) -> int:
    """The byte where the core begins (the format of native/instance_state.c)."""
    at = 8 + 4
    (n,) = struct.unpack_from("<I", blob, at)
    at += 4 + n
    (n_vars,) = struct.unpack_from("<I", blob, at)
    at += 4 + 8 * n_vars
    for _ in range(n_vars):
        (n,) = struct.unpack_from("<I", blob, at)
        at += 4 + (0 if n == 0xFFFFFFFF else n)
    return at + 4


def _signed(blob: bytearray) -> bytes:
    h = 1469598103934665603
    for byte in bytes(blob[:-8]):
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    struct.pack_into("<Q", blob, len(blob) - 8, h)
    return bytes(blob)


# field, struct format, values refused, values taken
HOSTILE = {
    "FjrPlant": [
        ("m.plant.cursor", "<d", [-1.0, BLOCK + 1.0, 1e9, math.nan, 0.5], [0.0, float(BLOCK)]),
        ("m.plant.contact", "<d", [-1.0, 2.0, 1e9, math.nan], [0.0, 1.0]),
        ("m.plant.rng", "<d", [-1.0, 2.0 ** 32, math.nan, 0.5, 1e300], [0.0, 2.0 ** 32 - 1]),
        ("k", "<q", [-1, 2 ** 53 + 1], [0, 7]),
        ("held", "<q", [-1, 10 ** 9], [0]),
        ("kind", "<i", [1, 3, 7, -7], [0]),
        ("h", "<d", [-1e-3, math.nan, math.inf], [0.0, 1e-3]),
    ],
    "FjrEstimator": [("m.lqe.started", "<d", [-1.0, 2.0, math.nan, 1e9], [0.0, 1.0]),
                     ("kind", "<i", [0, 2, 3], [1])],
    "FjrController": [("m.controller.state.started", "<d", [-1.0, 2.0, math.nan], [0.0, 1.0])],
}


@pytest.mark.parametrize("name", NAMES)
def test_state_values_out_of_their_bounds_are_refused_naming_the_field(unzipped, offsets, name):
    """A state whose every byte is well formed and signed, but whose values
    a step would use as an index, count or flag are out of bounds (a cursor
    of 1e9 would read outside the noise block): refused at fmi2DeSerializeFMUstate
    with fmi2Error and the field named; in bounds, taken."""
    host = Host(unzipped, "standalone", name)
    host.start(**({"estimation__mode": "lqe"} if name == "FjrEstimator" else {}))
    for k in range(7):
        host.step(k)
    state = host.call("getFMUstate")
    blob = host.call("serializeFMUstate", state)
    core = _core_at(blob)
    for field, fmt, refused, taken in HOSTILE[name]:
        for value in refused + taken:
            bad = bytearray(blob)
            struct.pack_into(fmt, bad, core + offsets[field], value)
            host.logs.clear()
            handle = host.call("deSerializeFMUstate", _signed(bad))
            if value in taken or (isinstance(value, float) and any(
                    isinstance(t, float) and t == value for t in taken)):
                assert host.statuses[-1] == 0, (field, value, host.logs)
                host.call("freeFMUstate", handle)
            else:
                assert host.statuses[-1] == 3, (field, value)
                assert host.logs and "reading a serialised FMU state failed" in host.logs[-1][1]
    for flip in range(0, len(blob), max(1, len(blob) // 97)):     # damaged bytes: the checksum
        bad = bytearray(blob)
        bad[flip] ^= 0x5A
        host.call("deSerializeFMUstate", bytes(bad))
        assert host.statuses[-1] == 3
    for cut in (0, 7, 8, 30, len(blob) // 2, len(blob) - 1):
        host.call("deSerializeFMUstate", blob[:cut])
        assert host.statuses[-1] == 3
    good = host.call("deSerializeFMUstate", blob)      # and the instance goes on
    host.call("setFMUstate", good)
    host.step(7)
    assert host.statuses[-1] == 0
    host.free()


def test_a_cursor_out_of_the_block_is_refused_naming_it(unzipped, offsets):
    host = Host(unzipped, "standalone", "FjrPlant")
    host.start()
    host.step(0)
    blob = host.call("serializeFMUstate", host.call("getFMUstate"))
    bad = bytearray(blob)
    struct.pack_into("<d", bad, _core_at(blob) + offsets["m.plant.cursor"], 1e9)
    host.call("deSerializeFMUstate", _signed(bad))
    assert host.logs[-1] == (3, "x: reading a serialised FMU state failed: field "
                                "model.sensors.draws.cursor holds a value out of its bounds")
    host.free()


@pytest.mark.parametrize("name", NAMES)
def test_a_state_serialised_by_one_instance_continues_in_a_fresh_one(unzipped, name):
    outputs = [v.name for v in DECLARATION[name].outputs]
    a = Host(unzipped, "standalone", name)
    a.start()
    for k in range(40):
        a.step(k)
    blob = a.call("serializeFMUstate", a.call("getFMUstate"))
    for k in range(40, 60):
        a.step(k)
    expected = a.call("getReal", [a.vr[o] for o in outputs])
    b = Host(unzipped, "standalone", name)
    b.call("setFMUstate", b.call("deSerializeFMUstate", blob))
    for k in range(40, 60):
        b.step(k)
    assert b.statuses.count(0) == len(b.statuses), b.logs
    assert b.call("getReal", [b.vr[o] for o in outputs]) == expected
    a.free()
    b.free()


@pytest.mark.parametrize("name", NAMES)
def test_a_state_restored_in_initialisation_mode_then_started_is_treated_alike(unzipped, name):
    # a host restores a state of a stepped run while the instance is being
    # initialised again (after fmi2Reset): what exitInitializationMode then
    # builds, the outputs at t0 and the next steps, is the same in both flavours
    outputs = [v.name for v in DECLARATION[name].outputs]
    seen = []
    for flavour in ("pythonfmu", "standalone"):
        h = Host(unzipped, flavour, name)
        h.start()
        for k in range(20):
            h.step(k)
        state = h.call("getFMUstate")
        h.call("reset")
        h.call("setupExperiment", None, 0.0)
        h.call("enterInitializationMode")
        h.call("getReal", [h.vr[o] for o in outputs])         # the start outputs, computed
        h.call("setFMUstate", state)
        h.call("exitInitializationMode")
        rows = [h.call("getReal", [h.vr[o] for o in outputs])]
        for k in (0, 20):                                     # one of the two is expected
            h.call("doStep", k * H, H)
            rows.append(h.call("getReal", [h.vr[o] for o in outputs]))
        seen.append((h.statuses, h.logs, rows))
        h.free()
    assert seen[1] == seen[0]


def _fake_compiler(folder: Path, name: str, says: str = "", code: int = 0) -> Path:
    """An executable ``name`` in ``folder`` that writes ``says`` to stderr and exits ``code``."""
    path = folder / name
    path.write_text(f"#!/bin/sh\nprintf '%s\\n' '{says}' >&2\nexit {code}\n")
    path.chmod(0o755)
    return path


def test_the_compilers_are_the_commands_found_on_the_path(tmp_path, monkeypatch):
    linux, windows = standalone.PLATFORMS["linux64"][0], standalone.PLATFORMS["win64"][0]
    monkeypatch.setenv("PATH", str(tmp_path))
    assert standalone.compilers() == {}
    _fake_compiler(tmp_path, linux)
    assert standalone.compilers() == {"linux64": linux}
    _fake_compiler(tmp_path, windows)
    assert standalone.compilers() == {"linux64": linux, "win64": windows}


def test_a_build_without_a_c_compiler_or_whose_shim_fails_says_which(tmp_path, monkeypatch):
    from fjr_fmu.fmu import build
    monkeypatch.setattr(standalone, "compilers", lambda: {})
    with pytest.raises(BuildError) as no_compiler:
        standalone.build_all_standalone(tmp_path / "out")
    assert str(no_compiler.value) == (f"no C compiler ({standalone.PLATFORMS['linux64'][0]}) found: "
                                      f"apt-get install gcc")
    monkeypatch.setenv("CC", "no-such-cc-here")
    with pytest.raises(BuildError) as missing:
        build.compile_shim("FjrPlant", 0)
    assert str(missing.value) == ("no C compiler (no-such-cc-here) found: the FMU binary is a small "
                                  "C shim (apt-get install gcc)")
    monkeypatch.setenv("CC", str(_fake_compiler(tmp_path, "cc", "fjr_shim.c:1: error: nope", 1)))
    with pytest.raises(BuildError) as failed:
        build.compile_shim("FjrPlant", 0)
    assert str(failed.value) == "compiling the FMU shim failed: fjr_shim.c:1: error: nope"


def test_the_source_hash_changes_with_a_carried_files_name_or_contents(tmp_path, monkeypatch):
    # The FMU's package copy is named by it (fjr_fmu_<hash>): two FMUs of
    # different code must never share a name in one process's sys.modules.
    from fjr_fmu.fmu import build
    package, slaves = tmp_path / "pkg", tmp_path / "fmus"
    for name in build.CARRIED:
        path = package / name if name.endswith(".py") else package / name / "a.py"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x = 1\n")
    slaves.mkdir()
    (slaves / "slave.py").write_text("y = 2\n")
    monkeypatch.setattr(build, "PACKAGE", package)
    monkeypatch.setattr(build, "SLAVES_DIR", slaves)
    first = build.source_hash()
    assert build.source_hash() == first and len(first) == 12
    carried = package / build.CARRIED[1] / "a.py"
    carried.rename(carried.with_name("b.py"))                    # the same bytes, another name
    renamed = build.source_hash()
    assert renamed != first
    carried.with_name("b.py").write_text("x = 2\n")
    assert build.source_hash() not in (first, renamed)
