"""The co-simulation master: any SSP 1.0 system of FMI 2.0 co-simulation FMUs,
driven through fmpy's FMU2Slave at fixed communication steps.

Roles, after libcosim: :mod:`fjr_fmu.cosim.ssp_read` turns the SSP into a plain
configuration; :class:`Execution` owns the instances, the integer step
counter and the run; the algorithm decides the order (Gauss-Seidel or
Jacobi); an observer records (:mod:`fjr_fmu.cosim.results`).

- Initialisation: every FMU gets setupExperiment, enters initialisation
  mode, gets the chosen parameter set, then values are passed along the
  connections (value = factor * source + offset) until no input changes.
- Gauss-Seidel steps the FMUs one after the other, each seeing the outputs
  its sources have just produced. The order is a topological order of the
  direct-feedthrough graph (B after A when an input of B fed by A reaches an
  output of B directly, per B's ModelStructure); where that leaves freedom,
  as in the robot loop where no output depends directly on an input, the
  order in which the SSD lists the components. A cycle of direct
  feedthrough is an algebraic loop: an error naming the components.
- Jacobi steps all FMUs on the values of the previous communication point.
- Time t_k = t0 + k h from the integer k, never by addition. With
  ``time_base="nanoseconds"`` it is computed as libcosim does: integer
  nanoseconds converted to seconds, t_k = (t0_ns + k h_ns) / 1e9, and each
  doStep gets h_k = t_k+1 - t_k (equal to h within a few ulps). Jacobi on
  that time base reproduces libcosim's runs of the same SSP.
"""

from __future__ import annotations

import math
import shutil
from ctypes import c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from .rules import check_connections, feedthrough
from .ssp_read import EXTRACT_LIMIT, SSPError, SystemConfig, extract

ALGORITHMS = ("gauss-seidel", "jacobi")
TIME_BASES = ("float", "nanoseconds")
DEFAULT_STEP = 1e-3
SETTLE_ROUNDS = 50
ROWS_PER_BLOCK = 500      # rows recorded between two hand-overs to the observer
FMI2_INTEGER = (-2 ** 31, 2 ** 31 - 1)     # fmi2Integer is a C int


class MasterError(RuntimeError):
    """A failed run; ``time`` and ``component`` say where."""

    def __init__(self, message: str, component: str | None = None, time: float | None = None):
        super().__init__(message)
        self.component, self.time = component, time


@dataclass
class Slave:
    """One FMU instance and what the master needs to know of it."""

    name: str
    md: object
    fmu: object
    folder: str
    variables: dict[str, object]
    logs: list[tuple[int, str]] = field(default_factory=list)
    fatal: bool = False      # after fmi2Fatal no function of it may be called (FMI 2.0)
    direct: set[str] | None = None                     # feedthrough(), once
    by_vr: dict = field(default_factory=dict)         # (type, value reference) -> variable

    def last_error(self) -> str:
        errors = [m for s, m in self.logs if s >= 2]
        return errors[-1] if errors else (self.logs[-1][1] if self.logs else "no message")

    def feedthrough(self) -> set[str]:
        """Inputs that some output depends on directly."""
        if self.direct is None:
            self.direct = feedthrough(self.md)
        return self.direct


