"""Parameters that check themselves: a dataclass field carries its symbol,
unit, meaning and allowed range (:func:`parameter`), :class:`Validated`
checks every field against it, and :class:`ParameterError` names the
parameter, the value and the range. :func:`markdown_table` makes the
parameter table of docs/scenarios-and-parameters.md from the metadata."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

INF = math.inf


class ParameterError(ValueError):
    """A parameter value outside its documented range."""


@dataclass(frozen=True)
class Range:
    """An interval of allowed values; open or closed at either end."""

    lo: float = -INF
    hi: float = INF
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, value: float) -> bool:
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def __str__(self) -> str:
        left = "(" if self.lo_open or self.lo == -INF else "["
        right = ")" if self.hi_open or self.hi == INF else "]"
        return f"{left}{_number(self.lo)}, {_number(self.hi)}{right}"


def _number(x: float) -> str:
    """A bound as printed: an integer exactly, a float in %g."""
    return str(x) if isinstance(x, int) else f"{x:g}"


POSITIVE = Range(0.0, INF, lo_open=True)
NON_NEGATIVE = Range(0.0, INF)
ANY = Range()


def parameter(default: Any, symbol: str, unit: str, doc: str,
              allowed: Range | tuple[str, ...] = ANY):
    """A dataclass field with the metadata every parameter carries.

    ``allowed`` is a :class:`Range` for numbers or a tuple of choices."""
    return field(default=default, metadata={
        "symbol": symbol, "unit": unit, "doc": doc, "allowed": allowed})


def fail(owner: str, name: str, value: Any, allowed: Any, why: str = "") -> None:
    """Raise the one error type for bad parameters, naming all a user needs."""
    reason = f": {why}" if why else ""
    raise ParameterError(
        f"{owner}.{name} = {value!r} is outside the allowed range {allowed}{reason}")


class Validated:
    """Checks every field against its metadata, then the cross-field rules."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for f in dataclasses.fields(self):
            value, allowed = getattr(self, f.name), f.metadata["allowed"]
            if isinstance(allowed, Range):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    fail(owner, f.name, value, allowed, "not a number")
                if not math.isfinite(value):
                    fail(owner, f.name, value, allowed, "not a finite number")
                if value not in allowed:
                    fail(owner, f.name, value, allowed, f.metadata["doc"])
            elif value not in allowed:
                fail(owner, f.name, value, allowed, f.metadata["doc"])
        self.check()

    def check(self) -> None:
        """Rules that involve more than one field; override where needed."""


def describe(cls) -> list[dict[str, Any]]:
    """One row per parameter of ``cls``: name, default and its metadata."""
    return [{"name": f.name, "default": f.default, **f.metadata}
            for f in dataclasses.fields(cls)]


def markdown_table(classes) -> str:
    """The parameter table of docs/scenarios-and-parameters.md, generated from the field metadata."""
    rows = ["| parameter | symbol | default | unit | allowed | meaning |",
            "|---|---|---|---|---|---|"]
    for cls in classes:
        for row in describe(cls):
            allowed = row["allowed"]
            allowed = ", ".join(allowed) if isinstance(allowed, tuple) else str(allowed)
            rows.append(f"| `{cls.__name__}.{row['name']}` | {row['symbol']} | "
                        f"{row['default']!r} | {row['unit']} | {allowed} | {row['doc']} |")
    return "\n".join(rows)
