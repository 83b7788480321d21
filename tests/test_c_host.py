"""Our own C co-simulation host (tests/c_host/cosim.c, run through
tests/cosim_host.py): the plain C FMU Decay in a loop of two, natively
with an empty environment and as a win64 program under wine, against the
Euler recursion and against each other bit for bit; the failures it
reports; pythonfmu FMUs (the trivial ones, with Integer and Boolean
connections, and the robot's three), whose runs must be `fjr-cosim run`'s
to the bit."""

import os
import struct
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

import cosim_host as ch
from fjr_fmu.cosim.ssp_read import SSPError
from systems import trivial_ssd

HERE = Path(__file__).parent
GUID = "{5c7a1e2e-decay-0001}"
# Decay's value references (tests/c_fmu/modelDescription.xml)
K, X0, U, X, X_MAX, N = 0, 1, 2, 3, 4, 0
H, STEPS = 0.01, 100


@pytest.fixture(scope="session")
def host_folder(tmp_path_factory):
    return tmp_path_factory.mktemp("cosim_host")


@pytest.fixture(scope="session")
def linux_host(host_folder):
    return ch.compile_host("linux64", host_folder)


@pytest.fixture(scope="session")
def win_host(host_folder):
    return ch.compile_host("win64", host_folder)


@pytest.fixture(scope="session")
def wine_env(host_folder):
    env = ch.wine_prefix(host_folder / "wineprefix")
    yield env
    ch.end_wine(env)


@pytest.fixture(scope="session")
def decay(host_folder):
    """tests/c_fmu unpacked, with its linux64 binary."""
    folder = host_folder / "decay"
    (folder / "resources").mkdir(parents=True)
    description = HERE / "c_fmu" / "modelDescription.xml"
    (folder / "modelDescription.xml").write_bytes(description.read_bytes())
    ch.compile_c("linux64", [HERE / "c_fmu" / "decay.c"],
                 folder / "binaries" / "linux64" / "Decay.so", shared=True)
    return folder


@pytest.fixture(scope="session")
def decay_win64(decay):
    """The same folder with the win64 binary too."""
    ch.compile_c("win64", [HERE / "c_fmu" / "decay.c"],
                 decay / "binaries" / "win64" / "Decay.dll", shared=True)
    return decay


def two_decays(folder, platform, algorithm, x_max=1e300):
    """a: x' = -2 x + 3 from x0 = 1; b: x' = -2 x + u_b from x0 = 0.5,
    u_b = 2 x_a + 0.5 through the connection's transformation."""
    fmus = [ch.Fmu(name, folder, "Decay", GUID) for name in ("a", "b")]
    a, b = (lambda vr, t="Real": ch.Var("a", vr, t)), (lambda vr, t="Real": ch.Var("b", vr, t))
    starts = [(a(K), 2.0), (a(U), 3.0), (a(X_MAX), x_max), (b(K), 2.0), (b(X0), 0.5)]
    return ch.config_text(fmus, H, STEPS * H, platform, starts, links=[(a(X), b(U), 2.0, 0.5)],
                          records=[(a(X), "a.x"), (b(X), "b.x"), (b(N, "Integer"), "b.n")],
                          algorithm=algorithm)


def euler(algorithm):
    """The rows two_decays must give, from the FMU's own formula
    x + h (-k x + u) in Python's IEEE doubles (the same operations in the
    same order as decay.c, compiled with -ffp-contract=off): b's input is
    a's x after a's step (Gauss-Seidel, a first) or before it (Jacobi)."""
    xa, xb, rows = 1.0, 0.5, []
    for k in range(STEPS + 1):
        rows.append([k * H, xa, xb, float(k)])
        xa_next = xa + H * (-2.0 * xa + 3.0)
        ub = 2.0 * (xa_next if algorithm == "gauss-seidel" else xa) + 0.5
        xa, xb = xa_next, xb + H * (-2.0 * xb + ub)
    return rows


