"""The named C interface: the structs of kernels.h, fast.h and master.h as ctypes
Structures, and the Python's values put into them by field name.

The headers are the one declaration of what C and Python share; this
module reads them (a small reader for the plain declarations they hold:
doubles, ints, arrays, pointers, nested structs, enums), so a field has one
name and one place. Filling is by name only:

- :func:`pack` lays a parameter struct out in a float array (the kernels'
  arrays are numpy arrays: they deep-copy and save with the FMU's state)
  from dataclasses, whose every field the struct must carry;
- :func:`slots` names the doubles of a struct by their FMU-style names
  (``tau[1]``, ``P_d``), to read a kernel's results or map an FMU's
  variables onto a compiled step's inputs and outputs;
- :func:`pointers` fills an ``_args_t`` with the addresses of the arrays of
  the same names, checking each array's size against what it points to.

:func:`check_sizes` holds every struct's size against the compiler's
(``fjr_sizeof`` in kernels.c); tests/test_kernels.py checks every field's
offset against the compiler's too.
"""

from __future__ import annotations

import ctypes
import dataclasses
import re
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np

HEADERS = tuple(Path(__file__).with_name(n) for n in ("fast.h", "kernels.h", "master.h"))

_SCALARS = {"double": ctypes.c_double, "int": ctypes.c_int, "long long": ctypes.c_longlong,
            "signed char": ctypes.c_byte, "void": None}


class LayoutError(RuntimeError):
    """Python and C do not agree on a struct: a field without a value, a
    value without a field, an array of the wrong size."""


class Header:
    """The structs (ctypes Structure classes, by C type name) and enum
    constants (name -> value) of C header text."""

    def __init__(self, text: str):
        text = re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.S)
        self.enums: dict[str, int] = {}
        for body in re.findall(r"\benum\s*\w*\s*\{([^}]*)\}", text):
            for value, name in enumerate(n.strip() for n in body.split(",") if n.strip()):
                self.enums[name] = value
        tags = dict(re.findall(r"typedef\s+struct\s+(\w+)\s+(\w+)\s*;", text))
        self.structs: dict[str, type] = {}
        self.pointee: dict[tuple[str, str], str] = {}   # (struct, field) -> pointed-at type
        for tag, body, name in re.findall(
                r"(?:typedef\s+)?struct\s*(\w*)\s*\{(.*?)\}\s*(\w*)\s*;", text, flags=re.S):
            name = name or tags[tag]
            self.structs[name] = type(name, (ctypes.Structure,),
                                      {"_fields_": list(self._fields(name, body))})

    def _fields(self, struct: str, body: str):
        for decl in filter(None, (d.strip() for d in body.split(";"))):
            function = re.match(r".*\(\s*\*\s*(\w+)\s*\)\s*\(", decl, flags=re.S)
            if function:                                   # a function pointer
                yield function.group(1), ctypes.c_void_p
                continue
            kind, names = re.match(r"(?:const\s+)?((?:signed\s+|long\s+)?\w+)\s+(.*)$", decl,
                                   flags=re.S).groups()
            for declarator in names.split(","):
                star, name, dims = re.match(r"\s*(\*?)\s*(\w+)\s*((?:\[\d+\]\s*)*)$",
                                            declarator).groups()
                if star:
                    self.pointee[struct, name] = kind
                    yield name, ctypes.c_void_p
                    continue
                ctype = self.structs[kind] if kind in self.structs else _SCALARS[kind]
                for n in reversed([int(d) for d in re.findall(r"\d+", dims)]):
                    ctype = ctype * n
                yield name, ctype


@lru_cache(maxsize=None)
def header() -> Header:
    return Header("\n".join(p.read_text() for p in HEADERS))


def struct(name: str) -> type:
    try:
        return header().structs[name]
    except KeyError:
        raise LayoutError(f"no struct {name} in {', '.join(p.name for p in HEADERS)}") from None


def check_sizes(lib) -> None:
    """Every struct as this module reads it has the compiler's size."""
    sizeof = lib.fjr_sizeof
    sizeof.argtypes, sizeof.restype = [ctypes.c_char_p], ctypes.c_size_t
    for name, cls in header().structs.items():
        if sizeof(name.encode()) != ctypes.sizeof(cls):
            raise LayoutError(f"{name} is {sizeof(name.encode())} bytes in the compiled "
                              f"library, {ctypes.sizeof(cls)} as read from the headers")


# --- parameter structs: float arrays filled by name ------------------------------