def callbacks_logging_to(logs: list) -> object:
    """fmi2CallbackFunctions of one instance, its log messages appended to
    ``logs`` as (status, message). Each instance gets its own struct: fmpy's
    default struct is shared by all instances of a process. Messages come
    as the FMU formats them (pythonfmu passes them whole; printf arguments
    of other FMUs are not expanded)."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    def log(env, instance, status, category, message):
        logs.append((status, message.decode(errors="replace") if isinstance(message, bytes) else str(message)))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return callbacks


def _instantiate(name: str, path, limit: float = EXTRACT_LIMIT) -> Slave:
    import tempfile
    from pathlib import Path

    if not path.is_file():
        raise SSPError(f"component {name!r}: FMU {path.name} is missing from the system")
    folder = tempfile.mkdtemp(prefix="fjr_fmu_")
    try:
        return _load(name, path, Path(folder), limit)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def _load(name: str, path, folder, limit: float = EXTRACT_LIMIT) -> Slave:
    """The FMU ``path`` unpacked into ``folder`` (at most ``limit`` bytes),
    read and instantiated."""
    from fmpy import platform, read_model_description, supported_platforms
    from fmpy.fmi2 import FMU2Slave
    try:
        extract(path, folder, limit)
        md = read_model_description(str(folder), validate=True)
        platforms = supported_platforms(str(folder))
    except SSPError as e:
        raise SSPError(f"component {name!r}: {e}") from None
    except Exception as e:
        raise SSPError(f"component {name!r}: {path.name} is not a usable FMU: {e}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SSPError(f"component {name!r}: {path.name} is FMI {md.fmiVersion} "
                       f"{'co-simulation' if md.coSimulation else 'model exchange only'}; "
                       f"the master runs FMI 2.0 co-simulation FMUs")
    if platform not in platforms:
        raise SSPError(f"component {name!r}: {path.name} has binaries for "
                       f"{', '.join(platforms) or 'no platform'} only; this machine is {platform}")
    slave = Slave(name, md, None, str(folder), {v.name: v for v in md.modelVariables},
                  by_vr={(v.type, v.valueReference): v for v in reversed(md.modelVariables)})
    try:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=callbacks_logging_to(slave.logs), loggingOn=True)
    except Exception as e:
        raise SSPError(f"component {name!r}: {path.name} cannot be loaded on this machine: {e}") from None
    slave.fmu = fmu          # fmu.callbacks keeps the struct (and its logger) alive
    return slave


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
    slice that holds its source values (see Execution._plan_transfers), or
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
        from fmpy.fmi1 import FMICallException
        raise FMICallException(function=name, status=status)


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


class Execution:
    """One run of a system: build with the configuration, then :meth:`run`."""

    def __init__(self, config: SystemConfig, parameter_set: str | None = None,
                 step_size: float | None = None, stop_time: float | None = None,
                 algorithm: str = "gauss-seidel", record: tuple[str, ...] = (),
                 warn: Callable[[str], None] = lambda message: None, time_base: str = "float",
                 overrides: dict[str, str] | None = None, extract_limit: float = EXTRACT_LIMIT):
        if algorithm not in ALGORITHMS:
            raise MasterError(f"unknown algorithm {algorithm!r}; choose {', '.join(ALGORITHMS)}")
        if time_base not in TIME_BASES:
            raise MasterError(f"unknown time base {time_base!r}; choose {', '.join(TIME_BASES)}")
        self.config, self.algorithm, self.time_base = config, algorithm, time_base
        self.h = step_size if step_size is not None else config.step_size
        if self.h is None:
            warn(f"the system gives no step size; using {DEFAULT_STEP:g} s")
            self.h = DEFAULT_STEP
        stop = stop_time if stop_time is not None else config.stop_time
        if stop is None:
            raise MasterError("the system gives no stop time: pass --stop-time")
        self.t0 = config.start_time
        self.steps = _step_count(self.t0, stop, self.h)
        self.stop = stop
        self.parameter_set = parameter_set
        self.slaves: list[Slave] = []
        try:
            if not config.components:
                raise SSPError("the system has no components: nothing to run")
            for name, comp in config.components.items():
                self.slaves.append(_instantiate(name, comp.source, extract_limit))
            self.index = {s.name: i for i, s in enumerate(self.slaves)}
            self.links = self._links()
            self.parameters = self._parameters(parameter_set)
            self._override(overrides or {})
            self.recorded = self._recorded(record)
            self.order = self._order() if algorithm == "gauss-seidel" else list(range(len(self.slaves)))
            self._plan_transfers()
        except BaseException:
            self.close()
            raise

    # --- set-up ---------------------------------------------------------------

    def _links(self) -> list[Link]:
        """The connections, checked by the rules (fjr_fmu.cosim.rules)."""
        resolved, problems = check_connections(
            self.config, {s.name: s.variables for s in self.slaves},
            {s.name: s.feedthrough() for s in self.slaves})
        if problems:
            raise SSPError(problems[0])
        return [Link(self.index[c.start_element], src.valueReference, self.index[c.end_element],
                     dst.valueReference, src.type, c.factor, c.offset, src.name, dst.name)
                for c, src, dst in resolved]

    def _parameters(self, name: str | None) -> list[dict[str, tuple[str, object]]]:
        """For each slave: the values of the chosen parameter set."""
        known = self.config.parameter_set_names()
        if name is not None and name not in known:
            raise SSPError(f"unknown parameter set {name!r}; the system has "
                           f"{', '.join(known) or 'none'}")
        chosen = []
        for slave in self.slaves:
            sets = self.config.components[slave.name].parameter_sets
            if name is None:
                values = sets[0].values if sets else {}
            else:
                values = next((s.values for s in sets if s.name == name), {})
            for var, (kind, value) in values.items():
                if var not in slave.variables:
                    raise SSPError(f"parameter set {name or 'default'}: component {slave.name!r} "
                                   f"has no variable {var!r}")
                _checked(kind, value, f"parameter set {name or 'default'}: {slave.name}.{var} = {value}")
            chosen.append(dict(values))
        return chosen

    def _override(self, overrides: dict[str, str]) -> None:
        """``component.variable`` = text, on top of the parameter set: the
        text is read as the FMU variable's type."""
        for item, text in overrides.items():
            comp, _, name = item.partition(".")
            if comp not in self.index or name not in self.slaves[self.index[comp]].variables:
                raise SSPError(f"cannot set {item!r}: no such component.variable")
            var = self.slaves[self.index[comp]].variables[name]
            if var.causality not in ("parameter", "input"):
                raise SSPError(f"cannot set {item!r}: it is an {var.causality}, not a parameter or input")
            self.parameters[self.index[comp]][name] = (var.type, _typed(var.type, text, item))

    def _recorded(self, extra) -> list[list[str]]:
        """Per slave, the variables to record: every connected output plus ``extra``."""
        names = [{} for _ in self.slaves]                # dicts: ordered sets
        for link in self.links:
            if link.type != "String":                  # the results hold numbers
                names[link.source][link.source_name] = None
        for item in extra:
            comp, _, var = item.partition(".")
            if comp not in self.index or var not in self.slaves[self.index[comp]].variables:
                raise SSPError(f"cannot record {item!r}: no such component.variable")
            if self.slaves[self.index[comp]].variables[var].type == "String":
                raise SSPError(f"cannot record {item!r}: a String, and the results hold numbers")
            names[self.index[comp]][var] = None
        return [list(n) for n in names]

    def _order(self) -> list[int]:
        """Gauss-Seidel order (see the module doc): Kahn's algorithm, the
        ready slave listed first in the SSD going first."""
        import heapq
        n = len(self.slaves)
        waits = [set() for _ in range(n)]                 # i must step after these
        for link in self.links:
            if link.source != link.target and \
                    link.target_name in self.slaves[link.target].feedthrough():
                waits[link.target].add(link.source)
        feeds = [[] for _ in range(n)]
        for i, sources in enumerate(waits):
            for source in sources:
                feeds[source].append(i)
        count = [len(w) for w in waits]
        ready = [i for i in range(n) if not count[i]]
        heapq.heapify(ready)
        order = []
        while ready:
            i = heapq.heappop(ready)
            order.append(i)
            for j in feeds[i]:
                count[j] -= 1
                if not count[j]:
                    heapq.heappush(ready, j)
        if len(order) < n:
            done = set(order)
            loop = [self.slaves[i].name for i in range(n) if i not in done]
            raise MasterError("algebraic loop: " + " -> ".join(loop) + " feed each other "
                              "through outputs that depend directly on their inputs")
        return order

    def _plan_transfers(self) -> None:
        """Batch the Real traffic (see :class:`RealPort`). After a slave
        steps, one fmi2GetReal reads everything taken from it into its
        slice of one value buffer: for each slave it feeds, the sources of
        those inputs in a run of their own (a value that feeds two slaves
        is read twice), then what is only recorded. Before a slave steps,
        one fmi2SetReal per source sets its inputs straight from that run.
        Other types go one by one, and what is recorded of them is read
        with its own call (:class:`OtherReads`) into the buffer after the
        Reals."""
        n = len(self.slaves)
        read_vrs: list[list[int]] = [[] for _ in range(n)]
        grouped: dict[tuple[int, int], list[Link]] = {}      # (target, source) -> Real links
        for k in self.links:
            if k.type == "Real":
                grouped.setdefault((k.target, k.source), []).append(k)
        runs = [[] for _ in range(n)]         # target -> [(source, first slot in its reads, links)]
        for (target, source), links in sorted(grouped.items()):
            runs[target].append((source, len(read_vrs[source]), links))
            read_vrs[source] += [k.source_vr for k in links]
        others = [[] for _ in range(n)]       # (type, vr) of what is recorded of other types
        record = []
        for i, names in enumerate(self.recorded):
            slot = {}
            for p, vr in enumerate(read_vrs[i]):
                slot.setdefault(vr, p)
            for name in names:
                var = self.slaves[i].variables[name]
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
        self.values = np.zeros(start[-1])
        self.record_index = np.array([start[i] + (p if p is not None else len(read_vrs[i]) + q)
                                      for i, p, q in record], dtype=np.intp)
        feeds = [[Feed([k.target_vr for k in links], start[source] + first,
                       start[source] + first + len(links), np.array([k.factor for k in links]),
                       np.array([k.offset for k in links])) for source, first, links in runs[i]]
                 for i in range(n)]
        self.ports = [RealPort(s.fmu, read_vrs[i], self.values, start[i], feeds[i])
                      for i, s in enumerate(self.slaves)]
        self.other_reads = [OtherReads(s.fmu, others[i], self.values[start[i] + len(read_vrs[i]):
                                                                     start[i + 1]])
                            if others[i] else None for i, s in enumerate(self.slaves)]
        self.other_links = [[] for _ in range(n)]
        for link in self.links:
            if link.type != "Real":
                self.other_links[link.target].append(link)

    def _read(self, i: int, t: float) -> None:
        """Read slave i's values at communication point t into the buffer."""
        port = self.ports[i]
        try:
            port.read()
            if self.other_reads[i] is not None:
                self.other_reads[i].read()
        except Exception as e:
            self._failed(self.slaves[i], "reading outputs", t, e)
        if not port.finite():
            self._not_finite(i, t)

    def _not_finite(self, i: int, t: float) -> None:
        """A NaN or infinity from an FMU that did not report it: the run
        stops at the first step that produced one."""
        slave, port = self.slaves[i], self.ports[i]
        bad = [f"{slave.by_vr['Real', vr].name} = {v}" for vr, v in zip(port.read_vrs, port.view)
               if not math.isfinite(v)]
        raise MasterError(f"{slave.name}: {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''} "
                          f"at t = {t:.9g} s is not finite: the system diverged", slave.name, t)

    def _feed(self, i: int, t: float) -> None:
        """Set slave i's inputs for the step from t."""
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

    def _call(self, slave: Slave, what: str, t: float, fn, *args):
        """``fn(*args)``, its failure a MasterError. The per-step calls
        (_feed, _do_step, _read) spell the try out themselves: at nine calls
        a step this extra layer cost about a tenth of a step."""
        try:
            return fn(*args)
        except Exception as e:
            self._failed(slave, what, t, e)

    def _failed(self, slave: Slave, what: str, t: float, e: Exception):
        """Raise the MasterError for an FMU call that failed with ``e``."""
        if isinstance(e, MasterError):
            raise e
        slave.fatal = slave.fatal or getattr(e, "status", None) == 4
        raise MasterError(f"{slave.name}: {what} failed at t = {t:.9g} s: {slave.last_error()} "
                          f"({e})", slave.name, t) from None

    def _get(self, slave_index: int, vrs, kind="Real"):
        fmu = self.slaves[slave_index].fmu
        if kind == "String":
            return [v.decode(errors="replace") for v in fmu.getString(vrs)]
        return {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[kind](vrs)

    def _transfer(self, links: list[Link], t: float) -> bool:
        """Pass values along ``links``; whether any target changed (a NaN
        that stays NaN is no change: the FMU's own checks report it)."""
        changed = False
        for link in links:
            value = self._get(link.source, [link.source_vr], link.type)[0]
            if link.type == "Real":
                value = link.factor * value + link.offset
            old = self._get(link.target, [link.target_vr], link.type)[0]
            if old != value and not (link.type == "Real" and math.isnan(old) and math.isnan(value)):
                changed = True
            self._set(link, value, transformed=True)
        return changed

    def initialise(self) -> None:
        t = self.t0
        for slave, values in zip(self.slaves, self.parameters):
            self._call(slave, "setupExperiment", t, slave.fmu.setupExperiment, None, t, self.stop)
            self._call(slave, "enterInitializationMode", t, slave.fmu.enterInitializationMode)
            for name, (_, value) in values.items():
                var = slave.variables[name]
                setter = {"Real": slave.fmu.setReal, "Integer": slave.fmu.setInteger,
                          "Boolean": slave.fmu.setBoolean, "String": slave.fmu.setString}[var.type]
                self._call(slave, f"setting {name}", t, setter, [var.valueReference], [value])
        for _ in range(SETTLE_ROUNDS):
            if not self._call(self.slaves[0], "initial value transfer", t, self._transfer, self.links, t):
                break
        else:
            raise MasterError(f"initial values did not settle in {SETTLE_ROUNDS} rounds")
        # Every slave gets to finish: one with bad parameters may feed the
        # others junk start values, and they fail too; all are reported.
        failures = []
        for slave in self.slaves:
            try:
                self._call(slave, "exitInitializationMode", t, slave.fmu.exitInitializationMode)
            except MasterError as e:
                failures.append(e)
        if failures:
            raise MasterError("; ".join(map(str, failures)), failures[0].component, t)
        for i in range(len(self.slaves)):
            self._read(i, t)

    def _record(self, row: np.ndarray, k: int) -> None:
        """time, then the recorded variables, at communication point k."""
        row[0] = self.time(k)
        np.take(self.values, self.record_index, out=row[1:])

    def step(self, k: int) -> None:
        """One communication step from t_k."""
        t, t1 = self.time(k), self.time(k + 1)
        h = self.h if self.time_base == "float" else t1 - t
        if self.algorithm == "jacobi":          # every feed from the values at t_k
            for i in self.order:
                self._feed(i, t)
            for i in self.order:
                self._do_step(i, t, h)
            for i in self.order:
                self._read(i, t1)
            return
        for i in self.order:
            self._feed(i, t)
            self._do_step(i, t, h)
            self._read(i, t1)

    def _set(self, link: Link, value, transformed: bool = False) -> None:
        fmu = self.slaves[link.target].fmu
        if link.type == "Real":
            fmu.setReal([link.target_vr], [value if transformed else link.factor * value + link.offset])
        else:
            {"Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
             "String": fmu.setString}[link.type]([link.target_vr], [value])

    def _do_step(self, i: int, t: float, h: float) -> None:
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
        ``stop_requested`` is asked between steps (never inside an FMU call,
        where an exception would reach the FMU's own Python code): when it
        says yes, the run ends with KeyboardInterrupt."""
        self.initialise()
        block = np.empty((ROWS_PER_BLOCK, 1 + len(self.record_index)))
        self._record(block[0], 0)
        n = k = 1
        try:
            for k in range(self.steps):
                if stop_requested():
                    raise KeyboardInterrupt
                self.step(k)
                if n == ROWS_PER_BLOCK:
                    observer.rows(block)
                    n = 0
                self._record(block[n], k + 1)
                n += 1
                if progress:
                    progress(k + 1, self.steps)
        except KeyboardInterrupt:
            if k == 0:           # stopped before the first step: no rows, no results file
                n = 0
            raise
        finally:
            observer.rows(block[:n])

    def reset(self, overrides: dict[str, str] | None = None) -> None:
        """Make the system fresh for another :meth:`run` with other
        ``overrides`` on the same parameter set: fmi2Reset of every
        instance, nothing extracted or instantiated again."""
        for slave in self.slaves:
            slave.logs.clear()
            self._call(slave, "reset", self.t0, slave.fmu.reset)
        self.parameters = self._parameters(self.parameter_set)
        self._override(overrides or {})

    def close(self) -> None:
        for slave in self.slaves:
            if slave.fatal:           # may not be called again; its folder can go
                shutil.rmtree(slave.folder, ignore_errors=True)
                continue
            try:
                slave.fmu.terminate()
            except Exception:
                pass
            try:
                slave.fmu.freeInstance()
            except Exception:
                pass
            shutil.rmtree(slave.folder, ignore_errors=True)
        self.slaves = []


def _typed(kind: str, text: str, item: str):
    try:
        value = float(text) if kind == "Real" else int(text) if kind == "Integer" else None
    except ValueError:
        raise SSPError(f"cannot set {item!r} to {text!r}: not a {kind} value") from None
    if value is not None:
        return _checked(kind, value, f"cannot set {item!r} to {text}")
    if kind == "Boolean":
        if text.lower() not in ("true", "false", "1", "0"):
            raise SSPError(f"cannot set {item!r} to {text!r}: not a Boolean (true or false)")
        return text.lower() in ("true", "1")
    return text


def _checked(kind: str, value, what: str):
    """``value`` if a variable of type ``kind`` can hold it: an Integer
    within what an fmi2Integer (a C int) holds; else an SSPError starting
    with ``what``. (Whether a Real may be infinite is the FMU's to say: an
    FMU of ours refuses it when it is set, naming the parameter.)"""
    lo, hi = FMI2_INTEGER
    if kind == "Integer" and not lo <= value <= hi:
        raise SSPError(f"{what}: outside fmi2Integer's range [{lo}, {hi}]")
    return value


def _step_count(t0: float, stop: float, h: float) -> int:
    if not (h > 0 and math.isfinite(h)):
        raise MasterError(f"step size {h!r} s: must be a positive number")
    if not math.isfinite(stop):
        raise MasterError(f"stop time {stop!r} s: must be a finite number of seconds")
    if not stop > t0:
        raise MasterError(f"stop time {stop!r} s must be after the start time {t0!r} s")
    if not (stop - t0) / h < 2 ** 53:
        raise MasterError(f"stop time {stop!r} s is too far: {(stop - t0) / h:.3g} steps of {h!r} s "
                          f"(at most 2^53, what a double counts exactly)")
    n = round((stop - t0) / h)
    if n < 1 or abs(n * h - (stop - t0)) > 1e-9 * h:
        raise MasterError(f"step size {h!r} s does not divide the run from {t0!r} s to {stop!r} s")
    return n