def bits(values):
    return [struct.pack("<d", v) for v in values]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_two_decays_natively_with_no_environment_are_euler_to_the_bit(
        linux_host, decay, tmp_path, algorithm):
    done, results = ch.run(linux_host, two_decays(decay, "linux64", algorithm), tmp_path)
    assert results.columns == ["time", "a.x", "b.x", "b.n"]
    expected = euler(algorithm)
    assert [bits(r) for r in results.rows] == [bits(r) for r in expected]     # no tolerance
    # and the closed form of a's Euler steps, x_n = 1.5 - 0.5 (1 - 2 h)^n, to rounding
    # (100 steps, each ~1e-16)
    for k, row in enumerate(results.rows):
        assert row[1] == pytest.approx(1.5 - 0.5 * 0.98 ** k, abs=1e-13)
    # the two algorithms differ: b sees a one step apart
    assert euler("jacobi")[-1][2] != euler("gauss-seidel")[-1][2]


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_win64_under_wine_writes_the_linux64_csv_bit_for_bit(
        linux_host, win_host, wine_env, decay_win64, tmp_path, algorithm):
    _, native = ch.run(linux_host, two_decays(decay_win64, "linux64", algorithm), tmp_path / "l")
    _, windows = ch.run(win_host, two_decays(decay_win64, "win64", algorithm), tmp_path / "w",
                        "win64", wine_env=wine_env)
    assert windows.text == native.text and len(native.rows) == STEPS + 1


def test_a_failed_step_names_the_fmu_call_and_time_and_keeps_the_rows(linux_host, decay, tmp_path):
    # x_n = 1.5 - 0.5 0.98^n passes 1.2 first at n = 26: the step from t = 25 h fails
    done, results = ch.run(linux_host, two_decays(decay, "linux64", "gauss-seidel", x_max=1.2),
                           tmp_path, check=False)
    assert done.returncode == 1
    assert f"cosim: a: fmi2DoStep at t = {25 * H:.17g} s returned fmi2Error" in done.stderr
    assert "x would pass x_max" in done.stderr                 # the FMU's logged reason
    assert len(results.rows) == 26 and results.rows[-1][0] == 25 * H


def test_a_library_that_is_not_there_is_a_clear_failure(linux_host, tmp_path):
    config = ch.config_text([ch.Fmu("a", tmp_path / "nothing", "Decay", GUID)], H, 1.0)
    done, _ = ch.run(linux_host, config, tmp_path, check=False)
    assert done.returncode == 1 and "cosim: a: cannot load" in done.stderr, done.stderr


@pytest.mark.parametrize("line, message", [
    ("colour a blue", "config line 4: unknown statement: colour"),
    ("set b 0 Real 1", "config line 4: no fmu of that name: b"),
    ("set a 0 Real one", "config line 4: not a number: one"),
    ("set a 0 Complex 1", "config line 4: not a type (Real, Integer, Boolean, String): Complex"),
    ("set a -1 Real 1", "config line 4: not an integer in range: -1"),
    ("set a 0 Boolean 2", "config line 4: not an integer in range: 2"),
    ("connect a 3 a 2 Integer 2 0", "config line 4: only a Real connection takes FACTOR OFFSET"),
    ("record a 3 Real", "config line 4: a word is missing"),
    ("step 0.3", "step does not divide the run"),
    ("order a a", "config: order names an fmu twice: a"),
    ("algorithm newton", "config line 4: not gauss-seidel or jacobi: newton"),
    ("stop 1 2", "config line 4: words left over"),
])
def test_a_bad_config_is_refused_with_its_line(linux_host, tmp_path, line, message):
    config = f"fmu a {tmp_path} Decay {GUID}\nstep 0.1\nstop 1\n{line}\n"
    done, results = ch.run(linux_host, config, tmp_path, check=False)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert results is None                       # refused before anything is written


def test_the_order_statement_sets_who_steps_first(linux_host, decay, tmp_path):
    # b before a in Gauss-Seidel: b sees a's x before a's step, as in Jacobi
    config = two_decays(decay, "linux64", "gauss-seidel") + "order b a\n"
    _, results = ch.run(linux_host, config, tmp_path)
    assert [bits(r) for r in results.rows] == [bits(r) for r in euler("jacobi")]


