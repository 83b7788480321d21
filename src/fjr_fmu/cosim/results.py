"""Recording a run: CSV streamed to disk (whole rows at every flush), or MAT.

A results file is written to a temporary file beside it and renamed when
the run ends (:class:`~fjr_fmu.cosim.output.Output`). A run that fails
still keeps every row it computed, with a last line ``# incomplete:
<reason>`` (numpy.loadtxt and pandas' comment='#' skip it).
"""

from __future__ import annotations

import csv
import os
import queue
import struct
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np

from .. import native
from .output import Output, results_format

try:
    import orjson
except ImportError:          # the "%.17g" formatter writes the CSV (csv_lines)
    orjson = None

HEADER_LIMIT = 1 << 20        # bytes: the longest header line load_csv reads


def one_line(text: str) -> str:
    """A message of several lines as one (for stderr and the CSV marker)."""
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def csv_lines(block: np.ndarray) -> str:
    """Rows as CSV lines, each number the shortest text that reads back as
    the same double, as orjson formats a float64 array (Ryu-class: about 4x
    faster than printf). Where orjson is missing, or a value is not finite
    (JSON has no inf or nan), native.format_rows: 17 significant digits,
    "%.17g", which read back to the same double too."""
    block = np.ascontiguousarray(block, dtype=float)
    if not len(block) or orjson is None or not np.isfinite(block).all():
        return native.format_rows(block)
    text = orjson.dumps(block, option=orjson.OPT_SERIALIZE_NUMPY)      # b"[[a,b],[c,d]]"
    return text[2:-2].replace(b"],[", b"\n").decode("ascii") + "\n"


class CSVObserver:
    """Rows go to ``<name>.part`` in whole lines, a block at a time (see
    Execution.run), flushed, so the file on disk ends with a complete row
    after every flush (a process killed in the middle of a write can leave
    the last one cut short: load_csv drops it); nothing of a block stays in
    memory after it is written (memory is flat in the run's length). Each
    number is the shortest text that reads back as the same double
    (:func:`csv_lines`).

    A thread of its own formats and writes the blocks: the run goes on
    meanwhile. A write that fails is
    raised by the next ``rows`` or by ``close``."""

    def __init__(self, path: str | Path, columns: list[str], replace: bool = True):
        self.path = Path(path)
        self.output = Output(self.path, binary=False, replace=replace)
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
                    self.file.write(csv_lines(block))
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
