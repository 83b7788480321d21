"""Small SSP systems of the trivial FMUs, written for the master's tests,
and a co-simulation run of a system as the tests make it."""

import shutil
import tempfile
from pathlib import Path

from fjr_fmu.fmu.components import DIAGNOSTICS
from fjr_fmu.cosim.execution import Execution
from fjr_fmu.cosim.results import CSVObserver
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.cosim.ssp_xml import NS

# component -> (model identifier, [(connector, kind, type)])
_GAIN = [("u", "input", "Real"), ("y", "output", "Real"), ("n", "output", "Integer"),
         ("positive", "output", "Boolean"), ("label", "output", "String")]
TRIVIAL = {"gain": ("TrivialGain", _GAIN),
           "integrator": ("TrivialIntegrator", [("u", "input", "Real"), ("x", "output", "Real"),
                                                ("hold", "input", "Boolean"),
                                                ("m", "input", "Integer"),
                                                ("m_seen", "output", "Integer"),
                                                ("label", "input", "String"),
                                                ("label_length", "output", "Integer")]),
           "gain2": ("TrivialGain", _GAIN)}


def parameter_set(name: str, values: dict[str, float]) -> str:
    """An inline ssd:ParameterBindings of Real values."""
    params = "".join(f'<ssv:Parameter name="{n}"><ssv:Real value="{v}"/></ssv:Parameter>'
                     for n, v in values.items())
    return ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
            f'<ssv:ParameterSet version="1.0" name="{name}"><ssv:Parameters>{params}'
            '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
            '</ssd:ParameterBindings>')


def trivial_ssd(folder: Path, fmus, connections, bindings="", experiment=True, types=None) -> Path:
    """An unpacked system of the trivial components that ``connections``
    (start, connector, end, connector, transformation XML) use; ``bindings``
    go to the integrator; ``types`` overrides a connector's declared type
    ({"integrator.hold": "Real"})."""
    (folder / "resources").mkdir(parents=True, exist_ok=True)
    for path in fmus.values():
        shutil.copy(path, folder / "resources" / Path(path).name)
    used = {c[0] for c in connections} | {c[2] for c in connections}
    types = types or {}
    comps = ""
    for name in [n for n in TRIVIAL if n in used]:
        ident, conns = TRIVIAL[name]
        cs = "".join(f'<ssd:Connector name="{n}" kind="{k}"><ssc:{types.get(f"{name}.{n}", t)}/>'
                     f'</ssd:Connector>' for n, k, t in conns)
        comps += (f'<ssd:Component name="{name}" source="resources/{ident}.fmu">'
                  f'<ssd:Connectors>{cs}</ssd:Connectors>'
                  f'{bindings if name == "integrator" else ""}</ssd:Component>')
    links = "".join(f'<ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" '
                    f'endConnector="{d}">{t}</ssd:Connection>' for a, b, c, d, t in connections)
    exp = '<ssd:DefaultExperiment startTime="0" stopTime="1"/>' if experiment else ""
    (folder / "SystemStructure.ssd").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>'
        f'<ssd:SystemStructureDescription xmlns:ssd="{NS["ssd"]}" xmlns:ssc="{NS["ssc"]}" '
        f'xmlns:ssv="{NS["ssv"]}" version="1.0" name="trivial"><ssd:System name="s">'
        f'<ssd:Elements>{comps}</ssd:Elements><ssd:Connections>{links}</ssd:Connections>'
        f'</ssd:System>{exp}</ssd:SystemStructureDescription>')
    return folder


def cosim(ssp, scenario=None, tmp=None, **kw):
    """(columns, rows) of a run of ``ssp`` (its variant ``scenario``)
    recording the robot's signals; its CSV in ``tmp``, else in a
    temporary folder of its own (never beside a system the session shares)."""
    if tmp is None:
        with tempfile.TemporaryDirectory(prefix="fjr_cosim_") as own:
            return cosim(ssp, scenario, own, **kw)
    config = load(ssp, variant=scenario)
    execution = Execution(config, scenario, record=tuple(DIAGNOSTICS), **kw)
    observer = CSVObserver(Path(tmp) / f"{scenario}-{kw.get('algorithm', 'gs')}.csv",
                           execution.columns())
    try:
        execution.run(observer)
    finally:
        observer.close()
        execution.close()
        config.close()
    return observer.columns, observer.array()
