"""The master's fixed-step loop in C (native/master.c, cosim/compiled.py):
the results of the Python loop bit for bit, for our FMUs and for others;
the same error at the same step with the same rows before it; the Python
loop where the C one cannot serve the plan."""

import numpy as np
import pytest

from fjr_fmu.cosim.errors import MasterError
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.cosim.ssp_xml import NS
from fjr_fmu.cosim.stepping import ROWS_PER_BLOCK
from fjr_fmu.fmu.components import DIAGNOSTICS
from systems import parameter_set, trivial_ssd

DOUBLE_PLUS_ONE = '<ssc:LinearTransformation factor="2" offset="1"/>'
# Reals transformed and not, Integers and Booleans recorded (no link of those types)
TRIVIAL_LINKS = [("gain", "y", "integrator", "u", DOUBLE_PLUS_ONE), ("gain", "y", "gain2", "u", "")]
TRIVIAL_RECORD = ("gain.n", "gain.positive", "integrator.m_seen", "integrator.label_length",
                  "gain2.y", "integrator.x")


COLUMNS = []      # of the last run


class Kept:
    """An observer that keeps a copy of every row."""

    def __init__(self):
        self.blocks = []

    def rows(self, block):
        self.blocks.append(block.copy())

    def array(self):
        return np.vstack(self.blocks) if self.blocks else np.empty((0, 0))


def run(path, loop, **options):
    """(rows, the error's text or None, whether the compiled loop ran),
    the columns in COLUMNS."""
    config = load(path)
    execution = Execution(config, loop=loop, **options)
    COLUMNS[:] = execution.columns()
    kept, error = Kept(), None
    try:
        execution.run(kept)
    except MasterError as e:
        error = str(e)
    finally:
        compiled = execution.compiled is not None
        execution.close()
        config.close()
    return kept.array(), error, compiled


def both(path, **options):
    compiled = run(path, "compiled", **options)
    python = run(path, "python", **options)
    assert compiled[2] and not python[2]
    return compiled[:2], python[:2]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("time_base", ["float", "nanoseconds"])
def test_our_system_gives_the_python_loops_results_bit_for_bit(system, algorithm, time_base):
    # 0.6 s: more than one block of rows, so a block's end is crossed
    (rows, error), (expected, _) = both(system, algorithm=algorithm, time_base=time_base,
                                        stop_time=0.6, record=tuple(DIAGNOSTICS))
    assert error is None and rows.shape == (601, expected.shape[1]) and 601 > ROWS_PER_BLOCK
    assert np.array_equal(rows, expected)      # bit for bit: no tolerance


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_other_fmus_transformed_feeds_integers_and_booleans(trivial_fmus, tmp_path, algorithm):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, TRIVIAL_LINKS)
    (rows, error), (expected, _) = both(folder, algorithm=algorithm, step_size=0.01,
                                        record=TRIVIAL_RECORD)
    assert error is None and rows.shape == (101, 1 + 1 + len(TRIVIAL_RECORD))   # + gain.y
    assert np.array_equal(rows, expected)
    # the integrator integrates 2 y + 1 of the gain's y = 1.5: x(1 s) = 4 (Euler, constant
    # input: exact but for rounding); the gain's Integer n and Boolean positive are recorded
    last = dict(zip(COLUMNS, rows[-1]))
    assert last["integrator.x"] == pytest.approx(4.0, abs=1e-12)
    assert last["gain.positive"] == 1.0 and last["gain.n"] == rows[0, COLUMNS.index("gain.n")] + 100


@pytest.mark.parametrize("values", [{"x_max": 2.02}, {"x_raise": 1.01}, {"x_unreadable": 1.01}],
                         ids=["fmi2Error", "fmi2Fatal", "unreadable"])
def test_an_fmu_fault_is_the_same_error_at_the_same_step(trivial_fmus, tmp_path, values):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, TRIVIAL_LINKS[:1],
                         bindings=parameter_set("faulty", values))
    (rows, error), (expected, expected_error) = both(
        folder, parameter_set="faulty", step_size=0.01, record=("integrator.x",))
    assert error is not None and error == expected_error
    assert len(rows) < 101 and np.array_equal(rows, expected)


