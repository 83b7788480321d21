"""The sensors' noise in C (native/noise.c) against numpy, the reference:
np.random.default_rng(seed).standard_normal, to the bit, and the
generator's state as eight 32-bit words in doubles (native/noise.h)."""

import shutil
import subprocess
import sys

import numpy as np
import pytest

from fjr_fmu import native
from fjr_fmu.model import sensors
from fjr_fmu.model.parameters import Noise
from fjr_fmu.model.sensors import BLOCK, NoiseStateError, Sensors

NOR_R = 3.6541528853610088      # numpy's ziggurat_nor_r: beyond it only the tail path returns
BAD_STATE = 1                   # noise.h's FJR_RNG_BAD_STATE
SEEDS = [0, 1, 2, 12345, 2 ** 31 - 1]
UNIT = Noise(seed=12345, sigma_q=1.0, sigma_qd=1.0, sigma_qm=1.0, sigma_qmd=1.0, sigma_f=1.0)


@pytest.fixture
def lib():
    lib = native.kernels()
    if lib is None:
        pytest.skip("no compiled kernels here")
    return lib


def numpy_words(bit_generator) -> list[int]:
    """numpy's PCG64 state as noise.h lays it out: state then increment,
    each as four 32-bit words, most significant first."""
    s = bit_generator.state["state"]
    return [(v >> k) & 0xFFFFFFFF for v in (s["state"], s["inc"]) for k in (96, 64, 32, 0)]


def c_seed(lib, seed) -> np.ndarray:
    rng = np.full(8, -1.0)
    lib.fjr_rng_seed(rng.ctypes.data, seed)
    return rng


def c_normals(lib, rng, n) -> np.ndarray:
    out = np.empty(n)
    assert lib.fjr_rng_normals(rng.ctypes.data, out.ctypes.data, n) == 0
    return out


@pytest.mark.parametrize("seed", SEEDS + [2 ** 32, 2 ** 64 - 1])     # 2^32 on: two entropy words
def test_the_seed_is_numpys_seed_sequence_into_pcg64(lib, seed):
    words = c_seed(lib, seed)
    assert words.tolist() == numpy_words(np.random.PCG64(seed))
    assert sensors.seeded(seed).tolist() == words.tolist()


@pytest.mark.parametrize("seed", SEEDS)
def test_the_normals_are_numpys_to_the_bit(lib, seed):
    n = 2_000_000 if seed == 1 else 200_000
    numpy_rng = np.random.default_rng(seed)
    expected = numpy_rng.standard_normal(n)
    rng = c_seed(lib, seed)
    # drawn in uneven pieces: the stream goes on across calls as one
    pieces = [1, 9 * BLOCK, 12345]
    got = np.concatenate([c_normals(lib, rng, m) for m in pieces + [n - sum(pieces)]])
    np.testing.assert_array_equal(got, expected)
    assert rng.tolist() == numpy_words(numpy_rng.bit_generator)    # the state after n draws
    tail = int(np.count_nonzero(np.abs(got) > NOR_R))
    # P(|x| > r) = erfc(r / sqrt 2) = 2.58e-4: the tail path was taken (n p >= 52)
    assert tail > 0.5 * 2.58e-4 * n
    if n >= 2_000_000:
        # Raw words the draws used beyond one each, counted on numpy's own
        # PCG64: the tail alone uses 2 per try, and a try at r = 3.65 is
        # accepted more often than not, so without the wedges this would be
        # below 5 per tail sample; it is about 80 (0.7 % of the draws leave
        # the rectangles, nearly all into the wedge test).
        extra = _words_used(seed, n, numpy_words(numpy_rng.bit_generator)) - n
        assert extra > 20 * tail


def _words_used(seed, n, final) -> int:
    """How many 64-bit outputs of PCG64(seed) lead to the state ``final`` (at least n)."""
    bits = np.random.PCG64(seed)
    bits.advance(n)
    k = n
    while numpy_words(bits) != final:
        bits.random_raw()
        k += 1
        assert k < 2 * n
    return k


def test_the_state_round_trips_through_its_words(lib):
    rng = c_seed(lib, 7)
    c_normals(lib, rng, 12345)
    saved = rng.copy()
    ahead = c_normals(lib, rng, 5000)
    rng[:] = saved                                      # restored, as an FMU state restores it
    np.testing.assert_array_equal(c_normals(lib, rng, 5000), ahead)
    # and numpy's PCG64 set from the same words goes on with the same numbers
    bits = np.random.PCG64(0)
    w = [int(v) for v in saved]
    bits.state = {"bit_generator": "PCG64", "has_uint32": 0, "uinteger": 0,
                  "state": {"state": int("".join(f"{v:08x}" for v in w[:4]), 16),
                            "inc": int("".join(f"{v:08x}" for v in w[4:]), 16)}}
    np.testing.assert_array_equal(np.random.Generator(bits).standard_normal(5000), ahead)


