"""system.ssp, the master and fjr-cosim run."""

import json
import os
import re
import subprocess
import sys
import zipfile
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fjr_fmu.app import cli
from fjr_fmu.app.cli import main
from fjr_fmu.model.closedloop import simulate
from fjr_fmu.cosim.algorithm import start_links
from fjr_fmu.cosim.execution import Execution, MasterError
from fjr_fmu.cosim.transfer import Link
from fjr_fmu.cosim.results import CSVObserver, load_csv
from fjr_fmu.model.scenarios import DEFAULT, SCENARIOS
from fjr_fmu.cosim.ssp_read import load
from fjr_fmu.cosim.ssp_xml import NS, parse
from systems import cosim, trivial_ssd

H = 1e-3
SAMPLERS = ("estimator", "controller")


@lru_cache(maxsize=None)
def reference(name):
    return simulate(SCENARIOS[name])


# --- the SSP file -------------------------------------------------------------

def test_every_variant_and_its_parameter_sets_are_valid_ssp(system, tmp_path):
    # the schema check of every SSD at the root (each a variant) and every
    # .ssv, by the reader's own validation against fmpy's SSP 1.0 XSDs
    with zipfile.ZipFile(system) as z:
        z.extractall(tmp_path)
        names = z.namelist()
    ssds = sorted(n for n in names if "/" not in n and n.endswith(".ssd"))
    assert ssds == sorted(["SystemStructure.ssd"] + [f"{n}.ssd" for n in SCENARIOS if n != DEFAULT])
    for name in names:
        if name.endswith(".ssv"):
            parse(tmp_path / name, "SystemStructureParameterValues.xsd")
    for ssd in ssds:
        doc = parse(tmp_path / ssd, "SystemStructureDescription.xsd")
        scenario = DEFAULT if ssd == "SystemStructure.ssd" else ssd[:-len(".ssd")]
        assert doc.get("name") == scenario and doc.get("description") == SCENARIOS[scenario].doc
        components = [c.get("name") for c in doc.iterfind("ssd:System/ssd:Elements/ssd:Component", NS)]
        assert components == ["estimator", "controller", "plant"]
        algorithm = doc.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                             "osp:FixedStepAlgorithm", NS)
        assert algorithm.get("baseStepSize") == "0.001"
        # each variant lasts its scenario's task (exp2-rest: 0.5 s more)
        stop = float(doc.find("ssd:DefaultExperiment", NS).get("stopTime"))
        assert stop == SCENARIOS[scenario].setup.task.duration == (3.5 if scenario == "exp2-rest" else 3.0)
        for c in doc.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
            bindings = c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
            assert [b.get("source") for b in bindings] == [f"resources/{scenario}/{c.get('name')}.ssv"]
        connectors = list(doc.iterfind(".//ssd:Connector", NS))
        assert connectors and all(len(list(c)) == 1 for c in connectors)      # typed


def _ssp_1_0_values(root, ssd):
    """Each component's parameters as SSP 1.0 applies them, read here with
    ElementTree alone: every ParameterBinding in document order (its .ssv,
    or inline values, under its prefix), a later value replacing an earlier."""
    from xml.etree import ElementTree as ET
    doc = ET.parse(root / ssd).getroot()
    kinds = {"Real": float, "Integer": int, "Boolean": lambda v: v in ("true", "1"), "String": str}
    out = {}
    for c in doc.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        values = out.setdefault(c.get("name"), {})
        for b in c.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            pset = (ET.parse(root / b.get("source")).getroot() if b.get("source")
                    else b.find("ssd:ParameterValues/ssv:ParameterSet", NS))
            for p in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
                (v,) = list(p)
                kind = v.tag.split("}")[1]
                values[b.get("prefix", "") + p.get("name")] = kinds[kind](v.get("value"))
    return out


