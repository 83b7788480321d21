"""The compiled kernels (kernels.c, plant.c, arm.c), and the one place
that chooses between them and the Python reference.

Each step's maths is a few hundred floating-point operations on 2-vectors
and 4x4 matrices; interpreted, that is ~100 us per part and per step, most
of a co-simulation step. The Python (model/arm.py's jets, and plant.py,
estimator.py, controller.py on top of them) is the reference, written once
for reading against the paper, and runs wherever the library is missing;
the C spells the hot parts (the plant's whole step with its contact
events, its RK4 step, contact force and end effector, the Kalman step, the
transform estimator, the controller's sample, the set-up) out for speed,
and noise.c numpy's seeded normals (so that a step in C can draw them).
Each hot Python function is marked with its compiled twin by :func:`twin`,
which calls the twin's adapter (compiled.py: the code that fills the
kernels' buffers and calls the library) while the library is in use, else
the reference. tests/test_kernels.py, test_plant_advance.py and
test_setup.py hold the two to rounding, tests/test_noise.py the noise to the
bit. The same library holds fjr_fast_step, a whole FMU step that an FMU's
shim calls without Python (fast.c, fast.h; :mod:`fjr_fmu.fmu.fast`), the
CSV formatter (:func:`format_rows`) and the co-simulation master's fixed-step
loop for any FMUs (master.c, master.h; :func:`master_run`). Every struct they
share with the Python is named in kernels.h, fast.h or master.h and filled
by name (:mod:`fjr_fmu.native.layout`). Their sin, cos, acos, atan2 and
integer powers are fjr_math.c's, not the C library's: the same bits from
gcc on linux64 and mingw-w64 on win64 (tests/test_fjr_math.py).

Where the library comes from:

- inside an FMU: the build compiled it into this package's copy in the
  FMU's resources (linux64); an FMU never compiles anything on its host;
- from a source install: compiled on first use with the system C compiler
  (``$CC``, else ``cc``) into ``$XDG_CACHE_HOME/fjr-cosim`` (default
  ``~/.cache/fjr-cosim``), named by the hash of the C sources.

``FJR_KERNELS=python`` in the environment (or :data:`PYTHON_ONLY` set at
run time) runs the Python reference.
The library is loaded with ``ctypes.PyDLL``: a call keeps the GIL, so
kernel calls of FMUs on different host threads never interleave (the
shim's calls of fjr_fast_step need no GIL: each touches only its own
instance's arrays).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import layout

SOURCES = tuple(Path(__file__).with_name(n)
                for n in ("kernels.c", "plant.c", "plant_advance.c", "arm.c", "setup.c", "fast.c",
                          "master.c", "noise.c", "fjr_math.c", "guard.c"))
SOURCE = SOURCES[0]
SHIPPED = Path(__file__).with_name("fjr_kernels.so")     # where the FMU build puts it
CFLAGS = ["-shared", "-fPIC", "-O2", "-ffp-contract=off", "-Wall", "-Werror"]

_p, _i, _d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
SIGNATURES = {
    "fjr_plant_rk4": ([_p, _p, _p, _i, _d, _p], _d),
    "fjr_plant_force": ([_p, _p, _i], _d),
    "fjr_plant_end_effector": ([_p, _p, _p], None),
    "fjr_plant_advance": ([_p, _p, _p, _p, _d, _p, _i, _p, ctypes.c_char_p, _i], _i),
    "fjr_kf_update": ([_i, _i, _i, _p, _p, _p, _p, _p, _p, _p, _p, _p], None),
    "fjr_controller_update": ([_p, _p, _d, _p, _d, _d, _p], _i),
    "fjr_transform": ([_p, _p, _p], None),
    "fjr_fast_step": ([_p, _d, _d], _i),
    "fjr_rest_state": ([_p, _p, _p, _p, _p, ctypes.c_char_p, _i], _i),
    "fjr_chain_matrices": ([_i, _d, _p, _p, _p], None),
    "fjr_controller_held": ([_p, _d, _p], None),
    "fjr_rng_seed": ([_p, ctypes.c_ulonglong], None),
    "fjr_rng_normals": ([_p, _p, ctypes.c_long], _i),
}

_loaded: dict = {}           # the library, the CSV formatter, the adapters
PYTHON_ONLY = os.environ.get("FJR_KERNELS", "").lower() == "python"
LINUX64 = sys.platform.startswith("linux") and platform.machine() == "x86_64"   # what FMUs ship


def kernels():
    """The loaded library, or None (no compiler, another platform, or
    FJR_KERNELS=python)."""
    if PYTHON_ONLY:
        return None
    try:
        return _loaded["lib"]
    except KeyError:
        lib = _loaded["lib"] = _load()
        return lib


def twin(name: str):
    """Mark a function as the Python reference of a compiled kernel: a call
    goes to ``compiled.<name>`` (its adapter, given the library and then the
    same arguments) while :func:`kernels` has the library, else to the
    reference. The choice between the two is made here and nowhere else."""
    def mark(reference):
        @functools.wraps(reference)
        def chosen(*args, **kwargs):
            lib = kernels()
            if lib is None:
                return reference(*args, **kwargs)
            return getattr(_adapters(), name)(lib, *args, **kwargs)
        chosen.reference, chosen.twin = reference, name
        return chosen
    return mark


def _adapters():
    """compiled.py, imported on first use (inside an FMU at once: see the
    end of this module)."""
    try:
        return _loaded["adapters"]
    except KeyError:
        module = _loaded["adapters"] = importlib.import_module(".compiled", __package__)
        return module


def _load():
    if SHIPPED.is_file():                  # an FMU's copy of the package: built for linux64
        path = SHIPPED if LINUX64 else None
    else:
        path = _compiled() if __package__ == "fjr_fmu.native" and os.name == "posix" else None
    if path is None:
        return None
    try:
        lib = ctypes.PyDLL(str(path))
    except OSError as e:
        if path == SHIPPED:                # an FMU's copy elsewhere: every step in Python
            return None
        raise RuntimeError(f"the compiled kernels {path} do not load: {e}") from None
    for name, (argtypes, restype) in SIGNATURES.items():
        function = getattr(lib, name)
        function.argtypes, function.restype = argtypes, restype
    layout.check_sizes(lib)
    return lib


def compile_to(out: Path) -> None:
    """Compile the kernels (SOURCES) into the shared library ``out``;
    RuntimeError with the compiler's message if that fails."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise RuntimeError(f"no C compiler ({cc}) found")
    done = subprocess.run([cc, *CFLAGS, f"-I{SOURCE.parent}", *map(str, SOURCES), "-o", str(out), "-lm"],
                          capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"compiling {', '.join(p.name for p in SOURCES)} failed: "
                           f"{done.stderr.strip()}")


