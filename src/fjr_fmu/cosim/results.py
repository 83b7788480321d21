"""Recording a run: CSV streamed to disk (whole rows at every flush), or MAT.

A results file is written to a temporary ``<name>.<random>.part`` beside it,
created exclusively (O_EXCL, O_NOFOLLOW), and renamed when the run ends: the
rename is the only step that touches the final name (see :class:`Output`). A
run that fails still keeps every row it computed, with a last line
``# incomplete: <reason>`` (numpy.loadtxt and pandas' comment='#' skip it).
"""

from __future__ import annotations

import csv
import errno
import fcntl
import os
import queue
import stat
import struct
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np

from .. import native

FORMATS = (".csv", ".mat")
HEADER_LIMIT = 1 << 20        # bytes: the longest header line load_csv reads


def one_line(text: str) -> str:
    """A message of several lines as one (for stderr and the CSV marker)."""
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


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
    run fails saying so and keeps its rows in its ``.part`` file."""

    def __init__(self, path: str | Path, binary: bool):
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


class CSVObserver:
    """Rows go to ``<name>.part`` in whole lines, a block at a time (see
    Execution.run), flushed, so the file on disk ends with a complete row
    after every flush (a process killed in the middle of a write can leave
    the last one cut short: load_csv drops it); nothing of a block stays in
    memory after it is written (memory is flat in the run's length). Numbers have 17 significant
    digits: they read back to the same double.

    A thread of its own formats and writes the blocks (native.format_rows
    releases the GIL): the run goes on meanwhile. A write that fails is
    raised by the next ``rows`` or by ``close``."""

    def __init__(self, path: str | Path, columns: list[str]):
        self.path = Path(path)
        self.output = Output(self.path, binary=False)
        self.file = self.output.file
        self.columns = columns
        self.file.write(",".join(map(csv_name, columns)) + "\n")
        self.count = 0
        self.blocks: queue.Queue = queue.Queue(maxsize=2)
        self.failure: OSError | None = None
        self.writer = threading.Thread(target=self._write, name="csv-writer", daemon=True)
        self.writer.start()

    def rows(self, block: np.ndarray) -> None:
        self._raise_failure()
        if len(block):
            self.blocks.put(block.copy())
            self.count += len(block)

    def _write(self) -> None:
        while (block := self.blocks.get()) is not None:
            if self.failure is None:
                try:
                    self.file.write(native.format_rows(block))
                    self.file.flush()
                except OSError as e:
                    self.failure = e

    def _raise_failure(self) -> None:
        if self.failure is not None:
            raise OSError(f"cannot write results to {self.path}: {self.failure}") from None

    def close(self, incomplete: str | None = None) -> Path | None:
        """Finish the file; None (and no file) if the run failed before its
        first row."""
        self.blocks.put(None)
        self.writer.join()
        try:
            self._raise_failure()
            if incomplete:
                self.file.write(f"# incomplete: {one_line(incomplete)}\n")
        except BaseException:
            self.output.publish(False)
            raise
        return self.output.publish(self.count > 0)

    def array(self) -> np.ndarray:
        """The rows written, read back from the closed file."""
        return load_csv(self.path)[1]


class MATObserver:
    """A MATLAB 5 file with one 1 x N double per column (named as the
    column with ``.[]`` made ``_``), ``columns`` and ``incomplete``. Memory
    stays flat: rows are held up to SPILL_ROWS, then spilled column by
    column to an anonymous temporary file, and on close each column is
    copied from it segment by segment. The target is opened at the start
    (see :class:`Output`), so an unwritable path fails before the run."""

    SPILL_ROWS = 8192

    def __init__(self, path: str | Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        self.output = Output(self.path, binary=True)
        self.spill = tempfile.TemporaryFile()
        self.held: list[np.ndarray] = []
        self.segments: list[tuple[int, int]] = []     # (offset in spill, rows)
        self.count = 0

    def rows(self, block: np.ndarray) -> None:
        if len(block):
            self.held.append(block.copy())
            self.count += len(block)
            if sum(map(len, self.held)) >= self.SPILL_ROWS:
                self._spill()

    def _spill(self) -> None:
        if self.held:
            data = np.concatenate(self.held)
            self.segments.append((self.spill.tell(), len(data)))
            self.spill.write(np.ascontiguousarray(data.T).tobytes())   # column by column
            self.held = []

    def close(self, incomplete: str | None = None) -> Path | None:
        import io

        from scipy.io import savemat
        try:
            self._spill()
            names = [c.replace(".", "_").replace("[", "_").replace("]", "") for c in self.columns]
            small = io.BytesIO()
            savemat(small, {"columns": np.array(self.columns, dtype=object),
                            "incomplete": incomplete or ""})
            f = self.output.file
            f.write(small.getvalue())
            for i, name in enumerate(names):
                f.write(_mat_double_header(name, self.count))
                for offset, n in self.segments:
                    self.spill.seek(offset + 8 * n * i)
                    f.write(self.spill.read(8 * n))
        except BaseException:
            self.output.publish(False)
            raise
        finally:
            self.spill.close()
        return self.output.publish(self.count > 0)

    def array(self) -> np.ndarray:
        from scipy.io import loadmat
        content = loadmat(str(self.path))
        names = [c.replace(".", "_").replace("[", "_").replace("]", "") for c in self.columns]
        return np.stack([content[n].ravel() for n in names], axis=1)


def _mat_double_header(name: str, n: int) -> bytes:
    """The start of a MAT 5 miMATRIX element holding a 1 x n double named
    ``name``, up to its data (n little-endian doubles follow)."""
    label = name.encode()
    label += b"\0" * (-len(label) % 8)
    parts = (struct.pack("<II", 6, 8) + struct.pack("<II", 6, 0)          # flags: mxDOUBLE_CLASS
             + struct.pack("<II", 5, 8) + struct.pack("<ii", 1, n)        # dimensions 1 x n
             + struct.pack("<II", 1, len(name.encode())) + label          # name
             + struct.pack("<II", 9, 8 * n))                              # miDOUBLE data
    return struct.pack("<II", 14, len(parts) + 8 * n) + parts


class Fanout:
    """Several observers of one run."""

    def __init__(self, *observers):
        self.observers = observers

    def rows(self, block: np.ndarray) -> None:
        for observer in self.observers:
            observer.rows(block)


def observer_for(path: str | Path, columns: list[str]):
    return (MATObserver if results_format(path) == ".mat" else CSVObserver)(path, columns)


def csv_name(name: str) -> str:
    """A column name as RFC 4180 writes a field: quoted if it holds a
    comma, a quote or a line break, its quotes doubled."""
    if any(c in name for c in ',"\r\n'):
        return '"' + name.replace('"', '""') + '"'
    return name


def load_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Columns and data of a results CSV. The incomplete marker is skipped,
    and so is a last line cut short: all that a crash in the middle of a
    write (kill -9, power loss) can leave at the end of a ``.part`` file."""
    with open(path, "rb") as f:
        columns = _header(f, path)
        whole = None                                 # rows to read: all, unless the last is cut short
        end = f.seek(0, os.SEEK_END)
        f.seek(max(end - 1, 0))
        if f.read(1) not in (b"\n", b""):
            f.seek(0)
            whole = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # a header without rows: no rows, no warning
        data = np.loadtxt(path, delimiter=",", skiprows=1, comments="#", ndmin=2, max_rows=whole)
    return columns, data


def _header(f, path) -> list[str]:
    """The column names of the first line (RFC 4180 quoting), read at most
    HEADER_LIMIT bytes far."""
    line = f.readline(HEADER_LIMIT + 1)
    if not line:
        raise ValueError(f"{path}: empty file, not a results CSV")
    if len(line) > HEADER_LIMIT:
        raise ValueError(f"{path}: first line longer than {HEADER_LIMIT} bytes: not a results CSV")
    try:
        return next(csv.reader([line.decode().rstrip("\r\n")]))
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{path}: header line unreadable: {e}") from None


class Aligned:
    """A results table with every signal on the time it was computed at.

    A sampler (a component in ``samplers``) holds over the step from t_k
    what it computed at t_k, so its value recorded at t_k+1 belongs to t_k;
    the other components' values belong to the time they are recorded at.
    ``a[name]`` is the column on t_0 .. t_N-1, ``a.t`` those times."""

    def __init__(self, columns: list[str], data: np.ndarray, samplers: tuple[str, ...]):
        self.col = {c: i for i, c in enumerate(columns)}
        self.data = data
        self.t = data[:-1, 0]
        self.samplers = tuple(f"{s}." for s in samplers)

    def has(self, *names: str) -> bool:
        return all(n in self.col for n in names)

    def __getitem__(self, name: str) -> np.ndarray:
        values = self.data[:, self.col[name]]
        return values[1:] if name.startswith(self.samplers) else values[:-1]
