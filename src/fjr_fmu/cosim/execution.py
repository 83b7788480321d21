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

:class:`Execution` is in three modules: here the set-up (instances,
connections, parameters, what is recorded, the transfer plan), the
initialisation, the FMU calls and the error of a failed one (component,
call, time), ``reset`` and ``close``; :mod:`fjr_fmu.cosim.initial_values`
the values the initialisation sets and passes;
:mod:`fjr_fmu.cosim.stepping` the stepping loop (t_k = t0 + k h, the
compiled loop or the Python one, the recorded blocks).
"""

from __future__ import annotations

import math
import re
from typing import Callable

import numpy as np

from .algorithm import ALGORITHMS, start_links
from .compiled import PHASES, compiled_steps
from .errors import MasterError, SSPError, did_you_mean
from .fmu import EXTRACT_LIMIT, Slave, instantiate
from .fmu import enabled as cache_enabled, untrusted as cache_untrusted
from .initial_values import InitialValues
from .rules import check_connections
from .ssp_config import SystemConfig, UnknownName
from .stepping import Position, Stepping
from .transfer import Link, call_error, described, plan
from .values import checked, step_count, typed

TIME_BASES = ("float", "nanoseconds")
LOOPS = ("compiled", "python")
DEFAULT_STEP = 1e-3
SETTLE_ROUNDS = 50


class Execution(InitialValues, Stepping):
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

    # --- the FMU calls, and the error of one that failed --------------------------

    def _not_finite(self, i: int, t: float) -> None:
        """A NaN or infinity from an FMU that did not report it: the run
        stops at the first step that produced one."""
        slave, port = self.slaves[i], self.ports[i]
        bad = [f"{slave.by_vr['Real', vr].name} = {v}" for vr, v in zip(port.read_vrs, port.view)
               if not math.isfinite(v)]
        raise MasterError(f"{slave.name}: {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''} "
                          f"is not finite: the system diverged {_where('reading outputs', t)}",
                          slave.name, t)

    def _call(self, slave: Slave, what: str, t: float, fn, *args):
        """``fn(*args)``, its failure a MasterError. The per-step calls
        (feed, do_step, read) spell the try out themselves: at nine calls
        a step this extra layer cost about a tenth of a step."""
        try:
            return fn(*args)
        except Exception as e:
            self._failed(slave, what, t, e)

    def _failed(self, slave: Slave, what: str, t: float, e: Exception):
        """Raise the MasterError for an FMU call that failed with ``e``: one
        line, "<component>: <why> (at <what>, t = <t> s)"."""
        if isinstance(e, MasterError):
            raise e
        raise MasterError(f"{slave.name}: {_why(slave, e)} {_where(what, t)}", slave.name,
                          t) from None

    def _get(self, slave_index: int, vrs, kind="Real"):
        fmu = self.slaves[slave_index].fmu
        if kind == "String":
            return [v.decode(errors="replace") for v in fmu.getString(vrs)]
        return {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[kind](vrs)

    def _setter(self, i: int, kind: str):
        fmu = self.slaves[i].fmu
        return {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                "String": fmu.setString}[kind]

    def initialise(self) -> None:
        t = self.t0
        for slave, values in zip(self.slaves, self.parameters):
            self._call(slave, "setupExperiment", t, slave.fmu.setupExperiment, None, t, self.stop)
            self._call(slave, "enterInitializationMode", t, slave.fmu.enterInitializationMode)
            self._call(slave, "setting parameters", t, self._set_parameters, slave, values, t)
        for _ in range(SETTLE_ROUNDS):
            if not self._transfer(self.start_links, t):
                break
        else:
            raise MasterError(f"initial values did not settle in {SETTLE_ROUNDS} rounds")
        # Every slave gets to finish: one with bad parameters may feed the
        # others junk start values, and they fail too; all are reported.
        failures = []
        for slave in self.slaves:
            try:
                slave.fmu.exitInitializationMode()
            except Exception as e:
                failures.append((slave.name, _why(slave, e)))
        if failures:
            raise MasterError("; ".join(f"{name}: {why}" for name, why in failures)
                              + f" {_where('initialisation', t)}", failures[0][0], t)
        for i in range(len(self.slaves)):
            self.read(i, t)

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


# What the fjr FMUs' logged errors begin with after "<instance>: " (fmi.Component._guard,
# native/instance.c fjr_fail: "<instance>: <what> failed: <message>") where the
# master's own words (see _where) say the same: the phase, and a step's time
_SAID_BY_THE_MASTER = re.compile(r"(initialisation|setting variables|reading variables"
                                 r"|step at t = \S+ s) failed: ")


def _why(slave: Slave, e: Exception) -> str:
    """Why an FMU call failed with ``e``: what the FMU logged last (without
    its instance name and the phase the master names), the status it
    returned only where it logged nothing (or the status is no failure an
    FMU explains: fmi2Pending, no fmi2Status); an error of another kind (a
    call fmpy refused) in its own words. After fmi2Fatal ``slave.fatal``."""
    from fmpy.fmi1 import FMICallException
    if not isinstance(e, FMICallException):
        return described(e) or type(e).__name__
    slave.fatal = slave.fatal or e.status == 4
    logged = slave.last_error().removeprefix(f"{slave.name}: ") if slave.logs else ""
    if said := _SAID_BY_THE_MASTER.match(logged):
        logged = logged[said.end():]
    if logged and e.status in (2, 3, 4):          # fmi2Discard, fmi2Error, fmi2Fatal
        return logged
    return described(e) + (f"; it logged: {logged}" if logged else " and logged nothing")


def _where(what: str, t: float) -> str:
    """The phase and time of a failure, as every failure's line ends."""
    return f"(at {what}, t = {t:.9g} s)"


def _position():
    """Where a run of the Python loop is: master.h's fjr_stop_t where the
    library is (fjr_fmu.app.guard reads it from C), else a Position."""
    from ..native import kernels, layout
    return layout.struct("fjr_stop_t")() if kernels() is not None else Position(0, 0)
