"""A slave's model through a run: built at initialisation for the current
parameters, its start outputs computed from the inputs (each again only
when what it depends on changed), then advanced by the fixed
communication steps (t = t0 + k h from an integer counter checked, the
inputs checked, n samples in a step of a sampler). The part of
:class:`fjr_fmu.fmu.fmi.Component` behind its FMI calls.

Timing (engineering notes section 6): a sampled component (estimator,
controller) computes, in the step from t_k, from its inputs at t_k, and
holds the result as its output; its outputs never depend directly on its
inputs, so Gauss-Seidel in the order estimator -> controller -> plant has
no algebraic loop.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from .snapshot import TOP

MAX_SAMPLES = 10 ** 7  # a sampler's samples in one communication step, at most


class ComponentError(RuntimeError):
    """A failed FMI call; the message is what the logger shows."""


def check_own_code(package: str, resources: str | None) -> None:
    """An FMU must run the package copy it carries, not one installed on the
    host. The copy's name holds the hash of its sources, and all pythonfmu
    FMUs of a process share one sys.modules: the package in use is the
    right code exactly when the FMU carries a package of that name."""
    if resources is None:
        return
    home = Path(resources)
    if not (home / package / "__init__.py").is_file():
        carried = sorted(p.name for p in home.glob("fjr_fmu*") if p.is_dir())
        raise ComponentError(f"this FMU runs the package {package!r}, but carries "
                             f"{', '.join(carried) or 'no fjr_fmu package'} in {home}")


class Lifecycle:
    """Initialisation and steps of a slave (:class:`~fjr_fmu.fmu.fmi.Component`,
    whose FMI calls come here: exitInitializationMode and doStep, each
    through its ``_guard``, and the outputs read in initialisation mode)."""

    def _initialise(self):
        """The model and the start outputs for the current parameters and
        inputs. The model is built again only when a parameter changed
        since it was, the outputs computed again only then or when an input
        they use changed (the declaration's start_inputs): the same values
        give the same model and outputs (the plant's consume one noise draw
        per build), so what exitInitializationMode leaves does not depend
        on how often the host read the outputs before."""
        model, built, computed = self._start
        parameters = self._key(self._parameter_key)
        inputs = self._key(self._input_key)
        fresh = model is None or model is not self.model or built != parameters
        self._start = (None, None, None)             # until both succeeded
        if fresh:
            self.model = self._built(parameters)
        if fresh or computed != inputs:
            self.values.update(self.outputs_held() if self.impossible_inputs()
                               else self.outputs_at_start())
        self._start = (self.model, parameters, inputs)

    def _built(self, parameters: tuple):
        """A model as :meth:`build` makes it for the current ``parameters``
        (their key). A sweep's worker restores its instances to their state
        as instantiated before each run, so the estimator and the
        controller are asked for the same model run after run: from the
        second time on, the model is a copy of an untouched twin kept at
        that build (a deep copy of the estimator costs a third of a build,
        the controller's too), while parameters that change at every run
        (the plant's noise seed in a sweep of seeds) cost a build alone."""
        twin, built = self._pristine
        if twin is not None and built == parameters:
            return copy.deepcopy(twin)
        check_own_code(TOP, self.resources)
        self._pristine = (None, None)
        model = self.build({g: self.group(g) for g, _ in self.groups})
        self._pristine = (copy.deepcopy(model) if built == parameters else None, parameters)
        return model

    def _key_of(self, names: list[str]) -> tuple:
        """What :meth:`_key` needs to fingerprint the variables ``names``."""
        reals = [n for n in names if n in self.values.vr]
        return (np.array([self.values.vr[n] for n in reals], dtype=np.intp),
                [n for n in names if n not in self.values.vr])

    def _key(self, of: tuple) -> tuple:
        """The current values of the variables ``of`` stands for, as one
        comparable object (the Reals' bytes: cheap at every read)."""
        vrs, others = of
        return self.values.reals[vrs].tobytes(), tuple([self.values.other[n] for n in others])

    def _outputs_in_initialisation(self) -> None:
        """In initialisation mode the outputs are computed from the current
        parameters and inputs (FMI 2.0: initial = calculated), so a master
        that propagates start values (libcosim does) sees real values."""
        try:
            self._initialise()
        except Exception:
            pass         # reported by exitInitializationMode

    def _output_getter(self, name):
        """An output's getter: up to date in initialisation mode."""
        def get():
            if self.initialising:
                self._outputs_in_initialisation()
            return self.values[name]
        return get

    # --- the steps -----------------------------------------------------------

    def _step(self, t, h):
        self.fast.ready = 0
        if self.model is None:
            raise ComponentError("doStep before initialisation finished")
        n = self._samples(h)
        if self.h is None:
            self.h = h / n if self.step_size_group is None else self.values[f"{self.step_size_group}.h"]
        expected = self.t0 + self.k * self.h
        if abs(h - n * self.h) > 1e-9 * self.h or abs(t - expected) > 1e-9 * max(1.0, abs(expected)):
            raise ComponentError(f"unexpected communication point t = {t!r} s, h = {h!r} s: "
                                 f"expected t = {expected!r} s, h = {n * self.h!r} s "
                                 f"(fixed steps from t0 = {self.t0!r} s)")
        values = self.values
        if not all([math.isfinite(values[n_]) for n_ in self._input_names]):
            bad = [n_ for n_ in self._input_names if not math.isfinite(values[n_])]
            raise ComponentError(f"input {', '.join(bad)} is not finite "
                                 f"({', '.join(repr(self.values[b]) for b in bad)})")
        why = self.impossible_inputs()
        if why and self.k == 0:       # at t0 the host may not have passed every value yet: hold
            self.held += n
            self.k += n
            return
        if why:
            raise ComponentError(why)
        for i in range(n):            # n samples inside the step, the inputs held
            self.values.update(self.advance(t if i == 0 else self.t0 + self.k * self.h, h / n))
            self.k += 1
        self._arm()

    def _samples(self, h) -> int:
        """How many samples a communication step of ``h`` takes: a sampler
        takes a whole multiple n of its sample time ``sampling.h`` (n
        samples with the inputs held); others one step of any size."""
        if not self.step_size_group:
            return 1
        h_param = self.values[f"{self.step_size_group}.h"]
        n = max(1, round(h / h_param)) if math.isfinite(h) and 0 < h <= MAX_SAMPLES * h_param else 1
        if abs(h - n * h_param) > 1e-9 * h_param:
            raise ComponentError(f"step size {h!r} s differs from the sample time "
                                 f"{self.step_size_group}.h = {h_param!r} s this component was "
                                 f"designed for")
        return n

    @property
    def first_sample(self) -> bool:
        """Whether the step being taken is the first that samples."""
        return self.k == self.held
