"""fjr-cosim info: a system's variants, components, inputs, outputs and
parameters with value, default, allowed range and unit."""

from fjr_fmu.app.cli import main


def test_info_lists_what_the_system_holds(system, capsys):
    assert main(["info", str(system), "--parameter-set", "exp1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{system}: variants exp2 (default), exp1, ")
    assert "values below: exp1" in out
    for component in ("estimator: FjrEstimator.fmu", "controller: FjrController.fmu",
                      "plant: FjrPlant.fmu"):
        assert f"\n{component}" in out
    assert "  inputs: tau[1] (N m), tau[2] (N m)\n" in out          # the plant's
    # exp1 has no payload on the plant: value 0, default 0.98, Table's range and unit
    assert "    payload.m = 0.0 (0.98; [0, 50]; kg) payload mass\n" in out
    assert "    gains.kp = 25.0 (25; (0, 1e+76]; 1/s) position sliding-surface gain\n" in out


def test_info_of_an_unknown_variant_is_a_usage_mistake(system, capsys):
    assert main(["info", str(system), "--parameter-set", "exp1-paylod"]) == 2
    assert "did you mean exp1-payload" in capsys.readouterr().err
