"""The rules a system's connections must follow, written once: the master
refuses a run with the first problem, ``fjr-cosim validate`` lists them all.

Each end must name a component, a connector the SSD declares and a variable
the FMU has, of the declared type and causality; a connection goes from an
output (or parameter) to an input (or parameter) of the same type, Real,
Integer, Boolean or String, with a linear transformation only between Reals;
no input is fed twice; no component feeds itself through an input that one
of its outputs depends on directly (an algebraic loop).
"""

from __future__ import annotations

from typing import NamedTuple

TYPES = ("Real", "Integer", "Boolean", "String")
SOURCES = ("output", "calculatedParameter", "parameter")
TARGETS = ("input", "parameter")


class Resolved(NamedTuple):
    """A connection whose two ends were found: the variables."""

    connection: object
    source: object
    target: object


def feedthrough(md) -> set[str]:
    """Inputs of an FMU (fmpy's ModelDescription) that some output depends
    on directly, per its ModelStructure."""
    return _inputs_reaching(md, md.outputs)


def start_dependencies(md) -> set[str]:
    """Inputs of an FMU whose start values some output is computed from in
    initialisation mode, per its ModelStructure/InitialUnknowns; every
    input where the FMU lists no InitialUnknowns (plain pythonfmu FMUs do
    not) but has outputs."""
    if not md.initialUnknowns and any(v.causality == "output" for v in md.modelVariables):
        return {v.name for v in md.modelVariables if v.causality == "input"}
    return _inputs_reaching(md, md.initialUnknowns)


def _inputs_reaching(md, unknowns) -> set[str]:
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    reached = set()
    for unknown in unknowns:
        deps = unknown.dependencies
        if deps is None:                # attribute absent: depends on everything
            return inputs
        reached |= {d.name for d in deps if d.name in inputs}
    return reached


def check_connections(config, variables: dict[str, dict], direct: dict[str, set[str]]
                      ) -> tuple[list[Resolved], list[str]]:
    """The connections of ``config`` resolved, and the problems found.
    ``variables``: component -> {name: fmpy ScalarVariable}, absent for a
    component whose FMU could not be read (its ends are not checked
    further); ``direct``: component -> its feedthrough inputs."""
    resolved, problems, fed = [], [], {}
    for c in config.connections:
        ends = [_end(config, variables, c.start_element, c.start_connector, "from", problems),
                _end(config, variables, c.end_element, c.end_connector, "to", problems)]
        key = (c.end_element, c.end_connector)
        if key in fed:
            problems.append(f"connection to {c.end_element}.{c.end_connector}: fed twice, "
                            f"from {fed[key]} and from {c.start_element}.{c.start_connector}")
        fed.setdefault(key, f"{c.start_element}.{c.start_connector}")
        if None in ends:
            continue
        found = _link_problem(c, *ends, direct.get(c.end_element, set()))
        if found:
            problems.append(found)
        else:
            resolved.append(Resolved(c, *ends))
    return resolved, problems


def _end(config, variables, element: str, connector: str, role: str, problems: list):
    """The variable at one end of a connection, or None (problem noted)."""
    where = f"connection {role} {element}.{connector}"
    if element not in config.components:
        problems.append(f"{where}: no component {element!r}")
        return None
    comp = config.components[element]
    if connector not in comp.connectors:
        problems.append(f"{where}: component {element!r} declares no connector {connector!r}")
        return None
    if element not in variables:
        return None
    if connector not in variables[element]:
        problems.append(f"{where}: the FMU of {element!r} has no variable {connector!r}")
        return None
    var, declared = variables[element][connector], comp.connectors[connector]
    if declared.type is not None and declared.type != var.type:
        problems.append(f"{where}: the SSD declares it {declared.type}, the FMU variable is {var.type}")
        return None
    if declared.kind in ("input", "output") and var.causality in ("input", "output") \
            and declared.kind != var.causality:
        problems.append(f"{where}: the SSD declares it an {declared.kind}, the FMU variable is "
                        f"an {var.causality}")
        return None
    return var


def _link_problem(c, src, dst, direct: set[str]) -> str | None:
    where = f"connection {c.start_element}.{c.start_connector} -> {c.end_element}.{c.end_connector}"
    if src.causality not in SOURCES:
        return f"{where}: the source is an {src.causality}, not an output"
    if dst.causality not in TARGETS:
        return f"{where}: the target is an {dst.causality}, not an input"
    if src.type != dst.type:
        return f"{where}: {src.type} cannot feed {dst.type}"
    if src.type not in TYPES:
        return f"{where}: {src.type} connections are not supported"
    if (c.factor != 1.0 or c.offset != 0.0) and src.type != "Real":
        return f"{where}: a linear transformation needs Real variables"
    if c.start_element == c.end_element and dst.name in direct:
        return (f"{where}: algebraic loop: {c.start_element!r} feeds itself through an input "
                f"its outputs depend on directly")
    return None
