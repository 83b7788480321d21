"""Fixtures shared by the tests: the kernels switch, built systems, hosts, scratch folders."""

import fcntl
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import pytest

from fjr_fmu import native
from fjr_fmu.app.system import build_system

# The tests' cache of unpacked FMUs (and of the compiled kernels) is a
# folder of the session's, removed at its end: no test touches the user's
# cache, and the runs that spawn a process pass it on. pytest-xdist's
# workers inherit the session's folder (its cache is made for runs at once):
# the kernels compile once, not once per worker.
_SHARED = "FJR_TEST_SESSION_CACHE"
_WORKER = "PYTEST_XDIST_WORKER" in os.environ and _SHARED in os.environ
_CACHE = os.environ[_SHARED] if _WORKER else tempfile.mkdtemp(prefix="fjr_test_cache_")
os.environ["XDG_CACHE_HOME"] = os.environ[_SHARED] = _CACHE
if "MUTANT_UNDER_TEST" in os.environ:
    # mutmut (tools/mutate_py.py): the processes a test starts import the
    # mutated copy this process imports, not the installed package. (Set
    # here: mutmut records no test at all when PYTHONPATH names the copy.)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(Path(native.__file__).parents[2]), os.environ.get("PYTHONPATH")]))

    _HUNG = open(Path.cwd() / "hung-tests.log", "a")       # mutmut captures stderr

    import mutmut_vendored                 # the FMUs' package copy under the mutant too
    mutmut_vendored.install()

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_setup(item):
        """Each test computes what it reads: mutmut maps a function to the
        tests that reached it, and a run one test cached (the model's and
        the tests' lru_caches) would hide it from the next; a mutant's
        session is also forked from the process of the stats pass, whose
        caches hold unmutated results. Empty them before every test. (Not
        the loaded kernels' or FMUs': their folders are the first
        session's, removed at its end.)"""
        import sys
        here = str(Path(__file__).parent)
        for name, module in list(sys.modules.items()):
            if name.startswith("fjr_fmu.model") or (getattr(module, "__file__", None) or "").startswith(here):
                for value in list(vars(module).values()):
                    if callable(getattr(value, "cache_clear", None)):
                        value.cache_clear()

    _SET_UP = {}      # a fixture of wider scope than a test -> the functions its setup reached

    @pytest.hookimpl(hookwrapper=True)
    def pytest_fixture_setup(fixturedef, request):
        """mutmut credits the functions a fixture's setup reaches to the
        test that set it up, and runs only the credited tests for their
        mutants: a module's fixture (test_plot's figures, test_description's
        compiled tables) serves every later test of the module with what it
        made, so each test using it is credited too (in the stats pass; a
        session's fixtures too where each session builds its systems, the
        build layer's, not where they are shared: FJR_TEST_BUILDS)."""
        from mutmut.mutation.trampoline import get_mutant_under_test
        from mutmut.state import state
        shared = fixturedef.scope == "session" and os.environ.get("FJR_TEST_BUILDS")
        if get_mutant_under_test() != "stats" or fixturedef.scope == "function" or shared:
            yield
            return
        outer, state()._stats = state()._stats, set()
        try:
            yield
        finally:
            _SET_UP[fixturedef] = set(state()._stats)
            state()._stats = outer | _SET_UP[fixturedef]

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_teardown(item, nextitem):
        if _SET_UP:
            from mutmut.state import state
            for fixturedefs in item._fixtureinfo.name2fixturedefs.values():
                for fixturedef in fixturedefs:
                    state()._stats.update(_SET_UP.get(fixturedef, ()))

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        """A mutant that hangs a test (a sweep waiting on a worker forever)
        ends the process, a kill: mutmut's own limit is on CPU time, which
        a wait does not spend. No quick test takes a minute."""
        import faulthandler
        faulthandler.dump_traceback_later(120, exit=True, file=_HUNG)
        yield
        faulthandler.cancel_dump_traceback_later()


@pytest.fixture
def python_only(monkeypatch):
    """python_only(True) switches the compiled kernels off (the Python
    reference runs), python_only(False) on; both return what is then in use."""
    def switch(off=True):
        monkeypatch.setattr(native, "PYTHON_ONLY", off)
        return native.kernels()
    return switch


class _NumpyWith:
    """numpy, but for the attributes given (a module's ``np`` replaced by it)."""

    def __init__(self, **functions):
        self.__dict__.update(functions)

    def __getattr__(self, name):
        import numpy
        return getattr(numpy, name)


@pytest.fixture
def kernel_trig(monkeypatch):
    """The Python reference's sin and cos (the jets' in model/jets.py, the
    plant's in plant.py: what the kernels stand in for; arm.py's inverse
    kinematics, which the tests draw states with, keeps numpy's) made the
    kernels' own (fjr_math.c, through the compiled library), for
    the tests that hold C and Python to the bit: the formulas are what they
    compare; numpy's and math's sin/cos round their own way in the last bit
    (fjr_math is tested against mpmath in tests/test_fjr_math.py)."""
    import ctypes

    import numpy as np

    from fjr_fmu.model import arm, jets, plant
    lib = native.kernels()
    if lib is None:
        pytest.skip("needs the compiled kernels")
    functions = {}
    for name in ("sin", "cos"):
        scalar = getattr(lib, f"fjr_{name}")
        scalar.argtypes, scalar.restype = [ctypes.c_double], ctypes.c_double

        def elementwise(x, scalar=scalar):
            a = np.asarray(x, dtype=float)
            out = np.array([scalar(v) for v in a.ravel().tolist()]).reshape(a.shape)
            return out if a.ndim else np.float64(out)
        functions[name] = elementwise
        monkeypatch.setattr(plant, name, lambda x, scalar=scalar: scalar(float(x)))
    monkeypatch.setattr(jets, "np", _NumpyWith(**functions))
    arm._trig_cached.cache_clear()          # no jet of the other sin/cos, before or after
    yield
    arm._trig_cached.cache_clear()


