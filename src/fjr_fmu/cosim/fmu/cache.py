"""Unpacked FMUs kept between runs, so that a run unpacks only what no
earlier run has unpacked (and the FMUs' Python sources keep their compiled
``__pycache__``).

An entry is one FMU archive's content unpacked, in
``<cache root>/fmus/<sha256 of the archive>-<copy>/fmu``, the cache root
being the compiled kernels' (``$XDG_CACHE_HOME/fjr-cosim``, default
``~/.cache/fjr-cosim``). It is unpacked into a temporary folder inside the
cache by :func:`fjr_fmu.cosim.fmu.unpack.extract` (the size limit and the
member checks apply as without the cache), its marker written last, and
renamed into place: a run never sees half an entry. Checking, repairing,
unpacking and pruning happen under one lock of the cache (flock), so two
runs that start at once unpack an archive once; where the lock does not
hold (runs on two machines sharing a network file system whose flock is
local to each), the run whose rename comes second uses the winner's
folder. Before every use the entry is checked (:func:`_state`): its
marker names the archive's SHA-256 and lists the SHA-256 of every file of
the entry, which must be exactly the files there (the archive's members,
and the bytecode the cache compiled for them: a file added, a .pyc edited
or cut short, a library planted beside the binary, all fail), each a
regular file of the user running that no one else may write; a damaged,
incomplete or foreign one is moved aside, removed and unpacked again.
The FMUs' Python writes no bytecode into an entry
(``sys.dont_write_bytecode`` while an FMU is loaded from it,
:func:`read_only`; the cache compiled it all at unpacking, so a start
costs no compiling). The cache's own folders must belong to the user and
not be writable by others (:mod:`fjr_fmu.native.trust`, as ssh checks
``~/.ssh``): otherwise the run goes on without the cache, saying why.

One process never gives one copy to two live instances: an FMU may keep
global state in its shared library (canBeInstantiatedOnlyOncePerProcess),
and loading the same file twice gives the same library. The second
instance of an archive in a process gets copy 1, the third copy 2, and so
on; a copy is free again once its instance is freed (never after fmi2Fatal).

At most KEEP archives are kept: after unpacking a new entry, the least
recently used archives beyond it are removed (with all their copies), as
are temporary folders an interrupted run left an hour ago or more.
``FJR_NO_CACHE=1`` (or ``fjr-cosim run --no-cache``) unpacks into a
temporary folder for the run instead.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import stat
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path, PurePosixPath

from ...native.trust import private_folder, why_untrusted
from ..errors import SSPError
from .unpack import checked_members, extract

OFF = "FJR_NO_CACHE"         # set (to anything but "" or "0"): no cache
KEEP = 8                     # archives kept
MARKER = "complete"          # written last: the archive's digest, the files' SHA-256 (JSON)
STALE = 3600.0               # s after which a temporary folder is taken as abandoned
_ENTRY = re.compile(r"([0-9a-f]{64})-(\d+)")

_lock = threading.Lock()
_in_use: set[Path] = set()   # entries this process has given to a live instance
extractions = 0              # archives unpacked by this process (what tests and benches observe)


def enabled() -> bool:
    return os.environ.get(OFF, "") in ("", "0")


def root() -> Path:
    from ...native import cache_root
    return cache_root() / "fmus"


def untrusted() -> str | None:
    """Why the cache may not be used (its folders are someone else's or
    writable by others), or None."""
    base = root()
    return why_untrusted(base.parent) or why_untrusted(base)


def checkout(archive: Path, limit: float) -> Path:
    """The folder of an intact copy of the FMU ``archive`` unpacked (at most
    ``limit`` bytes) that no other live instance of this process uses; give
    it back with :func:`release`."""
    digest = _sha256(archive)
    base = root()
    with _lock:
        copy = 0
        while base / f"{digest}-{copy}" in _in_use:
            copy += 1
        entry = base / f"{digest}-{copy}"
        _in_use.add(entry)
    try:
        _ensure(archive, entry, digest, limit)
    except BaseException:
        release(entry / "fmu")
        raise
    return entry / "fmu"


@contextlib.contextmanager
def read_only():
    """No bytecode written meanwhile (``sys.dont_write_bytecode``): around
    the loading of an FMU from an entry, whose Python the cache compiled."""
    before, sys.dont_write_bytecode = sys.dont_write_bytecode, True
    try:
        yield
    finally:
        sys.dont_write_bytecode = before


def release(folder: Path) -> None:
    """The copy whose unpacked FMU is ``folder`` is free for another
    instance of this process (its files stay)."""
    with _lock:
        _in_use.discard(Path(folder).parent)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _ensure(archive: Path, entry: Path, digest: str, limit: float) -> None:
    """``entry`` holds ``archive`` whole, unpacked anew if it did not."""
    with zipfile.ZipFile(archive) as z:
        members = checked_members(archive, z, limit)
    try:
        private_folder(entry.parent)
        with _locked(entry.parent):
            state = _state(entry, digest, members)
            if state == "intact":
                os.utime(entry / MARKER)             # the last use, for pruning
                return
            if state == "damaged":
                _discard(entry)
            part = Path(tempfile.mkdtemp(prefix="tmp-", dir=entry.parent))
            try:
                _unpack(archive, part, digest, limit)
                _rename_into_place(part, entry, digest, members)
            finally:
                shutil.rmtree(part, ignore_errors=True)
            _prune(entry.parent)
    except OSError as e:
        raise SSPError(f"the cache of unpacked FMUs ({entry.parent}) cannot be used: "
                       f"{e.strerror or e} (--no-cache or {OFF}=1 runs without it)") from None


@contextlib.contextmanager
def _locked(base: Path):
    """The cache's lock across processes and threads (flock), held while an
    entry is checked, repaired, unpacked or pruned: no run removes an entry
    that another one has just checked and is about to load."""
    with open(base / "lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def _rename_into_place(part: Path, entry: Path, digest: str, members) -> None:
    """``part`` renamed to ``entry`` (atomic: a run sees all of it or none);
    where a run the lock did not hold off (see the module's doc) won the
    race, its entry is used."""
    try:
        os.rename(part, entry)
    except OSError as e:
        if e.errno not in (errno.EEXIST, errno.ENOTEMPTY) or _state(entry, digest, members) != "intact":
            raise


def _unpack(archive: Path, part: Path, digest: str, limit: float) -> None:
    global extractions
    (part / "fmu").mkdir()
    extract(archive, part / "fmu", limit)
    _compile_python(part / "fmu" / "resources")
    with _lock:
        extractions += 1
    _private(part / "fmu")
    files = _hashes(part / "fmu")
    (part / MARKER).write_text(f"{digest}\n{json.dumps(files, indent=0)}\n")    # any file name
    _private(part)


def _private(folder: Path) -> None:
    """No file or folder under ``folder`` writable by others, whatever the umask."""
    for path in [folder, *folder.rglob("*")]:
        mode = os.lstat(path).st_mode
        if mode & 0o022 and not stat.S_ISLNK(mode):
            os.chmod(path, stat.S_IMODE(mode) & ~0o022)


def _hashes(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` by its path there; an
    OSError if anything under it is not a regular file or folder of the
    user running that only the user may write."""
    files = {}
    for dirpath, dirnames, filenames in os.walk(folder, onerror=_raise):
        for name in dirnames + filenames:
            path = Path(dirpath, name)
            st = os.lstat(path)
            why = why_untrusted(path, st)
            if why is None and not (stat.S_ISDIR(st.st_mode) or stat.S_ISREG(st.st_mode)):
                why = f"{path} is not a regular file or folder"
            if why:
                raise OSError(why)
            if stat.S_ISREG(st.st_mode):
                files[path.relative_to(folder).as_posix()] = _sha256(path)
    return files


def _raise(error: OSError) -> None:
    raise error


def _compile_python(resources: Path) -> None:
    """The Python sources an FMU carries (pythonfmu's slaves) compiled once
    into their __pycache__, whether or not the FMU's interpreter may write
    bytecode itself (PYTHONDONTWRITEBYTECODE); a source that does not
    compile is left to the FMU to report."""
    if resources.is_dir():
        import compileall
        compileall.compile_dir(str(resources), quiet=2)


def _state(entry: Path, digest: str, members) -> str:
    """"missing", "intact" (the marker names ``digest`` and lists the
    SHA-256 of exactly the files of the entry, among them every member of
    the archive with its size; everything the user's own and written by
    the user alone: see the module's doc) or "damaged"."""
    if not os.path.lexists(entry):
        return "missing"
    try:
        if why_untrusted(entry) or why_untrusted(entry / MARKER) or why_untrusted(entry / "fmu"):
            return "damaged"
        first, _, rest = (entry / MARKER).read_text().partition("\n")
        if first != digest or _hashes(entry / "fmu") != json.loads(rest):
            return "damaged"
        for m in members:
            path = entry.joinpath("fmu", *PurePosixPath(m.filename).parts)
            if not (path.is_dir() if m.is_dir() else path.stat().st_size == m.file_size):
                return "damaged"
    except (OSError, UnicodeDecodeError, ValueError):      # json's errors are ValueErrors
        return "damaged"
    return "intact"


def _discard(path: Path) -> None:
    """``path`` gone: renamed aside first (atomic: no run finds it half
    removed), then removed."""
    aside = Path(tempfile.mkdtemp(prefix="tmp-", dir=path.parent))
    try:
        os.rename(path, aside / path.name)
    except FileNotFoundError:
        pass
    shutil.rmtree(aside, ignore_errors=True)


def _prune(base: Path) -> None:
    """The KEEP most recently used archives kept, older ones removed with
    their copies (none that a live instance of this process uses), and
    temporary folders abandoned STALE seconds ago; under the lock."""
    used: dict[str, float] = {}
    now = time.time()
    for path in base.iterdir():
        match = _ENTRY.fullmatch(path.name)
        if match:
            used[match[1]] = max(used.get(match[1], 0.0), _last_use(path))
        elif path.name.startswith("tmp-") and now - _last_use(path) > STALE:
            shutil.rmtree(path, ignore_errors=True)
    with _lock:
        busy = {_ENTRY.fullmatch(p.name)[1] for p in _in_use if _ENTRY.fullmatch(p.name)}
    for digest in set(sorted(used, key=used.get, reverse=True)[KEEP:]) - busy:
        for path in base.glob(f"{digest}-*"):
            _discard(path)


def _last_use(path: Path) -> float:
    """When the entry (or temporary folder) ``path`` was last used."""
    try:
        return (path / MARKER).stat().st_mtime if _ENTRY.fullmatch(path.name) else path.stat().st_mtime
    except OSError:
        return 0.0
