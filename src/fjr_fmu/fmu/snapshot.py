"""An FMU instance's state: saved and restored (fmi2GetFMUstate,
fmi2SetFMUstate) as a deep copy, serialised in the documented binary
format of :mod:`fjr_fmu.fmu.state` (never pickle), and checked field by
field against the instance before a host gets a handle to it."""

from __future__ import annotations

import copy
import functools
import math
import uuid

import numpy as np

from . import state

TOP = __package__.partition(".")[0]      # fjr_fmu, or fjr_fmu_<hash> inside an FMU


def guid(identifier: str, digest: str) -> str:
    """The modelDescription GUID of FMU ``identifier`` built from sources
    with hash ``digest`` (build.source_hash)."""
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"fjr-cosim/{identifier}/{digest}")


@functools.lru_cache(maxsize=None)
def own_guid(identifier: str) -> str:
    """The GUID of the FMU this code runs in: its package copy is named
    fjr_fmu_<source hash>; from a source checkout, the hash of the sources."""
    digest = TOP.rpartition("_")[2] if TOP != "fjr_fmu" else None
    if digest is None:
        from .build import source_hash
        digest = source_hash()
    return guid(identifier, digest)


class Serialized:
    """What fmi2DeSerializeFMUstate gives the host: the bytes, checked by
    the instance (``snapshot`` then holds the state) before the shim hands
    the handle out. pythonfmu calls the class, not the instance, to make
    it, so making it cannot fail."""

    def __init__(self, data: bytes):
        self.data, self.snapshot = bytes(data), None


class Snapshots:
    """The state part of a slave (:class:`~fjr_fmu.fmu.fmi.Component`)."""

    def _get_fmu_state(self):
        return copy.deepcopy({"fmu": type(self).__name__, "guid": own_guid(type(self).__name__),
                              "values": self.values, "t0": self.t0, "k": self.k, "h": self.h,
                              "held": self.held, "model": self.model})

    def _set_fmu_state(self, snapshot):
        """Restore a state; a Serialized one not yet checked is only checked
        (the shim asks right after fmi2DeSerializeFMUstate)."""
        if isinstance(snapshot, Serialized) and snapshot.snapshot is None:
            self._guard("reading a serialised FMU state", self._check_serialized, snapshot)
        else:
            self._guard("restoring an FMU state", self._restore, snapshot)

    def _restore(self, snapshot):
        if isinstance(snapshot, Serialized):
            snapshot = snapshot.snapshot
        if not isinstance(snapshot, dict) or snapshot.get("fmu") != type(self).__name__:
            raise state.StateError("not a state of this FMU")
        self.fast.ready = 0
        snapshot = copy.deepcopy(snapshot)
        self.values, self.t0, self.k = snapshot["values"], snapshot["t0"], snapshot["k"]
        self.h, self.held, self.model = snapshot["h"], snapshot["held"], snapshot["model"]

    @staticmethod
    def _fmu_state_to_bytes(snapshot) -> bytes:
        if isinstance(snapshot, Serialized):
            return snapshot.data
        values = snapshot["values"]
        items = {"t0": snapshot["t0"], "k": snapshot["k"], "h": snapshot["h"],
                 "held": snapshot["held"], "values.reals": values.reals}
        items.update({f"values.{name}": v for name, v in values.other.items()})
        items["initialised"] = snapshot["model"] is not None
        if snapshot["model"] is not None:
            items.update({name: leaf[0] for name, leaf in
                          state.leaves(snapshot["model"], "model", {}).items()})
        return state.encode(snapshot["fmu"], snapshot["guid"], items)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return Serialized(data)

    def _check_serialized(self, serialized: Serialized) -> None:
        """Decode and check every field against this instance; the state
        it describes goes into ``serialized.snapshot``."""
        identifier = type(self).__name__
        fields = state.decode(serialized.data, identifier, own_guid(identifier))
        values = copy.deepcopy(self.values)
        expect = {"t0": (float,), "k": (int,), "h": (float, type(None)), "held": (int,),
                  "initialised": (bool,), "values.reals": (np.ndarray,)}
        expect.update({f"values.{n}": (type(v),) for n, v in values.other.items()})
        for name, types in expect.items():
            if name not in fields:
                raise state.StateError(f"field {name} is missing")
            value = fields[name][1]
            if type(value) not in types:
                raise state.StateError(f"field {name} is a {type(value).__name__}, "
                                       f"expected {' or '.join(t.__name__ for t in types)}")
        _check_counters({name: value for name, (_, value) in fields.items()})
        reals = fields["values.reals"][1]
        if reals.shape != values.reals.shape:
            raise state.StateError(f"field values.reals has shape {reals.shape}, "
                                   f"expected {values.reals.shape}")
        values.reals[:] = reals
        values.other.update({n: fields[f"values.{n}"][1] for n in values.other})
        unknown = [n for n in fields if n not in expect and not n.startswith("model.")]
        if unknown:
            raise state.StateError(f"unexpected fields {unknown[:3]}")
        model = None
        if fields["initialised"][1]:
            model = self.build({g: cls(**{n: values[q] for n, q in zip(names, qualified)})
                                for g, (cls, names, qualified) in self._fields.items()})
        state.apply(model, fields)
        serialized.snapshot = {"fmu": identifier, "guid": own_guid(identifier), "values": values,
                               "t0": fields["t0"][1], "k": fields["k"][1], "h": fields["h"][1],
                               "held": fields["held"][1], "model": model}


def _check_counters(fields: dict) -> None:
    """StateError unless the instance's own counters are ones it can go on
    from: k steps done (k >= 0), held of them held (0 <= held <= k), the
    status an fmi2Status (0 - 4), t0 finite and h positive (or not yet
    set). The model's own fields are checked by state.apply."""
    k, held, t0, h = fields["k"], fields["held"], fields["t0"], fields["h"]
    if k < 0:
        raise state.StateError(f"field k = {k}: the steps done cannot be negative")
    if not 0 <= held <= k:
        raise state.StateError(f"field held = {held}: the steps held are in [0, k = {k}]")
    if not math.isfinite(t0):
        raise state.StateError(f"field t0 = {t0!r} is not a finite time")
    if h is not None and not (math.isfinite(h) and h > 0):
        raise state.StateError(f"field h = {h!r} is not a positive step size")
    status = fields.get("values.status", 0)
    if not 0 <= status <= 4:
        raise state.StateError(f"field values.status = {status}: an fmi2Status is 0 - 4")
