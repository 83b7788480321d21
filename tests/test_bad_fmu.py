"""Bad FMUs in a system: a corrupt archive, a modelDescription that fails
validation, binaries for another platform only, a DTD with an entity
(issue 23 item 9). The run refuses them with the component and the
reason; validate counts them (issue 7, "FMUs")."""

import zipfile
from pathlib import Path

import pytest

from fjr_fmu.app.cli import main
from refusals import validated
from systems import parameter_set, trivial_ssd


def rewrite(fmu: Path, edit) -> None:
    """Rewrite the FMU archive; ``edit(name, data)`` returns the new
    (name, data) of each member."""
    with zipfile.ZipFile(fmu) as z:
        members = [edit(i.filename, z.read(i)) for i in z.infolist()]
    with zipfile.ZipFile(fmu, "w") as z:
        for name, data in members:
            z.writestr(name, data)


def corrupt(fmu: Path) -> None:
    fmu.write_bytes(b"PK\x03\x04" + b"\x00" * 64)


def invalid_description(fmu: Path) -> None:
    # An output of variability "constant" needs a start value (FMI 2.0, 2.2.7).
    rewrite(fmu, lambda name, data: (name, data.replace(
        b'name="y" valueReference="2" causality="output"',
        b'name="y" valueReference="2" causality="output" variability="constant"'))
        if name == "modelDescription.xml" else (name, data))


def with_entity(fmu: Path) -> None:
    # an internal entity that fmpy's parser would expand into the description
    rewrite(fmu, lambda name, data: (name, data.replace(
        b"<fmiModelDescription", b'<!DOCTYPE fmiModelDescription [<!ENTITY e "expanded">]>'
        b"<fmiModelDescription", 1).replace(b'modelName="', b'modelName="&e;', 1))
        if name == "modelDescription.xml" else (name, data))


def other_platform_only(fmu: Path) -> None:
    rewrite(fmu, lambda name, data: (name, data) if not name.startswith("binaries/linux64/")
            else ("binaries/darwin64/TrivialGain.dylib", data))


@pytest.mark.parametrize("damage, fragment", [
    (corrupt, "component 'gain': TrivialGain.fmu is not a usable FMU"),
    (invalid_description, "component 'gain': TrivialGain.fmu is not a usable FMU: "
                          "Failed to validate modelDescription.xml"),
    (with_entity, "component 'gain': TrivialGain.fmu: modelDescription.xml: DOCTYPE "
                  "declarations (DTDs, entities) are not allowed"),
    (other_platform_only, "component 'gain': TrivialGain.fmu has binaries for darwin64, win64 "
                          "only; this machine is linux64"),
])
def test_a_bad_fmu_is_refused_naming_component_and_reason(trivial_fmus, tmp_path, scratch, capsys,
                                                          damage, fragment):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    damage(folder / "resources" / "TrivialGain.fmu")
    out = tmp_path / "r.csv"
    assert main(["run", str(folder), "--step-size", "0.01", "-o", str(out)]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if "warning:" not in line]
    assert len(errors) == 1 and fragment in errors[0], errors
    assert not out.exists() and not list(tmp_path.glob("r.csv*.part"))


@pytest.mark.parametrize("damage, fragment", [
    (corrupt, "File is not a zip file"),
    (invalid_description, 'Variable "y"'),
    (with_entity, "TrivialGain.fmu: modelDescription.xml: DOCTYPE declarations (DTDs, entities) "
                  "are not allowed"),
])
def test_validate_reports_a_bad_fmu(trivial_fmus, tmp_path, scratch, capsys, damage, fragment):
    fmu = tmp_path / "TrivialGain.fmu"
    fmu.write_bytes(Path(trivial_fmus["trivial_gain"]).read_bytes())
    damage(fmu)
    assert main(["validate", str(fmu)]) >= 1
    assert fragment in capsys.readouterr().out


def over_one_mb(fmu: Path) -> None:
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr("resources/blob.bin", bytes(1_000_000))       # 1 kB deflated


@pytest.mark.parametrize("damage, fragment", [
    (with_entity, "TrivialIntegrator.fmu: modelDescription.xml: DOCTYPE declarations (DTDs, "
                  "entities) are not allowed"),
    (over_one_mb, "TrivialIntegrator.fmu: unpacks to 1.6"),
])
def test_validate_parses_nothing_of_an_fmu_it_refuses(trivial_fmus, tmp_path, capsys, damage,
                                                      fragment):
    # a description with a DTD is never parsed (no entity expanded), nor an
    # FMU over the limit read: why is its one problem, and its variables are
    # unknown (the binding of one it lacks goes unchecked)
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("typo", {"x_mux": 2.0}))
    damage(folder / "resources" / "TrivialIntegrator.fmu")
    problems, _ = validated(capsys, folder, "--max-extract-mb", "1")
    about = [p for p in problems if "integrator" in p]
    assert len(about) == 1 and about[0].startswith("component 'integrator': "), problems
    assert fragment in about[0]


@pytest.mark.parametrize("damage", [corrupt, invalid_description])
def test_a_bad_fmu_has_in_a_system_the_problems_it_has_alone_once_each(trivial_fmus, tmp_path,
                                                                       capsys, damage):
    # the system's validate lists what validate of the FMU lists, under the
    # component's name: each problem once, on a line of its own
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    fmu = folder / "resources" / "TrivialGain.fmu"
    damage(fmu)
    alone, _ = validated(capsys, fmu)
    problems, _ = validated(capsys, folder)
    assert [p for p in problems if p.startswith("component 'gain': ")] == \
        [f"component 'gain': {p}" for p in alone]
