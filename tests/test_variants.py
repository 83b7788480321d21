"""system.ssp's variants (issue 22, item 1): one SSD per scenario, the
default SystemStructure.ssd; --parameter-set finds a variant; a system
of an older fjr-cosim (every scenario a named binding in one SSD) still
runs each named set; bindings that disagree are warned about and the
last one wins, as SSP 1.0 says."""

import re
import shutil
import zipfile

import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.ssp_config import UnknownName
from fjr_fmu.cosim.ssp_read import SSPError, load
from fjr_fmu.cosim.ssp_xml import SSD_NAME
from fjr_fmu.model.scenarios import DEFAULT, SCENARIOS
from refusals import validated
from systems import parameter_set, trivial_ssd

OTHERS = [n for n in SCENARIOS if n != DEFAULT]


def _copy(unpacked, folder):
    shutil.copytree(unpacked, folder)
    return folder


def _binding(scenario, component):
    return f'<ssd:ParameterBinding source="resources/{scenario}/{component}.ssv" />'


def _rebind(folder, component, scenarios, ssd=SSD_NAME):
    """``component``'s bindings in ``ssd`` replaced by one per scenario, in that order."""
    path = folder / ssd
    text = path.read_text()
    old = re.escape(_binding(DEFAULT if ssd == SSD_NAME else ssd[:-4], component))
    new, n = re.subn(old, "".join(_binding(s, component) for s in scenarios), text)
    assert n == 1, component
    path.write_text(new)


def _old_layout(unpacked, folder):
    """system.ssp as fjr-cosim wrote it before its variants: one SSD whose
    every component binds every scenario's set, the default first."""
    _copy(unpacked, folder)
    for name in OTHERS:
        (folder / f"{name}.ssd").unlink()
    for component in ("estimator", "controller", "plant"):
        _rebind(folder, component, [DEFAULT] + OTHERS)
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace(f'name="{DEFAULT}"', 'name="fjr-cosim"', 1))
    return folder


def _run(system, out, capsys, *options):
    """fjr-cosim run; (its CSV's bytes, its stdout without the results line, its stderr)."""
    assert main(["run", str(system), "-o", str(out), *options]) == 0
    printed = capsys.readouterr()
    return out.read_bytes(), printed.out.split("\n", 1)[1], printed.err


# --- the variants ----------------------------------------------------------------------