def test_the_ssp_1_0_reading_of_system_ssp_is_exp2_and_of_each_variant_its_scenario(system,
                                                                                 tmp_path):
    # SSP 1.0 applies every binding of a component in order; so does this
    # test's own reader. SystemStructure.ssd must mean exp2 to it, each
    # other SSD its own scenario: the scenario's every field (each
    # component's view of it: parameter_values, what the FMUs' parameters
    # are) and a few physical values written out by hand.
    from fjr_fmu.app.system import parameter_values
    with zipfile.ZipFile(system) as z:
        z.extractall(tmp_path)
    default = _ssp_1_0_values(tmp_path, "SystemStructure.ssd")
    assert default["plant"]["payload.m"] == 0.98                  # the 0.98 kg block
    assert default["plant"]["noise.sigma_q"] == 0.05               # exp2's sensor noise, rad
    assert default["estimator"]["estimation.mode"] == "lqe"
    assert default["plant"]["wall.model"] != "none"                # not free's reading
    for name, sc in SCENARIOS.items():
        ssd = "SystemStructure.ssd" if name == DEFAULT else f"{name}.ssd"
        assert _ssp_1_0_values(tmp_path, ssd) == parameter_values(sc), name


def test_the_reader_gives_each_variant_its_scenario(system):
    config = load(system)
    try:
        assert list(config.variants) == [DEFAULT] + sorted(n for n in SCENARIOS if n != DEFAULT)
        assert config.name == DEFAULT and config.parameter_set_names() == list(config.variants)
        assert config.parameters()["plant"]["payload.m"] == ("Real", 0.98)
    finally:
        config.close()
    values = {}
    for name in SCENARIOS:
        config = load(system, variant=name)
        try:
            assert config.name == name and config.stop_time == SCENARIOS[name].setup.task.duration
            values[name] = {c: {k: v for k, (_, v) in p.items()}
                            for c, p in config.parameters(name).items()}
        finally:
            config.close()
    assert values["exp1"]["plant"]["payload.m"] == 0.0
    assert values["exp1-mismatch"]["controller"]["robot.k1"] == 198.49
    assert values["exp1-payload-nosmc"]["controller"]["gains.Kd_p"] == 0.0
    # Experiment 1 reads the plant as it is: the estimator's robot is the
    # sine sweep plus the block (notes 1: d = 2.254, 0.2552, 0.0942),
    # the -nominal sets keep the controller's.
    for name, d1 in (("exp1-payload", 2.254), ("exp1-payload-nominal", 2.087)):
        assert values[name]["estimator"]["robot.d1"] == pytest.approx(d1, abs=5e-4), name
    assert values["exp1-payload"]["estimator"]["robot.d2"] == pytest.approx(0.2552, abs=5e-5)
    assert values["exp1-payload"]["estimator"]["robot.d3"] == pytest.approx(0.0942, abs=5e-5)
    assert values["exp1-mismatch"]["estimator"]["robot.k1"] == 125.56
    assert values["exp1-mismatch-nominal"]["estimator"]["robot.k1"] == 198.49


# --- co-simulation equals the in-process loop -----------------------------------

