"""The points of a sweep: ``--vary`` specs read, checked against the
system's variables, and walked as a grid or as seeded draws."""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from typing import Iterator

import numpy as np


class SpecError(ValueError):
    """A usage mistake in the sweep's options (exit code 2)."""


# --- the points -------------------------------------------------------------------

_DISTRIBUTION = re.compile(r"^(normal|uniform)\((.*)\)$")


@dataclass(frozen=True)
class Vary:
    """One varied variable: its values (list, range) or a distribution."""

    name: str
    values: tuple[str, ...] = ()
    distribution: tuple[str, float, float] | None = None

    def pick(self, rng: np.random.Generator) -> str:
        """A random value: a draw of the distribution, or one of the values."""
        if self.distribution is None:
            return self.values[int(rng.integers(len(self.values)))]
        kind, a, b = self.distribution
        return repr(float(rng.normal(a, b) if kind == "normal" else rng.uniform(a, b)))


def parse_vary(item: str) -> Vary:
    name, sep, spec = (s.strip() for s in item.partition("="))
    if not sep or "." not in name or not spec:
        raise SpecError(f"--vary {item!r}: expected COMPONENT.VARIABLE=SPEC")
    where = f"--vary {name}={spec}"
    if m := _DISTRIBUTION.match(spec):
        args = _numbers(m.group(2), where)
        if len(args) != 2:
            raise SpecError(f"{where}: {m.group(1)}() takes two numbers")
        a, b = args
        if m.group(1) == "normal" and b < 0:
            raise SpecError(f"{where}: the standard deviation {b:g} is negative")
        if m.group(1) == "uniform" and b < a:
            raise SpecError(f"{where}: the upper end {b:g} is below the lower end {a:g}")
        return Vary(name, distribution=(m.group(1), a, b))
    parts = spec.split(":")
    if len(parts) == 1:
        values = tuple(v.strip() for v in spec.split(","))
        if not all(values):
            raise SpecError(f"{where}: an empty value in the list")
        if len(set(values)) < len(values):      # rows are told apart by their values
            raise SpecError(f"{where}: a value is listed twice")
    elif len(parts) == 2:
        first, last = (_integer(p, where) for p in parts)
        values = tuple(str(k) for k in range(first, last + 1))
    elif len(parts) == 3:
        start, stop = _numbers(",".join(parts[:2]), where)
        count = _integer(parts[2], where)
        # start + (stop - start) k / (count - 1): 0:2:11 gives 0.6, where
        # numpy.linspace's start + k step gives 0.6000000000000001
        values = tuple(repr(start + (stop - start) * k / (count - 1)) if count > 1 else repr(start)
                       for k in range(max(count, 0)))
    else:
        raise SpecError(f"{where}: a range is FIRST:LAST (integers) or START:STOP:COUNT")
    if not values:
        raise SpecError(f"{where}: the range is empty")
    return Vary(name, values)


def _numbers(text: str, where: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise SpecError(f"{where}: {text!r} is not a list of numbers") from None
    if not all(map(math.isfinite, values)):
        raise SpecError(f"{where}: the numbers must be finite")
    return values


def _integer(text: str, where: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise SpecError(f"{where}: {text.strip()!r} is not an integer") from None


def points(varies: list[Vary], samples: int | None, seed: int) -> Iterator[tuple[str, ...]]:
    """The varied values of each run, in order: the grid (product), or
    ``samples`` draws, each run's values drawn in the order of ``varies``."""
    if samples is None:
        yield from itertools.product(*(v.values for v in varies))
        return
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        yield tuple(v.pick(rng) for v in varies)


def run_count(varies: list[Vary], samples: int | None) -> int:
    return samples if samples is not None else math.prod(len(v.values) for v in varies)


def check_vary(vary: Vary, variables: dict[str, object], grid: bool) -> None:
    """Refuse a variable no component has, one that is not a parameter or
    an input, and values its type cannot take."""
    where = f"--vary {vary.name}"
    var = variables.get(vary.name)
    if var is None:
        raise SpecError(f"{where}: no such component.variable")
    if var.causality not in ("parameter", "input"):
        raise SpecError(f"{where}: it is an {var.causality}, not a parameter or input")
    if vary.distribution is not None:
        if grid:
            raise SpecError(f"{where}: a distribution needs --samples N (Monte Carlo)")
        if var.type != "Real":
            raise SpecError(f"{where}: a distribution draws Real values; it is {var.type}")
        return
    for text in vary.values:
        if not _fits(var.type, text):
            raise SpecError(f"{where}: {text!r} is not a {var.type} value")


def _fits(kind: str, text: str) -> bool:
    try:
        {"Real": float, "Integer": int}.get(kind, str)(text)
    except ValueError:
        return False
    return kind != "Boolean" or text.lower() in ("true", "false", "1", "0")