@pytest.mark.parametrize("command", ["run", "sweep", "validate"])
def test_the_help_lists_every_variant_a_line_each_the_default_marked(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    start = lines.index("variants of the system.ssp that fjr-cosim build writes "
                        "(--parameter-set NAME):")
    listed = lines[start + 1:start + 1 + len(SCENARIOS)]
    assert len(listed) == len(SCENARIOS)
    assert re.fullmatch(rf"  {DEFAULT} \(default\) +" + re.escape(SCENARIOS[DEFAULT].doc), listed[0])
    for line, name in zip(listed[1:], OTHERS):
        assert re.fullmatch(rf"  {re.escape(name)} +" + re.escape(SCENARIOS[name].doc), line), line


def test_two_variants_of_one_name_are_refused(unpacked, tmp_path):
    folder = _copy(unpacked, tmp_path / "sys")
    shutil.copy(folder / SSD_NAME, folder / "copy.ssd")        # still named exp2
    with pytest.raises(SSPError, match="two variants named 'exp2': SystemStructure.ssd and "
                                       "copy.ssd"):
        load(folder)


def test_a_broken_variant_is_a_problem_of_its_own(unpacked, tmp_path, capsys):
    # only the variant read is parsed in full: the others run, validate
    # names the broken one
    folder = _copy(unpacked, tmp_path / "sys")
    free = folder / "free.ssd"
    free.write_text(free.read_text().replace('<ssd:Component name="plant"', '<ssd:Component label="plant"'))
    assert main(["validate", str(folder)]) == 1
    out = capsys.readouterr().out
    assert "variant 'free': " in out and "free.ssd" in out and "not valid SSP 1.0" in out
    assert main(["run", str(folder), "--stop-time", "0.01", "-o", str(tmp_path / "r.csv")]) == 0
    assert main(["run", str(folder), "--parameter-set", "free", "--stop-time", "0.01",
                 "-o", str(tmp_path / "r.csv")]) == 1
    assert "free.ssd" in capsys.readouterr().err


def test_an_archive_unpacks_its_ssds_and_what_the_variant_read_references(system, scratch):
    # not the other variants' parameter sets: a run of exp1 unpacks its own
    config = load(system, variant="exp1")
    try:
        files = sorted(p.relative_to(config.root).as_posix() for p in config.root.rglob("*")
                       if p.is_file())
        fmus = [f"resources/{d}.fmu" for d in ("FjrController", "FjrEstimator", "FjrPlant")]
        ssvs = [f"resources/exp1/{c}.ssv" for c in ("controller", "estimator", "plant")]
        assert files == sorted([SSD_NAME] + [f"{n}.ssd" for n in OTHERS] + fmus + ssvs)
        with pytest.raises(UnknownName, match="unknown parameter set 'exp3'; the system's "
                                              f"variants: {DEFAULT} \\(default\\), "):
            config.read_variant("exp3")
        free = config.read_variant("free")           # unpacks its sets beside them
        assert free.parameters()["plant"]["wall.model"] == ("String", "none")
        assert (config.root / "resources" / "free" / "plant.ssv").is_file()
    finally:
        config.close()
    assert not config.root.exists()


def test_validate_checks_one_variant_if_asked(system, tmp_path, capsys):
    assert main(["validate", str(system), "--parameter-set", "exp1-payload"]) == 0
    assert main(["validate", str(system), "--parameter-set", "exp3"]) == 1
    assert "unknown parameter set 'exp3'; the system's variants: exp2 (default)" in \
        capsys.readouterr().out
    fmu = tmp_path / "FjrPlant.fmu"
    with zipfile.ZipFile(system) as z:
        fmu.write_bytes(z.read("resources/FjrPlant.fmu"))
    assert main(["validate", str(fmu), "--parameter-set", "exp1"]) == 1
    assert "an FMU has no variants" in capsys.readouterr().out


def _trivial_variant(folder, name, old, new):
    """A variant ``name`` of the trivial system in ``folder``: its SSD with one edit."""
    text = (folder / SSD_NAME).read_text()
    assert old in text and 'name="trivial"' in text
    (folder / f"{name}.ssd").write_text(text.replace('name="trivial"', f'name="{name}"', 1)
                                        .replace(old, new, 1))


def test_validate_labels_each_variants_problems_and_checks_the_one_asked(trivial_fmus, tmp_path,
                                                                         capsys):
    # the variant 'other' binds a variable the integrator lacks; the
    # default 'trivial' binds one it has
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("limits", {"x_max": 2.0}))
    _trivial_variant(folder, "other", '"x_max"', '"x_mux"')
    typo = "parameter set 'limits': component 'integrator' has no variable 'x_mux'"
    default, _ = validated(capsys, folder, "--parameter-set", "trivial")
    assert typo not in default
    assert validated(capsys, folder, "--parameter-set", "other")[0] == default + [typo]
    both, _ = validated(capsys, folder)
    # the FMUs' own problems are listed once, with the first variant using them
    assert both == [f"variant 'trivial': {p}" for p in default] + [f"variant 'other': {typo}"]


def test_a_broken_variant_does_not_end_the_check_of_the_next(trivial_fmus, tmp_path, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("limits", {"x_max": 2.0}))
    _trivial_variant(folder, "a-broken", '<ssd:Component name="gain"', '<ssd:Component label="gain"')
    _trivial_variant(folder, "b-typo", '"x_max"', '"x_mux"')
    lines, _ = validated(capsys, folder)
    broken = [line for line in lines if line.startswith("variant 'a-broken': ")]
    assert len(broken) == 1 and "a-broken.ssd" in broken[0] and "not valid SSP 1.0" in broken[0]
    assert ("variant 'b-typo': parameter set 'limits': component 'integrator' has no variable "
            "'x_mux'") in lines


