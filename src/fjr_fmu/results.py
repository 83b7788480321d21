"""Recording a run: CSV streamed to disk (whole rows at every flush), or MAT.

A CSV is written to ``<name>.part`` and renamed when the run ends; a run
that fails still keeps every row it computed, with a last line
``# incomplete: <reason>`` (numpy.loadtxt and pandas' comment='#' skip it).
"""

from __future__ import annotations

import os
import queue
import threading
from pathlib import Path

import numpy as np

from . import native


def one_line(text: str) -> str:
    """A message of several lines as one (for stderr and the CSV marker)."""
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _open_part(path: Path, mode: str):
    """``<path>.part``, opened for writing (its folder made if need be)."""
    part = path.with_name(path.name + ".part")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return part, open(part, mode, newline=None if "b" in mode else "")
    except OSError as e:
        raise OSError(f"cannot write results to {path}: {e.strerror}") from None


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
        self.part, self.file = _open_part(self.path, "w")
        self.columns = columns
        self.file.write(",".join(columns) + "\n")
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
            raise OSError(f"cannot write results to {self.part}: {self.failure}") from None

    def close(self, incomplete: str | None = None) -> Path | None:
        """Finish the file; None (and no file) if the run failed before its
        first row."""
        self.blocks.put(None)
        self.writer.join()
        try:
            self._raise_failure()
            if incomplete:
                self.file.write(f"# incomplete: {one_line(incomplete)}\n")
        finally:
            self.file.close()
        return _publish(self.part, self.path, self.count > 0)

    def array(self) -> np.ndarray:
        """The rows written, read back from the closed file."""
        return load_csv(self.path)[1]


class MATObserver:
    """Rows in memory (a MATLAB file is written whole), saved on close with
    scipy.io; the target is opened at the start, so an unwritable path
    fails before the run, not after it."""

    def __init__(self, path: str | Path, columns: list[str]):
        self.path, self.columns, self.blocks = Path(path), columns, []
        self.part, self.file = _open_part(self.path, "wb")
        self.count = 0

    def rows(self, block: np.ndarray) -> None:
        self.blocks.append(block.copy())
        self.count += len(block)

    def close(self, incomplete: str | None = None) -> Path | None:
        from scipy.io import savemat
        data = self.array()
        names = [c.replace(".", "_").replace("[", "_").replace("]", "") for c in self.columns]
        content = {n: data[:, i] for i, n in enumerate(names)}
        content["columns"] = np.array(self.columns, dtype=object)
        content["incomplete"] = incomplete or ""
        with self.file as f:
            savemat(f, content)
        return _publish(self.part, self.path, self.count > 0)

    def array(self) -> np.ndarray:
        return np.concatenate(self.blocks) if self.blocks else np.zeros((0, len(self.columns)))


class Fanout:
    """Several observers of one run."""

    def __init__(self, *observers):
        self.observers = observers

    def rows(self, block: np.ndarray) -> None:
        for observer in self.observers:
            observer.rows(block)


def _publish(part: Path, path: Path, has_rows: bool) -> Path | None:
    """Rename the finished ``part`` to ``path``: one step, so no reader ever
    sees a half-written file under the final name."""
    if not has_rows:
        part.unlink()
        return None
    os.replace(part, path)
    return path


def observer_for(path: str | Path, columns: list[str]):
    return MATObserver(path, columns) if str(path).endswith(".mat") else CSVObserver(path, columns)


def load_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Columns and data of a results CSV. The incomplete marker is skipped,
    and so is a last line cut short: all that a crash in the middle of a
    write (kill -9, power loss) can leave at the end of a ``.part`` file."""
    with open(path, "rb") as f:
        columns = f.readline().decode().strip().split(",")
        whole = None                                 # rows to read: all, unless the last is cut short
        end = f.seek(0, os.SEEK_END)
        f.seek(max(end - 1, 0))
        if f.read(1) not in (b"\n", b""):
            f.seek(0)
            whole = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1
    data = np.loadtxt(path, delimiter=",", skiprows=1, comments="#", ndmin=2, max_rows=whole)
    return columns, data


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