def _column(ref, name):
    m = re.match(r"(.*)\[(\d)\]$", name)
    return ref[m.group(1)][:, int(m.group(2)) - 1] if m else ref[name]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_gauss_seidel_equals_the_in_process_loop(system, name, tmp_path):
    # A sampler (estimator, controller) holds, over the step from t_k, what
    # it computed at t_k: its value recorded at t_k+1 is the in-process value
    # at t_k. With that, every signal agrees to 1e-9 (in fact bit for bit).
    columns, data = cosim(system, name, tmp_path, stop_time=SCENARIOS[name].setup.task.duration)
    ref = reference(name)
    assert len(data) == len(ref["time"]) == SCENARIOS[name].steps + 1
    np.testing.assert_array_equal(data[:, 0], ref["time"])
    for j, column in enumerate(columns[1:], 1):
        component, variable = column.split(".", 1)
        expected = _column(ref, variable)
        got = data[1:, j] if component in SAMPLERS else data[:, j]
        expected = expected[:-1] if component in SAMPLERS else expected
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9, err_msg=column)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_jacobi_stays_stable(system, name, tmp_path):
    # Jacobi delays every transfer by a step: the torque of t_k reaches the
    # plant at t_k+1, so the arm lags by about max|P_d'| h. Stable means no
    # more than that: the Gauss-Seidel error plus 2 h max|P_d'|.
    from fjr_fmu.app.summary import robot_summary
    stop = SCENARIOS[name].setup.task.duration
    columns, data = cosim(system, name, tmp_path, algorithm="jacobi", stop_time=stop)
    assert np.all(np.isfinite(data))
    jacobi = robot_summary(columns, data)
    gs_columns, gs_data = cosim(system, name, tmp_path, stop_time=stop)
    gauss = robot_summary(gs_columns, gs_data)
    peak_speed = 0.4 / 1.5 * 315 / 128
    assert jacobi["max |P_d - P| (m)"] <= gauss["max |P_d - P| (m)"] + 2 * H * peak_speed
    if SCENARIOS[name].setup.wall.model != "none":
        assert jacobi["min f (N)"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("flavour", ["system", "standalone_system"])
def test_libcosim_runs_the_same_ssp_and_equals_jacobi_on_its_time_base(flavour, request, tmp_path):
    # libcosim: Jacobi, SystemStructure.ssd with each component's first
    # binding (its only one: exp2), time from integer nanoseconds. Our
    # master with the same coupling and time base on exp2 gives the same
    # numbers; the standalone C FMUs' system.ssp alike.
    system = request.getfixturevalue(flavour)
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    columns, ours = cosim(system, DEFAULT, tmp_path, algorithm="jacobi", time_base="nanoseconds")
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(ssp_path=str(system))
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {n: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for n, i in index.items()}
    for column in columns[1:]:
        component, variable = column.split(".", 1)
        observer.start_time_series(index[component], value_reference=refs[component][variable],
                                   variable_type=CosimVariableType.REAL)
    assert execution.simulate_until(target_time=int(3e9))
    for j, column in enumerate(columns[1:], 1):
        component, variable = column.split(".", 1)
        _, _, values = observer.time_series_real_samples(index[component], refs[component][variable],
                                                         from_step=0, sample_count=3001)
        values = np.array(values)
        assert len(values) >= 3000
        np.testing.assert_allclose(values, ours[:len(values), j], rtol=0, atol=1e-9, err_msg=column)


# --- the master on other FMUs --------------------------------------------------------

@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_initial_transfer_goes_through_the_transformation_into_row_0(trivial_fmus, tmp_path,
                                                                          algorithm):
    # gain: y = k u, k = 0.5, u = 3 unconnected: y starts at 1.5; gain2.u is
    # fed 2 gain.y + 0.5 = 3.5 through the transformation, so gain2.y starts
    # at 0.5 * 3.5 = 1.75 in row 0 already (its own u = 3 would give 1.5, the
    # value untransformed 0.75, the factor alone 1.5, the offset alone 1.0);
    # constant from then on. Sums and products of halves: exact in binary.
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [
        ("gain", "y", "gain2", "u", '<ssc:LinearTransformation factor="2" offset="0.5"/>')])
    execution = Execution(load(folder), step_size=0.25, algorithm=algorithm,
                          record=("gain.y", "gain2.y"))
    observer = CSVObserver(tmp_path / "r.csv", execution.columns())
    execution.run(observer)
    observer.close()
    execution.close()
    columns, data = load_csv(tmp_path / "r.csv")
    assert columns[-2:] == ["gain.y", "gain2.y"] and data[0, 0] == 0.0
    assert list(data[0, -2:]) == [1.5, 1.75]
    assert np.all(data[:, -1] == 1.75)


