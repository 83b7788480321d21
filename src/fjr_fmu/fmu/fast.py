"""The FMUs' fast path, the Python side (fast.h has the rules once).

The Real values of an instance live in one array by value reference
(:class:`~fjr_fmu.fmu.values.Values`). While the instance is *ready*, its C
shim serves fmi2GetReal, fmi2SetReal of inputs and fmi2DoStep itself, from
that array, through the compiled step (native/fast.c, ``fjr_fast_step``),
without entering Python; the shim drops *ready* before it forwards any
other call. The compiled step declines, untouched, every step it cannot
take exactly as the Python would (the first sample, a new block of noise,
a bad input or communication point) and every step that fails (a refused
sample, a plant that diverged or chatters: the Python names the failure),
and Python takes it and arms the path again. Python stays the authority.

Here: the hand-over of an instance's ``fjr_fast_t`` to the shim that is
instantiating it (:func:`hand_over`), and :class:`FastPath`, the part of
the slave that arms the path after each step Python took. The component
says which compiled step it is and gives its arrays by name
(``fast_arrays``); its FMU variables are mapped onto the step's inputs and
outputs by name (kernels.h's ``_in_t``, ``_out_t``).
"""

from __future__ import annotations

import ctypes
import sys
import threading

import numpy as np
from pythonfmu.enums import Fmi2Status

from .. import native
from ..native import layout

# fast.h's components: the _args_t of the arrays each one's step works on,
# and the _in_t, _out_t of its FMU variables (kernels.h)
FAST_STEPS = {
    "FJR_PLANT": ("fjr_plant_args_t", "fjr_plant_in_t", "fjr_plant_out_t"),
    "FJR_LQE": ("fjr_lqe_args_t", "fjr_estimator_in_t", "fjr_estimator_out_t"),
    "FJR_TRANSFORM": ("fjr_transform_args_t", "fjr_estimator_in_t", "fjr_estimator_out_t"),
    "FJR_CONTROLLER": ("fjr_controller_args_t", "fjr_controller_in_t", "fjr_controller_out_t"),
}
HANDED = "_fjr_fast"          # sys._fjr_fast: thread id -> address of an fjr_fast_t


def hand_over(fast) -> bool:
    """Leave ``fast`` for the shim that is instantiating this instance, on
    this thread: the shim takes it from ``sys._fjr_fast`` under the
    thread's id right after pythonfmu's constructor returns, whichever copy
    of the binary the host loaded. False where there is no shim (another
    platform): every call then goes to Python."""
    if not native.LINUX64:
        return False
    sys.__dict__.setdefault(HANDED, {})[threading.get_native_id()] = ctypes.addressof(fast)
    return True


def taken(fast) -> bool:
    """Whether a shim took ``fast`` (it is no longer waiting in sys)."""
    return ctypes.addressof(fast) not in sys.__dict__.get(HANDED, {}).values()


class FastPath:
    """The fast path of a slave (:class:`~fjr_fmu.fmu.fmi.Component`)."""

    def fast_arrays(self) -> tuple[str, dict] | None:
        """(fast.h's component constant, the arrays of its _args_t by name)
        for fjr_fast_step, or None: every step then runs in Python."""
        return None

    k = property(lambda self: self.fast.k, lambda self, k: setattr(self.fast, "k", k),
                 doc="steps done (shared with the compiled step)")

    @staticmethod
    def kind_code(name: str) -> int:
        """fast.h's code of a kind of variable (FJR_REAL_INPUT ...)."""
        return layout.header().enums[name]

    def _fast_init(self, kinds: list[int]) -> None:
        self.fast = layout.struct("fjr_fast_t")(n_vars=len(kinds))
        self._fast_keep = {"kind": np.array(kinds, dtype=np.int8)}
        self.fast.kind = self._fast_keep["kind"].ctypes.data
        self._attached = hand_over(self.fast)

    def _arm(self) -> None:
        """After a step Python took: let the shim take the next ones in C,
        where a shim took this instance's fjr_fast_t and the compiled
        kernels are in use."""
        if self._attached and not taken(self.fast):
            self._attached = False         # said once: the host bypassed the shim
            self.log(f"{self.instance_name}: every step runs in Python (tens of us a step): "
                     f"the FMU's C shim did not instantiate it (a host that loads "
                     f"binaries/linux64/*_pythonfmu.so directly?)", Fmi2Status.warning)
        lib = native.kernels() if self._attached else None
        plan = self.fast_arrays() if lib is not None else None
        if plan is None:
            return
        component, arrays = plan
        args, inputs, outputs = FAST_STEPS[component]
        f, keep = self.fast, self._fast_keep
        if keep.get("component") != component:     # the step's variables, by name (kernels.h)
            for end, struct, declared in (("in", inputs, self.inputs), ("out", outputs, self.outputs)):
                names = list(layout.slots(struct))
                if sorted(names) != sorted(v.name for v in declared):
                    raise RuntimeError(f"{struct} of kernels.h does not name this FMU's "
                                       f"{end}puts: {', '.join(names)}")
                keep[end] = np.array([self.values.vr[n] for n in names], dtype=np.intc)
            f.in_vr, f.out_vr = keep["in"].ctypes.data, keep["out"].ctypes.data
            f.n_in, f.n_out, keep["component"] = len(keep["in"]), len(keep["out"]), component
        keep["args"] = layout.pointers(args, arrays)
        keep["arrays"] = arrays, self.values.reals        # alive while the C holds them
        f.args = ctypes.addressof(keep["args"])
        f.reals = self.values.reals.ctypes.data
        f.component, f.t0, f.h = layout.header().enums[component], self.t0, self.h
        f.step = ctypes.cast(lib.fjr_fast_step, ctypes.c_void_p).value
        f.ready = 1
