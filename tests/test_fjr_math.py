"""fjr_math.c, the kernels' own sin, cos, acos and atan2: below 1 ulp of
the exact value (mpmath at 50 digits) over seeded random arguments and the
edge cases; NaN and inf as the C library gives them; the same bits from
the linux64 build and the win64 build run under wine; and no kernel file
calling a C library function whose last bit differs between platforms."""

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mpmath import libmp

import cosim_host as ch

HERE = Path(__file__).parent
ROOT = HERE.parent
NATIVE = ROOT / "src" / "fjr_fmu" / "native"
PROBE = HERE / "c_math" / "probe.c"
SIN, COS, ACOS, ATAN2 = range(4)
PREC = 170                     # bits: 50 decimal digits and more
N = 100_000                    # random arguments per function (and per domain for sin, cos)
# The bar: every result within 1 ulp of the exact value (the C library's
# own bar on most platforms). A correctly rounded result is within 0.5 ulp;
# the kernels add the polynomial's error (below 2^-62 relative, see
# tools/fjr_math_constants.py) and a few roundings of small terms.
ULP = 1.0


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """probe.c (-DPROBE_LIBRARY) with fjr_math.c as a shared library, with the
    kernels' flags; probe(f, x, y=None) -> our results as an array."""
    import ctypes
    out = tmp_path_factory.mktemp("fjr_math") / "probe.so"
    subprocess.run([ch.compiler("linux64"), *ch.C99, "-shared", "-fPIC", "-DPROBE_LIBRARY",
                    f"-I{NATIVE}", str(PROBE), str(NATIVE / "fjr_math.c"), "-o", str(out), "-lm"],
                   check=True)
    lib = ctypes.CDLL(str(out))
    p = ctypes.c_void_p
    lib.fjr_probe.argtypes, lib.fjr_probe.restype = [ctypes.c_int, ctypes.c_long, p, p, p], None

    def run(f, x, y=None):
        x = np.ascontiguousarray(x, dtype=float)
        y = None if y is None else np.ascontiguousarray(y, dtype=float)
        result = np.empty_like(x)
        lib.fjr_probe(f, x.size, None if y is None else y.ctypes.data, x.ctypes.data,
                      result.ctypes.data)
        return result
    return run


def ulps(got: float, exact) -> float:
    """|got - exact| in units of the last place of `exact` (an mpf tuple):
    2^(e - 52) for exact in [2^e, 2^(e+1)), 2^-1074 among the subnormals."""
    if exact == libmp.fzero:
        return 0.0 if got == 0.0 else math.inf
    _, man, exp, bc = exact
    unit = max(exp + bc - 1 - 52, -1074)
    diff = libmp.mpf_sub(libmp.from_float(got), exact, 64)
    return abs(math.ldexp(libmp.to_float(diff), -unit))


def worst(got, exact) -> tuple[float, int]:
    errors = [ulps(g, e) for g, e in zip(got.tolist(), exact)]
    i = int(np.argmax(errors))
    return errors[i], i


def exact_of(function, *args):
    return [function(*(libmp.from_float(a) for a in values), PREC, libmp.round_nearest)
            for values in zip(*(np.asarray(a, dtype=float).tolist() for a in args))]


def near_multiples_of_pio2(count, rng):
    """The doubles nearest k pi/2 and their neighbours, |x| < 1e5: where the
    reduction cancels most (k pi/2 itself is never a double)."""
    k = rng.integers(-63_000, 63_000, count)
    half_pi = libmp.mpf_shift(libmp.mpf_pi(PREC), -1)
    x = np.array([libmp.to_float(libmp.mpf_mul(libmp.from_int(i), half_pi, PREC))
                  for i in k.tolist()])
    return np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])


def angles(rng):
    """The angles sin and cos are tested on: N each over a few rad, over
    |x| < 1e5 and with magnitudes from 2^-40 to 2^16, the multiples of pi/2,
    and 0, -0, tiny, the no-reduction boundary pi/4 and 1e5."""
    edges = [0.0, -0.0, 5e-324, -1e-300, 2.0 ** -27, np.nextafter(2.0 ** -27, 0), 1e-8,
             math.pi / 4, np.nextafter(math.pi / 4, 4), math.pi / 2, math.pi, 2 * math.pi,
             1e5, -1e5, 1.0, -1.0]
    scales = 2.0 ** rng.uniform(-40, 16, N) * rng.choice([-1.0, 1.0], N)
    return np.concatenate([edges, rng.uniform(-8, 8, N), rng.uniform(-1e5, 1e5, N), scales,
                           near_multiples_of_pio2(2000, rng)])


@pytest.mark.slow
@pytest.mark.parametrize("f, function, name", [(SIN, libmp.mpf_sin, "sin"),
                                               (COS, libmp.mpf_cos, "cos")])