def test_master_runs_other_fmus_with_a_linear_transformation(trivial_fmus, tmp_path):
    # gain: y = k u with k = 0.5, u = 3 (its start value, unconnected);
    # integrator: x' = u, fed by 2 y + 1 = 4: x(t) = 4 t exactly (Euler is
    # exact for a constant input). The gain has direct feedthrough, so
    # Gauss-Seidel steps it first, whatever the SSD order.
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [
        ("gain", "y", "integrator", "u", '<ssc:LinearTransformation factor="2" offset="1"/>')])
    warnings = []
    config = load(folder)
    execution = Execution(config, step_size=0.01, warn=warnings.append)
    assert [execution.slaves[i].name for i in execution.order] == ["gain", "integrator"]
    observer = CSVObserver(tmp_path / "r.csv", execution.columns())
    execution.run(observer)
    observer.close()
    execution.close()
    columns, data = load_csv(tmp_path / "r.csv")
    assert columns == ["time", "gain.y"]
    np.testing.assert_allclose(data[:, 1], 1.5, rtol=1e-15)
    execution2 = Execution(load(folder), step_size=0.01, record=("integrator.x",))
    observer2 = CSVObserver(tmp_path / "r2.csv", execution2.columns())
    execution2.run(observer2)
    observer2.close()
    execution2.close()
    _, data2 = load_csv(tmp_path / "r2.csv")
    np.testing.assert_allclose(data2[:, 2], 4.0 * data2[:, 0], rtol=1e-12, atol=1e-15)
    assert not warnings


def test_missing_step_size_falls_back_with_a_warning(trivial_fmus, tmp_path):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    warnings = []
    execution = Execution(load(folder), warn=warnings.append)
    assert execution.h == 1e-3 and "no step size" in warnings[0]
    execution.close()


def test_an_algebraic_loop_is_an_error_naming_the_components(trivial_fmus, tmp_path):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [
        ("gain", "y", "gain2", "u", ""), ("gain2", "y", "gain", "u", "")])
    with pytest.raises(MasterError, match="algebraic loop: gain -> gain2"):
        Execution(load(folder), step_size=0.01)


# --- the command line ---------------------------------------------------------------

@pytest.mark.parametrize("name, hint", [
    ("label_lenght", "; did you mean integrator.label_length?"),     # given without its component
    ("gain.qqqq", ""),                                                # nothing close: no hint
])
def test_an_unknown_name_to_record_is_one_line_with_the_closest_names(trivial_fmus, tmp_path, capsys,
                                                                      name, hint):
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")])
    assert main(["run", str(folder), "--step-size", "0.01", "--record", name,
                 "-o", str(tmp_path / "r.csv")]) == 2
    assert capsys.readouterr().err == (f"fjr-cosim run: error: cannot record {name!r}: "
                                       f"no such component.variable{hint}\n")


def test_run_writes_results_and_a_summary(system, tmp_path, capsys):
    out = tmp_path / "results.csv"
    assert main(["run", str(system), "--stop-time", "0.2", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "results:" in printed and "max |P_d - P| (m)" in printed and "min f (N)" in printed
    columns, data = load_csv(out)
    assert columns[0] == "time" and "plant.y" in columns and "controller.tau[1]" in columns
    assert len(data) == 201
    mat = tmp_path / "results.mat"
    assert main(["run", str(system), "--stop-time", "0.01", "-o", str(mat)]) == 0
    from scipy.io import loadmat
    content = loadmat(str(mat))
    assert content["plant_y"].size == 11


@pytest.mark.slow
def test_validate_passes_our_files_and_counts_problems(system, trivial_fmus, tmp_path, capsys):
    assert main(["validate", str(system)]) == 0
    fmu = tmp_path / "FjrPlant.fmu"
    with zipfile.ZipFile(system) as z:
        fmu.write_bytes(z.read("resources/FjrPlant.fmu"))
    assert main(["validate", str(fmu)]) == 0
    # A plain pythonfmu FMU lacks InitialUnknowns (engineering notes 9).
    assert main(["validate", str(trivial_fmus["trivial_gain"])]) == 1
    assert "InitialUnknowns" in capsys.readouterr().out
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "nope", "")])
    assert main(["validate", str(folder)]) >= 2          # two FMU problems + the connection
    assert "connection to integrator.nope: component 'integrator' declares no connector 'nope'" in capsys.readouterr().out


