"""Serialised states whose bytes are all right (name, version, GUID,
types, shapes, SHA-256) but whose values are not (issue 23, item 1): every
value a step takes as a count, an index or a flag, at -1, 0, its bounds,
one past them, 1e9 and NaN. Each is refused at fmi2DeSerializeFMUstate
with fmi2Error and a message naming the field, or, within its bounds,
taken and stepped from. The noise cursor and generator words: test_noise.py;
the standalone C flavour: test_standalone.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_fmu.fmu import build, state
from fjr_fmu.native import layout

NAN = math.nan
STARTED = layout.slots("fjr_controller_state_t")["started"]
FLAG_VALUES = [(-1.0, False), (0.0, True), (1.0, True), (2.0, False), (0.5, False), (1e9, False),
               (NAN, False)]
# (FMU, field, index in an array field or None, [(value, whether it is taken)])
CASES = [
    # the state is taken after one step (k = 1, held = 0)
    ("FjrPlant", "k", None, [(-1, False), (0, True), (10 ** 9, True)]),
    ("FjrPlant", "held", None, [(-1, False), (0, True), (1, True), (2, False), (10 ** 9, False)]),
    ("FjrController", "values.status", None, [(-1, False), (0, True), (4, True), (5, False),
                                              (10 ** 9, False)]),
    ("FjrEstimator", "h", None, [(NAN, False), (-1e-3, False), (0.0, False), (1e-3, True)]),
    ("FjrEstimator", "t0", None, [(NAN, False), (math.inf, False), (0.0, True)]),
    ("FjrPlant", "values.integration.substeps", None,
     [(-1, False), (0, False), (1, True), (10000, True), (10001, False), (10 ** 9, False)]),
    ("FjrPlant", "model.contact", 0, FLAG_VALUES),
    ("FjrPlant", "model.plant.kernel_buffers.contact", 0, FLAG_VALUES),
    ("FjrController", "model.kernel.state", STARTED, FLAG_VALUES),
]


def after_one_step(identifier: str):
    cls = build.slave_classes()[identifier]
    inst = cls(instance_name="hostile", resources=None)
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    assert inst.do_step(0.0, 1e-3)
    return cls, inst


@pytest.mark.parametrize("identifier, field, index, values", CASES,
                         ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_a_value_out_of_its_bounds_is_refused_naming_the_field(identifier, field, index, values):
    cls, inst = after_one_step(identifier)
    snapshot = inst._get_fmu_state()
    good = cls._fmu_state_to_bytes(snapshot)
    fields = {n: v for n, (_, v) in state.decode(good, identifier, snapshot["guid"]).items()}
    for value, taken in values:
        changed = value
        if index is not None:
            changed = fields[field].copy()
            changed.ravel()[index] = value
        serialized = cls._fmu_state_from_bytes(
            state.encode(identifier, snapshot["guid"], {**fields, field: changed}))
        inst.log_queue.clear()
        inst._set_fmu_state(serialized)
        if not taken:
            assert inst.values["status"] == 3, (field, value)
            assert f"field {field}" in inst.log_queue[-1].msg or \
                f"{field.removeprefix('values.')} = " in inst.log_queue[-1].msg, \
                (field, value, inst.log_queue[-1].msg)
            assert serialized.snapshot is None
            continue
        assert inst.values["status"] == 0, (field, value, [m.msg for m in inst.log_queue])
        inst._set_fmu_state(serialized)            # restored (fmi2SetFMUstate)
        # within its bounds the state steps on; a k that is not where the
        # host is fails that step with fmi2Error, as any wrong time does
        stepped = inst.do_step(inst.t0 + inst.k * 1e-3, 1e-3)
        assert stepped or "unexpected communication point" in inst.log_queue[-1].msg, (field, value)
    serialized = cls._fmu_state_from_bytes(good)                  # and the instance goes on
    inst._set_fmu_state(serialized)            # checked (fmi2DeSerializeFMUstate), then
    inst._set_fmu_state(serialized)            # restored (fmi2SetFMUstate), as the shim does
    assert inst.values["status"] == 0 and inst.do_step(1e-3, 1e-3)