def test_an_ssd_named_empty_is_the_variant_of_its_files_stem(trivial_fmus, tmp_path, scratch, capsys):
    # SSP 1.0 wants the name attribute but lets it be empty: the variant
    # is then named by its file (variant_files), and that name runs it
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace('name="trivial"', 'name=""', 1))
    out = tmp_path / "r.csv"
    run = ["run", str(folder), "--step-size", "0.5", "-o", str(out), "--parameter-set"]
    assert main(run + ["nope"]) == 2
    assert "the system's variants: SystemStructure (default)" in capsys.readouterr().err
    assert main(run + ["SystemStructure"]) == 0, capsys.readouterr().err


# --- several bindings: SSP 1.0 applies them all, the last one wins -------------------------

def _plant_parameters(folder, **kw):
    warnings = []
    config = load(folder, **kw)
    execution = Execution(config, kw.get("variant"), warn=warnings.append)
    try:
        return execution.parameters[execution.index["plant"]], warnings
    finally:
        execution.close()
        config.close()


@pytest.mark.parametrize("order, payload", [(["exp2", "exp1"], 0.0), (["exp1", "exp2"], 0.98)])
def test_the_last_of_disagreeing_bindings_wins_with_a_warning(unpacked, tmp_path, capsys, order,
                                                              payload):
    # a user's own SSP: the plant binds two scenarios' sets, which disagree
    # on the payload (0.98 kg in exp2, none in exp1) and the noise
    folder = _copy(unpacked, tmp_path / "sys")
    _rebind(folder, "plant", order)
    values, warnings = _plant_parameters(folder)
    assert values["payload.m"] == ("Real", payload)
    assert values["noise.sigma_q"] == ("Real", 0.05 if order[-1] == "exp2" else 0.0)
    assert len(warnings) == 1 and warnings[0].startswith("component 'plant': 2 parameter bindings set ")
    # the plant's first parameter the sets disagree on is the payload's mass
    first = {"exp2": 0.98, "exp1": 0.0}
    assert (f"e.g. payload.m = {first[order[0]]!r} in {order[0]}, {first[order[1]]!r} in {order[1]}; "
            f"SSP 1.0 applies them in order, the last one wins ({payload!r} in {order[1]})"
            in warnings[0])
    assert main(["validate", str(folder), "--parameter-set", "exp2"]) == 0     # a warning, no problem
    out = capsys.readouterr().out
    assert out.startswith(f"warning: {warnings[0]}\n") and out.endswith(": 0 problems\n")
    assert main(["run", str(folder), "--stop-time", "0.01", "-o", str(tmp_path / "r.csv")]) == 0
    assert f"fjr-cosim run: warning: {warnings[0]}" in capsys.readouterr().err


def test_bindings_that_agree_are_no_warning(unpacked, tmp_path, capsys):
    folder = _copy(unpacked, tmp_path / "sys")
    _rebind(folder, "plant", ["exp2", "exp2"])
    values, warnings = _plant_parameters(folder)
    assert values["payload.m"] == ("Real", 0.98) and warnings == []
    assert main(["validate", str(folder), "--parameter-set", "exp2"]) == 0
    assert "warning" not in capsys.readouterr().out


def test_validate_of_one_named_set_warns_of_no_other(trivial_fmus, tmp_path, capsys):
    # two bindings of the integrator, named low and high, disagree on x_max:
    # the variant applies both (a warning); --parameter-set high the one set
    low, high = (parameter_set(n, {"x_max": x}) for n, x in (("low", 1.0), ("high", 2.0)))
    both = low.replace("</ssd:ParameterBindings>", "") + high.replace("<ssd:ParameterBindings>", "")
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=both)
    problems, warnings = validated(capsys, folder)
    assert len(warnings) == 1 and warnings[0].startswith("warning: component 'integrator': 2 "
                                                         "parameter bindings set 1 variable")
    assert "the last one wins (2.0 in high)" in warnings[0]
    assert validated(capsys, folder, "--parameter-set", "high") == (problems, [])


