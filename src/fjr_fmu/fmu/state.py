"""Serialised FMU state: a documented binary format, never pickle.

A host hands fmi2DeSerializeFMUstate any bytes it likes; unpickling them
would run code in its process. The format instead holds plain fields only
(docs/guarantees.md, "Serialised FMU state"), all little-endian:

    magic    8 bytes  b"FJRSTATE"
    version  u16      FORMAT_VERSION
    fmu      text     the FMU's model identifier (FjrPlant, ...)
    guid     text     its modelDescription GUID
    count    u32      number of fields, then each field:
        name text, type u8, value:
            1 float   f64
            2 int     i64
            3 bool    u8 (0 or 1)
            4 none    (nothing)
            5 text    text
            6 array   u8 ndim (<= 4), u32 per dimension, f64 per element
            (7 was format version 1's numpy generator state, as JSON: the
            noise generator is an array now, model.sensors.draws.rng)
    checksum 32 bytes SHA-256 of everything before it
    (text = u32 byte length, then UTF-8)

:func:`leaves` walks a component's maths objects into named fields (the
layer adds the values and the step counter); :func:`apply` writes decoded
fields back into a freshly built twin after checking that every name,
type and shape is the one the twin has, and lets each part of the model
check what it holds (``check_state``). Any mismatch is a StateError.
"""

from __future__ import annotations

import functools
import hashlib
import struct

import numpy as np

from .. import native
from ..model.parameters import Validated

MAGIC = b"FJRSTATE"
FORMAT_VERSION = 2            # 2: the noise generator is an array (1 had type 7, rng)
_FLOAT, _INT, _BOOL, _NONE, _TEXT, _ARRAY = range(1, 7)
_RETIRED_RNG = 7
_TYPE_NAMES = {_FLOAT: "float", _INT: "int", _BOOL: "bool", _NONE: "none", _TEXT: "text",
               _ARRAY: "array"}
MAX_NDIM = 4
# float fields a compiled step takes as a flag (plant.c's int contact: C's
# conversion of a NaN or a huge double to int is undefined behaviour)
FLAGS = ("model.contact", "model.plant.kernel_buffers.contact")


class StateError(ValueError):
    """A serialised state this FMU instance cannot take; says why."""


# --- fields of a state -----------------------------------------------------------

def _type_of(value) -> int:
    if isinstance(value, bool):
        return _BOOL
    if isinstance(value, int):
        return _INT
    if isinstance(value, float):
        return _FLOAT
    if value is None:
        return _NONE
    if isinstance(value, str):
        return _TEXT
    if isinstance(value, np.ndarray) and value.dtype == np.float64:
        return _ARRAY
    raise StateError(f"cannot serialise a {type(value).__name__}")


def leaves(obj, prefix: str, out: dict) -> dict:
    """Named leaves of a maths object, name -> (value, write(value)): float
    arrays (written in place, so the addresses the kernels hold stay
    valid), kernel buffers by array name, scalars.
    Parameter dataclasses, tuples and lists (directions) and the kernels'
    packed parameters (``params``) are rebuilt from the parameters, so they
    are not state; the addresses of kernel buffers belong to the process."""
    if isinstance(obj, native.Buffers):
        for name, a in obj.arrays.items():
            if name != "params":                   # the parameters packed: rebuilt with them
                out[f"{prefix}.{name}"] = (a, lambda v, a=a: np.copyto(a, v))
        return out
    items = obj.items() if isinstance(obj, dict) else _attributes(obj).items()
    for key, value in items:
        name = f"{prefix}.{key}"
        if isinstance(value, (Validated, tuple, list)):
            continue
        if isinstance(value, (dict, native.Buffers)) or (
                hasattr(value, "__dict__") and not isinstance(value, np.ndarray)):
            leaves(value, name, out)
        elif isinstance(value, np.ndarray):
            out[name] = (value, lambda v, a=value: np.copyto(a, v))
        else:
            _type_of(value)                        # a leaf we can write, or StateError
            write = (lambda v, o=obj, k=key: o.__setitem__(k, v)) if isinstance(obj, dict) \
                else (lambda v, o=obj, k=key: setattr(o, k, v))
            out[name] = (value, write)
    return out


def _attributes(obj) -> dict:
    """An object's attributes, cached properties made (so a twin fresh
    from its parameters has the same fields as one that has run)."""
    for klass in type(obj).__mro__:
        for key, attr in vars(klass).items():
            if isinstance(attr, functools.cached_property):
                getattr(obj, key)
    return vars(obj)


def apply(model, decoded: dict[str, tuple[int, object]]) -> None:
    """Write the decoded ``model.*`` fields into ``model``, a twin freshly
    built from the same parameters: names, types and shapes must match."""
    targets = leaves(model, "model", {}) if model is not None else {}
    names = [n for n in decoded if n.startswith("model.")]
    missing, extra = sorted(set(targets) - set(names)), sorted(set(names) - set(targets))
    if missing or extra:
        raise StateError(f"fields do not match this FMU's state: missing {missing[:3]}, "
                         f"unexpected {extra[:3]}")
    for name in names:
        kind, value = decoded[name]
        current, write = targets[name]
        want = _type_of(current)
        if kind != want:
            raise StateError(f"field {name} is {_TYPE_NAMES[kind]}, expected {_TYPE_NAMES[want]}")
        if kind == _ARRAY and value.shape != current.shape:
            raise StateError(f"field {name} has shape {value.shape}, expected {current.shape}")
        write(value)
    for name in FLAGS:
        if name in targets:
            check_flags(name, targets[name][0])
    _check_parts(model)


