"""The fixed-step loop in compiled code (native/master.c), for any FMUs.

The transfer plan (:mod:`fjr_fmu.cosim.transfer`) is fixed before the
first step: which value references each fmi2GetReal and fmi2SetReal
moves, from and into which slots of one value buffer, in which order the
slaves step. :class:`CompiledSteps` hands that plan, with the FMUs' own
fmi2GetReal, fmi2SetReal, fmi2DoStep (and the fmi2GetInteger and
fmi2GetBoolean of what is recorded), to fjr_master_run, which runs a
block of steps into the recording buffer and returns to Python at the
block's end or at the first call that fails. Python keeps everything
else: set-up, the errors with component and time, signals, progress.

Where it cannot serve a plan it is not made (:func:`compiled_steps` is
None) and the Python loop runs: no library (no C compiler, FJR_KERNELS=
python), or a connection of another type than Real (set one by one
through fmpy, :attr:`Transfers.other_links`).
"""

from __future__ import annotations

import ctypes

import numpy as np

from .. import native
from ..native import layout


def _phases():
    """fjr_stop_t.phase -> (what failed, whether after the step, the FMI
    function; None: the slave's other read stop.call)."""
    e = layout.header().enums
    return {e["FJR_FEEDING"]: ("setting inputs", False, "fmi2SetReal"),
            e["FJR_STEPPING"]: ("doStep", False, "fmi2DoStep"),
            e["FJR_READING"]: ("reading outputs", True, "fmi2GetReal"),
            e["FJR_READING_OTHERS"]: ("reading outputs", True, None),
            e["FJR_NOT_FINITE"]: (None, True, None)}


PHASES = _phases()


def compiled_steps(transfers, order: list[int], jacobi: bool, time_base: str, t0: float,
                   h: float):
    """A :class:`CompiledSteps` for this plan, or None where the Python loop must run."""
    run = native.master_run()
    if run is None or any(transfers.other_links):
        return None
    return CompiledSteps(run, transfers, order, jacobi, time_base, t0, h)


class CompiledSteps:
    """The plan as master.h's structs (the arrays they point to kept here)
    and the call that steps it."""

    def __init__(self, run, transfers, order, jacobi, time_base, t0, h):
        self._run, self.order, self._alive = run, order, []
        slaves = (layout.struct("fjr_slave_t") * len(order))()
        for at, i in enumerate(order):
            slaves[at] = self._slave(transfers.ports[i], transfers.other_reads[i])
        self.record = np.ascontiguousarray(transfers.record_index, dtype=np.int64)
        self.plan = layout.struct("fjr_plan_t")(
            n_slaves=len(order), slaves=ctypes.addressof(slaves), jacobi=int(jacobi),
            nanoseconds=int(time_base == "nanoseconds"), t0=t0, h=h,
            t0_ns=round(t0 * 1e9), h_ns=round(h * 1e9), values=transfers.values.ctypes.data,
            n_record=len(self.record), record=self.record.ctypes.data)
        self._alive += [slaves, transfers]
        self.stop = layout.struct("fjr_stop_t")()

    def _slave(self, port, other):
        """fjr_slave_t of one slave: its RealPort's ctypes arguments, as they are."""
        feeds = (layout.struct("fjr_feed_t") * (len(port.direct) + len(port.transformed)))()
        for at, (vr, n, source) in enumerate(port.direct):
            feeds[at] = self._feed(vr, n, source)
        for at, (f, copy, (vr, n, source)) in enumerate(port.transformed, len(port.direct)):
            feeds[at] = self._feed(vr, n, port.values.ctypes.data + 8 * f.start, f.factor,
                                   f.offset, copy)
        reads = self._other_reads(other)
        self._alive += [feeds, reads]
        address = ctypes.addressof
        return layout.struct("fjr_slave_t")(
            component=port.component.value, get_real=_address(port._get), set_real=_address(port._set),
            do_step=_address(port._step), n_read=port.n_read.value, read_vr=address(port.read_vr),
            read_into=address(port.read_into) if port.read_into is not None else None,
            n_feeds=len(feeds), feeds=address(feeds), n_other_reads=len(reads),
            other_reads=address(reads))

    def _feed(self, vr, n, source, factor=None, offset=None, scratch=None):
        """fjr_feed_t: an identity feed from ``source`` (a ctypes array on the
        value buffer), or a transformed one from the address ``source``."""
        feed = layout.struct("fjr_feed_t")(n=n.value, vr=ctypes.addressof(vr))
        if factor is None:
            feed.source = ctypes.addressof(source)
            return feed
        factor, offset = (np.ascontiguousarray(a, dtype=float) for a in (factor, offset))
        self._alive += [factor, offset]
        feed.source = int(source)
        feed.factor, feed.offset, feed.scratch = factor.ctypes.data, offset.ctypes.data, \
            scratch.ctypes.data
        return feed

    def _other_reads(self, other):
        calls = other.calls if other is not None else []
        reads = (layout.struct("fjr_other_read_t") * len(calls))()
        for at, (_, get, vr, n, into, _, slots) in enumerate(calls):
            slot = np.ascontiguousarray(slots, dtype=np.int64)
            self._alive.append(slot)
            reads[at] = layout.struct("fjr_other_read_t")(
                get=_address(get), n=n.value, vr=ctypes.addressof(vr), got=ctypes.addressof(into),
                into=other.view.ctypes.data, slot=slot.ctypes.data)
        return reads

    def time_calls(self) -> np.ndarray:
        """From now on, the seconds spent feeding, stepping and reading
        summed into the array returned (for benchmarks)."""
        spent = np.zeros(3)
        self._alive.append(spent)
        self.plan.spent = spent.ctypes.data
        return spent

    def steps(self, k_end: int, block: np.ndarray) -> bool:
        """From :attr:`stop` (k: steps done, rows: rows in ``block``): steps
        until k_end or a full block; False if a call failed (then
        :attr:`stop` says where)."""
        return not self._run(ctypes.addressof(self.plan), k_end, block.ctypes.data, len(block),
                             ctypes.addressof(self.stop))


def _address(fn) -> int:
    return ctypes.cast(fn, ctypes.c_void_p).value