def test_a_value_that_is_not_finite_stops_both_loops_at_the_same_step(trivial_fmus, tmp_path):
    # u = 1e308 overflows the integrator to inf (see test_faults)
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, TRIVIAL_LINKS[:1])
    overrides = {"gain.u": "1e308", "integrator.x_max": "INF", "integrator.x_raise": "INF",
                 "integrator.x_unreadable": "INF"}
    (rows, error), (expected, expected_error) = both(
        folder, step_size=0.01, stop_time=3, overrides=overrides, record=("integrator.x",))
    assert error is not None and "is not finite" in error and error == expected_error
    assert np.array_equal(rows, expected) and np.isfinite(rows).all()


def test_a_link_of_another_type_runs_the_python_loop(trivial_fmus, tmp_path):
    # an Integer connection: set through fmpy one by one, which the C loop does not do
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus,
                         TRIVIAL_LINKS[:1] + [("gain", "n", "integrator", "m", "")])
    rows, error, compiled = run(folder, "compiled", step_size=0.01, record=("integrator.m_seen",))
    assert error is None and not compiled
    assert np.array_equal(rows, run(folder, "python", step_size=0.01,
                                    record=("integrator.m_seen",))[0])


def test_an_unknown_loop_is_refused(system):
    with pytest.raises(MasterError, match="unknown loop 'fortran'; choose compiled, python"):
        Execution(load(system), loop="fortran")


def mixed_system(folder, c_fmu, trivial_fmus, faults=None):
    """A pythonfmu gain feeding the plain C FMU Decay (u = 2 y), whose x
    feeds a second gain: y = 0.5 * 3 = 1.5, so Decay integrates
    x' = -2 x + 3 from x0 = 1."""
    (folder / "resources").mkdir(parents=True)
    for path in (c_fmu, trivial_fmus["trivial_gain"]):
        (folder / "resources" / path.name).write_bytes(path.read_bytes())

    def component(name, fmu, connectors, bindings=""):
        cs = "".join(f'<ssd:Connector name="{n}" kind="{k}"><ssc:{t}/></ssd:Connector>'
                     for n, k, t in connectors)
        return (f'<ssd:Component name="{name}" source="resources/{fmu}"><ssd:Connectors>{cs}'
                f'</ssd:Connectors>{bindings}</ssd:Component>')
    gain = [("u", "input", "Real"), ("y", "output", "Real")]
    decay = [("u", "input", "Real"), ("x", "output", "Real"), ("n", "output", "Integer")]
    comps = (component("gain", "TrivialGain.fmu", gain)
             + component("decay", "Decay.fmu", decay, parameter_set("p", faults or {"x_max": 1e300}))
             + component("gain2", "TrivialGain.fmu", gain))
    links = ('<ssd:Connection startElement="gain" startConnector="y" endElement="decay" '
             'endConnector="u"><ssc:LinearTransformation factor="2" offset="0"/></ssd:Connection>'
             '<ssd:Connection startElement="decay" startConnector="x" endElement="gain2" '
             'endConnector="u"/>')
    (folder / "SystemStructure.ssd").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?><ssd:SystemStructureDescription '
        f'xmlns:ssd="{NS["ssd"]}" xmlns:ssc="{NS["ssc"]}" xmlns:ssv="{NS["ssv"]}" version="1.0" '
        f'name="mixed"><ssd:System name="s"><ssd:Elements>{comps}</ssd:Elements>'
        f'<ssd:Connections>{links}</ssd:Connections></ssd:System>'
        f'<ssd:DefaultExperiment startTime="0" stopTime="1"/></ssd:SystemStructureDescription>')
    return folder


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_an_fmu_written_in_c_among_python_ones(c_fmu, trivial_fmus, tmp_path, algorithm):
    folder = mixed_system(tmp_path / "sys", c_fmu, trivial_fmus)
    (rows, error), (expected, _) = both(folder, algorithm=algorithm, step_size=0.01,
                                        record=("decay.n", "gain2.y"))
    assert error is None and np.array_equal(rows, expected)
    c = {name: rows[:, COLUMNS.index(name)] for name in ("decay.x", "decay.n", "gain2.y")}
    # Euler on x' = -2 x + 3: x_n = 1.5 - 0.5 (1 - 2 h)^n, to rounding (100 steps of ~1e-16)
    n = np.arange(101)
    np.testing.assert_allclose(c["decay.x"], 1.5 - 0.5 * 0.98 ** n, rtol=0, atol=1e-13)
    assert np.array_equal(c["decay.n"], n)
    # gain2 sees x of the same point (Gauss-Seidel: Decay steps first), or of the one before
    seen = c["decay.x"] if algorithm == "gauss-seidel" else np.r_[1.0, c["decay.x"][:-1]]
    np.testing.assert_allclose(c["gain2.y"], 0.5 * seen, rtol=1e-15)


