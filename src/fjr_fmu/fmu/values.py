"""An FMU instance's values by name: the Reals in one float array by value
reference (which the C shim serves on the fast path), the others in a
dict; and the maths' signals as FMU variables (:func:`flatten`)."""

from __future__ import annotations

from typing import Any

import numpy as np


class Values:
    """The variables' values by name. The Reals live in one float array by
    value reference (``reals``), which the C shim serves while it may
    (fast.h); the others (Integers, Strings) in a dict."""

    def __init__(self, n: int):
        self.reals = np.zeros(n)
        self.vr: dict[str, int] = {}             # Real name -> value reference
        self.other: dict[str, Any] = {}

    def add(self, name: str, vr: int, value, real: bool) -> None:
        if real:
            self.vr[name] = vr
            self.reals[vr] = value
        else:
            self.other[name] = value

    def __getitem__(self, name: str):
        vr = self.vr.get(name)
        return self.other[name] if vr is None else self.reals.item(vr)

    def __setitem__(self, name: str, value) -> None:
        vr = self.vr.get(name)
        if vr is None:
            self.other[name] = value
        else:
            self.reals[vr] = value

    def update(self, items: dict) -> None:
        for name, value in items.items():
            self[name] = value


def flatten(signals: dict) -> dict[str, float]:
    """Signal dict to FMI names: 2-vectors become name[1], name[2]."""
    flat = {}
    for name, value in signals.items():
        if type(value) is np.ndarray and value.shape == (2,):
            names = _ELEMENTS.get(name) or _ELEMENTS.setdefault(name, (f"{name}[1]", f"{name}[2]"))
            flat[names[0]], flat[names[1]] = value.tolist()
        else:
            flat[name] = float(value)
    return flat


_ELEMENTS: dict[str, tuple[str, str]] = {}      # name -> (name[1], name[2]), made once
