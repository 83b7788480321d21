"""The points of a sweep: ``--vary`` specs read, checked against the
system's variables, and walked as a grid or as seeded draws, lazily: a
range is its ends and a count, never a list of its values, so a sweep of
10^8 points starts at once (the size is refused first, see --max-runs)."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ...cosim.errors import UsageError, did_you_mean
from ...cosim.values import FMI2_INTEGER, a_value, integer, real


class SpecError(UsageError):
    """A usage mistake in the sweep's options (exit code 2)."""


_DISTRIBUTION = re.compile(r"^(normal|uniform)\((.*)\)$")


class IntegerRange(Sequence):
    """FIRST:LAST, both ends included, as texts."""

    def __init__(self, first: int, last: int):
        self.first, self.last = first, last

    def __len__(self) -> int:
        return max(self.last - self.first + 1, 0)

    def __getitem__(self, k: int) -> str:
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        return str(self.first + k % len(self))

    def __contains__(self, text) -> bool:
        try:
            k = integer(text)
        except (TypeError, ValueError):
            return False
        return str(k) == text and self.first <= k <= self.last


class FloatRange(Sequence):
    """START:STOP:COUNT, as texts: ``start + (stop - start) k / (count - 1)``
    (0:2:11 gives 0.6, where numpy.linspace's start + k step gives
    0.6000000000000001), each written with repr."""

    def __init__(self, start: float, stop: float, count: int):
        self.start, self.stop, self.count = start, stop, count

    def __len__(self) -> int:
        return max(self.count, 0)

    def __getitem__(self, k: int) -> str:
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        k %= len(self)
        return repr(self.start + (self.stop - self.start) * k / (self.count - 1)) if self.count > 1 \
            else repr(self.start)

    def __contains__(self, text) -> bool:
        try:
            x = real(text)
        except (TypeError, ValueError):
            return False
        span = self.stop - self.start
        k = round((x - self.start) / span * (self.count - 1)) if span and self.count > 1 else 0
        return 0 <= k < len(self) and self[k] == text


@dataclass(frozen=True)
class Vary:
    """One varied variable: its values (a list, a range) or a distribution."""

    name: str
    values: Sequence = ()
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
        return Vary(name, distribution=_distribution(m.group(1), m.group(2), where))
    parts = spec.split(":")
    if len(parts) == 1:
        values = tuple(v.strip() for v in spec.split(","))
        if not all(values):
            raise SpecError(f"{where}: an empty value in the list")
        if len(set(values)) < len(values):      # rows are told apart by their values
            raise SpecError(f"{where}: a value is listed twice")
        if any(c in v for v in values for c in "\r\n\0"):       # a row is one line
            raise SpecError(f"{where}: a value holds a line break")
    elif len(parts) == 2:
        values = IntegerRange(*(_integer(p, where) for p in parts))
    elif len(parts) == 3:
        start, stop = _numbers(",".join(parts[:2]), where)
        count = _integer(parts[2], where)
        if count > 1 and start == stop:
            raise SpecError(f"{where}: START = STOP gives one value {count} times")
        if count == 1 and start != stop:
            raise SpecError(f"{where}: a COUNT of 1 gives START alone: give START:START:1, or a list")
        values = FloatRange(start, stop, count)
    else:
        raise SpecError(f"{where}: a range is FIRST:LAST (integers) or START:STOP:COUNT")
    if not len(values):
        raise SpecError(f"{where}: the range is empty")
    return Vary(name, values)


def _distribution(kind: str, text: str, where: str) -> tuple[str, float, float]:
    args = _numbers(text, where)
    if len(args) != 2:
        raise SpecError(f"{where}: {kind}() takes two numbers")
    a, b = args
    if kind == "normal" and b < 0:
        raise SpecError(f"{where}: the standard deviation {b:g} is negative")
    if kind == "uniform" and b < a:
        raise SpecError(f"{where}: the upper end {b:g} is below the lower end {a:g}")
    return kind, a, b


