"""What a host's initialisation habits do to a scenario (issue 22, item 4):
the closed loop run by a plain fmpy host (FMU2Slave, no master of ours)
with each combination of

- the start: an initial value transfer in initialisation mode (outputs to
  inputs along the connections until nothing changes), none (the inputs
  keep their start values), or every input seeded 0.0 first (fmpy's
  simulate_ssp, cofmupy);
- the coupling: Jacobi (libcosim, fmpy's simulate_ssp), or Gauss-Seidel in
  each of the six orders of the three FMUs (a host stepping the components
  as it lists them),

and prints the largest difference of the plant's tangential position P
(plant.y) and contact force f (plant.f) to ``fjr-cosim run`` of the same
variant (Gauss-Seidel estimator -> controller -> plant after the ordered
initial transfer), and to the same coupling after the transfer (what the
start alone changes; the rest is the coupling's own lag, about
max|P_d'| h = 0.66 mm for each step of delay). A habit the FMUs refuse
prints the error instead. The row "estimator -> controller -> plant,
transfer" is our master's habit: 0 there checks the host loop itself.

Run: python bench/host_habits.py [--scenario exp2 exp1] [--stop-time 3]
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fjr_fmu.app.system import build_system, parameter_values
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.fmu import callbacks_logging_to
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.fmu.components import LOOP
from fjr_fmu.fmu.declaration import connections
from fjr_fmu.model.scenarios import SCENARIOS

STARTS = ("transfer", "start values", "zeros")
COUPLINGS = ["jacobi"] + [" -> ".join(p) for p in itertools.permutations(d.name for d in LOOP)]
RECORDED = ("y", "f")                     # of the plant: P and f
SETTLE_ROUNDS = 50
H = 1e-3


class Kept:
    """An observer keeping every row (the master's run)."""

    def __init__(self):
        self.blocks = []

    def rows(self, block):
        self.blocks.append(block.copy())


def ours(ssp: Path, scenario: str, stop: float) -> np.ndarray:
    """P and f of fjr-cosim run at every t_k: rows (y, f)."""
    config = load(ssp, variant=scenario)
    execution = Execution(config, scenario, stop_time=stop,
                          record=tuple(f"plant.{v}" for v in RECORDED))
    kept = Kept()
    try:
        execution.run(kept)
        columns = execution.columns()
    finally:
        execution.close()
        config.close()
    rows = np.vstack(kept.blocks)
    return rows[:, [columns.index(f"plant.{v}") for v in RECORDED]]


class Component:
    """One FMU instance of a host: values by name."""

    def __init__(self, name: str, folder: Path, fmu: Path, logs: list):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.type = {v.name: v.type for v in md.modelVariables}
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=False, callbacks=callbacks_logging_to(logs))

    def set(self, name: str, value) -> None:
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                  "String": self.fmu.setString}[self.type[name]]
        setter([self.vr[name]], [value])

    def get(self, name: str) -> float:
        return self.fmu.getReal([self.vr[name]])[0]


def _feed(components: dict[str, Component], into: str | None = None) -> bool:
    """Every connection's output to its input (only ``into``'s inputs if
    given); whether an input changed."""
    changed = False
    for a, out, b, inp in connections(LOOP):
        if into is None or b == into:
            value = components[a].get(out)
            changed |= components[b].get(inp) != value
            components[b].set(inp, value)
    return changed


def host(fmus: dict[str, tuple[Path, Path]], scenario: str, start: str, coupling: str,
         stop: float) -> np.ndarray:
    """P and f of a plain host's run at every t_k: rows (y, f); a
    RuntimeError with the FMU's last logged error if a call fails."""
    logs = []
    components = {name: Component(name, *fmus[name], logs) for name in fmus}
    try:
        _initialise(components, scenario, start)
        return _steps(components, coupling, stop)
    except FMICallException as e:
        raise RuntimeError(f"{e}: {logs[-1][1] if logs else ''}") from None
    finally:
        for c in components.values():
            try:
                c.fmu.terminate()
            except FMICallException:
                pass
            c.fmu.freeInstance()


def _initialise(components: dict[str, Component], scenario: str, start: str) -> None:
    """setupExperiment, the scenario's parameters, the start habit."""
    values = parameter_values(SCENARIOS[scenario])
    for name, c in components.items():
        c.fmu.setupExperiment(startTime=0.0)
        c.fmu.enterInitializationMode()
        for parameter, value in values[name].items():
            c.set(parameter, value)
        if start == "zeros":
            for inp in c.inputs:
                c.set(inp, 0.0)
    if start == "transfer":
        for _ in range(SETTLE_ROUNDS):
            if not _feed(components):
                break
    for c in components.values():
        c.fmu.exitInitializationMode()


def _steps(components: dict[str, Component], coupling: str, stop: float) -> np.ndarray:
    """The fixed-step loop, the plant's P and f recorded at every t_k."""
    order = None if coupling == "jacobi" else coupling.split(" -> ")
    plant = components["plant"]
    steps = round(stop / H)
    rows = np.empty((steps + 1, len(RECORDED)))
    for k in range(steps + 1):
        rows[k] = [plant.get(v) for v in RECORDED]
        if k == steps:
            break
        if order is None:                  # every FMU on the values of t_k
            _feed(components)
            for c in components.values():
                c.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        else:                              # each FMU on the latest values
            for name in order:
                _feed(components, into=name)
                components[name].fmu.doStep(currentCommunicationPoint=k * H,
                                            communicationStepSize=H)
    return rows


def _diffs(got: np.ndarray, reference: np.ndarray | None) -> str:
    """The largest |P| difference in mm and |f| difference in N, as table cells."""
    if reference is None:
        return "| "
    dy, df = np.abs(got - reference).max(axis=0)
    return f"{1e3 * dy:.3g} | {df:.3g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", nargs="+", default=["exp2", "exp1"])
    parser.add_argument("--stop-time", type=float, help="s (default: the scenario's task)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="fjr_bench_"))
    try:
        ssp = build_system(work / "build")
        fmus = {}
        with zipfile.ZipFile(ssp) as z:
            for d in LOOP:
                fmu = work / f"{d.identifier}.fmu"
                fmu.write_bytes(z.read(f"resources/{d.identifier}.fmu"))
                folder = work / d.identifier
                with zipfile.ZipFile(fmu) as f:
                    f.extractall(folder)
                fmus[d.name] = (folder, fmu)
        print("| scenario | coupling | start | P diff to fjr-cosim run (mm) | f diff (N) "
              "| P diff to the same coupling after a transfer (mm) | f diff (N) |")
        print("|---|---|---|---|---|---|---|")
        for scenario in args.scenario:
            stop = args.stop_time or SCENARIOS[scenario].setup.task.duration
            reference = ours(ssp, scenario, stop)
            for coupling in COUPLINGS:
                transferred = None
                for start in STARTS:
                    try:
                        got = host(fmus, scenario, start, coupling, stop)
                    except RuntimeError as e:
                        print(f"| {scenario} | {coupling} | {start} | {e} | | | |", flush=True)
                        continue
                    transferred = got if start == "transfer" else transferred
                    print(f"| {scenario} | {coupling} | {start} | {_diffs(got, reference)} | "
                          f"{_diffs(got, transferred)} |", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
