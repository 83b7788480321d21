"""``fjr-cosim info SYSTEM``: what a system holds, to read before a run or
a sweep: its variants, each component's FMU, inputs and outputs with
units, and parameters with their value in the variant, default, allowed
range and unit."""

from __future__ import annotations

from ..model.parameters import DOCUMENTED
from ..model.validated import describe


def _allowed() -> dict[str, str]:
    """``group.field`` -> the allowed values as the parameter table prints them."""
    out = {}
    for cls in DOCUMENTED:
        for row in describe(cls):
            allowed = row["allowed"]
            out[f"{cls.__name__.lower()}.{row['name']}"] = (
                ", ".join(map(str, allowed)) if isinstance(allowed, tuple) else str(allowed))
    return out


def info(path: str, parameter_set: str | None, limit: float) -> str:
    from fmpy import read_model_description

    from ..cosim.ssp_read import load
    config = load(path, limit, parameter_set)
    try:
        chosen = parameter_set or config.default_variant
        variants = [f"{v} (default)" if v == config.default_variant else v
                    for v in (config.variants or [config.name])]
        lines = [f"{path}: variants {', '.join(variants)}",
                 f"values below: {chosen} (--parameter-set NAME for another)"]
        given = config.parameters(parameter_set)
        allowed = _allowed()
        for name, comp in config.components.items():
            md = read_model_description(str(comp.source), validate=False)
            lines.append(f"\n{name}: {comp.source.name} ({md.modelName})")
            by_causality = {}
            for v in md.modelVariables:
                by_causality.setdefault(v.causality, []).append(v)
            for causality in ("input", "output"):
                vs = by_causality.get(causality, [])
                if vs:
                    lines.append(f"  {causality}s: " + ", ".join(
                        f"{v.name}" + (f" ({v.unit})" if v.unit else "") for v in vs))
            params = by_causality.get("parameter", [])
            if params:
                lines.append("  parameters: value (default; allowed; unit) meaning")
            for v in params:
                value = given.get(name, {}).get(v.name, (None, v.start))[1]
                meaning = (v.description or "").split(" [")[0]
                lines.append(f"    {v.name} = {value} ({v.start}; {allowed.get(v.name, 'any')}; "
                             f"{v.unit or '-'}) {meaning}")
        return "\n".join(lines)
    finally:
        config.close()
