"""fjr-cosim validate: the problems of an FMU or an SSP system, one per line."""

from __future__ import annotations

from pathlib import Path


def problems(path: str | Path, limit: float | None = None) -> list[str]:
    from .ssp_read import EXTRACT_LIMIT, SSPError, input_kind
    path = Path(path)
    try:
        input_kind(path)
    except SSPError as e:
        return [str(e)]
    if path.suffix.lower() == ".fmu":
        return fmu_problems(path)
    return ssp_problems(path, EXTRACT_LIMIT if limit is None else limit)


def fmu_problems(path: Path) -> list[str]:
    from fmpy.validation import validate_fmu
    try:
        found = validate_fmu(str(path))
    except Exception as e:          # not a zip, no modelDescription.xml, ...
        return [f"{path.name}: {e}"]
    return [f"{path.name}: {p}" for p in found]


def ssp_problems(path: Path, limit: float) -> list[str]:
    """Schema, components, connections (fjr_fmu.rules) and parameter sets
    of a system."""
    from fmpy import read_model_description

    from .rules import check_connections, feedthrough
    from .ssp_read import SSPError, load
    try:
        config = load(path, limit)
    except SSPError as e:
        return [str(e)]
    found = []
    try:
        variables, direct = {}, {}
        for name, comp in config.components.items():
            if not comp.source.is_file():
                found.append(f"component {name!r}: FMU {comp.source.name} is missing")
                continue
            fmu_found = fmu_problems(comp.source)
            found += [f"component {name!r}: {p}" for p in fmu_found]
            try:
                md = read_model_description(str(comp.source))
                variables[name] = {v.name: v for v in md.modelVariables}
                direct[name] = feedthrough(md)
            except Exception as e:
                found.append(f"component {name!r}: {e}")
        found += check_connections(config, variables, direct)[1]
        for name, comp in config.components.items():
            for pset in comp.parameter_sets:
                for var in pset.values:
                    if name in variables and var not in variables[name]:
                        found.append(f"parameter set {pset.name!r}: component {name!r} has no "
                                     f"variable {var!r}")
    finally:
        config.close()
    return found
