"""The values an initialisation moves (the part of
:class:`~fjr_fmu.cosim.execution.Execution` that ``initialise`` calls): a
component's parameter set, one call per type (one by one where one
fails, so that the error names the parameter), and the start values
passed along the connections (value = factor * source + offset), one get
per source and type, until no input changes.
"""

from __future__ import annotations

import math

from .fmu import Slave
from .transfer import Link


class InitialValues:
    """Parameters and start values of an
    :class:`~fjr_fmu.cosim.execution.Execution`, which sets up what they
    use (slaves, index) and makes the FMU calls (``_call``, ``_get``,
    ``_setter``)."""

    def _transfer(self, links: list[Link], t: float) -> bool:
        """Pass values along ``links``, one get per source and type and one
        get and set per target (an FMU in initialisation mode may compute
        its outputs anew at every read); whether any target changed (a NaN
        that stays NaN is no change: the FMU's own checks report it)."""
        changed = False
        for (source, kind), group in _grouped(links, lambda k: (k.source, k.type)):
            got = self._moved(source, t, self._get, source, [k.source_vr for k in group], kind)
            if kind == "Real":
                got = [k.factor * v + k.offset for k, v in zip(group, got)]
            sent = dict(zip(map(id, group), got))
            for target, into in _grouped(group, lambda k: k.target):
                values = [sent[id(k)] for k in into]
                vrs = [k.target_vr for k in into]
                old = self._moved(target, t, self._get, target, vrs, kind)
                changed = changed or any(
                    a != b and not (kind == "Real" and math.isnan(a) and math.isnan(b))
                    for a, b in zip(old, values))
                self._moved(target, t, self._setter(target, kind), vrs, values)
        return changed

    def _moved(self, i: int, t: float, fn, *args):
        """A get or set of the initial value transfer, its failure named
        after the component ``i`` that failed."""
        return self._call(self.slaves[i], "initial value transfer", t, fn, *args)

    def _set_parameters(self, slave: Slave, values: dict, t: float) -> None:
        """The parameter set's values, one call per type; where one fails,
        one by one, so the error names the parameter."""
        i = self.index[slave.name]
        for kind, names in _grouped(values, lambda name: slave.variables[name].type):
            vrs = [slave.variables[n].valueReference for n in names]
            try:
                self._setter(i, kind)(vrs, [values[n][1] for n in names])
            except Exception:
                for name, vr in zip(names, vrs):
                    self._call(slave, f"setting {name}", t, self._setter(i, kind), [vr],
                               [values[name][1]])
                raise


def _grouped(items, key) -> list[tuple[object, list]]:
    """``items`` grouped by ``key``, groups and items in their first order."""
    groups: dict = {}
    for item in items:
        groups.setdefault(key(item), []).append(item)
    return list(groups.items())