@pytest.mark.parametrize("needs, package", [
    (lambda: ch.compiler("win64"), "apt-get install gcc-mingw-w64-x86-64"),
    (ch.wine, "apt-get install wine64 wine"),
])
def test_without_mingw_or_wine_the_test_skips_naming_the_debian_package(monkeypatch, needs,
                                                                       package):
    monkeypatch.setattr(ch.shutil, "which", lambda name: None)
    with pytest.raises(pytest.skip.Exception, match=package):
        needs()


# --- pythonfmu FMUs: against fjr-cosim run -------------------------------------------

def python_env(**more):
    """The environment the pythonfmu FMUs need: our python3 first on PATH
    (their embedded interpreter takes its home from it)."""
    return dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
                **more)


def master_run(system, csv_path, *options):
    """``fjr-cosim run`` of ``system``: its CSV, read."""
    subprocess.run([sys.executable, "-m", "fjr_fmu", "run", str(system), "-o", str(csv_path),
                    *options], check=True, env=python_env(), capture_output=True,
                   timeout=ch.TIMEOUT)
    return ch.read_csv(csv_path)


def assert_same_columns_to_the_bit(host, master):
    assert sorted(host.columns) == sorted(master.columns)
    for name in master.columns:
        assert bits(host.column(name)) == bits(master.column(name)), name     # no tolerance


TRANSFORMED = '<ssc:LinearTransformation factor="2" offset="1"/>'


@pytest.mark.parametrize("hold", [False, True], ids=["x integrates", "x held"])
def test_integer_and_boolean_connections_and_a_transformation_as_fjr_cosim_runs_them(
        trivial_fmus, linux_host, tmp_path, hold):
    links = [("gain", "y", "integrator", "u", TRANSFORMED), ("gain", "n", "integrator", "m", "")]
    links += [("gain", "positive", "integrator", "hold", "")] if hold else []
    system = trivial_ssd(tmp_path / "sys", trivial_fmus, links)
    record = ("integrator.m_seen", "integrator.x")
    master = master_run(system, tmp_path / "master.csv", "--step-size", "0.01", "--record", *record)
    # plain pythonfmu FMUs (no shim of ours) need libpython loaded before them
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    host = ch.run_system(linux_host, system, tmp_path, env=python_env(LD_PRELOAD=str(libpython)),
                         step_size=0.01, record=record)
    assert_same_columns_to_the_bit(host, master)
    # the gain's y = 1.5 reaches u as 2 y + 1 = 4: x(1 s) = 4 (Euler, constant input:
    # exact but for the rounding of 100 additions); a true hold (y > 0) keeps x at 0;
    # the Integer n (steps taken) is seen by the integrator in the same step (gain first)
    assert host.column("integrator.x")[-1] == (0.0 if hold else pytest.approx(4.0, abs=1e-12))
    assert host.column("integrator.m_seen") == [float(k) for k in range(101)]


def test_a_string_connection_is_refused_by_the_helper(trivial_fmus, tmp_path):
    system = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "label", "integrator", "label", "")])
    with pytest.raises(SSPError, match="the C host passes no String: connection from gain.label"):
        ch.config_from_ssp(system, tmp_path / "fmus")


# --- the robot ------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_robots_pythonfmu_fmus_give_fjr_cosim_runs_csv_to_the_bit(
        system, linux_host, tmp_path, algorithm):
    master = master_run(system, tmp_path / "master.csv", "--stop-time", "0.2",
                        "--algorithm", algorithm)
    config, columns = ch.config_from_ssp(system, tmp_path / "fmus", stop_time=0.2,
                                         record=tuple(master.columns[1:]), algorithm=algorithm)
    assert "order estimator controller plant" in config
    _, host = ch.run(linux_host, config, tmp_path / "host", env=python_env())
    assert len(master.rows) == 201
    assert_same_columns_to_the_bit(host, master)


@pytest.mark.slow
def test_the_standalone_robot_runs_with_no_python_and_gives_linux64s_csv_under_wine(
        standalone_system, linux_host, win_host, wine_env, tmp_path):
    native = ch.run_system(linux_host, standalone_system, tmp_path / "l", stop_time=0.2)  # env -i
    windows = ch.run_system(win_host, standalone_system, tmp_path / "w", "win64",
                            wine_env=wine_env, stop_time=0.2)
    assert len(native.rows) == 201 and windows.text == native.text
