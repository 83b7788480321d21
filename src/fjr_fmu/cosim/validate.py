"""fjr-cosim validate: the problems of an FMU or an SSP system, one per
line; warnings (what is allowed but likely not meant) go to ``warn``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable


def problems(path: str | Path, limit: float | None = None, parameter_set: str | None = None,
             warn: Callable[[str], None] = lambda message: None) -> list[str]:
    """The problems of an FMU, or of a system's variant ``parameter_set``
    (None: of every variant)."""
    from .fmu import EXTRACT_LIMIT
    from .ssp_archive import input_kind
    from .ssp_read import SSPError
    path = Path(path)
    try:
        input_kind(path)
    except SSPError as e:
        return [str(e)]
    limit = EXTRACT_LIMIT if limit is None else limit
    if path.suffix.lower() == ".fmu":
        if parameter_set is not None:
            return [f"{path.name}: --parameter-set {parameter_set}: an FMU has no variants"]
        return fmu_problems(path, limit)
    return ssp_problems(path, limit, parameter_set, warn)


def _too_large(path: Path, limit: float) -> str | None:
    """Why an FMU is not read (fmpy reads it whole), or None."""
    import zipfile

    from .errors import SSPError
    from .fmu import checked_members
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

    from .fmu import model_description_problem
    refused = _too_large(path, limit) or model_description_problem(path, limit)
    if refused:
        return [refused]
    try:
        found = validate_fmu(str(path))
    except Exception as e:          # not a zip, no modelDescription.xml, ...
        return [f"{path.name}: {e}"]
    return [f"{path.name}: {p}" for p in found]


def ssp_problems(path: Path, limit: float, parameter_set: str | None = None,
                 warn: Callable[[str], None] = lambda message: None) -> list[str]:
    """Schema, components, connections (fjr_fmu.cosim.rules) and parameter
    sets of each variant of a system (only ``parameter_set`` if given);
    bindings that disagree are warned about. Each FMU is checked once."""
    from .ssp_read import SSPError, load
    try:
        config = load(path, limit, parameter_set)
    except SSPError as e:
        return [str(e)]
    found, fmus = [], {}
    try:
        if parameter_set is not None and parameter_set not in config.parameter_set_names():
            return [config.unknown(parameter_set)]
        names = [config.name] if parameter_set is not None else list(config.variants)
        for name in names:
            label = f"variant {name!r}: " if len(names) > 1 else ""
            try:
                variant = config if name == config.name else config.read_variant(name)
            except SSPError as e:
                found.append(f"{label}{e}")
                continue
            found += [label + p for p in _variant_problems(variant, limit, fmus)]
            if variant.merges(parameter_set if name == config.name else None):
                for message in variant.binding_conflicts():
                    warn(label + message)
    finally:
        config.close()
    return found


def _variant_problems(config, limit: float, fmus: dict) -> list[str]:
    """The problems of one variant; ``fmus`` keeps what is known of each
    FMU (its problems are reported with the first variant that uses it)."""
    from .rules import check_connections
    found, variables, direct = [], {}, {}
    for name, comp in config.components.items():
        if not comp.source.is_file():
            found.append(f"component {name!r}: FMU {comp.source.name} is missing")
            continue
        if comp.source not in fmus:
            fmus[comp.source] = _fmu_facts(comp.source, limit)
            found += [f"component {name!r}: {p}" for p in fmus[comp.source][0]]
        _, facts = fmus[comp.source]
        if facts is not None:
            variables[name], direct[name] = facts
    found += check_connections(config, variables, direct)[1]
    for name, comp in config.components.items():
        for pset in comp.parameter_sets:
            for var in pset.values:
                if name in variables and var not in variables[name]:
                    found.append(f"parameter set {pset.name!r}: component {name!r} has no "
                                 f"variable {var!r}")
    return found


def _fmu_facts(fmu: Path, limit: float) -> tuple[list[str], tuple | None]:
    """(fmpy's problems of an FMU, (its variables by name, its
    feedthrough) or None where its description cannot be read)."""
    from fmpy import read_model_description

    from .fmu import model_description_problem
    from .rules import feedthrough
    found = fmu_problems(fmu, limit)
    if _too_large(fmu, limit) or model_description_problem(fmu, limit):
        return found, None
    try:
        md = read_model_description(str(fmu))
        return found, ({v.name: v for v in md.modelVariables}, feedthrough(md))
    except Exception as e:          # what fmpy's validation, reading it too, has listed
        return found or [f"{fmu.name}: {e}"], None
