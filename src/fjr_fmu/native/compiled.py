"""The C adapters: each fills a kernel's buffers (kernels.h, by name), calls
the compiled kernels and gives back what its Python reference returns.

Only :func:`fjr_fmu.native.twin` calls them, with the loaded library
first and then the reference's own arguments; the reference each one
stands in for carries ``@native.twin("<its name>")``. The buffers belong
to the objects (``Plant.kernel_buffers``, ``ChainKF.ws``,
``Transform.kernel``, ``Controller.kernel``, ``Sensors.draws``): they are
their state too, and the shim's fast path works on the same arrays.
"""

from __future__ import annotations

import ctypes
import sys

import numpy as np

from . import layout


def _module_of(obj):
    """The module of ``obj``'s class, where the reference's result types
    live: the maths calls down into these adapters, which import none of it
    (native is the layer below the maths)."""
    return sys.modules[type(obj).__module__]


# --- plant.py ---------------------------------------------------------------------

def contact_force(lib, plant, Y, contact) -> float:
    """Plant.contact_force: fjr_plant_force."""
    b = plant.kernel_buffers
    b.Y[:] = Y
    return lib.fjr_plant_force(b.at["params"], b.at["Y"], int(contact))


def end_effector(lib, plant, Y) -> np.ndarray:
    """Plant.end_effector: fjr_plant_end_effector (the plant FMU's compiled step uses it too)."""
    b = plant.kernel_buffers
    b.Y[:] = Y
    lib.fjr_plant_end_effector(b.at["params"], b.at["Y"], b.at["X"])
    return b.X.copy()


def rk4_guard(lib, plant, Y, tau, contact, h) -> tuple[np.ndarray, float]:
    """plant.rk4_guard: fjr_plant_rk4."""
    b = plant.kernel_buffers
    b.Y[:] = Y
    b.tau[:] = tau
    g = lib.fjr_plant_rk4(b.at["params"], b.at["Y"], b.at["tau"], int(contact), h, b.at["out"])
    return b.out.copy(), g


def rest_state(lib, robot, wall, task) -> tuple[np.ndarray, bool]:
    """plant.rest_state: fjr_rest_state (setup.c)."""
    Y, contact, msg = np.zeros(8), ctypes.c_double(), ctypes.create_string_buffer(256)
    params = [layout.pack(name, source) for name, source in
              (("fjr_robot_t", robot), ("fjr_wall_t", wall), ("fjr_task_t", task))]
    if lib.fjr_rest_state(*(p.ctypes.data for p in params), Y.ctypes.data, ctypes.byref(contact),
                          msg, len(msg)):
        raise ValueError(msg.value.decode())
    return Y, bool(contact.value)


# --- sensors.py ---------------------------------------------------------------------

def seeded(lib, seed) -> np.ndarray:
    """sensors._seeded: fjr_rng_seed (the seed checked by sensors.seeded)."""
    rng = np.zeros(8)
    lib.fjr_rng_seed(rng.ctypes.data, seed)
    return rng


def draw(lib, sensors) -> None:
    """Sensors.draw: fjr_rng_normals, on the sensors' own arrays."""
    d = sensors.draws
    if lib.fjr_rng_normals(d.at["rng"], d.at["rows"], d.rows.size):
        _module_of(sensors).check_words(d.rng)          # says what is wrong with it
        raise RuntimeError(f"fjr_rng_normals refused the noise state {d.rng}")


def advance(lib, plant, state, tau, h):
    """plant.advance: fjr_plant_advance; its failure as the PlantError it names."""
    reference = _module_of(plant)
    tau = np.asarray(tau, dtype=float)
    if tau.shape != (2,):           # the C takes two numbers: the reference says what is wrong
        return reference.advance.reference(plant, state, tau, h)
    b, n = plant.kernel_buffers, ctypes.c_int()
    events, at = b.events, b.at["events"]
    while True:
        b.Y[:], b.contact[0], b.tau[:] = state.Y, state.contact, tau
        if lib.fjr_plant_advance(b.at["params"], b.at["Y"], b.at["contact"], b.at["tau"], h, at,
                                 len(events), ctypes.byref(n), None, 0):
            raise reference.PlantError(_failure(lib, b, h))
        if n.value <= len(events):
            break
        events = np.zeros((n.value, 2))   # more than the buffer holds (many sub-steps): again
        at = events.ctypes.data
    return (reference.PlantState(b.Y.copy(), bool(b.contact[0])),
            [reference.Event(t, bool(c)) for t, c in events[:n.value].tolist()] if n.value else [])


