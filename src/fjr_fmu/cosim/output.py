"""Where results go: a results file is written to a temporary
``<name>.<random>.part`` beside it, created exclusively (O_EXCL,
O_NOFOLLOW), and renamed when the run ends: the rename is the only step
that touches the final name (:class:`Output`). Special files (a FIFO,
/dev/null) are written through; an output that would clobber the input, a
folder or an unknown format is refused before the run
(:func:`check_output`)."""

from __future__ import annotations

import errno
import fcntl
import os
import stat
import tempfile
from pathlib import Path

FORMATS = (".csv", ".mat")


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


def _identity(path: Path):
    """What tells one file under ``path`` from another (None: no file)."""
    try:
        s = os.lstat(path)
    except FileNotFoundError:
        return None
    return s.st_dev, s.st_ino, s.st_mtime_ns, s.st_size


def _streamed(s: os.stat_result | None) -> bool:
    """Whether an existing file is written through: a FIFO or a character
    device (/dev/null, a terminal); neither can be replaced by a rename."""
    return s is not None and (stat.S_ISFIFO(s.st_mode) or stat.S_ISCHR(s.st_mode))


def _stat(path: Path) -> os.stat_result | None:
    try:
        return os.stat(path)                      # through symlinks
    except FileNotFoundError:
        return None
    except OSError as e:
        raise OSError(f"cannot write results to {path}: {e.strerror}") from None


def results_format(path: str | Path) -> str:
    """".csv" or ".mat" for an output path, the extension matched without
    regard to case; a FIFO or character device without one gets CSV."""
    suffix = Path(path).suffix.lower()
    if suffix in FORMATS:
        return suffix
    if not suffix and _streamed(_stat(Path(path))):
        return ".csv"
    raise ValueError(f"-o {path}: unknown results format {Path(path).suffix or '(no extension)'!r}: "
                     f"use {' or '.join(FORMATS)}")


def check_output(path: str | Path, system: str | Path) -> None:
    """Refuse before the run an output path that the run would fail to
    write or that would destroy its input: a folder, a block device or
    socket, the system's .ssp itself or a file inside its folder."""
    path = Path(path)
    s = _stat(path)
    if s is not None and stat.S_ISDIR(s.st_mode):
        raise ValueError(f"cannot write results to {path}: it is a folder")
    results_format(path)
    if s is not None and not stat.S_ISREG(s.st_mode) and not _streamed(s):
        raise ValueError(f"cannot write results to {path}: not a regular file, FIFO or character device")
    if _streamed(s):
        return
    final, system = Path(os.path.realpath(path)), Path(os.path.realpath(system))
    if final == system or system in final.parents:
        raise ValueError(f"cannot write results to {path}: it is {'the system' if final == system else 'inside the system folder'} "
                         f"{system} being run")


def _open_streamed(path: Path) -> int:
    """A FIFO or device opened for writing without waiting: a FIFO nobody
    reads is refused (a blocking open would wait for a reader, deaf to
    Ctrl-C), then the writes block as usual."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as e:
        if e.errno == errno.ENXIO:
            raise OSError(errno.ENXIO, "no process reads the FIFO") from None
        raise
    os.set_blocking(fd, True)
    return fd


class OutputClash(OSError):
    """Another run published the same results file while this one ran."""


class Output:
    """The file one run writes its results to.

    A FIFO or a character device (/dev/null, /dev/stdout on a terminal or
    pipe) is written through: streamed, no temporary file, no rename. Any
    other path is written to a temporary ``<name>.<random>.part`` in the
    folder of the final file (a symlink's target: the link stays), created
    with O_EXCL and O_NOFOLLOW, so no other run and no planted link can
    share it, then renamed over the final name. Two runs to one path: the
    rename happens under a lock of the folder, and only if the final name
    still holds the file that was there when the run started; otherwise the
    run fails saying so and keeps its rows in its ``.part`` file. With
    ``replace=False`` an existing file under the final name is never
    replaced: refused before the run, a clash if it appears meanwhile."""

    def __init__(self, path: str | Path, binary: bool, replace: bool = True):
        self.path = Path(path)
        mode = "wb" if binary else "w"
        s = _stat(self.path)
        try:
            if _streamed(s):
                self.temp, self.final = None, self.path
                self.file = open(_open_streamed(self.path), mode, newline=None if binary else "")
                return
            self.final = Path(os.path.realpath(self.path))
            self.final.parent.mkdir(parents=True, exist_ok=True)
            self.before = _identity(self.final)
            if self.before is not None and not replace:
                raise FileExistsError(errno.EEXIST, "it exists (not replaced)")
            fd, temp = tempfile.mkstemp(prefix=f"{self.final.name}.", suffix=".part",
                                        dir=self.final.parent)   # O_EXCL | O_NOFOLLOW
        except OSError as e:
            raise OSError(f"cannot write results to {path}: {e.strerror}") from None
        self.temp = Path(temp)
        os.fchmod(fd, 0o666 & ~_umask())
        self.file = open(fd, mode, newline=None if binary else "")

    def publish(self, keep: bool) -> Path | None:
        """Close the file and, if ``keep``, put it under the final name in
        one rename; else remove it and leave the final name untouched."""
        self.file.close()
        if self.temp is None:
            return self.path if keep else None
        if not keep:
            self.temp.unlink()
            return None
        folder = os.open(self.final.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            try:
                fcntl.flock(folder, fcntl.LOCK_EX)
            except OSError:
                pass          # a file system without flock (some NFS): the check alone
            if _identity(self.final) != self.before:
                raise OutputClash(f"{self.path} was written by another run while this one ran: "
                                  f"not replaced; this run's results are in {self.temp}")
            os.replace(self.temp, self.final)
        finally:
            os.close(folder)                         # releases the lock
        return self.path