@pytest.mark.parametrize("faults, rows, message", [
    # x_n = 1.5 - 0.5 0.98^n passes 1.2 first at n = 26: the step from t = 0.25 s fails
    ({"x_max": 1.2}, 26, "x would pass x_max (at doStep, t = 0.25 s)"),
    # u = 2 y = 3 above 2: refused at the first feed after initialisation
    ({"u_max": 2}, 1, "u exceeds u_max (at setting inputs, t = 0 s)"),
    # the recorded Integer n unreadable from n = 10: the read at t = 0.1 s fails
    ({"n_unreadable": 10}, 10, "n is unreadable (at reading outputs, t = 0.1 s)"),
], ids=["doStep", "feed", "integer read"])
def test_a_c_fmus_error_is_the_same_error_at_the_same_step(c_fmu, trivial_fmus, tmp_path,
                                                          faults, rows, message):
    folder = mixed_system(tmp_path / "sys", c_fmu, trivial_fmus, faults)
    (kept, error), (expected, expected_error) = both(folder, parameter_set="p", step_size=0.01,
                                                     record=("decay.n",))
    assert error == expected_error and error == f"decay: {message}", error
    assert len(kept) == rows and np.array_equal(kept, expected)


def test_more_than_four_values_not_finite_are_four_named_and_an_ellipsis(c_fmu, trivial_fmus,
                                                                        tmp_path):
    # five of Decay's Reals recorded, each set to inf, and x(0) = x0: six
    # values not finite at the first read
    folder = mixed_system(tmp_path / "sys", c_fmu, trivial_fmus)
    bad = ("decay.k", "decay.x0", "decay.x_max", "decay.u_max", "decay.n_unreadable")
    (_, error), (_, expected_error) = both(folder, step_size=0.01, record=bad,
                                           overrides={name: "INF" for name in bad})
    assert error == expected_error
    named, _, rest = error.removeprefix("decay: ").partition(" ... is not finite")
    assert len(named.split(", ")) == 4 and set(named.split(", ")) < {f"{n[6:]} = inf" for n in bad + ("decay.x",)}
    assert rest.startswith(": the system diverged (at reading outputs, t = 0 s)"), error


@pytest.mark.parametrize("loop", ["compiled", "python", "no library"])
def test_progress_is_told_the_steps_done_of_all(trivial_fmus, tmp_path, python_only, loop):
    # "no library": the compiled kernels off, the Python loop keeps its own position
    if loop == "no library":
        assert python_only(True) is None
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, TRIVIAL_LINKS[:1])
    config = load(folder)
    execution = Execution(config, loop="python" if loop == "no library" else loop,
                          step_size=0.01)                              # 1 s: 100 steps
    told = []
    try:
        execution.run(Kept(), progress=lambda k, n: told.append((k, n)))
    finally:
        execution.close()
        config.close()
    done = [k for k, _ in told]
    assert {n for _, n in told} == {100} and done[-1] == 100 and done == sorted(set(done))
