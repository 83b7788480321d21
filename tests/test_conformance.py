"""Conformance of everything fjr-cosim build makes (issue 22, item 5):
fmpy's validate_fmu and fjr-cosim validate on every FMU and on the system,
archive and folder, every variant. The SSD/SSV schema check of every
variant is test_cosim.test_every_variant_and_its_parameter_sets_are_valid_ssp;
the FMI 2.0 XSD check of the model descriptions is in test_fmus."""

import zipfile

import pytest
from fmpy.validation import validate_fmu

from fjr_fmu.app.cli import main
from fjr_fmu.fmu.components import LOOP
from fjr_fmu.model.scenarios import SCENARIOS

# every test here is an integration run (processes, a whole system): not in the quick loop
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def built_fmus(system, tmp_path_factory):
    """The FMUs inside system.ssp, as files."""
    out = tmp_path_factory.mktemp("built_fmus")
    with zipfile.ZipFile(system) as z:
        names = [n for n in z.namelist() if n.endswith(".fmu")]
        z.extractall(out, names)
    return [out / n for n in names]


def test_the_system_holds_one_fmu_per_component(built_fmus):
    assert sorted(p.name for p in built_fmus) == sorted(f"{d.identifier}.fmu" for d in LOOP)


def test_fmpy_and_fjr_cosim_validate_every_fmu(built_fmus, capsys):
    for fmu in built_fmus:
        assert validate_fmu(str(fmu)) == [], fmu.name
        assert main(["validate", str(fmu)]) == 0, capsys.readouterr().out
        assert capsys.readouterr().out == f"{fmu}: 0 problems\n"


def test_fjr_cosim_validate_passes_the_system_and_each_variant(system, unpacked, capsys):
    # no --parameter-set: every variant at once; then each one alone
    for path in (system, unpacked):
        assert main(["validate", str(path)]) == 0, capsys.readouterr().out
        assert capsys.readouterr().out == f"{path}: 0 problems\n"      # no warning either
    for name in SCENARIOS:
        assert main(["validate", str(system), "--parameter-set", name]) == 0, name
    assert "warning" not in capsys.readouterr().out
