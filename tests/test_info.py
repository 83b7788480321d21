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


def _listing(out: str) -> dict[str, list[str]]:
    """component -> its lines (the header's after it), from info's output."""
    blocks = out.split("\n\n")[1:]
    return {b.split(":")[0]: b.splitlines() for b in blocks}


def test_info_lists_each_variable_as_the_fmus_model_description_declares_it(system, unpacked,
                                                                           capsys):
    # The reference is the FMU's own modelDescription.xml (fmpy reads it)
    # and the parameter table's source (describe), not info's reading.
    from fmpy import read_model_description

    from fjr_fmu.model.parameters import DOCUMENTED
    from fjr_fmu.model.validated import describe
    assert main(["info", str(system)]) == 0
    listing = _listing(capsys.readouterr().out)
    table = {f"{cls.__name__.lower()}.{row['name']}": row["allowed"]
             for cls in DOCUMENTED for row in describe(cls)}
    assert set(listing) == {"plant", "estimator", "controller"}
    for name, lines in listing.items():
        fmu = next((unpacked / "resources").glob(f"*{name.capitalize()}.fmu"))
        md = read_model_description(str(fmu), validate=False)
        assert lines[0] == f"{name}: {fmu.name} ({md.modelName})"
        for causality in ("input", "output"):
            vs = [v for v in md.modelVariables if v.causality == causality]
            assert f"  {causality}s: " + ", ".join(
                v.name + (f" ({v.unit})" if v.unit else "") for v in vs) in lines
        params = [v for v in md.modelVariables if v.causality == "parameter"]
        at = lines.index("  parameters: value (default; allowed; unit) meaning")
        assert len(lines) == at + 1 + len(params)     # one line each, nothing else after
        for v, line in zip(params, lines[at + 1:]):
            allowed = table.get(v.name, "any")
            allowed = ", ".join(map(str, allowed)) if isinstance(allowed, tuple) else str(allowed)
            # the default variant's value, then the FMU's default
            assert line.startswith(f"    {v.name} = ")
            assert f" ({v.start}; {allowed}; {v.unit or '-'}) " in line
            assert line.endswith(") " + (v.description or "").split(" [")[0])


def test_info_of_components_without_units_or_ranges_says_so(trivial_fmus, tmp_path, capsys):
    # TrivialGain: parameter k (0.5, no unit, no declared range), an input
    # and outputs without units; the integrator's x_max bound to 7.5.
    from systems import parameter_set, trivial_ssd
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("set", {"x_max": 7.5}))
    assert main(["info", str(folder)]) == 0
    listing = _listing(capsys.readouterr().out)
    assert listing["gain"][1:] == ["  inputs: u", "  outputs: y, n, positive, label",
                                   "  parameters: value (default; allowed; unit) meaning",
                                   "    k = 0.5 (0.5; any; -) "]
    assert "    x_max = 7.5 (1e+300; any; -) " in listing["integrator"]
