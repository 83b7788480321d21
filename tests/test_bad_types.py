"""Signals and parameters of every type (issue 16): Integer, Boolean and
String variables connected and recorded with their own FMI calls; no
32-bit wrap; non-finite values refused naming the parameter; stop times
and empty systems with their own message."""

import re
from pathlib import Path

import numpy as np
import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.results import load_csv
from refusals import refused
from systems import trivial_ssd

PARAMETERS_PAGE = Path(__file__).parents[1] / "docs" / "scenarios-and-parameters.md"


EVERY_TYPE = [("gain", "y", "integrator", "u", ""), ("gain", "n", "integrator", "m", ""),
              ("gain", "positive", "integrator", "hold", ""),
              ("gain", "label", "integrator", "label", "")]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_integer_boolean_and_string_signals_are_connected_and_recorded(
        trivial_fmus, tmp_path, scratch, algorithm):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, EVERY_TYPE)
    out = tmp_path / "r.csv"
    assert main(["run", str(folder), "--step-size", "0.01", "--stop-time", "0.2",
                 "--algorithm", algorithm, "--record", "integrator.m_seen",
                 "integrator.label_length", "integrator.x", "-o", str(out)]) == 0
    columns, data = load_csv(out)
    assert columns == ["time", "gain.y", "gain.n", "gain.positive", "integrator.m_seen",
                       "integrator.label_length", "integrator.x"]
    col = dict(zip(columns, data.T))
    k = np.arange(21)
    np.testing.assert_array_equal(col["gain.n"], k)                   # steps the gain took
    np.testing.assert_array_equal(col["gain.positive"], 1.0)          # y = 0.5 * 3 > 0
    # m_seen(t_k) is the m the integrator stepped from t_k-1 with: the
    # gain's n after its step (Gauss-Seidel) or before it (Jacobi).
    lag = 0 if algorithm == "gauss-seidel" else 1
    np.testing.assert_array_equal(col["integrator.m_seen"], np.maximum(k - lag, 0))
    np.testing.assert_array_equal(col["integrator.label_length"], len("positive"))
    np.testing.assert_array_equal(col["integrator.x"], 0.0)          # held: hold = positive


def test_a_string_is_not_recorded_in_numeric_results(trivial_fmus, tmp_path, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, EVERY_TYPE)
    refused(capsys, ["run", str(folder), "--step-size", "0.01", "--record", "integrator.label"],
            "cannot record 'integrator.label': a String", tmp_path)


@pytest.mark.parametrize("value", ["4294967296", "2147483648", "-2147483649", "3000000000"])
def test_integers_beyond_fmi2integer_are_refused_not_wrapped(trivial_fmus, tmp_path, scratch,
                                                           capsys, value):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, EVERY_TYPE)
    refused(capsys, ["run", str(folder), "--step-size", "0.01", "--set", f"integrator.m={value}"],
            f"to {value}: outside fmi2Integer's range [-2147483648, 2147483647]", tmp_path)


@pytest.mark.parametrize("item, kind", [("gain.k=fast", "a Real"), ("integrator.m=1.5", "an Integer")])
def test_a_set_text_of_no_number_is_refused_with_the_forms_accepted(trivial_fmus, tmp_path, scratch,
                                                                   capsys, item, kind):
    # the forms are the contract docs/running-and-results.md states (as in
    # an SSV file); every example the message gives must itself be taken
    from fjr_fmu.cosim.values import typed
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, EVERY_TYPE)
    name, _, text = item.partition("=")
    err = refused(capsys, ["run", str(folder), "--step-size", "0.01", "--set", item],
                  f"cannot set {name!r} to {text!r}: not {kind} value (as in an SSV file: ", tmp_path)
    forms = err.split("as in an SSV file: ", 1)[1].rsplit(")", 1)[0]
    if kind == "a Real":
        for example in forms.split(", "):
            typed("Real", example, name)
    else:                                    # no examples: the rule, in words
        assert "ASCII digits" in forms and "optional sign" in forms, err


@pytest.mark.parametrize("text, held", [("true", True), ("1", True), ("false", False), ("0", False),
                                        ("yes", None)])
def test_a_boolean_set_takes_the_texts_of_xs_boolean(trivial_fmus, tmp_path, scratch, capsys, text,
                                                    held):
    # the integrator's hold, unconnected, is what --set says: held, x stays
    # 0; else x' = u = the gain's y = k u = 0.5 * 3 (docstrings of
    # tests/trivial), 1.5 at t = 1 s; any other text is refused
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    argv = ["run", str(folder), "--step-size", "0.1", "--set", f"integrator.hold={text}",
            "--record", "integrator.x"]
    if held is None:
        refused(capsys, argv, f"cannot set 'integrator.hold' to {text!r}: not a Boolean (true or "
                              f"false)", tmp_path)
        return
    out = tmp_path / "r.csv"
    assert main(argv + ["-o", str(out)]) == 0
    columns, data = load_csv(out)
    x = dict(zip(columns, data.T))["integrator.x"]
    # Euler is exact for a constant u; 1e-12: ten roundings of 0.15 added
    np.testing.assert_allclose(x[-1], 0.0 if held else 1.5, rtol=0, atol=1e-12)


