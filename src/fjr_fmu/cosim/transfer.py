"""The values a run moves: the resolved connections (:class:`Link`) and
the transfer plan that batches them (:func:`plan`), through the FMI C
functions themselves (:class:`RealPort`, :class:`OtherReads`).
"""

from __future__ import annotations

import math
from ctypes import c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class Feed(NamedTuple):
    """Inputs of one slave set by one fmi2SetReal: from ``values[start:stop]``
    of the master's value buffer, through value = factor * source + offset
    unless ``identity``."""

    vrs: list[int]
    start: int
    stop: int
    factor: np.ndarray
    offset: np.ndarray

    @property
    def identity(self) -> bool:
        return bool(np.all(self.factor == 1.0) and np.all(self.offset == 0.0))


class RealPort:
    """One slave's Real traffic through the FMI C functions themselves.

    fmpy's FMU2Slave.getReal/setReal/doStep build ctypes arrays and lists
    and pass a logging hook on every call; at our 1 ms steps that costs more
    than the FMUs' own maths. Here every argument is a ctypes object made
    once (the functions are called without argtypes, which halves ctypes'
    cost per call): reads land in place in ``view`` (the slave's slice of
    the master's value buffer), and each feed is set straight from the
    slice that holds its source values (see :func:`plan`), or
    from a transformed copy of it. The functions are the FMI 2.0 standard
    signatures looked up in the FMU's shared library; a status above
    fmi2Warning raises fmpy's FMICallException, as fmpy itself would."""

    def __init__(self, fmu, read_vrs: list[int], values: np.ndarray, start: int, feeds: list[Feed]):
        self.component, self.read_vrs = c_void_p(fmu.component), read_vrs
        self.view = values[start:start + len(read_vrs)]
        self._get, self._set, self._step = (_c_function(fmu.dll, name) for name in
                                            ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep"))
        self.n_read = c_size_t(len(read_vrs))
        self.read_vr = (c_uint * len(read_vrs))(*read_vrs)
        self.read_into = (c_double * len(read_vrs)).from_buffer(self.view) if read_vrs else None
        self.values = values
        self.direct, self.transformed = [], []
        for f in feeds:
            args = (c_uint * len(f.vrs))(*f.vrs), c_size_t(len(f.vrs))
            if f.identity:
                self.direct.append(args + ((c_double * len(f.vrs)).from_buffer(values[f.start:f.stop]),))
            else:
                copy = np.zeros(len(f.vrs))
                self.transformed.append((f, copy, args + ((c_double * len(f.vrs)).from_buffer(copy),)))
        self.no_prior = c_int(1)

    def read(self) -> None:
        if self.read_into is not None:
            _check("fmi2GetReal", self._get(self.component, self.read_vr, self.n_read, self.read_into))

    def feed(self) -> None:
        for vr, n, source in self.direct:
            _check("fmi2SetReal", self._set(self.component, vr, n, source))
        for f, copy, (vr, n, source) in self.transformed:
            np.multiply(self.values[f.start:f.stop], f.factor, out=copy)
            copy += f.offset
            _check("fmi2SetReal", self._set(self.component, vr, n, source))

    def do_step(self, t: float, h: float) -> None:
        _check("fmi2DoStep", self._step(self.component, c_double(t), c_double(h), self.no_prior))

    def finite(self) -> bool:
        """Whether every value read is finite. The sum of finite values is
        finite unless it overflows, so only a sum that is not is looked at
        value by value (a numpy reduction costs more than the sum)."""
        return math.isfinite(sum(self.view.tolist())) or bool(np.isfinite(self.view).all())


class OtherReads:
    """What is recorded of one slave's Integer and Boolean variables: one
    fmi2GetInteger and one fmi2GetBoolean each time (arguments made once),
    the values put into ``view`` as floats (a Boolean as 0 or 1)."""

    def __init__(self, fmu, wanted: list[tuple[str, int]], view: np.ndarray):
        self.component, self.view, self.calls = c_void_p(fmu.component), view, []
        for kind in ("Integer", "Boolean"):               # both are C ints in FMI 2.0
            slots = [p for p, (t, _) in enumerate(wanted) if t == kind]
            if slots:
                into = (c_int * len(slots))()
                self.calls.append((f"fmi2Get{kind}", _c_function(fmu.dll, f"fmi2Get{kind}"),
                                   (c_uint * len(slots))(*[wanted[p][1] for p in slots]),
                                   c_size_t(len(slots)), into, np.frombuffer(into, dtype=np.intc),
                                   np.array(slots, dtype=np.intp)))

    def read(self) -> None:
        for name, get, vr, n, into, got, slots in self.calls:
            _check(name, get(self.component, vr, n, into))
            self.view[slots] = got


def _c_function(dll, name: str):
    f = dll[name]                    # a fresh pointer: fmpy's own keeps its prototype
    f.restype = c_int
    return f


def _check(name: str, status: int) -> None:
    if status > 1:                   # fmi2OK 0, fmi2Warning 1
        raise call_error(name, status)


STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal")


def status_text(name: str, status: int) -> str:
    """FMI function ``name`` returning ``status``, in words: "fmi2DoStep
    returned fmi2Error". fmpy calls fmi2Pending (5) an "illegal return
    code" (its check is ``status in range(5)``): here it is named."""
    if 0 <= status < len(STATUS_NAMES):
        label = STATUS_NAMES[status]
    elif status == 5:
        label = ("fmi2Pending (the FMU would finish the step asynchronously, which FMI 2.0 "
                 "allows only after the master asked for it; fjr-cosim never does)")
    else:
        label = f"{status} (not an fmi2Status)"
    return f"{name} returned {label}"


def call_error(name: str, status: int) -> Exception:
    """The error of FMI function ``name`` returning ``status``, as fmpy
    raises it, in :func:`status_text`'s words."""
    from fmpy.fmi1 import FMICallException
    error = FMICallException(function=name, status=status)
    error.args = (status_text(name, status),)
    return error


def described(e: Exception) -> str:
    """An FMU call's failure in words: fmpy's FMICallException (raised by
    fmpy or by :func:`call_error`) as :func:`status_text` says it."""
    from fmpy.fmi1 import FMICallException
    if isinstance(e, FMICallException):
        return status_text(e.function, e.status)
    return str(e)


@dataclass
class Link:
    """A resolved connection: source output -> target input."""

    source: int
    source_vr: int
    target: int
    target_vr: int
    type: str
    factor: float
    offset: float
    source_name: str = ""
    target_name: str = ""


class Transfers(NamedTuple):
    """The plan of a run: ``values`` (every value read, one buffer), the
    slots of the recorded ones, and per slave its Real port, its reads of
    other types and its connections of other types."""

    values: np.ndarray
    record_index: np.ndarray
    ports: list[RealPort]
    other_reads: list[OtherReads | None]
    other_links: list[list[Link]]


def plan(slaves, links, recorded) -> Transfers:
    """The transfers of a run, the Real traffic batched (see :class:`RealPort`). After a slave
    steps, one fmi2GetReal reads everything taken from it into its
    slice of one value buffer: for each slave it feeds, the sources of
    those inputs in a run of their own (a value that feeds two slaves
    is read twice), then what is only recorded. Before a slave steps,
    one fmi2SetReal per source sets its inputs straight from that run.
    Other types go one by one, and what is recorded of them is read
    with its own call (:class:`OtherReads`) into the buffer after the
    Reals."""
    n = len(slaves)
    read_vrs: list[list[int]] = [[] for _ in range(n)]
    grouped: dict[tuple[int, int], list[Link]] = {}      # (target, source) -> Real links
    for k in links:
        if k.type == "Real":
            grouped.setdefault((k.target, k.source), []).append(k)
    runs = [[] for _ in range(n)]         # target -> [(source, first slot in its reads, links)]
    for (target, source), group in sorted(grouped.items()):
        runs[target].append((source, len(read_vrs[source]), group))
        read_vrs[source] += [k.source_vr for k in group]
    others = [[] for _ in range(n)]       # (type, vr) of what is recorded of other types
    record = []
    for i, names in enumerate(recorded):
        slot = {}
        for p, vr in enumerate(read_vrs[i]):
            slot.setdefault(vr, p)
        for name in names:
            var = slaves[i].variables[name]
            if var.type != "Real":
                others[i].append((var.type, var.valueReference))
                record.append((i, None, len(others[i]) - 1))
                continue
            if var.valueReference not in slot:
                slot[var.valueReference] = len(read_vrs[i])
                read_vrs[i].append(var.valueReference)
            record.append((i, slot[var.valueReference], None))
    sizes = [len(r) + len(o) for r, o in zip(read_vrs, others)]
    start = np.cumsum([0] + sizes)
    values = np.zeros(start[-1])
    record_index = np.array([start[i] + (p if p is not None else len(read_vrs[i]) + q)
                                  for i, p, q in record], dtype=np.intp)
    feeds = [[Feed([k.target_vr for k in group], start[source] + first,
                   start[source] + first + len(group), np.array([k.factor for k in group]),
                   np.array([k.offset for k in group])) for source, first, group in runs[i]]
             for i in range(n)]
    ports = [RealPort(s.fmu, read_vrs[i], values, start[i], feeds[i]) for i, s in enumerate(slaves)]
    other_reads = [OtherReads(s.fmu, others[i], values[start[i] + len(read_vrs[i]):start[i + 1]])
                   if others[i] else None for i, s in enumerate(slaves)]
    other_links = [[] for _ in range(n)]
    for link in links:
        if link.type != "Real":
            other_links[link.target].append(link)
    return Transfers(values, record_index, ports, other_reads, other_links)