@pytest.mark.slow
def test_run_with_plot_draws_the_figures(system, tmp_path, capsys):
    figures = tmp_path / "figures"
    assert main(["run", str(system), "--stop-time", "0.1", "-o", str(tmp_path / "r.csv"),
                 "--plot", str(figures)]) == 0
    names = sorted(p.name for p in figures.glob("*.png"))
    assert names == sorted(["trajectories.png", "errors.png", "joint_angles.png", "joint_rates.png",
                            "motors.png", "torques.png"])
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in figures.glob("*.png"))
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "r.csv"), "-o", str(tmp_path / "again")]) == 0
    assert len(list((tmp_path / "again").glob("*.png"))) == 6
    said = capsys.readouterr()                               # one line per figure
    assert sorted(said.out.splitlines()) == [f"figure: {tmp_path / 'again' / n}" for n in names]
    assert said.err == ""


@pytest.mark.slow
def test_build_says_one_line_per_fmu_as_it_is_written(tmp_path, capsys):
    from fjr_fmu.fmu import build
    dest = tmp_path / "build"
    assert main(["build", str(dest)]) == 0
    said = capsys.readouterr()
    assert said.out.splitlines() == [str(dest / f"{n}.fmu") for n in build.SLAVES] + \
        [str(dest / "system.ssp")]
    assert said.err == ""


def test_a_standalone_build_says_one_line_per_fmu_and_a_platform_left_out(tmp_path, capsys,
                                                                         monkeypatch):
    # as the build above, and a platform left out a warning on stderr (its
    # compilers and binaries stood in for: a real build takes 30 s)
    from fjr_fmu.fmu import standalone
    left_out = "win64: no x86_64-w64-mingw32-gcc (Debian package gcc-mingw-w64-x86-64): left out"
    monkeypatch.setattr(standalone, "compilers", lambda: {"linux64": "cc"})
    monkeypatch.setattr(standalone, "missing_platforms", lambda: [left_out])

    def build_one(d, dest, platforms, tmp, binary):
        (dest / f"{d.identifier}.fmu").write_bytes(binary(d, "linux64"))
        return dest / f"{d.identifier}.fmu"
    monkeypatch.setattr(standalone, "build_one_standalone", build_one)
    monkeypatch.setattr(standalone, "compile_objects", lambda platform, folder: [])
    monkeypatch.setattr(standalone, "compile_binary", lambda d, platform, objects: b"")
    dest = tmp_path / "standalone"
    assert main(["build", "--standalone", str(dest)]) == 0
    said = capsys.readouterr()
    assert said.out.splitlines() == [str(dest / f"{d.identifier}.fmu") for d in standalone.LOOP] + \
        [str(dest / "system.ssp")]
    assert said.err == f"fjr-cosim build: warning: {left_out}\n"


def _titles(monkeypatch, argv) -> list[str]:
    """``fjr-cosim argv`` (exit 0) and the titles of the figures it saves,
    read from the figures themselves."""
    from matplotlib.figure import Figure
    titles, savefig = [], Figure.savefig

    def saving(fig, *args, **kwargs):
        titles.append(fig.get_suptitle())
        return savefig(fig, *args, **kwargs)
    with monkeypatch.context() as m:
        m.setattr(Figure, "savefig", saving)
        assert main(argv) == 0
    return titles


