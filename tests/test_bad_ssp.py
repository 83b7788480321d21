"""Bad SSP input: refused with a clear message naming the problem, nothing
written outside the extraction folder, no results file, no temporary
folder left behind (issue 7, "SSP archives")."""

import random
import re
import shutil
import zipfile
from pathlib import Path

import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.ssp_read import SSPError, load
from fjr_fmu.cosim.ssp_xml import SSD_NAME
from refusals import validated
from systems import parameter_set, trivial_ssd


def archive(folder: Path, dest: Path) -> Path:
    """``folder`` zipped as an .ssp (members relative to it)."""
    with zipfile.ZipFile(dest, "w") as z:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(folder).as_posix())
    return dest


def edited(unpacked: Path, tmp_path: Path, old: str, new: str) -> Path:
    """The robot system as an .ssp with one edit of its SSD."""
    folder = tmp_path / "edited"
    shutil.copytree(unpacked, folder)
    text = (folder / SSD_NAME).read_text()
    assert old in text, old
    (folder / SSD_NAME).write_text(text.replace(old, new, 1))
    return archive(folder, tmp_path / "edited.ssp")


def refused(ssp: Path, tmp_path: Path, capsys, *options) -> str:
    """Run the system through the CLI; it must fail with one line on stderr
    and leave no results. Returns that line."""
    out = tmp_path / "results.csv"
    code = main(["run", str(ssp), "-o", str(out), *options])
    err = capsys.readouterr().err
    assert code == 1, err
    errors = [line for line in err.splitlines() if "warning:" not in line]
    assert len(errors) == 1 and "Traceback" not in err, err
    assert not out.exists() and not list(out.parent.glob("results.csv*.part"))
    return errors[0]


# --- the archive ------------------------------------------------------------------

@pytest.mark.parametrize("content, fragment", [
    (b"this is not a zip", "not an SSP archive"),
    (None, "no SystemStructure.ssd at the root"),
])
def test_not_an_ssp_archive(tmp_path, scratch, capsys, content, fragment):
    path = tmp_path / "bad.ssp"
    if content is None:
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("readme.txt", "no system here")
    else:
        path.write_bytes(content)
    assert fragment in refused(path, tmp_path, capsys)


@pytest.mark.parametrize("member", ["../escaped.txt", "/abs/escaped.txt", "resources/../../escaped.txt"])
def test_archive_members_may_not_leave_the_extraction_folder(tmp_path, scratch, capsys, member):
    bad = tmp_path / "evil.ssp"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr(SSD_NAME, "<x/>")
        z.writestr(member, "gotcha")
    assert f"member {member!r} would be written outside the extraction folder" in \
        refused(bad, tmp_path, capsys)
    assert not list(tmp_path.parent.rglob("escaped.txt")) and not Path("/abs/escaped.txt").exists()


# --- the XML ------------------------------------------------------------------------

def test_malformed_xml_names_file_and_line(unpacked, tmp_path, scratch, capsys):
    ssp = edited(unpacked, tmp_path, "</ssd:Elements>", "</ssd:Elementz>")
    err = refused(ssp, tmp_path, capsys)
    assert "SystemStructure.ssd: malformed XML" in err and "line" in err


def test_schema_invalid_xml_names_file_and_line(unpacked, tmp_path, scratch, capsys):
    ssp = edited(unpacked, tmp_path, '<ssd:Component name="plant"', '<ssd:Component label="plant"')
    err = refused(ssp, tmp_path, capsys)
    assert "not valid SSP 1.0" in err and "'name' is required" in err


def test_entities_are_never_expanded(unpacked, tmp_path, scratch, capsys):
    secret = tmp_path / "secret.txt"
    secret.write_text("do not read")
    ssp = edited(unpacked, tmp_path, "<?xml version='1.0' encoding='UTF-8'?>",
                 f'<?xml version="1.0"?><!DOCTYPE s [<!ENTITY x SYSTEM "file://{secret}">'
                 f'<!ENTITY e "xxxxxxxxxx"><!ENTITY b "&e;&e;&e;&e;&e;&e;&e;&e;">]>')
    folder = tmp_path / "edited"
    (folder / SSD_NAME).write_text((folder / SSD_NAME).read_text()
                                   .replace('name="exp2"', 'name="&x;&b;"', 1))
    ssp = archive(folder, tmp_path / "entities.ssp")
    err = refused(ssp, tmp_path, capsys)
    assert "DOCTYPE declarations (DTDs, entities) are not allowed" in err
    assert "do not read" not in err and "xxxxxxxxxx" not in err