def pack(name: str, source=None, **values) -> np.ndarray:
    """A float array laid out as struct ``name``, each field from ``values``
    or else the attribute of that name of ``source``; a nested struct from a
    dataclass (or mapping) of its own, a choice (a string) as its enum
    constant FJR_<CHOICE>."""
    cls = struct(name)
    out = np.zeros(ctypes.sizeof(cls) // 8)
    _fill(cls, out, 0, source, values)
    return out


def _fill(cls, out, base, source, values) -> None:
    names = {n for n, _ in cls._fields_}
    if dataclasses.is_dataclass(source):
        lost = [f.name for f in dataclasses.fields(source) if f.name not in names]
        if lost:
            raise LayoutError(f"{cls.__name__} has no field for {type(source).__name__}."
                              f"{', '.join(lost)}: the compiled maths would not see it")
    for field, ctype in cls._fields_:
        at = base + getattr(cls, field).offset // 8
        value = _value(cls, field, source, values)
        if isinstance(ctype, type) and issubclass(ctype, ctypes.Structure):
            _fill(ctype, out, at, value, {})
        elif isinstance(ctype, type) and issubclass(ctype, ctypes.Array):
            array = np.asarray(value, dtype=float).ravel()
            size = ctypes.sizeof(ctype) // 8
            if array.size != size:
                raise LayoutError(f"{cls.__name__}.{field} holds {size} numbers, got {array.size}")
            out[at:at + size] = array
        elif isinstance(value, str):
            constant = f"FJR_{value.upper()}"
            if constant not in header().enums:
                raise LayoutError(f"{cls.__name__}.{field} = {value!r}: no {constant} in kernels.h")
            out[at] = header().enums[constant]
        else:
            out[at] = float(value)


def _value(cls, field, source, values):
    if field in values:
        return values[field]
    if isinstance(source, Mapping) and field in source:
        return source[field]
    if source is not None and not isinstance(source, Mapping) and hasattr(source, field):
        return getattr(source, field)
    raise LayoutError(f"no value for {cls.__name__}.{field}")


@lru_cache(maxsize=None)
def slots(name: str) -> dict[str, int]:
    """The doubles of struct ``name`` by name -> index: ``P_d``, and
    ``tau[1]``, ``tau[2]`` for an array (1-based, as FMU variables are named;
    ``x[1][2]`` for a 2-D one)."""
    cls, out = struct(name), {}
    for field, ctype in cls._fields_:
        at = getattr(cls, field).offset // 8
        shape = []
        while isinstance(ctype, type) and issubclass(ctype, ctypes.Array):
            shape.append(ctype._length_)
            ctype = ctype._type_
        if ctype is not ctypes.c_double:
            raise LayoutError(f"{name}.{field} is not made of doubles")
        for k, index in enumerate(np.ndindex(*shape)):
            out[field + "".join(f"[{i + 1}]" for i in index)] = at + k
    return out


def field(name: str, member: str) -> slice:
    """The doubles of one (possibly array) member of struct ``name``."""
    cls = struct(name)
    at = getattr(cls, member).offset // 8
    return slice(at, at + getattr(cls, member).size // 8)


# --- args structs: pointers to the Python's arrays, by name ------------------------

def pointers(name: str, arrays: Mapping):
    """A ctypes instance of struct ``name`` whose pointer fields hold the
    addresses of ``arrays`` of the same names (a nested struct from a
    mapping of its own). The arrays must outlive it."""
    cls = struct(name)
    instance = cls()
    for member, ctype in cls._fields_:
        if member not in arrays:
            raise LayoutError(f"no array for {name}.{member}")
        array = arrays[member]
        if isinstance(ctype, type) and issubclass(ctype, ctypes.Structure):
            setattr(instance, member, pointers(ctype.__name__, array))
            continue
        if array.dtype != np.float64 or not array.flags.c_contiguous:
            raise LayoutError(f"{name}.{member} needs contiguous floats")
        pointee = header().pointee.get((name, member))
        if pointee in header().structs and array.nbytes != ctypes.sizeof(struct(pointee)):
            raise LayoutError(f"{name}.{member} points at a {pointee} of "
                              f"{ctypes.sizeof(struct(pointee))} bytes, got {array.nbytes}")
        setattr(instance, member, array.ctypes.data)
    return instance


class View:
    """A float array laid out as struct ``name`` (of doubles), its members
    by name: ``view.I_f`` is a float, ``view.I_p`` the array's slice;
    assigning to a member writes the array."""

    __slots__ = ("array", "members")

    def __init__(self, name: str, array: np.ndarray):
        object.__setattr__(self, "array", array)
        object.__setattr__(self, "members", _members(name))

    def __getattr__(self, member):
        at, size, scalar = self.members[member]
        return float(self.array[at]) if scalar else self.array[at:at + size]

    def __setattr__(self, member, value):
        at, size, _ = self.members[member]
        self.array[at:at + size] = value


@lru_cache(maxsize=None)
def _members(name: str) -> dict[str, tuple[int, int, bool]]:
    """member -> (first double, how many, whether a plain double)"""
    cls = struct(name)
    return {m: (getattr(cls, m).offset // 8, getattr(cls, m).size // 8, c is ctypes.c_double)
            for m, c in cls._fields_}
