"""The generic FMI 2.0 co-simulation layer shared by the three slaves.

It knows nothing of the robot: a slave names its component's declaration
(:class:`fjr_fmu.fmu.declaration.Declaration`: parameter groups, dataclasses
of :mod:`fjr_fmu.model.parameters` whose fields become the FMU parameters
``group.field`` with the field's default as start value, inputs, outputs,
sampling role) and implements three hooks (``build``, ``outputs_at_start``,
``advance``). This layer registers the variables, checks the communication
points (t = t0 + k h from an integer counter) and the inputs, turns every
failure into a logged error and ``status = 3`` (fmi2Error) instead of an
exception. Three parts live in modules of their own: the model built at
initialisation and advanced by the fixed steps, and the timing of a
sampled component (:mod:`fjr_fmu.fmu.lifecycle`); the fast path, where
the FMU's C shim takes the steps (:mod:`fjr_fmu.fmu.fast`); and the saved
and serialised state (:mod:`fjr_fmu.fmu.snapshot`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, ClassVar

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Integer, Real, String

from . import state
from .fast import FastPath
from .lifecycle import ComponentError, Lifecycle
from .snapshot import Snapshots
from .values import Values
from .declaration import Declaration, Var
from ..model.validated import ParameterError

STATUS = "status"      # local Integer: the fmi2Status of the last call (see shim)


def stretched(name: str, q) -> str | None:
    """Why link angles ``name`` cannot be sampled: sin q2 = 0 is a stretched
    (or folded) arm, J(q) singular; q = 0 is what an unconnected input
    holds. None if they can."""
    if math.sin(q[1]) != 0.0:
        return None
    return (f"input {name}[1], {name}[2] = {q[0]!r}, {q[1]!r} rad is a stretched arm "
            f"(J(q) singular): is {name} unconnected, or wrong?")


class Component(FastPath, Snapshots, Lifecycle, Fmi2Slave):
    """Base of the slaves: ``class FjrPlant(Component, declaration=PLANT)``
    takes its variables and roles from the declaration; the subclass
    implements the hooks."""

    declaration: ClassVar[Declaration]
    description: ClassVar[str] = ""
    groups: ClassVar[tuple[tuple[str, type], ...]] = ()
    inputs: ClassVar[tuple[Var, ...]] = ()
    outputs: ClassVar[tuple[Var, ...]] = ()
    tunable: ClassVar[tuple[str, ...]] = ()          # groups that may change while running
    step_size_group: ClassVar[str | None] = None     # group.h that fixes the step size

    def __init_subclass__(cls, declaration: Declaration | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if declaration is not None:
            cls.declaration = declaration
            for name in ("description", "groups", "inputs", "outputs", "tunable",
                         "step_size_group"):
                setattr(cls, name, getattr(declaration, name))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        variables = []                               # (name, start, causality, variability, doc)
        for group, cls in self.groups:
            default = cls()
            for f in dataclasses.fields(cls):
                variables.append((f"{group}.{f.name}", getattr(default, f.name),
                                  Fmi2Causality.parameter,
                                  Fmi2Variability.tunable if group in self.tunable else Fmi2Variability.fixed,
                                  f"{f.metadata['doc']} [{f.metadata['unit']}]"))
        for v in self.inputs:
            variables.append((v.name, v.start, Fmi2Causality.input, Fmi2Variability.continuous,
                              f"{v.doc} [{v.unit}]"))
        for v in self.outputs:
            variables.append((v.name, 0.0, Fmi2Causality.output, Fmi2Variability.continuous,
                              f"{v.doc} [{v.unit}]"))
        self.values = Values(len(variables) + 1)
        kinds = []
        for name, start, causality, variability, doc in variables:
            kinds.append(self._register(name, start, causality, variability, doc))
        self.values.add(STATUS, len(self.vars), 0, real=False)
        kinds.append(self.kind_code("FJR_INTEGER"))
        self.register_variable(Integer(STATUS, causality=Fmi2Causality.local,
                                       variability=Fmi2Variability.discrete,
                                       description="fmi2Status of the last call (0 ok, 3 error)",
                                       getter=lambda: self.values[STATUS]))
        self._parameter_key = self._key_of([v[0] for v in variables
                                            if v[2] == Fmi2Causality.parameter])
        self._input_key = self._key_of(self.declaration.start_input_names())
        self.t0, self.h, self.model = 0.0, None, None
        self._groups: dict[str, tuple] = {}
        self._fields = {}                            # group -> (class, fields, FMI names)
        for group, cls in self.groups:
            names = [f.name for f in dataclasses.fields(cls)]
            self._fields[group] = (cls, names, [f"{group}.{n}" for n in names])
        self._input_names = [v.name for v in self.inputs]
        self._real_vrs = frozenset(self.values.vr.values())
        self._output_vrs = frozenset(self.values.vr[v.name] for v in self.outputs)
        self._integer_vrs, self._boolean_vrs, self._string_vrs = (   # as the shim sees them
            frozenset(vr for vr, k in enumerate(kinds) if k == self.kind_code(name))
            for name in ("FJR_INTEGER", "FJR_BOOLEAN", "FJR_STRING"))
        self._status_vr = next(
            vr for vr, v in self.vars.items() if v.name == STATUS)
        self._fixed_vrs = frozenset(vr for vr, v in self.vars.items()
                                    if v.variability == Fmi2Variability.fixed)
        self._parameter_vrs = frozenset(vr for vr, v in self.vars.items() if vr in self._real_vrs
                                        and v.causality == Fmi2Causality.parameter)
        self.initialising = False
        self._start = (None, None, None)             # (model, parameters, inputs) of the start outputs
        self._pristine = (None, None)                # (twin of a build, its parameters): _built
        self.held = 0                                # first steps held: inputs still all 0.0
        self._fast_init(kinds)

    def _register(self, name, start, causality, variability, doc) -> int:
        """Register one variable; its kind for the shim (fast.h: fjr_fast_t.kind)."""
        kind = String if isinstance(start, str) else Integer if isinstance(start, int) \
            and not isinstance(start, bool) else Real
        self.values.add(name, len(self.vars), float(start) if kind is Real else start, kind is Real)
        if causality == Fmi2Causality.output:
            getter = self._output_getter(name)
        else:
            getter = (lambda: self.values[name])
        setter = (lambda value: self.values.__setitem__(name, value))
        self.register_variable(kind(name, causality=causality, variability=variability,
                                    description=doc, getter=getter, setter=setter))
        return self.kind_code("FJR_REAL_INPUT" if kind is Real and causality == Fmi2Causality.input
                              else {Real: "FJR_REAL", Integer: "FJR_INTEGER", String: "FJR_STRING"}[kind])

    # --- hooks --------------------------------------------------------------

    def build(self, params: dict[str, Any]) -> Any:
        """The maths objects from the parameter dataclasses (may raise)."""
        raise NotImplementedError

    def outputs_at_start(self) -> dict[str, float]:
        """Output values in initialisation mode, from the input start values.
        Where they use inputs (the declaration's start_inputs), it is
        called again on the same model when one of those changes: it must
        leave the model as built (the estimator and the controller work on
        a copy)."""
        raise NotImplementedError

    def advance(self, t: float, h: float) -> dict[str, float]:
        """One communication step from t; the outputs it leaves."""
        raise NotImplementedError

    def outputs_held(self) -> dict[str, float]:
        """Output values before the first sample, from the parameters alone
        (a sampler's hold values; by default those of outputs_at_start)."""
        return self.outputs_at_start()

    def impossible_inputs(self) -> str | None:
        """Why the inputs cannot be sampled (an unconnected input), or None."""
        return None

    # --- helpers for the hooks ----------------------------------------------

    def group(self, name: str):
        """The parameter dataclass of group ``name`` from the current values
        (built, and so validated, only when one of them changed)."""
        cls, names, qualified = self._fields[name]
        values = self.values
        key = tuple([values[n] for n in qualified])
        cached = self._groups.get(name)
        if cached is None or cached[0] != key:
            cached = self._groups[name] = (key, cls(**dict(zip(names, key))))
        return cached[1]

    def vec(self, name: str):
        return [self.values[f"{name}[1]"], self.values[f"{name}[2]"]]

    # --- FMI calls --------------------------------------------------------------

    def get_real(self, vrs):
        """pythonfmu's get_real, without a getter call per variable (in
        initialisation mode the outputs are brought up to date first, if
        any is read)."""
        if not self._readable(vrs, self._real_vrs, "Real"):
            return [math.nan] * len(vrs)
        if self.initialising and not self._output_vrs.isdisjoint(vrs):
            self._outputs_in_initialisation()
        return self.values.reals[vrs].tolist()

    def get_integer(self, vrs):
        if list(vrs) == [self._status_vr]:       # the shim's look at the last call's status
            return [self.values[STATUS]]
        return super().get_integer(vrs) if self._readable(vrs, self._integer_vrs, "Integer") \
            else [0] * len(vrs)

    def get_boolean(self, vrs):
        return super().get_boolean(vrs) if self._readable(vrs, self._boolean_vrs, "Boolean") \
            else [False] * len(vrs)

    def get_string(self, vrs):
        return super().get_string(vrs) if self._readable(vrs, self._string_vrs, "String") \
            else [""] * len(vrs)

    def _readable(self, vrs, known: frozenset, kind: str) -> bool:
        """Whether every one of ``vrs`` is a variable of type ``kind``.
        Through the shim a read that is not never gets here: the shim
        answers it with fmi2Error. Without the shim (a host that loads
        pythonfmu's library itself, as the win64 binaries are) it is an
        error logged with the references, the status variable at 3, and
        NaN (0, False, "") for the values: pythonfmu's own answer to a
        getter that raises, fmi2Fatal, left its interpreter unstable (a
        segfault in a later garbage collection). A good read leaves the
        status variable alone."""
        return known.issuperset(vrs) or \
            self._guard("reading variables", self._check_known, vrs, known, kind)

    @staticmethod
    def _check_known(vrs, known: frozenset, kind: str) -> None:
        bad = [str(vr & 0xFFFFFFFF) for vr in vrs if vr not in known]   # pythonfmu: signed
        raise ComponentError(f"no {kind} variable has the value reference "
                             f"{', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''}")

    def set_real(self, vrs, values):
        if self._settable(vrs, self._real_vrs, "Real") and \
                self._guard("setting variables", self._check_finite, vrs, values):
            self.values.reals[vrs] = values

    def set_integer(self, vrs, values):
        if self._settable(vrs, self._integer_vrs, "Integer"):
            super().set_integer(vrs, values)

    def set_string(self, vrs, values):
        if self._settable(vrs, self._string_vrs, "String"):
            super().set_string(vrs, values)

    def set_boolean(self, vrs, values):
        if self._settable(vrs, self._boolean_vrs, "Boolean"):
            super().set_boolean(vrs, values)

    def _settable(self, vrs, known: frozenset, kind: str) -> bool:
        """Whether every one of ``vrs`` is a variable of type ``kind`` that
        may be set now, else an error logged (the status variable at 3)
        naming the references or the fixed parameters. pythonfmu's own
        setters raise on another type or an unknown reference, which its
        library answers with fmi2Fatal, its interpreter left unstable (the
        host crashed at a later call), as for a read (:meth:`_readable`)."""
        return (known.issuperset(vrs)
                or self._guard("setting variables", self._check_known, vrs, known, kind)) \
            and self._guard("setting variables", self._check_settable, vrs)

    def _check_finite(self, vrs, values) -> None:
        """Every parameter is a finite number (parameters.Validated): a NaN
        or an infinity is refused when it is set, naming the parameter, not
        at initialisation after other components have computed with it."""
        if self._parameter_vrs.isdisjoint(vrs):
            return
        for vr, value in zip(vrs, values):
            if vr in self._parameter_vrs and not math.isfinite(value):
                raise ParameterError(f"{self.vars[vr].name} = {value!r}: not a finite number")

    def _check_settable(self, vrs) -> None:
        """FMI 2.0: a fixed parameter may not change once initialised (the
        maths built from it would not follow)."""
        if self.model is None or self.initialising:
            return
        fixed = [self.vars[vr].name for vr in vrs if vr in self._fixed_vrs]
        if fixed:
            tunable = ", ".join(f"{g}.*" for g in self.tunable) or "none"
            raise ComponentError(f"{', '.join(fixed)} cannot change after initialisation: "
                                 f"fixed parameters (tunable: {tunable})")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.t0 = float(start_time)
        self.values[STATUS] = int(Fmi2Status.ok)      # every call the shim checks sets it

    def enter_initialization_mode(self):
        self.fast.ready = 0
        self.initialising = True
        self.values[STATUS] = int(Fmi2Status.ok)

    def exit_initialization_mode(self):
        self.initialising = False
        self._guard("initialisation", self._initialise)

    def do_step(self, current_time, step_size, no_set_prior=None):
        return self._guard(f"step at t = {current_time!r} s", self._step, current_time, step_size)

    def _guard(self, what, fn, *args):
        """Run an FMI call; a failure is logged as an error, never raised."""
        try:
            fn(*args)
        except Exception as e:      # a bug too: fmi2Error with its message, not fmi2Fatal
            self.values[STATUS] = int(Fmi2Status.error)
            known = (ParameterError, ComponentError, state.StateError)
            kind = "" if isinstance(e, known) else f"{type(e).__name__}: "
            message = self._fmu_names(f"{self.instance_name}: {what} failed: {kind}{e}")
            self.log(message, Fmi2Status.error)
            return False
        self.values[STATUS] = int(Fmi2Status.ok)
        return True

    def _fmu_names(self, message: str) -> str:
        """A parameter error names the dataclass field (Robot.l1); the host
        knows the FMU variable (robot.l1)."""
        for group, cls in self.groups:
            message = re.sub(rf"\b{cls.__name__}\.(?=\w)", f"{group}.", message)
        return message

    # --- what the build needs -----------------------------------------------

    @classmethod
    def units(cls) -> dict[str, str]:
        """Unit of every Real variable, by name."""
        units = {f"{g}.{f.name}": f.metadata["unit"] for g, c in cls.groups
                 for f in dataclasses.fields(c)}
        units.update({v.name: v.unit for v in cls.inputs + cls.outputs})
        return {k: u for k, u in units.items() if u != "-"}