def _numbers(text: str, where: str) -> list[float]:
    try:
        values = [real(v.strip()) for v in text.split(",")]
    except ValueError:
        raise SpecError(f"{where}: {text!r} is not a list of numbers") from None
    if not all(map(math.isfinite, values)):
        raise SpecError(f"{where}: the numbers must be finite")
    return values


def _integer(text: str, where: str) -> int:
    try:
        return integer(text.strip())
    except ValueError:
        raise SpecError(f"{where}: {text.strip()!r} is not an integer") from None


def points(varies: list[Vary], samples: int | None, seed: int) -> Iterator[tuple[str, ...]]:
    """The varied values of each run, in order: the grid (the product, the
    last variable changing fastest), or ``samples`` draws, each run's
    values drawn in the order of ``varies``. Lazy: itertools.product would
    make a tuple of every range's values first."""
    if samples is None:
        yield from _product([v.values for v in varies])
        return
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        yield tuple(v.pick(rng) for v in varies)


def _product(axes: list[Sequence]) -> Iterator[tuple[str, ...]]:
    if not axes:
        yield ()
        return
    for value in axes[0]:
        for rest in _product(axes[1:]):
            yield (value,) + rest


def run_count(varies: list[Vary], samples: int | None) -> int:
    return samples if samples is not None else math.prod(len(v.values) for v in varies)


def in_grid(varies: list[Vary], values: tuple[str, ...]) -> bool:
    """Whether ``values`` is a point of the grid of ``varies``."""
    return len(values) == len(varies) and all(t in v.values for v, t in zip(varies, values))


def check_vary(vary: Vary, variables: dict[str, object], grid: bool) -> None:
    """Refuse a variable no component has, one that is not a parameter or
    an input, and values its type cannot take: a Real that is not finite,
    an Integer beyond fmi2Integer's range (a range by its ends)."""
    where = f"--vary {vary.name}"
    var = variables.get(vary.name)
    if var is None:
        raise SpecError(f"{where}: no such component.variable" + did_you_mean(vary.name, variables))
    if var.causality not in ("parameter", "input"):
        raise SpecError(f"{where}: it is an {var.causality}, not a parameter or input")
    if vary.distribution is not None:
        if grid:
            raise SpecError(f"{where}: a distribution needs --samples N (Monte Carlo)")
        if var.type != "Real":
            raise SpecError(f"{where}: a distribution draws Real values; it is {var.type}")
        return
    for text in extremes(vary) if isinstance(vary.values, (IntegerRange, FloatRange)) else vary.values:
        if problem := _unfit(var.type, text):
            raise SpecError(f"{where}: {text!r} is not {problem}")


def extremes(vary: Vary) -> list[str]:
    """The values that bound the others: a range's ends, a numeric list's
    least and greatest, a distribution's support if bounded (uniform);
    every value of a list of other texts."""
    if vary.distribution is not None:
        kind, a, b = vary.distribution
        return [repr(a), repr(b)] if kind == "uniform" else []
    values = vary.values
    if isinstance(values, (IntegerRange, FloatRange)):
        return list(dict.fromkeys([values[0], values[-1]]))
    try:
        numbers = sorted(values, key=real)
    except ValueError:
        return list(values)
    return list(dict.fromkeys([numbers[0], numbers[-1]]))


def _unfit(kind: str, text: str) -> str | None:
    """Why ``text`` is no value of type ``kind`` (None: it is one)."""
    try:
        if kind == "Real":
            return None if math.isfinite(real(text)) else "a finite Real value"
        if kind == "Integer":
            lo, hi = FMI2_INTEGER
            return None if lo <= integer(text) <= hi else f"an Integer in [{lo}, {hi}]"
    except ValueError:
        return a_value(kind)
    if kind == "Boolean" and text.lower() not in ("true", "false", "1", "0"):
        return "a Boolean value"
    return None
