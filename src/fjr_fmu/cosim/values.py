"""Values as the master reads them: text typed as an FMU variable's type,
an fmi2Integer's range, and the fixed-step count of a run."""

from __future__ import annotations

import math

from .errors import MasterError
from .ssp_read import SSPError

FMI2_INTEGER = (-2 ** 31, 2 ** 31 - 1)     # fmi2Integer is a C int


def typed(kind: str, text: str, item: str):
    try:
        value = float(text) if kind == "Real" else int(text) if kind == "Integer" else None
    except ValueError:
        raise SSPError(f"cannot set {item!r} to {text!r}: not a {kind} value") from None
    if value is not None:
        return checked(kind, value, f"cannot set {item!r} to {text}")
    if kind == "Boolean":
        if text.lower() not in ("true", "false", "1", "0"):
            raise SSPError(f"cannot set {item!r} to {text!r}: not a Boolean (true or false)")
        return text.lower() in ("true", "1")
    return text


def checked(kind: str, value, what: str):
    """``value`` if a variable of type ``kind`` can hold it: an Integer
    within what an fmi2Integer (a C int) holds; else an SSPError starting
    with ``what``. (Whether a Real may be infinite is the FMU's to say: an
    FMU of ours refuses it when it is set, naming the parameter.)"""
    lo, hi = FMI2_INTEGER
    if kind == "Integer" and not lo <= value <= hi:
        raise SSPError(f"{what}: outside fmi2Integer's range [{lo}, {hi}]")
    return value


def step_count(t0: float, stop: float, h: float) -> int:
    if not (h > 0 and math.isfinite(h)):
        raise MasterError(f"step size {h!r} s: must be a positive number")
    if not math.isfinite(stop):
        raise MasterError(f"stop time {stop!r} s: must be a finite number of seconds")
    if not stop > t0:
        raise MasterError(f"stop time {stop!r} s must be after the start time {t0!r} s")
    if not (stop - t0) / h < 2 ** 53:
        raise MasterError(f"stop time {stop!r} s is too far: {(stop - t0) / h:.3g} steps of {h!r} s "
                          f"(at most 2^53, what a double counts exactly)")
    n = round((stop - t0) / h)
    if n < 1 or abs(n * h - (stop - t0)) > 1e-9 * h:
        raise MasterError(f"step size {h!r} s does not divide the run from {t0!r} s to {stop!r} s")
    return n


def parse_overrides(items: list[str]) -> dict[str, str]:
    """``--set COMPONENT.VARIABLE=VALUE`` items: the texts by name (each
    read as its variable's type later, by :func:`typed`)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or "." not in name or not value:
            raise ValueError(f"--set {item!r}: expected COMPONENT.VARIABLE=VALUE")
        out[name.strip()] = value.strip()
    return out