@pytest.mark.parametrize("raw", ["fast", "0", "-0.001", "-0", "nan", "inf", "5e-324x", ""])
def test_a_malformed_step_size_annotation_is_refused(unpacked, tmp_path, scratch, capsys, raw):
    # 0 and below, and no finite number: at the bound and past it
    ssp = edited(unpacked, tmp_path, 'baseStepSize="0.001"', f'baseStepSize="{raw}"')
    assert f"baseStepSize={raw!r} is not a positive number of seconds" in refused(ssp, tmp_path, capsys)


def test_a_positive_step_size_annotation_is_the_runs_step(unpacked, tmp_path, scratch, capsys):
    # inside the bound: the SSD's step is taken as the run's step
    # (and then refused as not dividing the run, which shows it was taken)
    ssp = edited(unpacked, tmp_path, 'baseStepSize="0.001"', 'baseStepSize="0.0007"')
    assert "step size 0.0007 s does not divide the run" in refused(ssp, tmp_path, capsys)


# --- the components ---------------------------------------------------------------------

def test_a_missing_fmu_is_named(unpacked, tmp_path, scratch, capsys):
    folder = tmp_path / "s"
    shutil.copytree(unpacked, folder)
    (folder / "resources" / "FjrPlant.fmu").unlink()
    ssp = archive(folder, tmp_path / "s.ssp")
    assert "component 'plant': FMU FjrPlant.fmu is missing" in refused(ssp, tmp_path, capsys)


def test_validate_goes_on_past_a_missing_fmu_to_the_next_components(trivial_fmus, tmp_path, capsys):
    # the gain comes first in the SSD; the integrator's binding names a
    # variable its FMU lacks: both are listed (and counted in the exit code)
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("typo", {"x_mux": 2.0}))
    (folder / "resources" / "TrivialGain.fmu").unlink()
    problems, _ = validated(capsys, folder)
    assert "component 'gain': FMU TrivialGain.fmu is missing" in problems
    assert "parameter set 'typo': component 'integrator' has no variable 'x_mux'" in problems


def test_a_model_exchange_fmu_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    fmu = folder / "resources" / "TrivialGain.fmu"
    _rewrite_model_description(fmu, lambda md: re.sub(
        rb"<CoSimulation [^>]*/>", b'<ModelExchange modelIdentifier="TrivialGain"/>', md))
    ssp = archive(folder, tmp_path / "me.ssp")
    assert ("component 'gain': TrivialGain.fmu is FMI 2.0 model exchange only; the master runs "
            "FMI 2.0 co-simulation FMUs") in refused(ssp, tmp_path, capsys)


def _rewrite_model_description(fmu: Path, edit) -> None:
    with zipfile.ZipFile(fmu) as z:
        members = {i.filename: z.read(i) for i in z.infolist()}
    members["modelDescription.xml"] = edit(members["modelDescription.xml"])
    with zipfile.ZipFile(fmu, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


# --- the connections ------------------------------------------------------------------

def test_a_connection_to_an_undeclared_connector(unpacked, tmp_path, scratch, capsys):
    ssp = edited(unpacked, tmp_path, 'endElement="plant" endConnector="tau[1]"',
                 'endElement="plant" endConnector="tau[9]"')
    assert ("connection to plant.tau[9]: component 'plant' declares no connector 'tau[9]'"
            in refused(ssp, tmp_path, capsys))


def test_a_connection_to_a_variable_the_fmu_lacks(trivial_fmus, tmp_path, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "hold", "")],
                         types={"integrator.hold": "Real"})
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace('"hold"', '"brake"'))
    ssp = archive(folder, tmp_path / "s.ssp")
    assert ("connection to integrator.brake: the FMU of 'integrator' has no variable 'brake'"
            in refused(ssp, tmp_path, capsys))