HOSTILE = [-1.0, 2.0 ** 32, float("nan"), 1e300, float("inf"), -float("inf"), 0.5, -0.0 - 1e-300]


@pytest.mark.parametrize("bad", HOSTILE)
@pytest.mark.parametrize("at", [0, 3, 7])
def test_hostile_words_are_refused_without_a_crash(lib, bad, at):
    rng = c_seed(lib, 1)
    rng[at] = bad
    before, out = rng.copy(), np.full(9, 42.0)
    assert lib.fjr_rng_normals(rng.ctypes.data, out.ctypes.data, out.size) == BAD_STATE
    np.testing.assert_array_equal(rng, before)          # untouched (NaN compares equal here)
    assert (out == 42.0).all()
    with pytest.raises(NoiseStateError, match=r"8 integers in \[0, 2\*\*32\)"):
        sensors.check_words(rng)


@pytest.mark.parametrize("kernels_off", [False, True])
def test_sensors_draw_numpys_blocks_either_way(monkeypatch, kernels_off):
    monkeypatch.setattr(native, "PYTHON_ONLY", kernels_off)
    s = Sensors(UNIT)
    Y = np.zeros(8)
    got = np.array([[*m.q, *m.qd, *m.qm, *m.qmd, m.f] for m in
                    (s.measure(Y, 0.0) for _ in range(2 * BLOCK + 1))])
    numpy_rng = np.random.default_rng(12345)
    blocks = np.concatenate([numpy_rng.standard_normal((BLOCK, 9)) for _ in range(3)])
    # unit sigmas, zero truth: the measurement is the draw (1.0 * z + 0.0 is exact)
    np.testing.assert_array_equal(got, blocks[:2 * BLOCK + 1])
    assert s.draws.rng.tolist() == numpy_words(numpy_rng.bit_generator)
    s.draws.rng[2] = np.nan
    s.draws.cursor[0] = BLOCK
    with pytest.raises(NoiseStateError):
        s.measure(Y, 0.0)


@pytest.mark.parametrize("seed", SEEDS + [2 ** 64 - 1])
def test_the_python_seed_is_numpys_pcg64_state_in_eight_doubles(seed):
    # the reference the compiled twin is held to: numpy's own PCG64(seed)
    words = sensors.seeded(seed)
    assert words.dtype == np.float64 and words.tolist() == numpy_words(np.random.PCG64(seed))
    # and numpy's PCG64 set from them is the seeded one, nothing buffered
    assert sensors._pcg64(words).state == np.random.PCG64(seed).state


def test_words_at_the_ends_of_their_range_are_a_state():
    sensors.check_words([0.0, 2.0 ** 32 - 1] * 4)
    with pytest.raises(NoiseStateError) as refused:
        sensors.check_words([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, np.nan, -1.0])
    # the refusal lists the eight words it got, so a user sees which are bad
    listed = str(refused.value).split("got ")[1].strip("[]").split(",")
    np.testing.assert_array_equal([float(w) for w in listed], [0, 1, 2, 3, 4, 5, np.nan, -1])


@pytest.mark.parametrize("used", [0, BLOCK])
def test_a_restored_cursor_at_either_end_of_the_block_draws_on(used):
    # cursor [used, BLOCK], used in [0, BLOCK]: 0 = a drawn block, none of
    # it used; BLOCK = all used, the next sample draws the next block.
    s = Sensors(UNIT)
    numpy_rng = np.random.default_rng(UNIT.seed)
    s.draw()
    first = numpy_rng.standard_normal((BLOCK, 9))
    s.draws.cursor[0] = used
    s.check_state()
    m = s.measure(np.zeros(8), 0.0)
    expected = first[0] if used == 0 else numpy_rng.standard_normal((BLOCK, 9))[0]
    # unit sigmas, zero truth: the measurement is the draw, exactly
    np.testing.assert_array_equal([*m.q, *m.qd, *m.qm, *m.qmd, m.f], expected)


@pytest.mark.parametrize("seed", [-1, 2 ** 64, 1.5, True, "1"])
def test_a_seed_out_of_range_is_an_error(seed):
    with pytest.raises(ValueError, match=r"a noise seed is an integer in \[0, 2\*\*64\)"):
        sensors.seeded(seed)


