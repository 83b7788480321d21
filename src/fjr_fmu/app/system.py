"""Write system.ssp: the closed loop of the three FMUs as an SSP 1.0 system.

Layout: ``SystemStructure.ssd`` at the root, the FMUs under ``resources/``,
one parameter set per scenario and component under
``resources/<scenario>/<component>.ssv``. Every component binds every
scenario's set (a named ``ssv:ParameterSet``); the default scenario is
listed first, because libcosim applies each component's first binding.
The components, their connectors and connections come from their
declarations (:mod:`fjr_fmu.fmu.components`), listed in the Gauss-Seidel order
of the notes (estimator, controller, plant). The step size stands both in
our own reading of ``DefaultExperiment`` and in the OSP annotation libcosim
reads.
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..fmu.components import LOOP
from ..fmu.declaration import connections
from ..model.scenarios import DEFAULT, SCENARIOS, Scenario
from ..cosim.ssp_read import NS

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def parameter_values(sc: Scenario) -> dict[str, dict[str, object]]:
    """Each component's FMU parameters (``group.field``) in scenario ``sc``."""
    return {d.name: {f"{g}.{f.name}": getattr(group, f.name)
                     for g, _ in d.groups for group in [sc.group(g, d.name)]
                     for f in dataclasses.fields(group)}
            for d in LOOP}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def ssv(name: str, values: dict[str, object]) -> bytes:
    """A parameter set: one ssv:Parameter per FMU parameter."""
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for key, value in values.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), name=key)
        kind = "String" if isinstance(value, str) else "Integer" if isinstance(value, int) else "Real"
        ET.SubElement(p, _q("ssv", kind), value=repr(float(value)) if kind == "Real" else str(value))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def ssd(stop_time: float, step_size: float) -> bytes:
    """SystemStructure.ssd of the closed loop."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name="fjr-cosim")
    system = ET.SubElement(root, _q("ssd", "System"), name="robot")
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    order = [DEFAULT] + [s for s in SCENARIOS if s != DEFAULT]
    for d in LOOP:
        el = ET.SubElement(elements, _q("ssd", "Component"), name=d.name,
                           type="application/x-fmu-sharedlibrary",
                           source=f"resources/{d.identifier}.fmu")
        connectors = ET.SubElement(el, _q("ssd", "Connectors"))
        for kind, variables in (("input", d.inputs), ("output", d.outputs)):
            for v in variables:
                c = ET.SubElement(connectors, _q("ssd", "Connector"), name=v.name, kind=kind)
                ET.SubElement(c, _q("ssc", "Real"))
        bindings = ET.SubElement(el, _q("ssd", "ParameterBindings"))
        for scenario in order:
            ET.SubElement(bindings, _q("ssd", "ParameterBinding"),
                          source=f"resources/{scenario}/{d.name}.ssv")
    links = ET.SubElement(system, _q("ssd", "Connections"))
    for a, out, b, inp in connections(LOOP):
        ET.SubElement(links, _q("ssd", "Connection"), startElement=a, startConnector=out,
                      endElement=b, endConnector=inp)
    experiment = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0",
                               stopTime=repr(stop_time))
    annotations = ET.SubElement(experiment, _q("ssd", "Annotations"))
    annotation = ET.SubElement(annotations, _q("ssc", "Annotation"), type="com.opensimulationplatform")
    algorithm = ET.SubElement(annotation, _q("osp", "Algorithm"))
    ET.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(step_size))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_system(dest: str | Path = "build", standalone: bool = False, progress=None) -> Path:
    """The three FMUs and system.ssp (with every scenario) into ``dest``:
    the pythonfmu flavour, or the standalone C FMUs."""
    if standalone:
        from ..fmu.standalone import build_all_standalone as build_all
        fmus = {p.stem: p for p in build_all(dest, progress=progress)}
    else:
        from ..fmu.build import build_all
        fmus = {p.stem: p for p in build_all(dest)}
    return write_ssp(fmus, Path(dest) / "system.ssp")


def write_ssp(fmus: dict[str, Path], target: Path) -> Path:
    """system.ssp from the built FMUs; parameter values from the scenarios."""
    default = SCENARIOS[DEFAULT]
    target = Path(target)
    part = target.with_suffix(".ssp.part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(zipfile.ZipInfo("SystemStructure.ssd", (1980, 1, 1, 0, 0, 0)),
                   ssd(default.setup.task.duration, default.sampling.h))
        for identifier, path in sorted(fmus.items()):
            z.writestr(zipfile.ZipInfo(f"resources/{identifier}.fmu", (1980, 1, 1, 0, 0, 0)),
                       Path(path).read_bytes())
        for name, sc in SCENARIOS.items():
            for component, values in parameter_values(sc).items():
                z.writestr(zipfile.ZipInfo(f"resources/{name}/{component}.ssv", (1980, 1, 1, 0, 0, 0)),
                           ssv(name, values))
    part.replace(target)
    return target
