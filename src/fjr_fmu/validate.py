"""fjr-cosim validate: the problems of an FMU or an SSP system, one per line."""

from __future__ import annotations

from pathlib import Path


def problems(path: str | Path) -> list[str]:
    path = Path(path)
    if not path.exists():
        return [f"{path}: no such file or folder"]
    if path.suffix == ".fmu":
        return fmu_problems(path)
    return ssp_problems(path)


def fmu_problems(path: Path) -> list[str]:
    from fmpy.validation import validate_fmu
    try:
        found = validate_fmu(str(path))
    except Exception as e:          # not a zip, no modelDescription.xml, ...
        return [f"{path.name}: {e}"]
    return [f"{path.name}: {p}" for p in found]


def ssp_problems(path: Path) -> list[str]:
    """Schema, components, connections and parameter sets of a system."""
    from fmpy import read_model_description

    from .ssp_read import SSPError, load
    try:
        config = load(path)
    except SSPError as e:
        return [str(e)]
    found = []
    try:
        variables = {}
        for name, comp in config.components.items():
            if not comp.source.is_file():
                found.append(f"component {name!r}: FMU {comp.source.name} is missing")
                continue
            fmu_found = fmu_problems(comp.source)
            found += [f"component {name!r}: {p}" for p in fmu_found]
            try:
                md = read_model_description(str(comp.source))
                variables[name] = {v.name: v for v in md.modelVariables}
            except Exception as e:
                found.append(f"component {name!r}: {e}")
        for c in config.connections:
            for element, connector, role, kinds in (
                    (c.start_element, c.start_connector, "from", ("output", "parameter", "calculatedParameter")),
                    (c.end_element, c.end_connector, "to", ("input", "parameter"))):
                if element not in config.components:
                    found.append(f"connection {role} {element}.{connector}: no such component")
                elif element in variables and connector not in variables[element]:
                    found.append(f"connection {role} {element}.{connector}: no such variable")
                elif element in variables and variables[element][connector].causality not in kinds:
                    found.append(f"connection {role} {element}.{connector}: it is an "
                                 f"{variables[element][connector].causality}")
            ends = [variables.get(e, {}).get(v) for e, v in ((c.start_element, c.start_connector),
                                                            (c.end_element, c.end_connector))]
            if all(ends) and ends[0].type != ends[1].type:
                found.append(f"connection {c.start_element}.{c.start_connector} -> "
                             f"{c.end_element}.{c.end_connector}: {ends[0].type} cannot feed {ends[1].type}")
        for name, comp in config.components.items():
            for pset in comp.parameter_sets:
                for var in pset.values:
                    if name in variables and var not in variables[name]:
                        found.append(f"parameter set {pset.name!r}: component {name!r} has no "
                                     f"variable {var!r}")
    finally:
        config.close()
    return found
