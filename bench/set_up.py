"""Set-up time of the master against the number of components.

A chain of n trivial gains (TrivialGain from tests/trivial, direct
feedthrough: gain_i.y -> gain_i+1.u), listed in the SSD in reverse so the
Gauss-Seidel order has to be found, loaded with fjr_fmu.cosim.ssp_read and set
up by fjr_fmu.cosim.execution.Execution: the connection rules, the order, the
recorded variables and the transfer plan. What is not measured: the FMUs
are not unpacked or instantiated (10 000 copies of a pythonfmu FMU are 6.5
GB unpacked); every component shares one model description and a stub
instance. ``--ref REF`` sets up the same systems with the master.py of git
revision REF as well, in the same run (only up to --ref-max components:
it was cubic).

Run: python bench/set_up.py [--sizes 300 1000 3000 10000] [--ref main]
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmpy import read_model_description

from fjr_fmu.cosim import execution as master
from fjr_fmu.cosim.ssp_read import NS, load

HERE = Path(__file__).resolve().parent


def chain_ssd(folder: Path, n: int) -> Path:
    comps = "".join(
        f'<ssd:Component name="g{i}" source="resources/TrivialGain.fmu"><ssd:Connectors>'
        f'<ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
        f'<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>'
        f'</ssd:Connectors></ssd:Component>' for i in reversed(range(n)))
    links = "".join(f'<ssd:Connection startElement="g{i}" startConnector="y" endElement="g{i + 1}" '
                    f'endConnector="u"/>' for i in range(n - 1))
    (folder / "SystemStructure.ssd").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>'
        f'<ssd:SystemStructureDescription xmlns:ssd="{NS["ssd"]}" xmlns:ssc="{NS["ssc"]}" '
        f'version="1.0" name="chain"><ssd:System name="s"><ssd:Elements>{comps}</ssd:Elements>'
        f'<ssd:Connections>{links}</ssd:Connections></ssd:System>'
        f'<ssd:DefaultExperiment startTime="0" stopTime="1"/></ssd:SystemStructureDescription>')
    return folder


class StubFMU:
    """What set-up needs of an instance: a component pointer and C functions."""

    component = None

    def __init__(self):
        self.dll = self

    def __getitem__(self, name):
        return ctypes.CFUNCTYPE(ctypes.c_int)(lambda: 0)


def setup_time(module, folder: Path, md) -> tuple[float, float]:
    """(loading the SSD, setting up the Execution) in seconds."""
    def instantiate(name, *args):
        slave = module.Slave(name, md, StubFMU(), str(folder / "none"),
                             {v.name: v for v in md.modelVariables})
        if hasattr(slave, "by_vr"):
            slave.by_vr = {(v.type, v.valueReference): v for v in md.modelVariables}
        return slave
    setattr(module, "instantiate" if hasattr(module, "instantiate") else "_instantiate", instantiate)
    module.Slave.close = lambda self: None
    t0 = time.perf_counter()
    config = load(folder)
    t1 = time.perf_counter()
    execution = module.Execution(config, step_size=0.01)
    t2 = time.perf_counter()
    assert [execution.slaves[i].name for i in execution.order[:3]] == ["g0", "g1", "g2"]
    execution.slaves = []                      # nothing to terminate
    return t1 - t0, t2 - t1


def master_at(ref: str):
    """The module of Execution at git revision ``ref``: its src/fjr_fmu as a
    package of another name (its own imports are relative), in the layout
    of that revision (fjr_fmu.master before the layers, cosim.execution
    after)."""
    folder = Path(tempfile.mkdtemp())
    tar = subprocess.run(["git", "archive", ref, "src/fjr_fmu"], cwd=HERE.parent,
                         capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=tar, check=True)
    (folder / "src" / "fjr_fmu").rename(folder / "fjr_fmu_ref")
    sys.path.insert(0, str(folder))
    for name in ("fjr_fmu_ref.cosim.execution", "fjr_fmu_ref.master"):
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError:
            continue
    raise SystemExit(f"{ref}: no master found")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[300, 1000, 3000, 10000])
    parser.add_argument("--ref", help="also time the master.py of this git revision")
    parser.add_argument("--ref-max", type=int, default=300)
    args = parser.parse_args()
    from pythonfmu.builder import FmuBuilder
    work = Path(tempfile.mkdtemp())
    fmu = FmuBuilder.build_FMU(HERE.parent / "tests" / "trivial" / "trivial_gain.py", dest=work)
    md = read_model_description(str(fmu))
    old = master_at(args.ref) if args.ref else None
    print("components  load SSD (s)  set-up (s)  set-up per component (us)"
          + (f"  set-up at {args.ref} (s)" if old else ""))
    for n in args.sizes:
        folder = work / f"chain{n}"
        (folder / "resources").mkdir(parents=True)
        chain_ssd(folder, n)
        load_s, setup_s = setup_time(master, folder, md)
        line = f"{n:10d}  {load_s:12.3f}  {setup_s:10.3f}  {1e6 * setup_s / n:25.1f}"
        if old and n <= args.ref_max:
            line += f"  {setup_time(old, folder, md)[1]:10.3f}"
        print(line, flush=True)


if __name__ == "__main__":
    sys.exit(main())
