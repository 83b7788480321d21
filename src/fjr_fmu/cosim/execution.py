"""The execution of an SSP 1.0 system of FMI 2.0 co-simulation FMUs at
fixed communication steps (libcosim's execution role): it owns the
instances, the parameters, the integer step counter and the run.

Roles, after libcosim: :mod:`fjr_fmu.cosim.ssp_read` turns the SSP into a
plain configuration; :mod:`fjr_fmu.cosim.rules` checks its connections;
:mod:`fjr_fmu.cosim.fmu` loads each FMU; :mod:`fjr_fmu.cosim.transfer`
plans how values move; :mod:`fjr_fmu.cosim.algorithm` steps them
(Gauss-Seidel or Jacobi); an observer records (:mod:`fjr_fmu.cosim.results`).

- Initialisation: every FMU gets setupExperiment, enters initialisation
  mode, gets the chosen parameter set (all its component's bindings in
  the variant read, in order: SSP 1.0), then values are passed along the
  connections (value = factor * source + offset) until no input changes,
  the sources in the order the start values flow (each FMU's
  InitialUnknowns, :func:`~fjr_fmu.cosim.algorithm.start_links`): in a
  loop like the robot's, one round carries them and a second finds no
  change, and each FMU computes its start outputs once.
- Time t_k = t0 + k h from the integer k, never by addition. With
  ``time_base="nanoseconds"`` it is computed as libcosim does: integer
  nanoseconds converted to seconds, t_k = (t0_ns + k h_ns) / 1e9, and each
  doStep gets h_k = t_k+1 - t_k (equal to h within a few ulps). Jacobi on
  that time base reproduces libcosim's runs of the same SSP.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .algorithm import ALGORITHMS, start_links
from .compiled import PHASES, compiled_steps
from .errors import MasterError, did_you_mean
from .fmu import EXTRACT_LIMIT, Slave, instantiate
from .fmu import enabled as cache_enabled, untrusted as cache_untrusted
from .rules import check_connections
from .ssp_config import SystemConfig, UnknownName
from .ssp_read import SSPError
from .transfer import Link, call_error, described, plan
from .values import checked, step_count, typed

TIME_BASES = ("float", "nanoseconds")
LOOPS = ("compiled", "python")
DEFAULT_STEP = 1e-3
SETTLE_ROUNDS = 50
ROWS_PER_BLOCK = 500      # rows recorded between two hand-overs to the observer
CALL_SECONDS = 0.02       # the loop comes back to Python about this often (signals, progress)


@dataclass
class Position:
    """Where a run is: communication steps done, rows in the recording block."""

    k: int
    rows: int
    current: int = -1    # the slave whose call runs now (master.h's fjr_stop_t.current)


class Execution:
    """One run of a system: build with the configuration, then :meth:`run`."""

    def __init__(self, config: SystemConfig, parameter_set: str | None = None,
                 step_size: float | None = None, stop_time: float | None = None,
                 algorithm: str = "gauss-seidel", record: tuple[str, ...] = (),
                 warn: Callable[[str], None] = lambda message: None, time_base: str = "float",
                 overrides: dict[str, str] | None = None, extract_limit: float = EXTRACT_LIMIT,
                 loop: str = "compiled", cache: bool | None = None):
        if algorithm not in ALGORITHMS:
            raise MasterError(f"unknown algorithm {algorithm!r}; choose {', '.join(ALGORITHMS)}")
        if time_base not in TIME_BASES:
            raise MasterError(f"unknown time base {time_base!r}; choose {', '.join(TIME_BASES)}")
        if loop not in LOOPS:
            raise MasterError(f"unknown loop {loop!r}; choose {', '.join(LOOPS)}")
        self.config, self.algorithm, self.time_base = config, algorithm, time_base
        self.at, self.block = Position(0, 0), np.empty((0, 0))     # where run() is
        self.compiled = None
        self.h = step_size if step_size is not None else config.step_size
        if self.h is None:
            warn(f"the system gives no step size; using {DEFAULT_STEP:g} s")
            self.h = DEFAULT_STEP
        stop = stop_time if stop_time is not None else config.stop_time
        if stop is None:
            raise MasterError("the system gives no stop time: pass --stop-time")
        self.t0 = config.start_time
        self.steps = step_count(self.t0, stop, self.h)
        self.stop = stop
        self.parameter_set = parameter_set
        self.slaves: list[Slave] = []
        try:
            if not config.components:
                raise SSPError("the system has no components: nothing to run")
            cache = cache_enabled() if cache is None else cache   # None: unless FJR_NO_CACHE
            if cache and (why := cache_untrusted()):
                warn(f"the cache of unpacked FMUs is not used: {why}")
                cache = False
            for name, comp in config.components.items():
                self.slaves.append(instantiate(name, comp.source, extract_limit, cache))
            self.index = {s.name: i for i, s in enumerate(self.slaves)}
            self.links = self._links()
            self.parameters = self._parameters(parameter_set)
            if config.merges(parameter_set):
                for message in config.binding_conflicts():
                    warn(message)
            self._override(overrides or {})
            self.recorded = self._recorded(record)
            self.coupling = ALGORITHMS[algorithm](self.slaves, self.links)
            self.start_links = start_links(self.slaves, self.links)
            transfers = plan(self.slaves, self.links, self.recorded)
            (self.values, self.record_index, self.ports, self.other_reads,
             self.other_links) = transfers
            # the fixed-step loop in C where it can serve this plan (cosim/compiled.py)
            self.compiled = compiled_steps(
                transfers, self.order, algorithm == "jacobi", time_base, self.t0,
                self.h) if loop == "compiled" else None
            self.at = self.compiled.stop if self.compiled is not None else _position()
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
        """For each slave: the values of the chosen parameter set (the
        variant read, by the SSP 1.0 rule; see SystemConfig.parameters)."""
        given = self.config.parameters(name)
        chosen = []
        for slave in self.slaves:
            values = given[slave.name]
            for var, (kind, value) in values.items():
                if var not in slave.variables:
                    raise SSPError(f"parameter set {name or 'default'}: component {slave.name!r} "
                                   f"has no variable {var!r}")
                checked(kind, value, f"parameter set {name or 'default'}: {slave.name}.{var} = {value}")
            chosen.append(dict(values))
        return chosen

    def _override(self, overrides: dict[str, str]) -> None:
        """``component.variable`` = text, on top of the parameter set: the
        text is read as the FMU variable's type."""
        for item, text in overrides.items():
            comp, _, name = item.partition(".")
            if comp not in self.index or name not in self.slaves[self.index[comp]].variables:
                raise UnknownName(f"cannot set {item!r}: no such component.variable"
                                  + did_you_mean(item, self.variable_names()))
            var = self.slaves[self.index[comp]].variables[name]
            if var.causality not in ("parameter", "input"):
                raise SSPError(f"cannot set {item!r}: it is an {var.causality}, not a parameter or input")
            self.parameters[self.index[comp]][name] = (var.type, typed(var.type, text, item))

    def variable_names(self) -> list[str]:
        """Every ``component.variable`` of the system's FMUs."""
        return [f"{s.name}.{v}" for s in self.slaves for v in s.variables]

    def _recorded(self, extra) -> list[list[str]]:
        """Per slave, the variables to record: every connected output plus ``extra``."""
        names = [{} for _ in self.slaves]                # dicts: ordered sets
        for link in self.links:
            if link.type != "String":                  # the results hold numbers
                names[link.source][link.source_name] = None
        for item in extra:
            comp, _, var = item.partition(".")
            if comp not in self.index or var not in self.slaves[self.index[comp]].variables:
                raise UnknownName(f"cannot record {item!r}: no such component.variable"
                                  + did_you_mean(item, self.variable_names()))
            if self.slaves[self.index[comp]].variables[var].type == "String":
                raise SSPError(f"cannot record {item!r}: a String, and the results hold numbers")
            names[self.index[comp]][var] = None
        return [list(n) for n in names]

    @property
    def order(self) -> list[int]:
        """The order the slaves step in."""
        return self.coupling.order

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

    def _not_finite(self, i: int, t: float) -> None:
        """A NaN or infinity from an FMU that did not report it: the run
        stops at the first step that produced one."""
        slave, port = self.slaves[i], self.ports[i]
        bad = [f"{slave.by_vr['Real', vr].name} = {v}" for vr, v in zip(port.read_vrs, port.view)
               if not math.isfinite(v)]
        raise MasterError(f"{slave.name}: {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''} "
                          f"at t = {t:.9g} s is not finite: the system diverged", slave.name, t)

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

    def _call(self, slave: Slave, what: str, t: float, fn, *args):
        """``fn(*args)``, its failure a MasterError. The per-step calls
        (feed, do_step, read) spell the try out themselves: at nine calls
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
                          f"({described(e)})", slave.name, t) from None

    def _get(self, slave_index: int, vrs, kind="Real"):
        fmu = self.slaves[slave_index].fmu
        if kind == "String":
            return [v.decode(errors="replace") for v in fmu.getString(vrs)]
        return {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[kind](vrs)

    def _transfer(self, links: list[Link], t: float) -> bool:
        """Pass values along ``links``, one get per source and type and one
        get and set per target (an FMU in initialisation mode may compute
        its outputs anew at every read); whether any target changed (a NaN
        that stays NaN is no change: the FMU's own checks report it)."""
        changed = False
        for (source, kind), group in _grouped(links, lambda k: (k.source, k.type)):
            got = self._get(source, [k.source_vr for k in group], kind)
            if kind == "Real":
                got = [k.factor * v + k.offset for k, v in zip(group, got)]
            sent = dict(zip(map(id, group), got))
            for target, into in _grouped(group, lambda k: k.target):
                values = [sent[id(k)] for k in into]
                old = self._get(target, [k.target_vr for k in into], kind)
                changed = changed or any(
                    a != b and not (kind == "Real" and math.isnan(a) and math.isnan(b))
                    for a, b in zip(old, values))
                self._setter(target, kind)([k.target_vr for k in into], values)
        return changed

    def _setter(self, i: int, kind: str):
        fmu = self.slaves[i].fmu
        return {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                "String": fmu.setString}[kind]

    def _set_parameters(self, slave: Slave, values: dict, t: float) -> None:
        """The parameter set's values, one call per type; where one fails,
        one by one, so the error names the parameter."""
        i = self.index[slave.name]
        for kind, names in _grouped(values, lambda name: slave.variables[name].type):
            vrs = [slave.variables[n].valueReference for n in names]
            try:
                self._setter(i, kind)(vrs, [values[n][1] for n in names])
            except Exception:
                for name, vr in zip(names, vrs):
                    self._call(slave, f"setting {name}", t, self._setter(i, kind), [vr],
                               [values[name][1]])
                raise

    def initialise(self) -> None:
        t = self.t0
        for slave, values in zip(self.slaves, self.parameters):
            self._call(slave, "setupExperiment", t, slave.fmu.setupExperiment, None, t, self.stop)
            self._call(slave, "enterInitializationMode", t, slave.fmu.enterInitializationMode)
            self._call(slave, "setting parameters", t, self._set_parameters, slave, values, t)
        for _ in range(SETTLE_ROUNDS):
            if not self._call(self.slaves[0], "initial value transfer", t, self._transfer,
                              self.start_links, t):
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
            self.read(i, t)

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

    def _compiled_failed(self):
        """The MasterError the Python loop raises for the call the compiled
        loop stopped at (master.h's fjr_stop_t)."""
        stop = self.compiled.stop
        i = self.compiled.order[stop.slave]
        what, after_step, name = PHASES[stop.phase]
        t = self.time(stop.k + after_step)
        if what is None:
            self._not_finite(i, t)
        name = name or self.other_reads[i].calls[stop.call][0]
        self._failed(self.slaves[i], what, t, call_error(name, stop.status))

    def reset(self, overrides: dict[str, str] | None = None, fresh: list | None = None) -> None:
        """Make the system fresh for another :meth:`run` with other
        ``overrides`` on the same parameter set: fmi2Reset of every
        instance, nothing extracted or instantiated again; or, for an
        instance ``fresh`` holds a state of (fmi2GetFMUstate as instantiated),
        fmi2SetFMUstate of it: the same fresh instance, where pythonfmu's
        reset builds the Python object anew (2 ms for the three)."""
        for slave, state in zip(self.slaves, fresh or [None] * len(self.slaves)):
            slave.logs.clear()
            if state is None:
                self._call(slave, "reset", self.t0, slave.fmu.reset)
            else:
                self._call(slave, "restoring its fresh state", self.t0, slave.fmu.setFMUstate, state)
        self.parameters = self._parameters(self.parameter_set)
        self._override(overrides or {})

    def close(self) -> None:
        for slave in self.slaves:
            if slave.fatal:           # may not be called again; its folder is given up
                slave.give_back_folder(reusable=False)
                continue
            try:
                slave.fmu.terminate()
            except Exception:
                pass
            try:
                slave.fmu.freeInstance()
            except Exception:
                slave.give_back_folder(reusable=False)
                continue
            slave.give_back_folder(reusable=True)
        self.slaves = []


def _position():
    """Where a run of the Python loop is: master.h's fjr_stop_t where the
    library is (fjr_fmu.app.guard reads it from C), else a Position."""
    from ..native import kernels, layout
    return layout.struct("fjr_stop_t")() if kernels() is not None else Position(0, 0)


def _grouped(items, key) -> list[tuple[object, list]]:
    """``items`` grouped by ``key``, groups and items in their first order."""
    groups: dict = {}
    for item in items:
        groups.setdefault(key(item), []).append(item)
    return list(groups.items())
