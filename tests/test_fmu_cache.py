"""The cache of unpacked FMUs (issue 17, start-up): a run unpacks only
what no run has unpacked before, concurrent runs share it safely, a
damaged entry is repaired, the opt-out works, the results do not depend on
it, and two instances of one FMU never share a library. Every test points
the cache at its own tmp_path (XDG_CACHE_HOME), never the user's."""

import errno
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.fmu import cache as fmu_cache
from fjr_fmu.cosim.ssp_read import load
from refusals import refused
from systems import trivial_ssd

RAMP = [("gain", "y", "integrator", "u", "")]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """The fmus folder of a cache of this test's own (empty)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv(fmu_cache.OFF, raising=False)
    return tmp_path / "cache" / "fjr-cosim" / "fmus"


def entries(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.is_dir())


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """(inode, mtime) of every unpacked file (not the marker, which each use
    touches, nor __pycache__), and of the cache's folder: an unpacking anew
    gives new inodes, and its temporary folder changes the cache folder's
    mtime even where its result is thrown away."""
    files = [root] + [p for p in root.glob("*/fmu/**/*") if p.is_file() and "__pycache__" not in p.parts]
    return {str(p.relative_to(root)): (p.stat().st_ino, p.stat().st_mtime_ns) for p in files}


def last_uses(root: Path) -> dict[str, int]:
    """The markers' mtimes, which each use of an entry touches."""
    return {p.parent.name: p.stat().st_mtime_ns for p in root.glob(f"*/{fmu_cache.MARKER}")}


def run_process(system, out: Path, env: dict, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fjr_fmu", "run", str(system), "-o", str(out),
                             *extra], env={**os.environ, **env},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_a_second_run_unpacks_nothing(trivial_fmus, tmp_path, cache):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    env = {"XDG_CACHE_HOME": str(tmp_path / "cache")}
    for out in ("r1.csv", "r2.csv"):
        proc = run_process(folder, tmp_path / out, env, "--step-size", "0.01", "--stop-time", "0.05")
        assert proc.wait(timeout=120) == 0, proc.communicate()
        if out == "r1.csv":
            first, names = snapshot(cache), entries(cache)
    assert len(names) == 2 and all(n.endswith("-0") for n in names)      # gain, integrator
    assert entries(cache) == names and snapshot(cache) == first
    assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()


def test_a_second_execution_in_one_process_unpacks_nothing(trivial_fmus, tmp_path, cache):
    config = load(trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP))
    try:
        counts = []
        for _ in range(2):
            before = fmu_cache.extractions
            Execution(config, step_size=0.01).close()
            counts.append(fmu_cache.extractions - before)
    finally:
        config.close()
    assert counts == [2, 0]


@pytest.mark.slow
def test_two_runs_started_at_once_on_a_cold_cache_both_succeed(system, tmp_path, cache):
    env = {"XDG_CACHE_HOME": str(tmp_path / "cache")}
    procs = [run_process(system, tmp_path / f"r{i}.csv", env, "--stop-time", "0.2") for i in (1, 2)]
    for proc in procs:
        assert proc.wait(timeout=300) == 0, proc.communicate()
    assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()
    assert len(entries(cache)) == 3 and all(n.endswith("-0") for n in entries(cache))
    assert not list(cache.glob("tmp-*"))


def _library(entry: Path) -> Path:
    return next(entry.glob("fmu/binaries/linux64/*.so"))


def _replace(path: Path, data: bytes) -> None:
    """A new file under ``path`` (the test process may still map the old
    library: writing into it would pull the pages from under it)."""
    path.unlink()
    path.write_bytes(data)


@pytest.mark.parametrize("damage", [
    lambda entry: _replace(_library(entry), _library(entry).read_bytes()[:1000]),    # cut short
    lambda entry: (entry / "fmu" / "modelDescription.xml").unlink(),
    lambda entry: (entry / fmu_cache.MARKER).unlink(),          # unpacking never finished
], ids=["library-cut-short", "file-missing", "no-marker"])
def test_a_damaged_entry_is_unpacked_again(trivial_fmus, tmp_path, cache, capsys, damage):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    argv = ["run", str(folder), "--step-size", "0.01", "--stop-time", "0.05", "-o"]
    assert main(argv + [str(tmp_path / "r1.csv")]) == 0
    entry = next(p for p in cache.iterdir() if (p / "fmu" / "binaries").is_dir()
                 and "TrivialGain" in str(_library(p)))
    damage(entry)
    assert main(argv + [str(tmp_path / "r2.csv")]) == 0
    with zipfile.ZipFile(folder / "resources" / "TrivialGain.fmu") as z:
        for name in ("binaries/linux64/TrivialGain.so", "modelDescription.xml"):
            assert (entry / "fmu" / name).read_bytes() == z.read(name), name
    assert (entry / fmu_cache.MARKER).is_file()
    assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()
    assert not list(cache.glob("tmp-*"))