def test_an_integer_binding_beyond_fmi2integer_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
               '<ssv:ParameterSet version="1.0" name="wide"><ssv:Parameters>'
               '<ssv:Parameter name="m"><ssv:Integer value="4294967296"/></ssv:Parameter>'
               '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
               '</ssd:ParameterBindings>')
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, EVERY_TYPE, bindings=binding)
    refused(capsys, ["run", str(folder), "--step-size", "0.01"],
            "parameter set default: integrator.m = 4294967296: outside fmi2Integer's range", tmp_path)


def test_the_seeds_advertised_range_is_what_is_accepted(system, tmp_path, scratch, capsys):
    # fmi2Integer is a C int: the largest seed it can carry is 2^31 - 1.
    row = next(line for line in PARAMETERS_PAGE.read_text().splitlines() if line.startswith("| `Noise.seed`"))
    assert "| [0, 2147483647] |" in row, row
    out = tmp_path / "ok.csv"
    assert main(["run", str(system), "--stop-time", "0.01", "--set",
                 "plant.noise.seed=2147483647", "-o", str(out)]) == 0
    assert len(load_csv(out)[1]) == 11
    capsys.readouterr()
    refused(capsys, ["run", str(system), "--stop-time", "0.01", "--set", "plant.noise.seed=2147483648"],
            "outside fmi2Integer's range", tmp_path)
    refused(capsys, ["run", str(system), "--stop-time", "0.01", "--set", "plant.noise.seed=-1"],
            "noise.seed = -1 is outside the allowed range [0, 2147483647]", tmp_path)


@pytest.mark.parametrize("item", ["plant.robot.k1=INF", "plant.robot.k1=NaN", "plant.robot.k1=-INF",
                                  "controller.gains.kp=INF"])     # xs:double's spellings
def test_a_non_finite_set_is_refused_naming_the_parameter(system, tmp_path, scratch, capsys, item):
    component, _, rest = item.partition(".")
    name, _, value = rest.partition("=")
    err = refused(capsys, ["run", str(system), "--stop-time", "0.01", "--set", item],
                  f"{component}: {name} = {float(value)}: not a finite number "   # as the FMU
                  f"(at setting {name}, t = 0 s)", tmp_path)                       # prints it
    assert err.count(component) == 1, err


def test_a_non_finite_ssv_value_is_refused_naming_the_parameter(unpacked, tmp_path, scratch, capsys):
    import shutil
    folder = tmp_path / "sys"
    shutil.copytree(unpacked, folder)
    ssv = folder / "resources" / "exp2" / "plant.ssv"
    text = ssv.read_text()
    new = re.sub(r'(name="robot\.k1">\s*<ssv:Real value=")[^"]*"', r'\1INF"', text)
    assert new != text
    ssv.write_text(new)
    refused(capsys, ["run", str(folder), "--stop-time", "0.01", "--parameter-set", "exp2"],
            "fjr-cosim run: error: plant: robot.k1 = inf: not a finite number "
            "(at setting robot.k1, t = 0 s)", tmp_path)


def test_a_gain_whose_powers_overflow_is_refused_naming_it(system, tmp_path, scratch, capsys):
    refused(capsys, ["run", str(system), "--stop-time", "0.01", "--set", "controller.gains.kp=1e308"],
            "gains.kp = 1e+308 is outside the allowed range (0, 1e+76]", tmp_path)


@pytest.mark.parametrize("stop, fragment", [
    ("inf", "stop time inf s: must be a finite number of seconds"),
    ("nan", "stop time nan s: must be a finite number of seconds"),
    ("1e308", "stop time 1e+308 s is too far: inf steps of 0.001 s"),
    ("1e20", "stop time 1e+20 s is too far: 1e+23 steps of 0.001 s"),
])
def test_a_stop_time_out_of_reach_has_its_own_message(system, tmp_path, scratch, capsys, stop,
                                                      fragment):
    refused(capsys, ["run", str(system), "--stop-time", stop], fragment, tmp_path)


def test_a_system_without_components_says_so(trivial_fmus, tmp_path, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [])
    ssd = folder / "SystemStructure.ssd"       # no Elements, no Connections: the schema wants
    ssd.write_text(ssd.read_text().replace("<ssd:Elements></ssd:Elements>", "")     # children
                   .replace("<ssd:Connections></ssd:Connections>", ""))
    refused(capsys, ["run", str(folder), "--step-size", "0.01"],
            "the system has no components: nothing to run", tmp_path)
    assert main(["validate", str(folder)]) == 1
    assert "the system has no components" in capsys.readouterr().out


def test_a_nan_start_value_settles_and_is_reported_not_looped_on(trivial_fmus, tmp_path, scratch,
                                                                capsys):
    # The trivial FMUs check nothing: y = k u = NaN feeds the integrator.
    # NaN != NaN made every initial transfer a change ("did not settle in
    # 50 rounds"); the NaN output is what to report.
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    err = refused(capsys, ["run", str(folder), "--step-size", "0.01", "--set", "gain.k=NaN"],
                  "gain: y = nan is not finite: the system diverged (at reading outputs, t = 0 s)",
                  tmp_path)
    assert "settle" not in err