def check_flags(name: str, values) -> None:
    """StateError unless every one of ``values`` (field ``name``) is 0 or 1."""
    for value in np.ravel(values).tolist():
        if value not in (0.0, 1.0):
            raise StateError(f"field {name} holds {value!r}: a flag must be 0 or 1")


def _check_parts(model) -> None:
    """Each part of the model that can check what it now holds does
    (Sensors: the noise generator's words and cursor); its ValueError is a
    StateError."""
    parts = model.values() if isinstance(model, dict) else [model]
    for part in parts:
        check = getattr(part, "check_state", None)
        if callable(check):
            try:
                check()
            except ValueError as e:
                raise StateError(str(e)) from None


# --- bytes ---------------------------------------------------------------------

def _text(s: str) -> bytes:
    b = s.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def _encode_value(value) -> bytes:
    kind = _type_of(value)
    head = struct.pack("<B", kind)
    if kind == _FLOAT:
        return head + struct.pack("<d", value)
    if kind == _INT:
        return head + struct.pack("<q", value)
    if kind == _BOOL:
        return head + struct.pack("<B", int(value))
    if kind == _NONE:
        return head
    if kind == _TEXT:
        return head + _text(value)
    if value.ndim > MAX_NDIM:
        raise StateError(f"cannot serialise an array of {value.ndim} dimensions")
    return (head + struct.pack(f"<B{value.ndim}I", value.ndim, *value.shape)
            + np.ascontiguousarray(value, dtype="<f8").tobytes())


def encode(fmu: str, guid: str, items: dict) -> bytes:
    body = [MAGIC, struct.pack("<H", FORMAT_VERSION), _text(fmu), _text(guid),
            struct.pack("<I", len(items))]
    for name, value in items.items():
        body += [_text(name), _encode_value(value)]
    data = b"".join(body)
    return data + hashlib.sha256(data).digest()


class _Reader:
    def __init__(self, data: bytes):
        self.data, self.at = data, 0

    def take(self, n: int, what: str) -> bytes:
        if n < 0 or self.at + n > len(self.data):
            raise StateError(f"truncated: {what} needs {n} bytes at offset {self.at}, "
                             f"{len(self.data) - self.at} left")
        chunk = self.data[self.at:self.at + n]
        self.at += n
        return chunk

    def unpack(self, fmt: str, what: str):
        return struct.unpack(fmt, self.take(struct.calcsize(fmt), what))

    def text(self, what: str) -> str:
        (n,) = self.unpack("<I", what)
        try:
            return self.take(n, what).decode("utf-8")
        except UnicodeDecodeError:
            raise StateError(f"{what} is not UTF-8 text") from None

    def value(self, name: str):
        (kind,) = self.unpack("<B", f"the type of {name}")
        if kind == _FLOAT:
            return kind, self.unpack("<d", name)[0]
        if kind == _INT:
            return kind, self.unpack("<q", name)[0]
        if kind == _BOOL:
            (b,) = self.unpack("<B", name)
            if b > 1:
                raise StateError(f"field {name}: a bool must be 0 or 1, not {b}")
            return kind, bool(b)
        if kind == _NONE:
            return kind, None
        if kind == _TEXT:
            return kind, self.text(name)
        if kind == _RETIRED_RNG:
            raise StateError(f"field {name}: type 7 (a numpy generator's state) belongs to "
                             f"format version 1; the noise generator is an array since version 2")
        if kind == _ARRAY:
            (ndim,) = self.unpack("<B", name)
            if ndim > MAX_NDIM:
                raise StateError(f"field {name}: {ndim} dimensions (at most {MAX_NDIM})")
            shape = self.unpack(f"<{ndim}I", name)
            count = int(np.prod(shape, dtype=np.int64))
            raw = self.take(8 * count, name)
            return kind, np.frombuffer(raw, dtype="<f8").reshape(shape).astype(np.float64)
        raise StateError(f"field {name}: unknown type code {kind}")


def decode(data: bytes, fmu: str, guid: str) -> dict[str, tuple[int, object]]:
    """The fields of a serialised state of FMU ``fmu`` with ``guid``, by
    name: (type code, value). Everything is checked before it is used."""
    data = bytes(data)
    if len(data) < len(MAGIC) + 32 or not data.startswith(MAGIC):
        raise StateError("not an fjr-cosim FMU state (no FJRSTATE header)")
    body, checksum = data[:-32], data[-32:]
    if hashlib.sha256(body).digest() != checksum:
        raise StateError("checksum mismatch: the state is corrupt, truncated or extended")
    r = _Reader(body)
    r.take(len(MAGIC), "magic")
    (version,) = r.unpack("<H", "the format version")
    if version != FORMAT_VERSION:
        raise StateError(f"format version {version}, this FMU reads version {FORMAT_VERSION}")
    saved_fmu, saved_guid = r.text("the FMU name"), r.text("the GUID")
    if saved_fmu != fmu:
        raise StateError(f"a state of {saved_fmu}, not of {fmu}")
    if saved_guid != guid:
        raise StateError(f"a state of {fmu} with GUID {saved_guid}, this FMU has {guid}")
    (count,) = r.unpack("<I", "the field count")
    fields = {}
    for _ in range(count):
        name = r.text("a field name")
        if name in fields:
            raise StateError(f"field {name} appears twice")
        fields[name] = r.value(name)
    if r.at != len(body):
        raise StateError(f"{len(body) - r.at} bytes after the last field")
    return fields