@pytest.mark.slow
def test_plot_titles_a_runs_figures_with_its_scenario_as_run_plot_does(system, tmp_path,
                                                                       monkeypatch):
    pytest.importorskip("matplotlib")
    out = tmp_path / "r.csv"
    drawn = _titles(monkeypatch, ["run", str(system), "--parameter-set", "exp1", "--stop-time",
                                  "0.05", "-o", str(out), "--plot", str(tmp_path / "a")])
    assert len(drawn) == 6 and all(t.endswith(": exp1") for t in drawn), drawn
    # the CSV stays a plain table; what the run was is beside it
    header = out.read_text().splitlines()[0]
    assert header.startswith("time,") and "exp1" not in header
    record = json.loads((tmp_path / "r.csv.json").read_text())
    assert (record["variant"], record["parameter set"], record["stop time"]) == ("exp1", "exp1", 0.05)
    assert _titles(monkeypatch, ["plot", str(out), "-o", str(tmp_path / "b")]) == drawn
    (tmp_path / "r.csv.json").unlink()               # a CSV without its record: today's titles
    bare = _titles(monkeypatch, ["plot", str(out), "-o", str(tmp_path / "c")])
    assert bare == [t.removesuffix(": exp1") for t in drawn]


@pytest.mark.parametrize("logs, status, why", [
    ([], 3, "fmi2DoStep returned fmi2Error and logged nothing"),
    ([(3, "plant: step at t = 0.25 s failed: x too big")], 3, "x too big"),
    ([(3, "plant: initialisation failed: k = -1")], 2, "k = -1"),
    ([(4, "plant: restoring an FMU state failed: damaged")], 4,    # the master does not say that
     "restoring an FMU state failed: damaged"),
    ([(0, "plant: busy")], 5, "fmi2DoStep returned fmi2Pending (the FMU would finish the step "
                              "asynchronously, which FMI 2.0 allows only after the master asked "
                              "for it; fjr-cosim never does); it logged: busy"),
    ([], 7, "fmi2DoStep returned 7 (not an fmi2Status) and logged nothing"),
])
def test_an_fmu_failure_is_its_logged_words_or_else_its_status(logs, status, why):
    from fjr_fmu.cosim.execution import _why
    from fjr_fmu.cosim.fmu import Slave
    from fjr_fmu.cosim.transfer import call_error
    slave = Slave("plant", None, None, "", {}, logs=logs)
    assert _why(slave, call_error("fmi2DoStep", status)) == why
    assert slave.fatal == (status == 4)


def test_each_component_logs_to_its_own_list(system):
    # fmpy shares one callback struct among instances by default: messages
    # would land with whichever instance set its logger last.
    config = load(system, variant="exp1")
    execution = Execution(config, "exp1", stop_time=0.01)
    try:
        execution.initialise()
        plant = execution.slaves[execution.index["plant"]]
        plant.fmu.setReal([plant.variables["tau[1]"].valueReference], [float("nan")])
        with pytest.raises(MasterError, match=r"^plant: input tau\[1\] is not finite \(nan\) "
                                              r"\(at doStep, t = 0 s\)$"):
            execution._call(plant, "doStep", 0.0, plant.fmu.doStep, 0.0, 1e-3)
        others = [s for s in execution.slaves if s is not plant]
        assert all(not any("tau[1]" in m for _, m in s.logs) for s in others)
    finally:
        execution.close()
        config.close()


def _all_reals(execution):
    """(component, variable) -> value of every Real of every slave."""
    out = {}
    for s in execution.slaves:
        reals = [v for v in s.md.modelVariables if v.type == "Real"]
        out.update(zip([(s.name, v.name) for v in reals],
                       s.fmu.getReal([v.valueReference for v in reals])))
    return out