def test_sin_and_cos_are_within_one_ulp(probe, f, function, name):
    x = angles(np.random.default_rng(20240611 + f))
    got = probe(f, x)
    error, i = worst(got, exact_of(function, x))
    print(f"fjr_{name}: max error {error:.3f} ulp at x = {x[i]!r} over {x.size} arguments")
    assert error < ULP, f"fjr_{name}({x[i]!r}) = {got[i]!r} is {error:.3f} ulp off"


def test_beyond_the_reduction_sin_and_cos_are_the_c_librarys(probe):
    """|x| >= 2^19 pi/2 (8.2e5 rad) is past what three parts of pi/2 reduce
    exactly: there fjr_math hands over to the C library (Python's math.sin
    and math.cos are the C library's)."""
    x = [823550.0, -3e7, 1e300, -5.0e15]
    assert probe(SIN, x).tolist() == [math.sin(v) for v in x]
    assert probe(COS, x).tolist() == [math.cos(v) for v in x]


def test_sin_keeps_the_sign_of_zero_and_cos_of_zero_is_one(probe):
    got = probe(SIN, [0.0, -0.0])
    assert got.tolist() == [0.0, 0.0] and math.copysign(1.0, got[1]) == -1.0
    assert probe(COS, [0.0, -0.0]).tolist() == [1.0, 1.0]


@pytest.mark.slow
def test_acos_is_within_one_ulp(probe):
    rng = np.random.default_rng(7)
    near_one = 1.0 - 2.0 ** rng.uniform(-53, -1, N // 5)
    edges = [1.0, -1.0, 0.0, -0.0, 0.5, -0.5, np.nextafter(0.5, 1), np.nextafter(-0.5, -1),
             np.nextafter(1.0, 0), np.nextafter(-1.0, 0), 1e-300, -5e-324]
    x = np.concatenate([edges, rng.uniform(-1, 1, N), near_one, -near_one])
    got = probe(ACOS, x)
    error, i = worst(got, exact_of(libmp.mpf_acos, x))
    print(f"fjr_acos: max error {error:.3f} ulp at x = {x[i]!r} over {x.size} arguments")
    assert error < ULP, f"fjr_acos({x[i]!r}) = {got[i]!r} is {error:.3f} ulp off"
    # acos(1) = 0 and acos(-1) = pi exactly (the nearest double), as C99 F.9.1.1 asks of the first
    assert probe(ACOS, [1.0, -1.0]).tolist() == [0.0, math.pi]


@pytest.mark.slow
def test_atan2_is_within_one_ulp(probe):
    rng = np.random.default_rng(11)
    y = rng.standard_normal(N) * 10.0 ** rng.uniform(-6, 6, N)      # all quadrants,
    x = rng.standard_normal(N) * 10.0 ** rng.uniform(-6, 6, N)      # ratios to 1e12 and more
    ratio = 2.0 ** rng.uniform(-70, 70, N // 10)                     # past the 2^+-60 branches
    big, small = 2.0 ** rng.uniform(500, 1000, N // 20), 2.0 ** rng.uniform(-1070, -500, N // 20)
    ys = np.concatenate([y, ratio, -ratio, big, small, big * 0.7, small])
    xs = np.concatenate([x, np.ones_like(ratio), -np.ones_like(ratio), big * 0.9, small * 1.3,
                         -big, -small * 3])
    got = probe(ATAN2, xs, ys)
    error, i = worst(got, exact_of(libmp.mpf_atan2, ys, xs))
    print(f"fjr_atan2: max error {error:.3f} ulp at (y, x) = ({ys[i]!r}, {xs[i]!r}) "
          f"over {xs.size} arguments")
    assert error < ULP, f"fjr_atan2({ys[i]!r}, {xs[i]!r}) = {got[i]!r} is {error:.3f} ulp off"


INF, NAN, PI = math.inf, math.nan, math.pi
# C99 Annex F.9.1.4: atan2 of zeros and infinities (pi, pi/2, pi/4, 3pi/4 rounded)
ATAN2_SPECIAL = [
    ((0.0, 1.0), 0.0), ((-0.0, 1.0), -0.0), ((0.0, 0.0), 0.0), ((-0.0, 0.0), -0.0),
    ((0.0, -0.0), PI), ((-0.0, -0.0), -PI), ((0.0, -1.0), PI), ((-0.0, -1.0), -PI),
    ((1.0, 0.0), PI / 2), ((-1.0, -0.0), -PI / 2), ((INF, 1.0), PI / 2), ((-INF, -1.0), -PI / 2),
    ((1.0, INF), 0.0), ((-1.0, INF), -0.0), ((1.0, -INF), PI), ((-1.0, -INF), -PI),
    ((INF, INF), PI / 4), ((-INF, INF), -PI / 4), ((INF, -INF), 3 * PI / 4),
    ((-INF, -INF), -3 * PI / 4),
]


@pytest.mark.parametrize("args, want", ATAN2_SPECIAL)
def test_atan2_of_zeros_and_infinities_is_c99s(probe, args, want):
    y, x = args
    got = probe(ATAN2, [x], [y])[0]
    assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want)


@pytest.mark.parametrize("f, x, y", [(SIN, INF, None), (SIN, -INF, None), (SIN, NAN, None),
                                     (COS, INF, None), (COS, NAN, None), (ACOS, NAN, None),
                                     (ACOS, 1.0000000000000002, None), (ACOS, -2.0, None),
                                     (ACOS, INF, None), (ATAN2, NAN, 1.0), (ATAN2, 1.0, NAN),
                                     (ATAN2, NAN, INF)])
def test_nan_and_out_of_domain_give_nan(probe, f, x, y):
    assert math.isnan(probe(f, [x], None if y is None else [y])[0])


def test_the_constants_header_is_what_its_generator_writes():
    """fjr_math_constants.h is generated: an edit by hand fails here."""
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "fjr_math_constants.py")],
                          capture_output=True, text=True, check=True)
    assert done.stdout == (NATIVE / "fjr_math_constants.h").read_text()


