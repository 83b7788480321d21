"""Values as the master reads them: text typed as an FMU variable's type,
an fmi2Integer's range, and the fixed-step count of a run."""

from __future__ import annotations

import math
import re

from .errors import MasterError, SSPError, UsageError

FMI2_INTEGER = (-2 ** 31, 2 ** 31 - 1)     # fmi2Integer is a C int
# The texts of a Real and an Integer in an SSV file and in FMI 2.0's XML:
# XML Schema's xs:double and xs:int, ASCII digits only (Python's float and
# int also take "1_2", "١" (an Arabic-Indic one), " 12 ", "infinity")
_REAL = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?|[+-]?INF|NaN")
_INTEGER = re.compile(r"[+-]?[0-9]+")
FORMS = {"Real": "as in an SSV file: 0.98, -1.5e-3, INF, -INF, NaN",
         "Integer": "as in an SSV file: ASCII digits, an optional sign"}


def a_value(kind: str) -> str:
    """'a Real value (as in an SSV file: ...)', 'an Integer value (...)'."""
    article = "an" if kind[:1] in "AEIOU" else "a"
    return f"{article} {kind} value" + (f" ({FORMS[kind]})" if kind in FORMS else "")


def real(text: str) -> float:
    """The double an xs:double text stands for; ValueError for any other text."""
    if not _REAL.fullmatch(text):
        raise ValueError(f"not a Real: {text!r}")
    return float(text)


def integer(text: str) -> int:
    """The integer an xs:int text stands for (its range not checked:
    :func:`checked`); ValueError for any other text."""
    if not _INTEGER.fullmatch(text):
        raise ValueError(f"not an Integer: {text!r}")
    return int(text)


def typed(kind: str, text: str, item: str):
    try:
        value = real(text) if kind == "Real" else integer(text) if kind == "Integer" else None
    except ValueError:
        raise SSPError(f"cannot set {item!r} to {text!r}: not {a_value(kind)}") from None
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
            hint = f" (--set {name.strip()}=VALUE, no spaces around '=')" if "." in name else ""
            raise UsageError(f"--set {item!r}: expected COMPONENT.VARIABLE=VALUE{hint}")
        out[name.strip()] = value            # as given: " 12 " is no number
    return out