def test_a_restored_plant_state_with_a_hostile_generator_is_refused():
    # fmi2DeSerializeFMUstate of a re-signed state (the checksum recomputed):
    # the generator's words and the cursor are checked before the state is
    # taken, so neither the Python nor the compiled step ever draws from them.
    from fjr_fmu.fmu import build, state
    cls = build.slave_classes()["FjrPlant"]
    inst = cls(instance_name="noise", resources=None)
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    snapshot = inst._get_fmu_state()
    good = cls._fmu_state_to_bytes(snapshot)
    fields = {n: v for n, (_, v) in state.decode(good, "FjrPlant", snapshot["guid"]).items()}
    rng, cursor = fields["model.sensors.draws.rng"], fields["model.sensors.draws.cursor"]
    cases = {"the noise generator's state must be 8 integers":
             [{"model.sensors.draws.rng": np.where(np.arange(8) == k, bad, rng)}
              for bad in HOSTILE for k in (0, 5)],
             f"the noise cursor must be [used, {BLOCK}]":
             [{"model.sensors.draws.cursor": np.array(c)}
              for c in ([5.0, 1e9], [-1.0, BLOCK], [BLOCK + 1.0, BLOCK], [0.5, BLOCK],
                        [np.nan, BLOCK], [3.0, np.nan])]}
    for fragment, changes in cases.items():
        for change in changes:
            serialized = cls._fmu_state_from_bytes(state.encode("FjrPlant", snapshot["guid"],
                                                                {**fields, **change}))
            inst.log_queue.clear()
            inst._set_fmu_state(serialized)
            assert inst.values["status"] == 3, change
            assert fragment in inst.log_queue[-1].msg, (change, inst.log_queue[-1].msg)
            assert serialized.snapshot is None
    # a field of the retired type 7 (format 1's numpy generator as JSON)
    old = _with_type_7(good, snapshot["guid"], state)
    inst.log_queue.clear()
    inst._set_fmu_state(cls._fmu_state_from_bytes(old))
    assert inst.values["status"] == 3
    assert "type 7 (a numpy generator's state) belongs to format version 1" in \
        inst.log_queue[-1].msg
    inst._set_fmu_state(cls._fmu_state_from_bytes(good))
    assert inst.values["status"] == 0
    started = np.random.default_rng(1)          # the first block, drawn for the start outputs
    started.standard_normal((BLOCK, 9))
    assert rng.tolist() == numpy_words(started.bit_generator) and cursor.tolist() == [1.0, BLOCK]


def _with_type_7(good: bytes, guid: str, state) -> bytes:
    """``good`` with one more field, model.sensors.rng, of type 7 (JSON text), re-signed."""
    import json
    import struct
    body = good[:-32]
    text = json.dumps(np.random.PCG64(1).state).encode()
    name = b"model.sensors.rng"
    field = struct.pack("<I", len(name)) + name + struct.pack("<BI", 7, len(text)) + text
    head = len(state.MAGIC) + 2
    for _ in range(2):                                  # the FMU name, the GUID
        head += 4 + struct.unpack_from("<I", body, head)[0]
    (count,) = struct.unpack_from("<I", body, head)
    body = body[:head] + struct.pack("<I", count + 1) + body[head + 4:] + field
    return body + state.hashlib.sha256(body).digest()


@pytest.mark.parametrize("cc", ["gcc", "x86_64-w64-mingw32-gcc"])
def test_noise_c_is_plain_c99_for_both_compilers(cc, tmp_path):
    if shutil.which(cc) is None:
        pytest.skip(f"no {cc} here")
    done = subprocess.run([cc, "-std=c99", "-pedantic", "-O2", "-ffp-contract=off", "-Wall",
                           "-Wextra", "-Werror", "-c", str(native.SOURCE.with_name("noise.c")),
                           "-o", str(tmp_path / "noise.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_plant_fmus_compiled_step_draws_the_next_block_as_numpy_does(system, monkeypatch):
    # 1100 steps cross a block: the compiled step draws the second block
    # itself (noise.c); with the fast path off and Sensors.draw's reference
    # put in for its adapter, Python draws it with numpy.
    from fjr_fmu.fmu.build import source_hash
    from systems import cosim
    fast = cosim(system, "exp2", stop_time=1.1)[1]
    package = f"fjr_fmu_{source_hash()}"
    monkeypatch.setattr(sys.modules[f"{package}.fmu.fmi"].Component, "_arm", lambda self: None)
    monkeypatch.setattr(sys.modules[f"{package}.native.compiled"], "draw",
                        lambda lib, s: type(s).draw.reference(s))
    np.testing.assert_array_equal(cosim(system, "exp2", stop_time=1.1)[1], fast)
