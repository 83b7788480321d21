"""What the test_bad_* tests check of a refusal: one line on stderr, never
a traceback, the fragment that names the problem, no results left; and of
fjr-cosim validate: one line a problem, as many as it counts."""

from fjr_fmu.app.cli import main


def one_line(capsys) -> str:
    out = capsys.readouterr()
    assert len(out.err.strip().splitlines()) == 1 and "Traceback" not in out.err, out.err
    return out.err


def refused(capsys, argv, fragment, tmp_path) -> str:
    """``fjr-cosim argv -o tmp_path/r.csv`` exits 1 with ``fragment`` in one
    line, and no r.csv nor a .part file of it exists; the message."""
    out = tmp_path / "r.csv"
    assert main(argv + ["-o", str(out)]) == 1
    err = one_line(capsys)
    assert fragment in err, err
    assert not out.exists() and not list(tmp_path.glob("r.csv*.part"))
    return err


def validated(capsys, path, *options) -> tuple[list[str], list[str]]:
    """``fjr-cosim validate path options``: (its problem lines, its
    warnings); as many problems as its exit code and its last line count."""
    code = main(["validate", str(path), *options])
    *lines, total = capsys.readouterr().out.splitlines()
    problems = [line for line in lines if not line.startswith("warning: ")]
    assert total == f"{path}: {code} problem{'s' if code != 1 else ''}" and len(problems) == code, lines
    return problems, [line for line in lines if line not in problems]
