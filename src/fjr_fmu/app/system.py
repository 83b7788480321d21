"""Write system.ssp: the closed loop of the three FMUs as an SSP 1.0 system.

Layout: one SSD per scenario at the root, each a variant of the system
(SSP 1.0): ``SystemStructure.ssd`` is the default scenario (exp2), every
other one ``<scenario>.ssd``, each named after its scenario (the ``name``
attribute names a variant) and described by it. They share the FMUs under
``resources/`` and differ in their bindings: each component of a variant
binds its scenario's parameter set alone,
``resources/<scenario>/<component>.ssv``, so a tool that applies every
binding (SSP 1.0), the first one (libcosim) or reads only
SystemStructure.ssd runs the same scenario. The components, their
connectors and connections come from their declarations
(:mod:`fjr_fmu.fmu.components`), listed in the Gauss-Seidel order of the
notes (estimator, controller, plant). Each variant's DefaultExperiment
lasts its scenario's task; the step size stands both in our own reading of
``DefaultExperiment`` and in the OSP annotation libcosim reads.
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..fmu.components import LOOP
from ..fmu.declaration import connections
from ..model.scenarios import DEFAULT, SCENARIOS, Scenario
from ..cosim.ssp_xml import NS, SSD_NAME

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


def ssd(sc: Scenario) -> bytes:
    """The SSD of the closed loop in scenario ``sc`` (its variant)."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=sc.name,
                      description=sc.doc)
    system = ET.SubElement(root, _q("ssd", "System"), name="robot")
    elements = ET.SubElement(system, _q("ssd", "Elements"))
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
        ET.SubElement(bindings, _q("ssd", "ParameterBinding"), source=ssv_path(sc.name, d.name))
    links = ET.SubElement(system, _q("ssd", "Connections"))
    for a, out, b, inp in connections(LOOP):
        ET.SubElement(links, _q("ssd", "Connection"), startElement=a, startConnector=out,
                      endElement=b, endConnector=inp)
    experiment = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0",
                               stopTime=repr(sc.setup.task.duration))
    annotations = ET.SubElement(experiment, _q("ssd", "Annotations"))
    annotation = ET.SubElement(annotations, _q("ssc", "Annotation"), type="com.opensimulationplatform")
    algorithm = ET.SubElement(annotation, _q("osp", "Algorithm"))
    ET.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(sc.sampling.h))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_system(dest: str | Path = "build", standalone: bool = False, progress=None,
                 notice=None) -> Path:
    """The three FMUs and system.ssp (with every scenario) into ``dest``:
    the pythonfmu flavour, or the standalone C FMUs (``notice(line)`` for
    each platform left out); ``progress(path)`` after each FMU is written."""
    if standalone:
        from ..fmu.standalone import build_all_standalone
        fmus = {p.stem: p for p in build_all_standalone(dest, progress=progress, notice=notice)}
    else:
        from ..fmu.build import build_all
        fmus = {p.stem: p for p in build_all(dest, progress=progress)}
    return write_ssp(fmus, Path(dest) / "system.ssp")


def ssd_path(scenario: str) -> str:
    """The archive member of a scenario's variant."""
    return SSD_NAME if scenario == DEFAULT else f"{scenario}.ssd"


def ssv_path(scenario: str, component: str) -> str:
    """The archive member of a component's parameter set in a scenario."""
    return f"resources/{scenario}/{component}.ssv"


def variant_names() -> list[str]:
    """The scenarios in the order system.ssp holds their variants: the default first."""
    return [DEFAULT] + [n for n in SCENARIOS if n != DEFAULT]


def variants_help() -> str:
    """The variants of the system.ssp fjr-cosim build writes, a line each,
    the default marked (for the commands' help)."""
    names = variant_names()
    labels = {n: f"{n} (default)" if n == DEFAULT else n for n in names}
    width = max(map(len, labels.values()))
    return ("variants of the system.ssp that fjr-cosim build writes (--parameter-set NAME):\n"
            + "\n".join(f"  {labels[n]:{width}s}  {SCENARIOS[n].doc}" for n in names))


def write_ssp(fmus: dict[str, Path], target: Path) -> Path:
    """system.ssp from the built FMUs; parameter values from the scenarios."""
    target = Path(target)
    part = target.with_suffix(".ssp.part")
    names = variant_names()
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        for name in names:
            z.writestr(zipfile.ZipInfo(ssd_path(name), (1980, 1, 1, 0, 0, 0)), ssd(SCENARIOS[name]))
        for identifier, path in sorted(fmus.items()):
            z.writestr(zipfile.ZipInfo(f"resources/{identifier}.fmu", (1980, 1, 1, 0, 0, 0)),
                       Path(path).read_bytes())
        for name in names:
            for component, values in parameter_values(SCENARIOS[name]).items():
                z.writestr(zipfile.ZipInfo(ssv_path(name, component), (1980, 1, 1, 0, 0, 0)),
                           ssv(name, values))
    part.replace(target)
    return target
