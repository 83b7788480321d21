"""The plain configuration an SSP 1.0 system is read into (by
:mod:`fjr_fmu.cosim.ssp_read`): its components with their connectors and
parameter bindings, its connections, its experiment and its variants;
which parameter values a variant applies (SSP 1.0: every binding in
order, the last one winning) and the names ``--parameter-set`` takes."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from .errors import SSPError, UsageError, did_you_mean
from .fmu import EXTRACT_LIMIT


class UnknownName(SSPError, UsageError):
    """A variable or parameter set the system does not have (exit code 2)."""


@dataclass
class Connector:
    name: str
    kind: str            # input, output, parameter, calculatedParameter, inout
    type: str | None     # Real, Integer, Boolean, String, or None (not given)


@dataclass
class ParameterSet:
    name: str | None
    values: dict[str, tuple[str, object]]   # parameter name -> (type, value)
    source: str = "inline"                  # the .ssv it came from


@dataclass
class Component:
    name: str
    source: Path
    connectors: dict[str, Connector]
    parameter_sets: list[ParameterSet]

    def values(self) -> dict[str, tuple[str, object]]:
        """What SSP 1.0 applies: every binding in document order, a later
        binding's value winning."""
        merged = {}
        for pset in self.parameter_sets:
            merged.update(pset.values)
        return merged

    def values_of(self, name: str) -> dict[str, tuple[str, object]]:
        """The values of the first binding whose parameter set is named
        ``name`` (the reading of older systems); none if it has no such set."""
        return next((s.values for s in self.parameter_sets if s.name == name), {})

    def conflicts(self) -> list[tuple[str, list[tuple[ParameterSet, object]]]]:
        """The variables several bindings set to different values, each with
        the bindings that set it and their values, in document order."""
        setters: dict[str, list[tuple[ParameterSet, object]]] = {}
        for pset in self.parameter_sets:
            for var, value in pset.values.items():
                setters.setdefault(var, []).append((pset, value))
        return [(var, found) for var, found in setters.items()
                if len({repr(v) for _, v in found}) > 1]


@dataclass
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class SystemConfig:
    name: str                                 # the variant's name (its SSD's name attribute)
    root: Path
    components: dict[str, Component]          # in the order the SSD lists them
    connections: list[Connection]
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None
    cleanup: list[Path] = field(default_factory=list)
    variants: dict[str, Path] = field(default_factory=dict)   # name -> SSD, the default first
    ssd: Path | None = None                   # the SSD this configuration was read from
    archive: Path | None = None               # the .ssp root was unpacked from (None: a folder)
    limit: float = EXTRACT_LIMIT              # what the archive may unpack to

    @property
    def default_variant(self) -> str:
        return next(iter(self.variants), self.name)

    def binding_names(self) -> list[str]:
        """The names of the parameter sets this variant's bindings carry."""
        names = []
        for c in self.components.values():
            names += [p.name for p in c.parameter_sets if p.name and p.name not in names]
        return names

    def parameter_set_names(self) -> list[str]:
        """The names --parameter-set takes: the variants, then the names of
        parameter sets in this variant's bindings (older systems)."""
        names = list(self.variants) or [self.name]
        return names + [n for n in self.binding_names() if n not in names]

    def merges(self, name: str | None) -> bool:
        """Whether ``name`` means this variant as SSP 1.0 reads it (all
        bindings), not one named parameter set of its bindings."""
        return name is None or name == self.name

    def parameters(self, name: str | None = None) -> dict[str, dict[str, tuple[str, object]]]:
        """Each component's parameter values: this variant's (``name`` None
        or this variant's name) by the SSP 1.0 rule, or, where ``name`` is
        no variant but names parameter sets of the bindings (an older
        system), the first binding of that name of each component."""
        if self.merges(name):
            return {c: comp.values() for c, comp in self.components.items()}
        if name in self.variants:
            raise SSPError(f"parameter set {name!r} is the variant {self.variants[name].name}, "
                           f"not the {self.ssd.name if self.ssd else 'SSD'} read: load the "
                           f"system with variant={name!r}")
        if name in self.binding_names():
            return {c: comp.values_of(name) for c, comp in self.components.items()}
        raise UnknownName(self.unknown(name))

    def unknown(self, name: str) -> str:
        """The message for a parameter set this system does not have."""
        variants = [f"{v} (default)" if v == self.default_variant else v
                    for v in (self.variants or [self.name])]
        others = [n for n in self.binding_names() if n not in self.variants]
        return (f"unknown parameter set {name!r}; the system's variants: {', '.join(variants)}"
                + (f"; parameter sets its bindings name: {', '.join(others)}" if others else "")
                + did_you_mean(name, list(self.variants or [self.name]) + others))

    def binding_conflicts(self) -> list[str]:
        """One line per component whose bindings set one variable to
        different values (SSP 1.0 applies them in order: the last wins)."""
        lines = []
        for cname, comp in self.components.items():
            found = comp.conflicts()
            if not found:
                continue
            var, setters = found[0]
            first = setters[0]
            other = next(s for s in setters if repr(s[1]) != repr(first[1]))
            named = first[0].name and len({p.name for p, _ in setters}) == len(setters)
            lines.append(f"component {cname!r}: {len(comp.parameter_sets)} parameter bindings "
                         f"set {len(found)} variable{'s' if len(found) != 1 else ''} to different "
                         f"values, e.g. {var} = {_setter(first)}, {_setter(other)}; SSP 1.0 "
                         f"applies them in order, the last one wins ({_setter(setters[-1])})"
                         + ("; --parameter-set NAME applies the sets named NAME alone"
                            if named else ""))
        return lines

    def read_variant(self, name: str) -> SystemConfig:
        """Another variant of the same system, from the same folder (which
        this configuration keeps and removes), what it references unpacked
        there first."""
        from .ssp_archive import _extract_sources    # here, not at the top: ssp_read imports this module
        from .ssp_read import _read_ssd
        if name not in self.variants:
            raise UnknownName(self.unknown(name))
        if self.archive is not None:
            _extract_sources(self.archive, self.root, self.limit, self.variants[name])
        config = _read_ssd(self.root, self.variants, name)
        config.archive, config.limit = self.archive, self.limit
        return config

    def close(self) -> None:
        for path in self.cleanup:
            shutil.rmtree(path, ignore_errors=True)
        self.cleanup.clear()


def _setter(setter: tuple[ParameterSet, tuple[str, object]]) -> str:
    """A binding's value of a variable, and which binding it is."""
    pset, (_, value) = setter
    return f"{value!r} in {pset.name or pset.source}"