def test_a_cache_that_cannot_be_written_is_one_line_and_no_cache_still_runs(
        trivial_fmus, tmp_path, cache, scratch, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    cache.parent.parent.mkdir()
    cache.parent.write_text("a file where the cache's folder would be")
    refused(capsys, ["run", str(folder), "--step-size", "0.01"],
            "component 'gain': the cache of unpacked FMUs", tmp_path)
    assert main(["run", str(folder), "--step-size", "0.01", "--stop-time", "0.05", "--no-cache",
                 "-o", str(tmp_path / "r.csv")]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("opt_out", ["flag", "environment"])
def test_the_opt_out_unpacks_into_temporary_folders_and_gives_the_same_results(
        system, tmp_path, cache, scratch, monkeypatch, opt_out):
    argv = ["run", str(system), "--stop-time", "0.1", "-o"]
    assert main(argv + [str(tmp_path / "cached.csv")]) == 0
    cached, used = snapshot(cache), last_uses(cache)
    if opt_out == "environment":
        monkeypatch.setenv(fmu_cache.OFF, "1")
    assert main(argv + [str(tmp_path / "uncached.csv")] + (["--no-cache"] if opt_out == "flag" else [])) == 0
    assert snapshot(cache) == cached and last_uses(cache) == used     # not even looked at
    assert (tmp_path / "cached.csv").read_bytes() == (tmp_path / "uncached.csv").read_bytes()
    # the scratch fixture: the temporary folders of the run without the cache are gone


def test_a_run_without_the_cache_never_creates_it(trivial_fmus, tmp_path, cache, scratch):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    assert main(["run", str(folder), "--step-size", "0.01", "--stop-time", "0.05", "--no-cache",
                 "-o", str(tmp_path / "r.csv")]) == 0
    assert not cache.exists()


def test_two_instances_of_one_fmu_load_their_own_library(trivial_fmus, tmp_path, cache):
    config = load(trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "gain2", "u", "")]))
    try:
        first = Execution(config, step_size=0.01)
        other = Execution(config, step_size=0.01)           # a second live run in this process
        try:
            folders = [Path(s.folder) for e in (first, other) for s in e.slaves]
            handles = {s.fmu.dll._handle for e in (first, other) for s in e.slaves}
        finally:
            first.close()
            other.close()
        before = fmu_cache.extractions
        again = Execution(config, step_size=0.01)            # the copies are free again
        again.close()
    finally:
        config.close()
    assert len(set(folders)) == 4 and len(handles) == 4
    assert {f.parent.name.rsplit("-", 1)[1] for f in folders} == {"0", "1", "2", "3"}
    assert len({f.parent.name.rsplit("-", 1)[0] for f in folders}) == 1      # one archive
    assert fmu_cache.extractions == before


def test_the_limit_applies_to_a_cached_fmu_too(trivial_fmus, tmp_path, cache, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    assert main(["run", str(folder), "--step-size", "0.01", "--stop-time", "0.05",
                 "-o", str(tmp_path / "first.csv")]) == 0
    capsys.readouterr()
    refused(capsys, ["run", str(folder), "--step-size", "0.01", "--max-extract-mb", "0.01"],
            "more than the limit of 0.01 MB (--max-extract-mb raises it)", tmp_path)


def test_an_fmu_over_the_limit_leaves_nothing_in_the_cache(trivial_fmus, tmp_path, cache, capsys):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    fmu = folder / "resources" / "TrivialGain.fmu"
    with zipfile.ZipFile(fmu, "a") as z:
        z.writestr("resources/blob.bin", bytes(2_000_000))
    refused(capsys, ["run", str(folder), "--step-size", "0.01", "--max-extract-mb", "1"],
            "component 'gain': ", tmp_path)
    assert not cache.exists() or entries(cache) == []          # no entry, no temporary folder


def _archives(trivial_fmus, tmp_path, n: int) -> list[Path]:
    """``n`` archives of one FMU that differ in their zip comment only."""
    out = []
    for i in range(n):
        path = tmp_path / f"g{i}" / "TrivialGain.fmu"
        path.parent.mkdir()
        path.write_bytes(Path(trivial_fmus["trivial_gain"]).read_bytes())
        with zipfile.ZipFile(path, "a") as z:
            z.comment = f"copy {i}".encode()
        out.append(path)
    return out


def test_only_the_most_recently_used_archives_are_kept(trivial_fmus, tmp_path, cache, monkeypatch):
    monkeypatch.setattr(fmu_cache, "KEEP", 2)
    archives = _archives(trivial_fmus, tmp_path, 5)
    digests = [fmu_cache._sha256(a) for a in archives]
    held = fmu_cache.checkout(archives[0], 1e9)           # in use: never pruned
    for archive in archives[1:]:
        fmu_cache.release(fmu_cache.checkout(archive, 1e9))
    fmu_cache.release(held)
    kept = {name.rsplit("-", 1)[0] for name in entries(cache)}
    assert kept == {digests[0], digests[3], digests[4]}


def test_temporary_folders_of_an_interrupted_unpacking_are_removed_later(trivial_fmus, tmp_path,
                                                                         cache):
    old, new = cache / "tmp-abandoned", cache / "tmp-in-progress"
    for folder in (old, new):
        (folder / "fmu").mkdir(parents=True)
    hours_ago = time.time() - 2 * fmu_cache.STALE
    os.utime(old, (hours_ago, hours_ago))
    fmu_cache.release(fmu_cache.checkout(_archives(trivial_fmus, tmp_path, 1)[0], 1e9))
    assert not old.exists() and new.exists()


def test_a_copy_whose_instance_ended_in_fatal_is_not_used_again(trivial_fmus, tmp_path, cache):
    config = load(trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "gain2", "u", "")]))
    try:
        first = Execution(config, step_size=0.01)
        folders = [s.folder for s in first.slaves]
        first.slaves[0].fatal = True           # as after fmi2Fatal: never freed, never reused
        first.close()
        again = Execution(config, step_size=0.01)
        later = [s.folder for s in again.slaves]
        again.close()
    finally:
        config.close()
    assert folders[0] not in later and folders[1] in later     # copy 0 stays given up, 1 is free