def test_initial_values_flow_in_their_order_and_settle_in_two_rounds(system, monkeypatch):
    """The plant's start outputs use no input, the estimator's the plant's
    readings, the controller's the estimate (InitialUnknowns): in that
    order one round carries the start values and a second finds no change;
    the values are those of the SSD's order (three rounds), to the bit."""
    config = load(system)
    results = {}
    for order in ("start", "ssd"):
        execution = Execution(config, "exp2")
        try:
            sources = [execution.slaves[link.source].name
                       for link in start_links(execution.slaves, execution.links)]
            assert list(dict.fromkeys(sources)) == ["plant", "estimator", "controller"]
            if order == "ssd":
                execution.start_links = execution.links
            rounds, transfer = [], execution._transfer
            monkeypatch.setattr(execution, "_transfer",
                                lambda links, t: rounds.append(transfer(links, t)) or rounds[-1])
            execution.initialise()
            results[order] = rounds, _all_reals(execution)
        finally:
            execution.close()
    config.close()
    assert results["start"][0] == [True, False]
    assert len(results["ssd"][0]) > 2
    assert results["start"][1] == results["ssd"][1]


def test_the_start_order_follows_initial_dependencies_and_leaves_cycles_in_the_ssds_order():
    def slave(*start_inputs):
        return SimpleNamespace(start_inputs=lambda: set(start_inputs))

    def link(source, target, name):
        return Link(source, 0, target, 0, "Real", 1.0, 0.0, "y", name)
    # 0 <- 1 <- 2 in start values; 3 for nobody (its input is no start input)
    slaves = [slave("a"), slave("b"), slave(), slave()]
    links = [link(1, 0, "a"), link(0, 3, "not a start input"), link(2, 1, "b")]
    assert [(k.source, k.target) for k in start_links(slaves, links)] == [(2, 1), (1, 0), (0, 3)]
    # 0 and 1 wait for each other: a cycle may have several fixed points, and
    # the SSD's order picks the one the rounds settle on (as it always did)
    slaves = [slave("a"), slave("b", "c"), slave()]
    links = [link(1, 0, "a"), link(0, 1, "b"), link(2, 1, "c")]
    assert start_links(slaves, links) == links


# --- fjr-cosim run against the paper and the in-process loop -------------------------

SIM_P, SIM_V, SIM_F = 0.25e-3, 1.25e-3, 0.006      # the paper's simulation figures


def _run_cli(system, name, out, capsys):
    # the whole task: a scenario with a rest runs longer than system.ssp's default
    stop = repr(SCENARIOS[name].setup.task.duration)
    assert main(["run", str(system), "--parameter-set", name, "--stop-time", stop, "-o", str(out)]) == 0
    printed = {}
    for line in capsys.readouterr().out.splitlines():
        if line.startswith("  "):
            key, value = line.strip().rsplit(" ", 1)
            printed[key.strip()] = value
    return printed, *load_csv(out)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["exp1", "exp1-payload"])
def test_run_meets_the_paper_simulation_figures_inside_the_boundary_layer(system, name, tmp_path,
                                                                          capsys):
    printed, columns, data = _run_cli(system, name, tmp_path / "r.csv", capsys)
    assert float(printed["max |P_d - P| (m)"]) <= SIM_P
    assert float(printed["max |P_d' - P'| (m/s)"]) <= SIM_V
    assert float(printed["max |f_d - f| (N)"]) <= SIM_F
    gains = SCENARIOS[name].gains
    late = data[:, 0] > 0.1 + H                # S of t_k is recorded at t_k+1
    assert np.abs(data[late, columns.index("controller.S_p")]).max() <= gains.phi_p
    assert np.abs(data[late, columns.index("controller.S_f")]).max() <= gains.phi_f


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_the_run_summary_equals_the_in_process_figures(system, name, tmp_path, capsys):
    # The in-process loop measures on the analytic P_d, P_d' of the
    # trajectory; the run must print the same figures (P_d' from the
    # controller's P_d_dot, not a difference quotient), to 1e-9 in value
    # and digit for digit as printed.
    from fjr_fmu.model.closedloop import tracking_errors
    from fjr_fmu.app.summary import RobotSummary
    printed, columns, data = _run_cli(system, name, tmp_path / "r.csv", capsys)
    ref = reference(name)
    e = tracking_errors(SCENARIOS[name], ref)
    expected = {"max |P_d - P| (m)": e["P"], "max |P_d' - P'| (m/s)": e["V"],
                "max |f_d - f| (N)": e["f"], "max |tau[1]| (N m)": e["tau"][0],
                "max |tau[2]| (N m)": e["tau"][1], "min f (N)": ref["f"].min()}
    summary = RobotSummary(columns)
    for start in range(0, len(data), 7):       # in blocks, as the run feeds it
        summary.rows(data[start:start + 7])
    figures = summary.result()
    assert set(printed) == set(figures) == set(expected)
    for key, value in expected.items():
        assert figures[key] == pytest.approx(value, rel=0, abs=1e-9), key
        assert printed[key] == f"{value:.6g}", key


