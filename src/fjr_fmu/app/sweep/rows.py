"""The rows of a sweep on disk: one CSV line per finished run, appended
in one write and fsync'ed; the file created exclusively and locked while
a session writes it; read back in bytes (a last line cut short, however
long and wherever it was cut, dropped), and the runs already done for
``--resume``."""

from __future__ import annotations

import collections
import csv
import fcntl
import io
import os
from contextlib import suppress
from pathlib import Path
from typing import Iterator

from .spec import SpecError

BLOCK = 1 << 16                  # bytes read at a time, looking back for the last newline


def _line(values: list[object]) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(
        [repr(v) if isinstance(v, float) else v for v in values])
    return out.getvalue()


class RowFile:
    """A sweep's output as one session writes it: whole lines, one
    os.write and one fsync per group of rows (a chunk's), under an
    exclusive lock (flock) held from the open to the close, so a second
    session on the same file is refused at once. :meth:`create` makes it
    (O_EXCL: two sweeps started at once to one -o cannot both have it);
    :meth:`resume` opens an existing one."""

    def __init__(self, path: Path, fd: int, created: bool):
        self.path, self.fd, self.created, self.count = path, fd, created, 0
        self.columns: list[str] = []
        self.companions: list[Path] = []        # files that go with a new file that goes
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise SpecError(f"{path}: another sweep is writing it (it holds the file's lock)") from None
        except OSError:
            pass              # a file system without flock (some NFS): O_EXCL alone guards it

    @classmethod
    def create(cls, path: Path) -> "RowFile":
        """A new file; FileExistsError if the name is taken."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        except FileExistsError:
            raise
        except OSError as e:
            raise OSError(f"cannot write the sweep to {path}: {e.strerror}") from None
        return cls(path, fd, created=True)

    @classmethod
    def resume(cls, path: Path) -> "RowFile":
        try:
            fd = os.open(path, os.O_RDWR | os.O_APPEND)
        except OSError as e:
            raise OSError(f"cannot write the sweep to {path}: {e.strerror}") from None
        return cls(path, fd, created=False)

    def header(self, columns: list[str]) -> None:
        self.columns = columns
        self._write(_line(columns))

    def rows(self, rows: list[dict[str, object]]) -> None:
        if rows:
            self._write("".join(_line([values.get(c, "") for c in self.columns]) for values in rows))
            self.count += len(rows)

    def _write(self, text: str) -> None:
        os.write(self.fd, text.encode())
        os.fsync(self.fd)

    def cut_unfinished(self) -> None:
        """Cut off a last line without its newline (a crash in the middle
        of a write), so the next row starts on a line of its own."""
        end = os.lseek(self.fd, 0, os.SEEK_END)
        os.ftruncate(self.fd, last_line_end(self.fd, end))

    def close(self) -> None:
        """Close (and unlock); a file this session created and wrote no row
        to goes (a failed set-up or scheduler connection leaves nothing that
        blocks the next try)."""
        if self.created and not self.count:
            with suppress(OSError):
                if os.path.samestat(os.fstat(self.fd), os.stat(self.path)):
                    os.unlink(self.path)
                    for path in self.companions:
                        path.unlink(missing_ok=True)
        os.close(self.fd)


def last_line_end(fd: int, end: int) -> int:
    """The offset just after the last newline before ``end`` (0: none),
    looking back a block at a time, whatever the last line's length."""
    while end > 0:
        start = max(end - BLOCK, 0)
        at = os.pread(fd, end - start, start).rfind(b"\n")
        if at >= 0:
            return start + at + 1
        end = start
    return 0


def read_rows(path: Path) -> tuple[list[str], Iterator[list[str]]]:
    """Header and rows of a sweep CSV (streamed), read as bytes: a last
    line without its newline is dropped, whatever bytes it was cut in
    (a UTF-8 character too); every complete line is UTF-8, as written."""
    f = open(path, "rb")
    first = f.readline()
    header = _fields(first, path, 1) if first.endswith(b"\n") else []

    def rows():
        with f:
            for number, line in enumerate(f, 2):
                if line.endswith(b"\n"):
                    yield _fields(line, path, number)
    return header, rows()


def _fields(line: bytes, path: Path, number: int) -> list[str]:
    try:
        text = line.decode()
    except UnicodeDecodeError:
        raise ValueError(f"{path}, line {number}: not UTF-8 (the file was changed)") from None
    return next(csv.reader([text]), [])


def done_runs(path: Path, columns: list[str], names: tuple[str, ...]) -> collections.Counter:
    """How many rows ``path`` holds of each point (the varied values),
    after checking its header is ``columns``."""
    header, rows = read_rows(path)
    if header != columns:
        raise SpecError(f"--resume: {path} has other columns than this sweep "
                        f"({','.join(header[:len(names)]) or 'no header'} ...)")
    return collections.Counter(tuple(row[:len(names)]) for row in rows)