@pytest.mark.slow
def test_linux64_and_win64_compute_the_same_bits(tmp_path):
    """probe.c as a program, built by gcc and by mingw-w64 (run under wine):
    the hash of our results over 300000 arguments per function must agree;
    the C libraries' column is printed for comparison."""
    flags = [*ch.C99, f"-I{NATIVE}", str(PROBE), str(NATIVE / "fjr_math.c")]
    native_exe, win_exe = tmp_path / "probe", tmp_path / "probe.exe"
    subprocess.run([ch.compiler("linux64"), *flags, "-o", str(native_exe), "-lm"], check=True)
    subprocess.run([ch.compiler("win64"), "-D__USE_MINGW_ANSI_STDIO=1", *flags, "-static-libgcc",
                    "-o", str(win_exe)], check=True)
    wine = ch.wine()
    env = {"WINEPREFIX": str(tmp_path / "wineprefix"), "WINEDEBUG": "-all",
           "WINEDLLOVERRIDES": "mscoree,mshtml=", "HOME": str(tmp_path), "PATH": "/usr/bin:/bin"}
    linux = subprocess.run([str(native_exe)], capture_output=True, text=True, check=True).stdout
    try:
        done = subprocess.run([wine, str(win_exe)], capture_output=True, text=True, env=env,
                              timeout=ch.TIMEOUT)
    finally:
        ch.end_wine(env)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = {p: [line.split() for line in out.replace("\r\n", "\n").splitlines()]
             for p, out in (("linux64", linux), ("win64", done.stdout))}
    assert [row[0] for row in lines["linux64"]] == ["sin", "cos", "acos", "atan2"]
    for a, b in zip(lines["linux64"], lines["win64"]):
        print(f"{a[0]:6s} ours {a[2]} {b[2]}   libm {a[3]} {b[3]} "
              f"({'same' if a[3] == b[3] else 'differs'})")
    assert [row[:3] for row in lines["linux64"]] == [row[:3] for row in lines["win64"]]


# C99's <math.h> functions whose results a C library rounds its own way (glibc
# and mingw-w64 differ in the last bit for several); sqrt, fabs, floor, fmax,
# frexp, ... are exact everywhere and allowed. gcc may merge sin and cos
# into sincos, so that is listed too.
PLATFORM_MATHS = {name + suffix for suffix in ("", "f", "l") for name in (
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh",
    "acosh", "atanh", "exp", "exp2", "expm1", "log", "log10", "log2", "log1p", "pow", "cbrt",
    "hypot", "erf", "erfc", "tgamma", "lgamma", "sincos")}
KERNELS = ("kernels.c", "plant.c", "plant_advance.c", "arm.c", "setup.c", "fast.c")


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm: apt-get install binutils")
@pytest.mark.parametrize("source", KERNELS)
def test_a_kernel_calls_no_platform_dependent_maths(source, tmp_path):
    """Each kernel file compiled alone: none of the symbols it leaves to the
    linker is a C library function with a platform's last bit."""
    obj = tmp_path / (source + ".o")
    subprocess.run([ch.compiler("linux64"), *ch.C99, "-c", "-fPIC", f"-I{NATIVE}",
                    str(NATIVE / source), "-o", str(obj)], check=True)
    listed = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True)
    undefined = {line.split()[-1] for line in listed.stdout.splitlines() if line.strip()}
    assert not undefined & PLATFORM_MATHS, f"{source} calls {sorted(undefined & PLATFORM_MATHS)}"