def _failure(lib, b, h) -> str:
    """What the step that just failed on the buffers b says: the same step
    again (it left them as they were), with room for its message."""
    msg = ctypes.create_string_buffer(256)
    lib.fjr_plant_advance(b.at["params"], b.at["Y"], b.at["contact"], b.at["tau"], h, None, 0,
                          None, msg, len(msg))
    return msg.value.decode()


# --- estimator.py -------------------------------------------------------------------

KF_MAX = (4, 2)       # fjr_kf_update's fixed arrays (kernels.c): n <= 4 states, p <= 2 measured


def kf_step(lib, kf, y, u) -> np.ndarray:
    """ChainKF._step: fjr_kf_update, on the filter's own arrays; a chain
    beyond the kernel's arrays steps in the Python reference."""
    ws, at = kf.ws, kf.ws.at
    if ws.x.shape[0] > KF_MAX[0] or len(y) > KF_MAX[1]:
        return type(kf)._step.reference(kf, y, u)
    ws.y[:] = y
    ws.u[:] = u
    lib.fjr_kf_update(ws.x.shape[0], len(y), ws.x.shape[1], at["A"], at["B"], at["Qd"], at["R"],
                      at["y"], at["u"], at["x"], at["P"], at["L"])
    return ws.x


def chain_matrices(lib, order, h, q_psd) -> tuple[np.ndarray, ...]:
    """estimator.chain_matrices: fjr_chain_matrices (setup.c), times q_psd."""
    A, B, Qd = np.zeros((order, order)), np.zeros((order, 1)), np.zeros((order, order))
    lib.fjr_chain_matrices(order, h, A.ctypes.data, B.ctypes.data, Qd.ctypes.data)
    return A, B, q_psd * Qd


_MEASUREMENT = {name: layout.field("fjr_measurement_t", name)      # sensors.Measurement's fields
                for name, _ in layout.struct("fjr_measurement_t")._fields_}
_X, _FD = layout.field("fjr_estimate_t", "x"), layout.field("fjr_estimate_t", "fd")


def transform(lib, estimator, y, v_prev=None):
    """Transform.update: fjr_transform."""
    b = estimator.kernel
    for name, at in _MEASUREMENT.items():
        b.y[at] = getattr(y, name)
    lib.fjr_transform(b.at["params"], b.at["y"], b.at["out"])
    return _module_of(estimator).Estimate(b.out[_X].reshape(4, 2).copy(), float(y.f),
                                            float(b.out[_FD][0]))


# --- controller.py ------------------------------------------------------------------

def controller_update(lib, controller, t, x, f, fd):
    """Controller.update: fjr_controller_update, the gains packed anew
    when they changed (the FMU's gains are tunable)."""
    b, reference = controller.kernel, _module_of(controller)
    if controller.packed_gains is not controller.gains:
        b.params[:] = controller.params()
        controller.packed_gains = controller.gains
    b.x[:] = x
    refused = lib.fjr_controller_update(b.at["params"], b.at["state"], t, b.at["x"], f, fd,
                                        b.at["out"])
    if refused:
        controller.check_finite(x, f, fd)
        raise reference.singular_error(x, layout.View("fjr_sample_t", b.out).cond)
    o, m = layout.View("fjr_sample_t", b.out), controller.E.shape[1]
    return reference.Output(o.tau.copy(), o.v.copy(), o.P_d, o.f_d, o.S_p[:m].copy(), o.S_f,
                            o.e_P[:m].copy(), o.e_f, o.P_d_dot)


def controller_held(lib, controller, t):
    """Controller.held: fjr_controller_held (arm.c)."""
    b, reference = controller.kernel, _module_of(controller)
    if controller.packed_gains is not controller.gains:
        b.params[:] = controller.params()
        controller.packed_gains = controller.gains
    out = np.zeros_like(b.out)
    lib.fjr_controller_held(b.at["params"], t, out.ctypes.data)
    o, m = layout.View("fjr_sample_t", out), controller.E.shape[1]
    return reference.Output(o.tau.copy(), o.v.copy(), o.P_d, o.f_d, o.S_p[:m].copy(), o.S_f,
                            o.e_P[:m].copy(), o.e_f, o.P_d_dot)