def cache_root() -> Path:
    """Where fjr-cosim keeps what it makes once and reuses: the compiled
    kernels here, unpacked FMUs (:mod:`fjr_fmu.cosim.fmu.cache`) under it."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fjr-cosim"


def source_digest() -> str:
    """What the compiled kernels are made of: the C sources and headers,
    the flags and which sources are compiled."""
    return hashlib.sha256(b"".join(p.read_bytes() for p in sorted(SOURCE.parent.glob("*.[ch]")))
                          + " ".join(CFLAGS + [p.name for p in SOURCES]).encode()).hexdigest()[:16]


def _compiled() -> Path | None:
    """The cached library for these C sources, compiled if need be; None
    where there is no C compiler (the Python reference then runs). A
    compile that fails is a RuntimeError with the compiler's message: a
    broken kernel must not pass as "no compiler here". The cached library
    is loaded only if it and the cache folder are the user's own and no one
    else may write them (:mod:`.trust`), and its SHA-256 is the one written
    beside it when it was compiled; otherwise it is compiled anew (into a
    folder of this process's own where the cache may not be trusted)."""
    from .trust import why_untrusted
    cache = cache_root()
    path = cache / f"kernels-{source_digest()}.so"
    trusted = why_untrusted(cache) is None and why_untrusted(path) is None
    if trusted and path.is_file() and _sealed(path):
        return path
    if shutil.which(os.environ.get("CC", "cc")) is None:
        return None
    try:
        if not trusted:
            raise OSError("the cache may not be trusted")
        cache.mkdir(parents=True, exist_ok=True)
        tmp = tempfile.TemporaryDirectory(dir=cache)
    except OSError:                        # no cache to use: compile for this process only
        tmp = tempfile.TemporaryDirectory(prefix="fjr_kernels_")
        path = Path(tmp.name) / path.name
        _loaded["scratch"] = tmp
        compile_to(path)
        return path
    with tmp:
        part = Path(tmp.name) / path.name
        compile_to(part)
        seal = Path(tmp.name) / "seal"
        seal.write_text(_sha256(part))
        os.chmod(part, 0o755)              # whatever the umask: no one else writes them
        os.chmod(seal, 0o644)
        part.replace(path)                 # atomic: a concurrent process sees all or nothing
        seal.replace(_seal_of(path))
    return path


def _seal_of(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _sealed(library: Path) -> bool:
    """Whether ``library`` has the SHA-256 written beside it when it was compiled."""
    from .trust import why_untrusted
    seal = _seal_of(library)
    try:
        return why_untrusted(seal) is None and seal.read_text() == _sha256(library)
    except OSError:
        return False


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def format_rows(block: np.ndarray) -> str:
    """Rows as CSV lines, each number as "%.17g" writes it: by kernels.c's
    fjr_format_rows, which runs without the GIL (so a thread can format
    while the run goes on), else by Python."""
    fn = _formatter()
    if fn is None:
        line = ",".join(["%.17g"] * block.shape[1]) + "\n"
        return "".join([line % tuple(r) for r in block.tolist()])
    block = np.ascontiguousarray(block, dtype=float)
    cap = 26 * block.size + 1
    out = ctypes.create_string_buffer(cap)
    n = fn(block.ctypes.data, block.shape[0], block.shape[1], out, cap)
    return out.raw[:n].decode("ascii")


def _formatter():
    return _released("fjr_format_rows", [_p, _i, _i, ctypes.c_char_p, ctypes.c_size_t],
                     ctypes.c_size_t)


def master_run():
    """master.c's fjr_master_run (the master's fixed-step loop), or None
    where the library is missing. Called without the GIL: the FMUs it
    calls take it if they need it."""
    return _released("fjr_master_run", [_p, ctypes.c_longlong, _p, _i, _p], _i)


def _released(name: str, argtypes, restype):
    """The library's function ``name`` called through ctypes.CDLL, which
    releases the GIL for the call; None without the library."""
    lib = kernels()
    if lib is None:
        return None
    try:
        return _loaded[name]
    except KeyError:
        fn = getattr(ctypes.CDLL(lib._name), name)
        fn.argtypes, fn.restype = argtypes, restype
        _loaded[name] = fn
        return fn


class Buffers:
    """Arrays a kernel reads and writes, with their addresses taken once
    (taking an array's address costs more than many a kernel call).
    Pickles, and so deep-copies, as its arrays."""

    def __init__(self, **arrays):
        self.__setstate__({name: np.ascontiguousarray(a, dtype=float) for name, a in arrays.items()})

    def __getstate__(self):
        return self.arrays

    def __setstate__(self, arrays):
        self.arrays = arrays
        self.at = {name: a.ctypes.data for name, a in arrays.items()}
        self.__dict__.update(arrays)


if SHIPPED.is_file():
    # Inside an FMU, load now, the library and the adapters: pythonfmu keeps
    # this module for the whole process while the host may delete the folder
    # it was extracted to (where a later import would look).
    _loaded["lib"] = _load()
    _adapters()
