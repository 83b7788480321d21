"""The stepping loop of a run (the part of
:class:`~fjr_fmu.cosim.execution.Execution` that takes the fixed
communication steps): values read and fed through the transfer plan, each
step from t_k by the coupling algorithm, the communication points recorded
into blocks handed to the observer, in the compiled loop or in Python.

Time t_k = t0 + k h from the integer k, never by addition. With
``time_base="nanoseconds"`` it is computed as libcosim does: integer
nanoseconds converted to seconds, t_k = (t0_ns + k h_ns) / 1e9, and each
doStep gets h_k = t_k+1 - t_k (equal to h within a few ulps). Jacobi on
that time base reproduces libcosim's runs of the same SSP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .transfer import Link

ROWS_PER_BLOCK = 500      # rows recorded between two hand-overs to the observer
CALL_SECONDS = 0.02       # the loop comes back to Python about this often (signals, progress)


@dataclass
class Position:
    """Where a run is: communication steps done, rows in the recording block."""

    k: int
    rows: int
    current: int = -1    # the slave whose call runs now (master.h's fjr_stop_t.current)


class Stepping:
    """The steps of an :class:`~fjr_fmu.cosim.execution.Execution`, which
    sets up what they use (slaves, ports, coupling, compiled loop) and
    reports their failures (``_failed``, ``_not_finite``, ``_compiled_failed``)."""

    def read(self, i: int, t: float) -> None:
        """Read slave i's values at communication point t into the buffer."""
        port, self.at.current = self.ports[i], i
        try:
            port.read()
            if self.other_reads[i] is not None:
                self.other_reads[i].read()
        except Exception as e:
            self._failed(self.slaves[i], "reading outputs", t, e)
        if not port.finite():
            self._not_finite(i, t)

    def feed(self, i: int, t: float) -> None:
        """Set slave i's inputs for the step from t."""
        self.at.current = i
        try:
            self.ports[i].feed()
            for link in self.other_links[i]:
                self._set(link, self._get(link.source, [link.source_vr], link.type)[0])
        except Exception as e:
            self._failed(self.slaves[i], "setting inputs", t, e)

    # --- the run ------------------------------------------------------------------

    def time(self, k: int) -> float:
        if self.time_base == "nanoseconds":
            return (round(self.t0 * 1e9) + k * round(self.h * 1e9)) / 1e9
        return self.t0 + k * self.h

    def columns(self) -> list[str]:
        return ["time"] + [f"{s.name}.{v}" for s, names in zip(self.slaves, self.recorded) for v in names]

    def step(self, k: int) -> None:
        """One communication step from t_k."""
        t, t1 = self.time(k), self.time(k + 1)
        self.coupling.step(self, t, t1, self.h if self.time_base == "float" else t1 - t)

    def _record(self, row: np.ndarray, k: int) -> None:
        """time, then the recorded variables, at communication point k."""
        row[0] = self.time(k)
        np.take(self.values, self.record_index, out=row[1:])

    def _set(self, link: Link, value) -> None:
        """The target of ``link`` set from the source's ``value``."""
        if link.type == "Real":
            value = link.factor * value + link.offset
        self._setter(link.target, link.type)([link.target_vr], [value])

    def do_step(self, i: int, t: float, h: float) -> None:
        self.at.current = i
        try:
            self.ports[i].do_step(t, h)
        except Exception as e:
            self._failed(self.slaves[i], "doStep", t, e)

    def run(self, observer, progress: Callable[[int, int], None] | None = None,
            stop_requested: Callable[[], bool] = lambda: False) -> None:
        """Initialise, then step to the stop time. The communication points
        go to ``observer.rows`` as blocks (arrays of rows, ROWS_PER_BLOCK
        at most, reused: an observer copies what it keeps); on failure the
        rows so far are handed over before the error goes on.
        ``stop_requested`` and ``progress`` are called between runs of steps,
        at the end of a block or every CALL_SECONDS or so, whichever comes
        first (never inside an FMU call, where an exception would reach the
        FMU's own Python code): when it says yes, the run ends with
        KeyboardInterrupt."""
        self.initialise()
        block = np.empty((ROWS_PER_BLOCK, 1 + len(self.record_index)))
        self._record(block[0], 0)
        # where the run is: in the compiled loop's own fjr_stop_t, which it
        # updates as it goes (nothing to copy back, that a signal could cut)
        at = self.at             # the compiled loop's own, or _position()
        at.k, at.rows, at.current = 0, 1, -1
        self.block = block       # for rows_so_far
        steps = 1                # per call of _steps: grown to last about CALL_SECONDS
        try:
            while at.k < self.steps:
                if stop_requested():
                    raise KeyboardInterrupt
                if at.rows == ROWS_PER_BLOCK:
                    observer.rows(block)
                    at.rows = 0
                k, began = at.k, time.perf_counter()
                self._steps(at, block, min(self.steps, at.k + steps))
                took = time.perf_counter() - began
                steps = max(1, min(2 * steps, round(CALL_SECONDS * (at.k - k) / max(took, 1e-9))))
                if progress:
                    progress(at.k, self.steps)
        except KeyboardInterrupt:
            if at.k == 0:          # stopped before the first step: no rows, no results file
                at.rows = 0
            raise
        finally:
            observer.rows(block[:at.rows])

    def _steps(self, at, block: np.ndarray, k_end: int) -> None:
        """Steps from ``at`` until k_end or a full block, each communication
        point recorded into ``block``: compiled, else here."""
        if self.compiled is not None:
            if not self.compiled.steps(k_end, block):
                self._compiled_failed()
            return
        while at.k < k_end and at.rows < len(block):
            self.step(at.k)
            at.current = -1
            at.k += 1
            self._record(block[at.rows], at.k)
            at.rows += 1

    def rows_so_far(self) -> np.ndarray:
        """The rows of a running :meth:`run` not yet handed to its observer."""
        return self.block[:self.at.rows]

    def stepping_names(self) -> list[str]:
        """The components by the index the run's position (``at.current``) uses."""
        order = self.compiled.order if self.compiled is not None else range(len(self.slaves))
        return [self.slaves[i].name for i in order]
