"""Bad SSP input: refused with SSPError and a clear message, nothing written
outside the extraction folder (part of issue 7; more to come)."""

import random
import shutil
import tempfile
import zipfile
from pathlib import Path

import pytest

from fjr_fmu.build import build_system
from fjr_fmu.ssp_read import SSD_NAME, SSPError, load


@pytest.fixture(scope="module")
def unpacked(tmp_path_factory):
    ssp = build_system(tmp_path_factory.mktemp("sys"))
    folder = tmp_path_factory.mktemp("unpacked")
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    return folder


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
                + text.split("?>", 1)[1].replace('name="fjr-cosim"', 'name="&e;"', 1))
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


def test_entities_are_never_expanded(unpacked, tmp_path):
    text = (unpacked / SSD_NAME).read_text().split("?>", 1)[1]
    secret = tmp_path / "secret.txt"
    secret.write_text("do not read")
    (tmp_path / "resources").symlink_to(unpacked / "resources")
    (tmp_path / SSD_NAME).write_text(
        f'<?xml version="1.0"?><!DOCTYPE s [<!ENTITY x SYSTEM "file://{secret}">]>'
        + text.replace('name="fjr-cosim"', 'name="&x;"', 1))
    with pytest.raises(SSPError, match="DOCTYPE|external entity") as refused:
        load(tmp_path)
    assert "do not read" not in str(refused.value)


def test_archive_members_may_not_leave_the_extraction_folder(tmp_path):
    bad = tmp_path / "evil.ssp"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr(SSD_NAME, "<x/>")
        z.writestr("../escaped.txt", "gotcha")
    before = set(Path(tempfile.gettempdir()).glob("fjr_ssp_*"))
    with pytest.raises(SSPError, match="outside the extraction folder"):
        load(bad)
    assert not (tmp_path.parent / "escaped.txt").exists()
    assert set(Path(tempfile.gettempdir()).glob("fjr_ssp_*")) == before      # nothing left behind


@pytest.mark.parametrize("content, fragment", [
    (b"this is not a zip", "not an SSP archive"),
    (None, "no SystemStructure.ssd at the root"),
])
def test_not_an_ssp_archive(tmp_path, content, fragment):
    path = tmp_path / "bad.ssp"
    if content is None:
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("readme.txt", "no system here")
    else:
        path.write_bytes(content)
    with pytest.raises(SSPError, match=fragment):
        load(path)


def test_a_missing_fmu_is_named(unpacked, tmp_path):
    from fjr_fmu.master import Execution
    shutil.copytree(unpacked, tmp_path / "s")
    (tmp_path / "s" / "resources" / "FjrPlant.fmu").unlink()
    config = load(tmp_path / "s")
    with pytest.raises(SSPError, match="component 'plant': FMU FjrPlant.fmu is missing"):
        Execution(config)
    config.close()


@pytest.mark.parametrize("signum", ["SIGTERM", "SIGINT"])
def test_an_interrupted_run_keeps_valid_results_and_cleans_up(unpacked, tmp_path, signum):
    import os
    import signal
    import subprocess
    import sys
    import time

    import numpy as np
    out = tmp_path / "r.csv"
    part = tmp_path / "r.csv.part"
    before = set(Path(tempfile.gettempdir()).glob("fjr_ssp_*"))
    ssp = tmp_path / "system.ssp"
    shutil.make_archive(str(ssp.with_suffix("")), "zip", unpacked)
    shutil.move(str(ssp.with_suffix(".zip")), ssp)
    proc = subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(ssp), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (part.exists() and part.stat().st_size > 200_000):
        time.sleep(0.1)
    assert part.exists(), "the run never started writing"
    proc.send_signal(getattr(signal, signum))
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "interrupted" in stderr and "Traceback" not in stderr
    lines = out.read_text().splitlines()
    assert lines[-1] == "# incomplete: interrupted"
    data = np.loadtxt(out, delimiter=",", skiprows=1, comments="#", ndmin=2)
    assert 10 < len(data) < 3001
    np.testing.assert_allclose(np.diff(data[:, 0]), 1e-3, rtol=1e-9)      # every step kept
    assert not part.exists()
    assert set(Path(tempfile.gettempdir()).glob("fjr_ssp_*")) <= before   # extraction removed
