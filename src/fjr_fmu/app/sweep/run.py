"""One run of a sweep, on a worker: the system extracted and instantiated
once per worker thread, every later point from each instance's state as
instantiated (fmi2SetFMUstate; fmi2Reset where an FMU cannot), its row as
``fjr-cosim run`` would summarise it."""

from __future__ import annotations

import atexit
import gc
import hashlib
import shutil
import tempfile
import threading
import time
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CONTACT_LOST = "contact lost"
STATUS = "status"
WALL = "wall time (s)"

# --- one run, on a worker -----------------------------------------------------------

@dataclass(frozen=True)
class Settings:
    """What every run of a sweep shares."""

    parameter_set: str | None
    fixed: tuple[tuple[str, str], ...]           # --set
    stop_time: float | None
    step_size: float | None
    algorithm: str
    record: tuple[str, ...]
    keep_runs: str | None = None


class ContactWatch:
    """Whether the contact (``plant.contact``) was made and later lost."""

    def __init__(self, columns: list[str]):
        self.i = columns.index("plant.contact") if "plant.contact" in columns else None
        self.made = self.lost = False

    def rows(self, block: np.ndarray) -> None:
        if self.i is None or not len(block):
            return
        contact = block[:, self.i] > 0.5
        if self.made and not contact.all():
            self.lost = True
        elif contact.any():
            first = int(np.argmax(contact))
            self.made = True
            self.lost = self.lost or not contact[first:].all()


class WorkerSystem:
    """The system of one worker thread: extracted and instantiated once,
    reset for every further run."""

    def __init__(self, ssp: bytes, settings: Settings):
        from ...cosim.ssp_read import load
        self.settings, self.execution, self.fresh = settings, None, []
        self.folder = tempfile.mkdtemp(prefix="fjr_sweep_")
        try:
            path = Path(self.folder) / "system.ssp"
            path.write_bytes(ssp)
            self.config = load(path, variant=settings.parameter_set)
        except BaseException:
            shutil.rmtree(self.folder, ignore_errors=True)
            raise

    def run(self, overrides: dict[str, str], keep: Path | None) -> dict[str, object]:
        from ...cosim.execution import Execution
        from ...cosim.results import CSVObserver, Fanout
        from ..summary import RobotSummary
        s = self.settings
        if self.execution is None:
            self.execution = Execution(self.config, s.parameter_set, s.step_size, s.stop_time,
                                       s.algorithm, s.record, overrides=overrides)
            self.fresh = [_fresh_state(slave) for slave in self.execution.slaves]
            # What the worker holds now (dask, the FMUs' code and instances)
            # lives as long as it does: out of the cyclic collector's way,
            # whose full passes over it cost a few ms a run (gc.freeze)
            gc.freeze()
        else:
            self.execution.reset(overrides, self.fresh)
        columns = self.execution.columns()
        summary, contact = RobotSummary(columns), ContactWatch(columns)
        observers = [summary, contact] + ([CSVObserver(keep, columns, replace=False)] if keep else [])
        failure = None
        try:
            self.execution.run(Fanout(*observers))
        except Exception as e:
            failure = e
            raise
        finally:
            if keep:
                observers[-1].close(None if failure is None else str(failure))
        return {**summary.result(), CONTACT_LOST: int(contact.lost)}

    def close(self) -> None:
        if self.execution is not None:
            for slave, state in zip(self.execution.slaves, self.fresh):
                if state is not None and not slave.fatal:
                    with suppress(Exception):
                        slave.fmu.freeFMUstate(state)
            self.execution.close()
            self.execution = None
        self.config.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def _fresh_state(slave) -> object | None:
    """The slave's FMU state as instantiated, for :meth:`Execution.reset`;
    None (fmi2Reset then) where the FMU cannot give it."""
    if not slave.md.coSimulation.canGetAndSetFMUstate:
        return None
    try:
        return slave.fmu.getFMUstate()
    except Exception:
        return None


_local = threading.local()


def _system(ssp: bytes, settings: Settings) -> WorkerSystem:
    """This thread's system for ``ssp`` and ``settings``, made on first use."""
    if getattr(_local, "ssp", None) is ssp and _local.settings == settings:
        return _local.system          # the same bytes object (the plugin's): no hashing again
    key = (hashlib.sha256(ssp).hexdigest(), settings)
    if getattr(_local, "key", None) != key:
        _drop_system()
        _local.system, _local.key = WorkerSystem(ssp, settings), key
        atexit.register(_local.system.close)
    _local.ssp, _local.settings = ssp, settings
    return _local.system


def _drop_system() -> None:
    system = getattr(_local, "system", None)
    _local.system = _local.key = _local.ssp = _local.settings = None
    if system is not None:
        atexit.unregister(system.close)
        system.close()


def run_point(ssp: bytes, settings: Settings, index: int, names: tuple[str, ...],
              values: tuple[str, ...]) -> dict[str, object]:
    """One run (on a worker): the row's figures, status and wall time. A
    failed run is a row with the error's line; the instances it leaves are
    dropped (the next run makes fresh ones)."""
    from ...cosim.results import one_line
    start = time.perf_counter()
    overrides = {**dict(settings.fixed), **dict(zip(names, values))}
    keep = Path(settings.keep_runs) / f"run-{index:05d}.csv" if settings.keep_runs else None
    try:
        row = {**_system(ssp, settings).run(overrides, keep), STATUS: "ok"}
    except Exception as e:
        _drop_system()
        row = {STATUS: one_line(str(e)) or type(e).__name__}
    row[WALL] = time.perf_counter() - start
    return row