@pytest.fixture(scope="session")
def session_folder(request, tmp_path_factory) -> Path:
    """A folder the session's pytest-xdist workers share: above their own;
    FJR_TEST_BUILDS instead, if set: tools/mutate_py.py keeps the systems
    built there, once and unmutated, across the hundreds of sessions of a
    mutation run (a mutant of the build is then seen only by the tests
    that build on their own)."""
    if os.environ.get("FJR_TEST_BUILDS"):
        return Path(os.environ["FJR_TEST_BUILDS"])
    root = tmp_path_factory.getbasetemp()
    return root.parent if hasattr(request.config, "workerinput") else root


def once_per_session(root: Path, name: str, make) -> Path:
    """``make(folder)``'s path, made once per test session however many
    pytest-xdist workers ask: the first under a lock, the others wait and
    take it. What it makes is the tests' to read, never to change."""
    folder, lock, done = (root / f"shared-{name}{end}" for end in ("", ".lock", ".made"))
    with open(lock, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            done.write_text(str(Path(make(folder)).relative_to(folder)))
        return folder / done.read_text()


@pytest.fixture(scope="session")
def system(session_folder):
    """system.ssp as fjr-cosim build writes it (its FMUs beside it)."""
    return once_per_session(session_folder, "system", build_system)


@pytest.fixture(scope="session")
def standalone_system(session_folder):
    """system.ssp of the standalone C FMUs (fjr-cosim build --standalone),
    its FMUs beside it."""
    return once_per_session(session_folder, "standalone",
                            lambda folder: build_system(folder, standalone=True))


@pytest.fixture(scope="session")
def unpacked(system, tmp_path_factory):
    """The same system as a folder."""
    folder = tmp_path_factory.mktemp("unpacked")
    with zipfile.ZipFile(system) as z:
        z.extractall(folder)
    return folder


@pytest.fixture(scope="session")
def trivial_fmus(tmp_path_factory):
    # the product's way to the builder: after a pythonfmu FMU ran in this
    # process, `pythonfmu` is the copy the FMU carries, without binaries
    from fjr_fmu.fmu.build import _fmu_builder
    FmuBuilder = _fmu_builder()
    out = tmp_path_factory.mktemp("trivial")
    here = Path(__file__).parent / "trivial"
    return {p.stem: FmuBuilder.build_FMU(here / f"{p.stem}.py", dest=out)
            for p in here.glob("trivial_*.py")}


@pytest.fixture(scope="session")
def c_host(tmp_path_factory):
    """tests/c_host/host.c compiled: a non-Python FMI host."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("the C host test needs a C compiler (cc)")
    exe = tmp_path_factory.mktemp("c_host") / "host"
    source = Path(__file__).parent / "c_host" / "host.c"
    subprocess.run([cc, "-O1", "-Wall", "-Werror", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(source), "-o", str(exe), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="session")
def c_fmu(tmp_path_factory):
    """tests/c_fmu compiled and zipped: Decay.fmu, an FMU written in plain C."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("the C FMU test needs a C compiler (cc)")
    here, work = Path(__file__).parent / "c_fmu", tmp_path_factory.mktemp("c_fmu")
    library = work / "Decay.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-Wno-unused-parameter",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(here / "decay.c"), "-o",
                    str(library)], check=True)
    fmu = work / "Decay.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(here / "modelDescription.xml", "modelDescription.xml")
        z.write(library, "binaries/linux64/Decay.so")
    return fmu


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """Temporary files of the code under test go to a folder of their own,
    which must be empty again when the test ends: nothing left behind."""
    folder = tmp_path / "scratch"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    yield folder
    left = sorted(p.name for p in folder.iterdir())
    assert not left, f"left behind in the temporary folder: {left}"


# --- ending the test process ---------------------------------------------------
# One CI run in six aborted *after* pytest had reported every test passed:
# glibc "corrupted double-linked list" while the interpreter finalised, with
# hundreds of FMU libraries (pythonfmu, libcosim) loaded and unloaded in
# this one process. The likely cause came to light later: pythonfmu's
# library frees its PyState pointer twice at exit, which the FMU shim now
# prevents (fjr_shim.c, point 3; a C host aborted with "corrupted unsorted
# chunks" before, and the c_host tests caught it). Until CI has shown it
# gone, the test verdict stays pytest's: the process ends with it once the
# report is written, without native teardown. Not under mutmut
# (MUTANT_UNDER_TEST set), which runs pytest several times in its process.

_EXIT_STATUS = {}


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["code"] = int(exitstatus)
    if not _WORKER:                             # the workers' is the session's
        shutil.rmtree(_CACHE, ignore_errors=True)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    import os
    if "code" in _EXIT_STATUS and not hasattr(config, "workerinput") \
            and "MUTANT_UNDER_TEST" not in os.environ:
        import sys
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["code"])