def test_the_cache_is_under_xdg_cache_home_else_the_home_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert fmu_cache.root() == tmp_path / "xdg" / "fjr-cosim" / "fmus"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert fmu_cache.root() == tmp_path / "home" / ".cache" / "fjr-cosim" / "fmus"


@pytest.mark.parametrize("member", ["../escaped.txt", "../../fmus/escaped.txt", "/abs/escaped.txt"])
def test_an_fmu_member_that_would_leave_its_folder_is_refused_before_the_cache(
        trivial_fmus, tmp_path, cache, capsys, member):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, RAMP)
    with zipfile.ZipFile(folder / "resources" / "TrivialGain.fmu", "a") as z:
        z.writestr(member, "gotcha")
    refused(capsys, ["run", str(folder), "--step-size", "0.01"],
            f"member {member!r} would be written outside the extraction folder", tmp_path)
    assert not list(tmp_path.rglob("escaped.txt")) and not Path("/abs/escaped.txt").exists()
    assert not cache.exists() or entries(cache) == []


def test_an_entry_unpacked_under_umask_0_is_writable_by_no_one_else(trivial_fmus, tmp_path, cache):
    # the cache's own check refuses a file others may write: the unpacking
    # itself must leave none, whatever the umask the run started with
    before = os.umask(0)
    try:
        folder = fmu_cache.checkout(_archives(trivial_fmus, tmp_path, 1)[0], 1e9)
    finally:
        os.umask(before)
    fmu_cache.release(folder)
    paths = [folder.parent, *folder.parent.rglob("*")]
    assert len(paths) > 3 and not [p for p in paths if p.lstat().st_mode & 0o022]


def test_a_damaged_entry_that_cannot_be_removed_whole_is_replaced_and_pruned_later(
        trivial_fmus, tmp_path, cache, monkeypatch):
    # On NFS a file another process still holds open is silly-renamed and
    # its folder cannot be removed (EBUSY): the damaged entry moved aside
    # stays, the run goes on with a fresh one, and once that leftover is
    # stale and removable a later unpacking's pruning takes it.
    first, other = _archives(trivial_fmus, tmp_path, 2)
    fmu_cache.release(entry := fmu_cache.checkout(first, 1e9))
    (entry.parent / fmu_cache.MARKER).unlink()                 # damaged
    unlink = os.unlink

    def busy(path, *args, **kw):
        if os.path.basename(path) == "modelDescription.xml":
            raise OSError(errno.EBUSY, "Device or resource busy", path)
        return unlink(path, *args, **kw)
    monkeypatch.setattr(os, "unlink", busy)
    again = fmu_cache.checkout(first, 1e9)
    monkeypatch.setattr(os, "unlink", unlink)
    fmu_cache.release(again)
    assert again == entry and (entry.parent / fmu_cache.MARKER).is_file()
    leftovers = [p for p in cache.iterdir() if p.is_dir() and p.name not in entries_of(first)]
    assert leftovers                                           # the aside, kept
    hours_ago = time.time() - 2 * fmu_cache.STALE
    for path in leftovers:
        os.utime(path, (hours_ago, hours_ago))
    fmu_cache.release(fmu_cache.checkout(other, 1e9))          # a new entry: pruning runs
    assert entries(cache) == sorted(entries_of(first) + entries_of(other))


def entries_of(archive: Path) -> list[str]:
    return [f"{fmu_cache._sha256(archive)}-0"]
