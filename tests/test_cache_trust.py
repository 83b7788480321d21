"""The caches check what they load (issue 23, item 2): an entry of the FMU
cache is the files its marker lists with their SHA-256, nothing more, the
user's own; a replaced or damaged .pyc, a library planted beside the
binary or a file others may write makes it unpacked again; a cache folder
others may write is not used (a warning; the run goes on without it); the
compiled kernels are loaded from the cache only if they are the user's own
with the SHA-256 written beside them."""

from __future__ import annotations

import marshal
import os
from pathlib import Path

import pytest

from fjr_fmu.cosim.fmu import cache as fmu_cache
from systems import trivial_ssd
from test_fmu_cache import RAMP, cache, run_process  # noqa: F401 (cache is a fixture)

# every test here is an integration run (processes, a whole system): not in the quick loop
pytestmark = pytest.mark.slow

ARGS = ("--step-size", "0.01", "--stop-time", "0.05")


def first_run(trivial_fmus, tmp_path) -> tuple[Path, dict, Path]:
    """A system run once with a cache of its own: (system, environment, the
    TrivialGain entry)."""
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    env = {"XDG_CACHE_HOME": str(tmp_path / "cache")}
    run(folder, tmp_path / "r1.csv", env)
    entry = next(p for p in (tmp_path / "cache" / "fjr-cosim" / "fmus").iterdir()
                 if list(p.glob("fmu/binaries/linux64/TrivialGain.so")))
    return folder, env, entry


def run(folder, out: Path, env: dict, code: int = 0) -> str:
    proc = run_process(folder, out, env, *ARGS)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    return err


def bytecode(entry: Path) -> Path:
    return next(entry.glob("fmu/resources/**/__pycache__/*.pyc"))


def same_code(pyc: bytes, other: bytes) -> bool:
    """Whether two .pyc files hold the same module code (compiled anew, one
    has another source mtime in its header and another unpacking folder in
    its file names)."""
    a, b = marshal.loads(pyc[16:]), marshal.loads(other[16:])
    return (a.co_code, a.co_names) == (b.co_code, b.co_names)


def planted(pyc: Path, proof: Path) -> bytes:
    """A .pyc with ``pyc``'s header (so Python takes it for its source)
    whose code writes ``proof``."""
    code = compile(f"open({str(proof)!r}, 'w').write('ran')\n", str(pyc), "exec")
    return pyc.read_bytes()[:16] + marshal.dumps(code)


def test_a_replaced_pyc_is_not_run_but_unpacked_again(trivial_fmus, tmp_path, cache):
    folder, env, entry = first_run(trivial_fmus, tmp_path)
    pyc, proof = bytecode(entry), tmp_path / "planted-code-ran"
    good = pyc.read_bytes()
    pyc.write_bytes(planted(pyc, proof))
    run(folder, tmp_path / "r2.csv", env)
    assert not proof.exists() and same_code(pyc.read_bytes(), good)
    assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()


def test_a_damaged_pyc_is_repaired(trivial_fmus, tmp_path, cache):
    folder, env, entry = first_run(trivial_fmus, tmp_path)
    pyc = bytecode(entry)
    good = pyc.read_bytes()
    pyc.write_bytes(good[:20])
    for out in ("r2.csv", "r3.csv"):
        run(folder, tmp_path / out, env)
        assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / out).read_bytes()
    assert same_code(pyc.read_bytes(), good)


@pytest.mark.parametrize("damage", [
    lambda entry: (entry / "fmu" / "binaries" / "linux64" / "libextra.so").write_bytes(b"\x7fELF"),
    lambda entry: os.chmod(entry / "fmu" / "modelDescription.xml", 0o666),
    lambda entry: (entry / "fmu" / "resources" / "extra.py").write_text("x = 1\n"),
], ids=["library-planted", "writable-by-others", "file-added"])
def test_an_entry_with_more_or_open_files_is_unpacked_again(trivial_fmus, tmp_path, cache, damage):
    folder, env, entry = first_run(trivial_fmus, tmp_path)
    listed = sorted(p.relative_to(entry) for p in entry.rglob("*"))
    damage(entry)
    run(folder, tmp_path / "r2.csv", env)
    assert sorted(p.relative_to(entry) for p in entry.rglob("*")) == listed
    assert not (entry / "fmu" / "modelDescription.xml").stat().st_mode & 0o022


def test_a_cache_others_may_write_is_not_used(trivial_fmus, tmp_path, cache):
    folder, env, entry = first_run(trivial_fmus, tmp_path)
    pyc, proof = bytecode(entry), tmp_path / "planted-code-ran"
    os.chmod(cache, 0o777)                          # anyone could have planted ...
    pyc.write_bytes(planted(pyc, proof))            # ... this
    err = run(folder, tmp_path / "r2.csv", env)
    assert "warning: the cache of unpacked FMUs is not used: " in err and \
        "may be written by others" in err, err
    assert not proof.exists() and pyc.read_bytes().endswith(marshal.dumps(
        compile(f"open({str(proof)!r}, 'w').write('ran')\n", str(pyc), "exec")))   # not touched
    assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()


def test_kernels_in_a_cache_others_may_write_or_without_their_sha256_are_not_loaded(
        tmp_path, monkeypatch):
    from fjr_fmu import native
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cached = native._compiled()
    assert cached is not None and cached.parent == tmp_path / "cache" / "fjr-cosim"
    assert native._compiled() == cached                            # the cache serves it
    os.chmod(cached, 0o777)
    assert native._compiled().parent != cached.parent              # compiled apart
    os.chmod(cached, 0o755)
    cached.with_name(cached.name + ".sha256").write_text("0" * 64)  # not what was compiled
    assert native._compiled() == cached and native._sealed(cached)  # compiled anew into it