@pytest.mark.slow
def test_a_run_that_would_cut_the_task_says_so(system, tmp_path, capsys):
    # each variant stops at the end of its task (exp2-rest at 3.5 s); a
    # --set that lengthens the task does not move the stop time
    out = ["-o", str(tmp_path / "r.csv")]
    assert main(["run", str(system), "--set", "controller.task.t_rest=0.5"] + out) == 0
    assert "the task of exp2 lasts 3.5 s" in capsys.readouterr().err
    assert main(["run", str(system), "--parameter-set", "exp2-rest", "--set",
                 "controller.task.t_rest=0"] + out) == 0
    assert "the task of exp2-rest lasts 3 s" in capsys.readouterr().err
    assert main(["run", str(system), "--parameter-set", "exp2-rest"] + out) == 0
    assert "(3501 rows)" in capsys.readouterr().out
    assert main(["run", str(system), "--stop-time", "0.1"] + out) == 0
    assert main(["run", str(system)] + out) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("command", [["fjr-cosim"], [sys.executable, "-m", "fjr_fmu"]],
                         ids=["console script", "python -m"])
def test_the_command_ends_a_run_at_once_with_its_output_whole(system, tmp_path, command):
    # after a run the process skips the interpreter's teardown (os._exit):
    # what it printed must still reach a pipe whole, and its exit code hold
    if command[0] == "fjr-cosim":
        command = [str(Path(sys.executable).with_name("fjr-cosim"))]
    out = tmp_path / "r.csv"
    done = subprocess.run(command + ["run", str(system), "--stop-time", "0.2", "-o", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"results: {out} (201 rows)") and "min f (N)" in done.stdout
    assert len(load_csv(out)[1]) == 201
    bad = subprocess.run(command + ["run", str(system), "--stop-time", "0.2", "-o", str(out),
                                    "--set", "plant.robot.k1=-1"], capture_output=True, text=True)
    assert bad.returncode == 1 and "k1" in bad.stderr and bad.stderr.count("\n") == 1, bad.stderr


# what the command's process sees once numpy is imported: the BLAS variables, its threads
_BLAS_PROBE = """
import os, sys
from fjr_fmu.app import cli
def probe():
    import numpy
    numpy.ones((8, 8)) @ numpy.ones((8, 8))
    print(os.environ["OPENBLAS_NUM_THREADS"], os.environ["MKL_NUM_THREADS"],
          len(os.listdir("/proc/self/task")))
    return 0
cli.main = probe
cli.entry()
"""


@pytest.mark.parametrize("given", [None, "2"])
def test_the_command_runs_blas_on_one_thread_unless_told_otherwise(given):
    # OpenBLAS starts a thread per core at numpy's import and they spin
    # after each call: CPU a parallel user's other runs need, no speed for
    # our 8 x 8 matrices
    env = {k: v for k, v in os.environ.items() if k not in cli.BLAS_THREADS}
    if given:
        env["OPENBLAS_NUM_THREADS"] = given
    done = subprocess.run([sys.executable, "-c", _BLAS_PROBE], env=env, capture_output=True,
                          text=True, check=True)
    openblas, mkl, threads = done.stdout.split()
    assert (openblas, mkl) == (given or "1", "1")
    if not given:
        assert threads == "1"          # the main thread only: no pool
