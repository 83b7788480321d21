"""Archives and systems that make no sense (issue 16): size limits, what
is extracted, nesting, duplicate names, an input fed twice, a feedthrough
self-loop, names that need CSV quoting, inputs that are not files, and
results CSVs that cannot be plotted."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.results import load_csv
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.cosim.ssp_xml import SSD_NAME
from refusals import one_line, refused, validated
from systems import parameter_set, trivial_ssd

MB = 1_000_000


def ramp(tmp_path, trivial_fmus, connections=(("gain", "y", "integrator", "u", ""),)):
    return trivial_ssd(tmp_path / "sys", trivial_fmus, list(connections))


def zipped(folder: Path, dest: Path, extra: dict[str, bytes] = ()) -> Path:
    """``folder`` as an .ssp, with ``extra`` members added (deflated)."""
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(folder).as_posix())
        for name, data in dict(extra).items():
            z.writestr(name, data)
    return dest


# --- archives ---------------------------------------------------------------------

def test_members_nothing_references_are_not_extracted(trivial_fmus, tmp_path, scratch):
    ssp = zipped(ramp(tmp_path, trivial_fmus), tmp_path / "s.ssp",
                 {"resources/unused.bin": bytes(30 * MB), "notes/readme.txt": b"hello"})
    config = load(ssp, limit=20 * MB)             # the unused 30 MB count for nothing
    try:
        extracted = sorted(p.relative_to(config.root).as_posix() for p in config.root.rglob("*")
                           if p.is_file())
    finally:
        config.close()
    assert extracted == [SSD_NAME, "resources/TrivialGain.fmu", "resources/TrivialIntegrator.fmu"]


def test_a_referenced_member_over_the_limit_is_refused_before_writing(trivial_fmus, tmp_path,
                                                                     scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus)
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace("resources/TrivialGain.fmu", "resources/Big.fmu"))
    ssp = zipped(folder, tmp_path / "s.ssp", {"resources/Big.fmu": bytes(30 * MB)})
    refused(capsys, ["run", str(ssp), "--step-size", "0.01", "--max-extract-mb", "20"],
            "more than the limit of 20 MB (--max-extract-mb raises it)", tmp_path)
    # raised, the limit lets it through to the next check: zeros are no FMU
    refused(capsys, ["run", str(ssp), "--step-size", "0.01", "--max-extract-mb", "40"],
            "component 'gain': Big.fmu is not a usable FMU", tmp_path)
    assert main(["validate", str(ssp), "--max-extract-mb", "20"]) == 1
    assert "more than the limit of 20 MB" in capsys.readouterr().out


def test_a_member_larger_than_it_declares_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus)
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace("resources/TrivialGain.fmu", "resources/Big.fmu"))
    ssp = zipped(folder, tmp_path / "s.ssp", {"resources/Big.fmu": bytes(30 * MB)})
    _declare_size(ssp, "resources/Big.fmu", 1000)             # a lie: 1 kB
    err = refused(capsys, ["run", str(ssp), "--step-size", "0.01", "--max-extract-mb", "20"],
                  f"{ssp}: ", tmp_path)
    # zipfile reads no more than the declared size and then finds the
    # CRC wrong; were it to read on, the count of bytes written stops it.
    assert "Bad CRC-32" in err or "more than the limit of 20 MB" in err, err


@pytest.mark.filterwarnings("ignore:Duplicate name")         # zipfile, writing the test's archive
def test_a_member_twice_in_the_archive_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus)
    ssp = zipped(folder, tmp_path / "s.ssp", {"resources/TrivialGain.fmu": b"another"})
    refused(capsys, ["run", str(ssp), "--step-size", "0.01"],
            "member 'resources/TrivialGain.fmu' appears twice", tmp_path)


def _declare_size(ssp: Path, name: str, size: int) -> None:
    """Overwrite the uncompressed size of the last member ``name`` in its
    local header and its central directory entry."""
    with zipfile.ZipFile(ssp) as z:
        info = [i for i in z.infolist() if i.filename == name][-1]
    data = bytearray(ssp.read_bytes())
    data[info.header_offset + 22:info.header_offset + 26] = size.to_bytes(4, "little")
    central = data.rindex(b"PK\x01\x02")
    while not data[central + 46:central + 46 + len(name)] == name.encode():
        central = data.rindex(b"PK\x01\x02", 0, central)
    data[central + 24:central + 28] = size.to_bytes(4, "little")
    ssp.write_bytes(bytes(data))


def test_an_fmu_over_the_limit_is_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus)
    fmu = folder / "resources" / "TrivialGain.fmu"
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr("resources/blob.bin", bytes(30 * MB))      # 30 kB deflated
    err = refused(capsys, ["run", str(folder), "--step-size", "0.01", "--max-extract-mb", "20"],
                  "component 'gain': ", tmp_path)
    assert "TrivialGain.fmu: unpacks to 30.6" in err and "more than the limit of 20 MB" in err
    assert main(["validate", str(folder), "--max-extract-mb", "20"]) >= 1   # not read whole
    assert "TrivialGain.fmu: unpacks to 30.6" in capsys.readouterr().out


@pytest.mark.parametrize("large", [False, True])
def test_a_diagnostic_the_ssd_leaves_undeclared_is_recorded_from_the_fmu(trivial_fmus, tmp_path,
                                                                        scratch, large):
    # the robot's diagnostics (plant.x among them) are recorded where the
    # FMU has them (docs/running-and-results.md), declared as connectors or
    # not: here the integrator, named plant, whose SSD does not declare x;
    # also an FMU over the default limit that the run's raised limit lets in
    folder = ramp(tmp_path, trivial_fmus)
    ssd = folder / SSD_NAME
    text = ssd.read_text()
    declared = '<ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>'
    assert text.count(declared) == 1
    ssd.write_text(text.replace(declared, "").replace('"integrator"', '"plant"'))
    options = []
    if large:
        fmu = folder / "resources" / "TrivialIntegrator.fmu"
        with zipfile.ZipFile(fmu, "a") as z:
            z.writestr("resources/table.bin", bytes(1000))
        _declare_size(fmu, "resources/table.bin", 600 * MB)       # a lie: not 600 MB written
        options = ["--max-extract-mb", "1000"]
    out = tmp_path / "r.csv"
    assert main(["run", str(folder), "--step-size", "0.5", "-o", str(out), *options]) == 0
    assert out.read_text().splitlines()[0].split(",") == ["time", "gain.y", "plant.x"]


def test_a_raised_limit_is_the_limit_of_a_model_description_too(trivial_fmus, tmp_path, capsys):
    # the integrator's modelDescription.xml declares 600 MB (a lie: zipfile
    # reads the bytes there are): refused at the default limit; raised, the
    # limit lets it through, and validate finds what it finds with the
    # declared size true (the FMUs' own problems, the binding's typo)
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=parameter_set("typo", {"x_mux": 2.0}))
    true_size = validated(capsys, folder)
    assert "parameter set 'typo': component 'integrator' has no variable 'x_mux'" in true_size[0]
    _declare_size(folder / "resources" / "TrivialIntegrator.fmu", "modelDescription.xml", 600 * MB)
    problems, _ = validated(capsys, folder)
    about = [p for p in problems if p.startswith("component 'integrator': ")]
    assert len(about) == 1 and "TrivialIntegrator.fmu: unpacks to 600." in about[0], problems
    assert about[0].endswith("more than the limit of 500 MB (--max-extract-mb raises it)")
    assert validated(capsys, folder, "--max-extract-mb", "1000") == true_size


def test_deeply_nested_folders_get_a_proper_message(trivial_fmus, tmp_path, scratch, capsys):
    deep = "/".join(["d"] * 2000) + "/x.txt"
    ssp = zipped(ramp(tmp_path, trivial_fmus), tmp_path / "s.ssp", {deep: b"x"})
    err = refused(capsys, ["run", str(ssp)], "is nested 2000 folders deep (at most 64)", tmp_path)
    assert "recursion" not in err


# --- systems that make no sense ---------------------------------------------------------

def _both(capsys, tmp_path, folder, fragment):
    """Refused by run, and listed by validate."""
    refused(capsys, ["run", str(folder), "--step-size", "0.01"], fragment, tmp_path)
    assert main(["validate", str(folder)]) >= 1
    assert fragment in capsys.readouterr().out


def test_duplicate_component_names_are_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus, [("gain", "y", "integrator", "u", ""),
                                           ("gain2", "y", "integrator", "hold", "")])
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace('"gain2"', '"gain"'))
    _both(capsys, tmp_path, folder, "two components named 'gain'")


def test_two_connections_into_one_input_are_refused(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus, [("gain", "y", "integrator", "u", ""),
                                           ("gain2", "y", "integrator", "u", "")])
    _both(capsys, tmp_path, folder, "connection to integrator.u: fed twice, from gain.y and from gain2.y")


def test_a_feedthrough_self_loop_is_an_algebraic_loop(trivial_fmus, tmp_path, scratch, capsys):
    folder = ramp(tmp_path, trivial_fmus, [("gain", "y", "gain", "u", "")])
    _both(capsys, tmp_path, folder, "connection gain.y -> gain.u: algebraic loop: 'gain' feeds itself")


def test_names_with_commas_and_quotes_are_quoted_in_the_csv_header(trivial_fmus, tmp_path, scratch):
    folder = ramp(tmp_path, trivial_fmus)
    ssd = folder / SSD_NAME
    ssd.write_text(ssd.read_text().replace('"gain"', '"ga,&quot;in"'))
    out = tmp_path / "r.csv"
    assert main(["run", str(folder), "--step-size", "0.01", "--stop-time", "0.1", "-o", str(out)]) == 0
    assert out.read_text().splitlines()[0] == 'time,"ga,""in.y"'         # RFC 4180
    columns, data = load_csv(out)
    assert columns == ["time", 'ga,"in.y'] and data.shape == (11, 2)


@pytest.mark.parametrize("kind", ["fifo", "/dev/zero"])
@pytest.mark.parametrize("command", ["run", "validate"])
def test_an_input_that_is_not_a_file_or_folder_is_refused_unopened(tmp_path, kind, command):
    path = tmp_path / "system.ssp"
    if kind == "fifo":
        os.mkfifo(path)                            # open() would block: no writer comes
    else:
        path = Path(kind)                          # read() would never end
    proc = subprocess.run([sys.executable, "-m", "fjr_fmu", command, str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert f"{path}: not a regular file or folder" in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr


# --- fjr-cosim plot -----------------------------------------------------------------

def test_plot_of_a_csv_without_the_robots_signals_says_what_is_missing(tmp_path, capsys):
    csv = tmp_path / "r.csv"
    csv.write_text("time,a\n0,1\n1,2\n2,3\n3,4\n")
    assert main(["plot", str(csv), "-o", str(tmp_path / "figures")]) == 1
    err = one_line(capsys)
    assert "nothing to plot: none of the robot's signals" in err and "plant.q[1]" in err
    assert not (tmp_path / "figures").exists()


def test_plot_of_an_empty_csv_is_one_line(tmp_path, capsys):
    csv = tmp_path / "r.csv"
    csv.write_text("")
    assert main(["plot", str(csv), "-o", str(tmp_path / "figures")]) == 1
    assert "empty file, not a results CSV" in one_line(capsys)
    assert not (tmp_path / "figures").exists()


def test_plot_of_a_huge_single_line_reads_a_bounded_header(tmp_path, capsys):
    csv = tmp_path / "r.csv"
    with open(csv, "wb") as f:                   # 50 MB, no line break
        f.write(b"a," * (25 * MB))
    import tracemalloc
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401  (its import and font list, tens of MB, are not the read measured)
    tracemalloc.start()
    assert main(["plot", str(csv), "-o", str(tmp_path / "figures")]) == 1
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "first line longer than 1048576 bytes" in one_line(capsys)
    assert peak < 10 * MB, peak                  # the 1 MiB header, not the 50 MB line
