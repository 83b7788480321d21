"""Recording a run: CSV streamed to disk (valid at every flush), or MAT.

A CSV is written to ``<name>.part`` and renamed when the run ends; a run
that fails still keeps every row it computed, with a last line
``# incomplete: <reason>`` (numpy.loadtxt and pandas' comment='#' skip it).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


class CSVObserver:
    def __init__(self, path: str | Path, columns: list[str], flush_every: int = 500):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.columns = columns
        try:
            self.file = open(self.part, "w", newline="")
        except OSError as e:
            raise OSError(f"cannot write results to {self.path}: {e.strerror}") from None
        self.file.write(",".join(columns) + "\n")
        self.flush_every, self.count = flush_every, 0
        self.rows: list[list[float]] = []        # kept for the summary

    def row(self, values) -> None:
        self.file.write(",".join(f"{v:.17g}" for v in values) + "\n")
        self.rows.append(values)
        self.count += 1
        if self.count % self.flush_every == 0:
            self.file.flush()

    def close(self, incomplete: str | None = None) -> Path:
        if incomplete:
            self.file.write(f"# incomplete: {incomplete}\n")
        self.file.close()
        os.replace(self.part, self.path)
        return self.path

    def array(self) -> np.ndarray:
        return np.array(self.rows)


class MATObserver(CSVObserver):
    """Rows in memory, written as a MATLAB file on close (scipy.io)."""

    def __init__(self, path: str | Path, columns: list[str]):
        self.path, self.columns, self.rows = Path(path), columns, []
        self.part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True) if not self.path.parent.exists() else None

    def row(self, values) -> None:
        self.rows.append(values)

    def close(self, incomplete: str | None = None) -> Path:
        from scipy.io import savemat
        data = np.array(self.rows)
        names = [c.replace(".", "_").replace("[", "_").replace("]", "") for c in self.columns]
        content = {n: data[:, i] if len(data) else np.zeros(0) for i, n in enumerate(names)}
        content["columns"] = np.array(self.columns, dtype=object)
        content["incomplete"] = incomplete or ""
        with open(self.part, "wb") as f:
            savemat(f, content)
        os.replace(self.part, self.path)
        return self.path


def observer_for(path: str | Path, columns: list[str]):
    return MATObserver(path, columns) if str(path).endswith(".mat") else CSVObserver(path, columns)


def load_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Columns and data of a results CSV (the incomplete marker is skipped)."""
    with open(path) as f:
        columns = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, comments="#", ndmin=2)
    return columns, data


class Aligned:
    """A results table with every signal on the time it was computed at.

    A sampler (estimator, controller) holds over the step from t_k what it
    computed at t_k, so its value recorded at t_k+1 belongs to t_k; the
    plant's values belong to the time they are recorded at. ``a[name]`` is
    the column on t_0 .. t_N-1, ``a.t`` those times."""

    SAMPLERS = ("estimator.", "controller.")

    def __init__(self, columns: list[str], data: np.ndarray):
        self.col = {c: i for i, c in enumerate(columns)}
        self.data = data
        self.t = data[:-1, 0]

    def has(self, *names: str) -> bool:
        return all(n in self.col for n in names)

    def __getitem__(self, name: str) -> np.ndarray:
        values = self.data[:, self.col[name]]
        return values[1:] if name.startswith(self.SAMPLERS) else values[:-1]
