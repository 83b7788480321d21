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
    limit = EXTRACT_LIMIT if limit is None else limit
    if path.suffix.lower() == ".fmu":
        return fmu_problems(path, limit)
    return ssp_problems(path, limit)


def _too_large(path: Path, limit: float) -> str | None:
    """Why an FMU is not read (fmpy reads it whole), or None."""
    import zipfile

    from .ssp_read import SSPError, checked_members
    try:
        with zipfile.ZipFile(path) as z:
            checked_members(path, z, limit)
    except SSPError as e:
        return str(e)
    except Exception:
        return None                 # not a zip: fmpy says so
    return None


def fmu_problems(path: Path, limit: float) -> list[str]:
    """fmpy's validation of an FMU whose declared size is within ``limit``."""
    from fmpy.validation import validate_fmu
    too_large = _too_large(path, limit)
    if too_large:
        return [too_large]
    try:
        found = validate_fmu(str(path))
    except Exception as e:          # not a zip, no modelDescription.xml, ...
        return [f"{path.name}: {e}"]
    return [f"{path.name}: {p}" for p in found]


def ssp_problems(path: Path, limit: float) -> list[str]:
    """Schema, components, connections (fjr_fmu.cosim.rules) and parameter sets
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
            fmu_found = fmu_problems(comp.source, limit)
            found += [f"component {name!r}: {p}" for p in fmu_found]
            if _too_large(comp.source, limit):
                continue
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
