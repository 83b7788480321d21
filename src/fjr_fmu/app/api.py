"""The Python API: :func:`run` and :func:`sweep`, for scripts and notebooks.

The same master as ``fjr-cosim run`` and ``fjr-cosim sweep``: the same
parameter set, ``--set`` texts, recorded signals and summary, so a run's
arrays are the CSV's numbers bit for bit (the CSV's are the shortest
text that reads back as the same double).
"""

from __future__ import annotations

import contextlib
import csv
import io
import tempfile
from pathlib import Path

import numpy as np


class RunResult:
    """The time series of one run (``result["plant.y"]``, a numpy array per
    column, ``"time"`` first) and its summary (``result.summary``: the
    figures ``fjr-cosim run`` prints, by the same names)."""

    def __init__(self, columns: list[str], data: np.ndarray, summary: dict[str, float]):
        self.columns, self.data, self.summary = list(columns), data, summary
        self._at = {c: i for i, c in enumerate(self.columns)}

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._at:
            from difflib import get_close_matches
            close = get_close_matches(name, self.columns, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(f"no column {name!r} in the results{hint}")
        return self.data[:, self._at[name]]

    def __contains__(self, name: str) -> bool:
        return name in self._at

    def __len__(self) -> int:
        return len(self.data)

    def to_pandas(self):
        """A pandas DataFrame of the columns (pandas is not a dependency)."""
        try:
            import pandas
        except ImportError:
            raise ImportError("to_pandas needs pandas: pip install pandas") from None
        return pandas.DataFrame(self.data, columns=self.columns)

    def __repr__(self) -> str:
        return f"<RunResult {len(self)} rows x {len(self.columns)} columns>"


class _Rows:
    """An observer that keeps every row in memory, block by block."""

    def __init__(self):
        self.blocks = []

    def rows(self, block: np.ndarray) -> None:
        self.blocks.append(np.array(block, dtype=float))

    def array(self, width: int) -> np.ndarray:
        return np.concatenate(self.blocks) if self.blocks else np.zeros((0, width))


def set_texts(values: dict | None) -> list[str]:
    """``{"plant.payload.m": 0.5}`` as ``--set`` items; a float as ``repr``
    (which reads back as the same double), anything else as ``str``."""
    items = []
    for name, value in (values or {}).items():
        if isinstance(value, bool) or not isinstance(value, float):
            text = str(value).lower() if isinstance(value, bool) else str(value)
        else:
            text = repr(value)
        items.append(f"{name}={text}")
    return items


def recorded_signals(config, record=()) -> tuple[str, ...]:
    """What a run records on top of every connected output: the robot's
    diagnostics the system has, then ``record`` (as ``run --record``)."""
    from ..cosim.ssp_archive import fmu_variable_names
    from ..fmu.components import DIAGNOSTICS

    known = {f"{c}.{v}" for c, comp in config.components.items() for v in comp.connectors}

    def in_fmu(name):
        comp, _, var = name.partition(".")
        source = config.components[comp].source if comp in config.components else None
        return source is not None and source.is_file() and var in fmu_variable_names(source)
    return tuple(dict.fromkeys([s for s in DIAGNOSTICS if s in known or in_fmu(s)] + list(record)))


def run(system, parameter_set: str | None = None, set: dict | None = None,
        stop_time: float | None = None, algorithm: str = "gauss-seidel",
        record=(), step_size: float | None = None) -> RunResult:
    """One co-simulation of ``system`` (an ``.ssp`` or a folder), as
    ``fjr-cosim run`` runs it; returns a :class:`RunResult`. Errors are
    raised (``ValueError`` for bad input, ``MasterError`` from the run)."""
    from ..cosim.execution import Execution
    from ..cosim.results import Fanout
    from ..cosim.ssp_read import load
    from ..cosim.values import parse_overrides
    from .summary import RobotSummary

    overrides = parse_overrides(set_texts(set))
    config = load(str(system), variant=parameter_set)
    execution = None
    try:
        execution = Execution(config, parameter_set, step_size, stop_time, algorithm,
                              recorded_signals(config, record), overrides=overrides)
        columns = execution.columns()
        rows, summary = _Rows(), RobotSummary(columns)
        execution.run(Fanout(rows, summary))
        return RunResult(columns, rows.array(len(columns)), summary.result())
    finally:
        if execution is not None:
            execution.close()
        config.close()


def sweep(system, vary: dict, parameter_set: str | None = None, set: dict | None = None,
          samples: int | None = None, seed: int = 0, stop_time: float | None = None,
          algorithm: str = "gauss-seidel", workers: int | None = None,
          output=None) -> list[dict]:
    """``fjr-cosim sweep``: ``vary`` maps ``COMPONENT.VARIABLE`` to a SPEC
    text as ``--vary`` takes it (``"1:20"``, ``"0:2:21"``, ``"normal(0.98,0.1)"``)
    or to a list of values. Returns the rows (a dict per run: the varied
    values as texts, the figures as floats, ``status``); they are also in
    ``output`` (a CSV; a temporary file when not given). Needs the
    ``[sweep]`` extra (dask)."""
    from .cli import main

    argv = ["sweep", str(system), "--seed", str(seed), "--algorithm", algorithm]
    for name, spec in vary.items():
        text = spec if isinstance(spec, str) else ",".join(
            repr(v) if isinstance(v, float) else str(v) for v in spec)
        argv += ["--vary", f"{name}={text}"]
    for item in set_texts(set):
        argv += ["--set", item]
    for flag, value in (("--parameter-set", parameter_set), ("--samples", samples),
                        ("--stop-time", stop_time), ("--workers", workers)):
        if value is not None:
            argv += [flag, str(value)]
    with contextlib.ExitStack() as stack:
        if output is None:
            output = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "sweep.csv"
        said, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(err):
            code = main(argv + ["-o", str(output)])
        if code != 0:
            lines = [l for l in err.getvalue().splitlines() if "error" in l] or [f"exit code {code}"]
            raise RuntimeError(lines[-1])
        return _read_rows(output, vary)


def _read_rows(path, varied) -> list[dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for row in rows:
        out.append({k: v if k in varied or k == "status" else _number(v) for k, v in row.items()})
    return out


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text