@pytest.mark.parametrize("connection, types, fragment", [
    (("gain", "y", "integrator", "x"), {},
     "connection gain.y -> integrator.x: the target is an output, not an input"),
    (("gain", "u", "integrator", "u"), {},
     "connection gain.u -> integrator.u: the source is an input, not an output"),
    (("gain", "y", "integrator", "hold"), {},
     "connection gain.y -> integrator.hold: Real cannot feed Boolean"),
    (("gain", "y", "integrator", "u"), {"integrator.u": "Integer"},
     "connection to integrator.u: the SSD declares it Integer, the FMU variable is Real"),
])
def test_type_and_causality_mismatches(trivial_fmus, tmp_path, scratch, capsys, connection,
                                       types, fragment):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [connection + ("",)], types=types)
    assert fragment in refused(archive(folder, tmp_path / "s.ssp"), tmp_path, capsys)


def test_a_connector_declared_with_the_wrong_kind(trivial_fmus, tmp_path, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace('name="y" kind="output"', 'name="y" kind="input"'))
    assert ("connection from gain.y: the SSD declares it an input, the FMU variable is an output"
            in refused(archive(folder, tmp_path / "s.ssp"), tmp_path, capsys))


# --- the parameter sets ------------------------------------------------------------------

def test_an_unknown_parameter_set(system, tmp_path, scratch, capsys):
    # a name the system lacks is a usage mistake: exit code 2, as in sweep
    out = tmp_path / "results.csv"
    assert main(["run", str(system), "-o", str(out), "--parameter-set", "exp3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and not out.exists(), err
    assert ("unknown parameter set 'exp3'; the system's variants: exp2 (default), exp1, "
            "exp1-mismatch, " in err and ", free; did you mean exp2 or exp1?" in err)


def test_a_binding_to_a_variable_the_fmu_lacks(trivial_fmus, tmp_path, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("typo", {"x_mux": 2.0}))
    assert ("parameter set default: component 'integrator' has no variable 'x_mux'"
            in refused(archive(folder, tmp_path / "s.ssp"), tmp_path, capsys))


# --- any SSD ----------------------------------------------------------------------------------

def _mutate(text: str, rng: random.Random) -> str:
    """One random edit of the kinds a broken tool or a hand edit makes."""
    i, j = sorted(rng.sample(range(len(text)), 2))
    j = min(j, i + rng.randint(1, 80))
    kind = rng.randrange(7)
    if kind == 0:
        return text[:i] + text[j:]                                   # delete a piece
    if kind == 1:
        return text[:i] + text[i:j] + text[i:j] + text[j:]           # duplicate it
    if kind == 2:
        return text[:i] + rng.choice("<>&\"'=/ ;x0-") + text[i + 1:]  # corrupt a character
    if kind == 3:                                                    # change a number
        return text.replace('"0.001"', f'"{rng.choice(["-1", "0", "abc", "1e400", ""])}"', 1)
    if kind == 4:                                                    # rename a reference
        return text.replace('endConnector="tau[1]"', 'endConnector="tau[9]"', 1) if rng.random() < .5 \
            else text.replace('source="resources/FjrPlant.fmu"', 'source="../../etc/passwd"', 1)
    if kind == 5:                                                    # an entity bomb
        return ('<?xml version="1.0"?><!DOCTYPE a [<!ENTITY e "xxxxxxxxxx">]>'
                + text.split("?>", 1)[1].replace('name="exp2"', 'name="&e;"', 1))
    return text[:i]                                                  # truncated file


def test_two_hundred_mutated_ssds_load_or_fail_with_our_error(unpacked, tmp_path):
    original = (unpacked / SSD_NAME).read_text()
    rng = random.Random(20261212)
    outcomes = {"loaded": 0, "refused": 0}
    for n in range(200):
        folder = tmp_path / f"m{n}"
        folder.mkdir()
        (folder / "resources").symlink_to(unpacked / "resources")
        (folder / SSD_NAME).write_text(_mutate(original, rng))
        try:
            load(folder).close()
            outcomes["loaded"] += 1
        except SSPError as e:
            assert str(e), "an error must say something"
            outcomes["refused"] += 1
    assert outcomes["refused"] > 50 and sum(outcomes.values()) == 200, outcomes