# --- a system.ssp of an older fjr-cosim --------------------------------------------------

def test_an_old_system_without_a_name_applies_every_binding_and_warns(unpacked, tmp_path):
    # SSP 1.0's reading of the old file is its last set, free: no wall
    folder = _old_layout(unpacked, tmp_path / "old")
    values, warnings = _plant_parameters(folder)
    assert values["wall.model"] == ("String", "none") and values["payload.m"] == ("Real", 0.0)
    assert [w.split(":")[0] for w in warnings] == [f"component '{c}'" for c in
                                                  ("estimator", "controller", "plant")]
    assert all(f"{len(SCENARIOS)} parameter bindings" in w for w in warnings)
    named, warnings = _plant_parameters(folder, variant="exp1-payload")   # no such variant
    assert named["payload.m"] == ("Real", 0.98) and named["noise.sigma_q"] == ("Real", 0.0)
    assert warnings == []
    # each name once, in the order the components bind them
    with pytest.raises(SSPError, match=re.escape(
            "unknown parameter set 'exp3'; the system's variants: fjr-cosim (default); parameter "
            f"sets its bindings name: {', '.join([DEFAULT] + OTHERS)}; did you mean ")):
        _plant_parameters(folder, variant="exp3")


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("name", ["exp1", "exp1-mismatch", "exp2", "exp2-rest", "free"])
def test_each_variant_runs_as_the_named_set_of_the_old_system_to_the_bit(system, unpacked, tmp_path,
                                                                        capsys, name, algorithm):
    # the old file's --parameter-set NAME is what runs gave before the
    # variants: the variant of that name must give the same bytes
    old = _old_layout(unpacked, tmp_path / "old")
    options = ["--parameter-set", name, "--algorithm", algorithm,
               "--stop-time", repr(SCENARIOS[name].setup.task.duration)]
    variant = _run(system, tmp_path / "new.csv", capsys, *options)
    before = _run(old, tmp_path / "old.csv", capsys, *options)
    assert variant[0] == before[0] and variant[1] == before[1]
    assert variant[2] == before[2] == ""                  # no warning: one named set each


def test_a_system_written_afresh_holds_each_scenario_as_its_variant(unpacked, tmp_path):
    # write_ssp from the session's FMUs, read back as a host reads it: every
    # scenario a variant (exp2 the default), lasting its task at its sample
    # period, the loop's components and connections, and every parameter
    # of each FMU bound to the scenario's value of that group and field.
    from fmpy import read_model_description

    from fjr_fmu.app.system import write_ssp
    from fjr_fmu.fmu.components import LOOP
    from fjr_fmu.fmu.declaration import connections
    fmus = {p.stem: p for p in (unpacked / "resources").glob("*.fmu")}
    ssp = write_ssp(fmus, tmp_path / "system.ssp")
    names = [DEFAULT] + [n for n in SCENARIOS if n != DEFAULT]
    declared = {d.name: [v.name for v in read_model_description(str(fmus[d.identifier]))
                         .modelVariables if v.causality == "parameter"] for d in LOOP}
    for name in names:
        sc, config = SCENARIOS[name], load(ssp, variant=name)
        try:
            assert config.name == name and config.default_variant == DEFAULT
            assert sorted(config.variants) == sorted(names)
            assert (config.stop_time, config.step_size) == (sc.setup.task.duration, sc.sampling.h)
            assert list(config.components) == [d.name for d in LOOP]
            assert [(c.start_element, c.start_connector, c.end_element, c.end_connector,
                     c.factor, c.offset) for c in config.connections] == \
                [link + (1.0, 0.0) for link in connections(LOOP)]
            for component, given in config.parameters().items():
                assert list(given) == declared[component]
                for var, (_, value) in given.items():
                    group, field = var.split(".")
                    assert value == getattr(sc.group(group, component), field), (name, var)
        finally:
            config.close()
