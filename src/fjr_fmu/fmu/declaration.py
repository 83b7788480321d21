"""What a component of a co-simulated system is, declared once: its
variables, parameter groups, sampling role and place in the loop.

Generic (it knows nothing of the robot): :mod:`fjr_fmu.fmu.components`
declares the robot's three. From a declaration come the FMU slave's
registrations (:class:`fjr_fmu.fmu.fmi.Component`), the SSP connectors and
connections of the system file, the interface table of docs/fmus-in-other-tools.md and the
variables a compiled step reads and writes (kernels.h, by name).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


class Var(NamedTuple):
    """One FMU variable. An input's ``source`` is the component whose
    output of the same name feeds it in the system (None: unconnected)."""

    name: str
    unit: str
    doc: str
    start: float | None = None
    source: str | None = None


def vector(name: str, unit: str, doc: str, start=None, source: str | None = None) -> list[Var]:
    """``name[1]``, ``name[2]``: the structured, 1-based names of a 2-vector."""
    return [Var(f"{name}[{i + 1}]", unit, f"{doc} {i + 1}",
                None if start is None else float(start[i]), source) for i in range(2)]


@dataclass(frozen=True)
class Declaration:
    """A component: ``name`` in the system, its FMU (``identifier``, the
    slave class, made from ``fmus/<script>.py``), its parameter groups
    (``group.field`` variables from the dataclasses), inputs and outputs.

    A ``sampler`` computes in the step from t_k, from its inputs at t_k,
    and holds the result as its output until t_k+1 (its recorded value at
    t_k+1 belongs to t_k); its step size is fixed by the group ``sampling``
    (``sampling.h``). ``start_inputs``: the inputs whose start values its
    outputs in initialisation mode are computed from (an input vector by
    its name: ``q_meas`` for q_meas[1] and q_meas[2]); None: all of them.
    They are the InitialUnknowns' dependencies of its modelDescription."""

    name: str
    identifier: str
    script: str
    description: str
    groups: tuple[tuple[str, type], ...]
    inputs: tuple[Var, ...]
    outputs: tuple[Var, ...]
    tunable: tuple[str, ...] = ()
    sampler: bool = False
    start_inputs: tuple[str, ...] | None = None

    @property
    def step_size_group(self) -> str | None:
        return "sampling" if self.sampler else None

    def start_input_names(self) -> list[str]:
        """The variables of ``start_inputs``, in the order of ``inputs``."""
        if self.start_inputs is None:
            return [v.name for v in self.inputs]
        names = [v.name for v in self.inputs
                 if v.name in self.start_inputs or v.name.partition("[")[0] in self.start_inputs]
        unknown = set(self.start_inputs) - {n.partition("[")[0] for n in names} - set(names)
        if unknown:
            raise ValueError(f"{self.name}: start_inputs {sorted(unknown)} are no inputs")
        return names


def connections(loop: tuple[Declaration, ...]) -> list[tuple[str, str, str, str]]:
    """(from component, output, to component, input) of every input that
    names its source, in the loop's order."""
    return [(v.source, v.name, d.name, v.name) for d in loop for v in d.inputs if v.source]


def unconnected_outputs(loop: tuple[Declaration, ...]) -> list[str]:
    """``component.output`` of every output no connection carries."""
    carried = {(a, out) for a, out, _, _ in connections(loop)}
    return [f"{d.name}.{v.name}" for d in loop for v in d.outputs if (d.name, v.name) not in carried]


def interface_table(loop: tuple[Declaration, ...]) -> str:
    """The table (docs/fmus-in-other-tools.md) of the components' inputs, outputs and parameters."""
    rows = ["| FMU | variable | causality | unit | meaning |", "|---|---|---|---|---|"]
    for d in loop:
        for causality, variables in (("input", d.inputs), ("output", d.outputs)):
            for v in variables:
                rows.append(f"| {d.identifier} | `{v.name}` | {causality} | {v.unit} | {v.doc} |")
        groups = ", ".join(f"`{g}.*`" for g, _ in d.groups)
        rows.append(f"| {d.identifier} | {groups} | parameter | see Parameters | one per field of "
                    f"the parameter groups |")
    return "\n".join(rows)
