"""The Python API (fjr_fmu.run, fjr_fmu.sweep): the CLI's master and results."""

import numpy as np
import pytest

import fjr_fmu
from fjr_fmu.app.api import RunResult
from fjr_fmu.app.cli import main
from fjr_fmu.cosim.results import load_csv
from systems import parameter_set, trivial_ssd


@pytest.mark.slow
def test_run_equals_the_cli_csv_to_the_bit(system, tmp_path):
    out = tmp_path / "r.csv"
    settings = ["--parameter-set", "exp1", "--stop-time", "0.5", "--set", "plant.payload.m=0.5"]
    assert main(["run", str(system), *settings, "-o", str(out)]) == 0
    columns, data = load_csv(out)
    r = fjr_fmu.run(system, parameter_set="exp1", stop_time=0.5, set={"plant.payload.m": 0.5})
    assert r.columns == columns and r.data.shape == data.shape == (501, len(columns))
    # the CSV holds each double as the shortest text that reads back as it: equal bits
    assert np.array_equal(r.data.view(np.int64), data.view(np.int64))
    assert np.array_equal(r["plant.y"], data[:, columns.index("plant.y")])
    assert set(r.summary) >= {"max |P_d - P| (m)", "min f (N)"}


def test_an_unknown_column_names_the_close_ones(system):
    r = fjr_fmu.run(system, stop_time=0.01)
    with pytest.raises(KeyError, match=r"did you mean plant\.y"):
        r["plant.yy"]


def test_an_unknown_column_far_from_every_name_has_no_hint():
    r = RunResult(["time", "plant.y"], np.zeros((1, 2)), {})
    with pytest.raises(KeyError) as refused:
        r["controller.tau[1]"]
    assert refused.value.args[0] == "no column 'controller.tau[1]' in the results"


def test_a_run_returns_every_step_of_the_parameter_set_asked_for(trivial_fmus, tmp_path):
    # gain.y = k u = 0.5 * 3 into the integrator: x = 1.5 t (Euler is exact
    # for a constant). Two bindings of x_max: SSP 1.0 applies both, the
    # last wins; the older systems' named parameter set "low" is the first.
    bindings = (parameter_set("low", {"x_max": 0.1}).removesuffix("</ssd:ParameterBindings>")
                + parameter_set("high", {"x_max": 100.0}).removeprefix("<ssd:ParameterBindings>"))
    folder = trivial_ssd(tmp_path / "sys", trivial_fmus, [("gain", "y", "integrator", "u", "")],
                         bindings=bindings)
    r = fjr_fmu.run(folder, stop_time=0.2, step_size=0.01, record=("integrator.x",))
    assert len(r) == 21 and np.allclose(r["time"], np.linspace(0, 0.2, 21), rtol=0, atol=1e-15)
    assert np.allclose(r["integrator.x"], 1.5 * r["time"], rtol=1e-12, atol=1e-15)   # rounding
    with pytest.raises(Exception, match=r"x = 0\.1\d* exceeds x_max = 0\.1"):
        fjr_fmu.run(folder, parameter_set="low", stop_time=0.2, step_size=0.01)


def test_bad_input_is_refused_as_the_cli_refuses_it(system):
    with pytest.raises(Exception, match="payload.m"):
        fjr_fmu.run(system, stop_time=0.01, set={"plant.payload.m": -1.0})


def test_to_pandas(system):
    pandas = pytest.importorskip("pandas")
    r = fjr_fmu.run(system, stop_time=0.01)
    df = r.to_pandas()
    assert isinstance(df, pandas.DataFrame) and list(df.columns) == r.columns


def test_sweep_is_the_cli_sweep_of_the_same_settings(tmp_path, monkeypatch):
    # what fjr-cosim sweep is handed, read by its own parser, and the rows
    # of the CSV it writes (a stand-in here: a real sweep takes seconds)
    from fjr_fmu.app import cli
    from fjr_fmu.app.cli_parser import _parser
    handed = []

    def sweep_cli(argv):
        handed.append(argv)
        out = argv[argv.index("-o") + 1]
        with open(out, "w") as f:
            f.write("plant.payload.m,status,max |P_d - P| (m)\n0.5,ok,0.25\n1.0,failed,\n")
        return 0
    monkeypatch.setattr(cli, "main", sweep_cli)
    out = tmp_path / "s.csv"
    rows = fjr_fmu.sweep("system.ssp", {"plant.payload.m": [0.5, 1.0]}, set={"plant.noise.seed": 3},
                         samples=4, stop_time=0.2, output=out)
    command = ("sweep system.ssp --vary plant.payload.m=0.5,1.0 --set plant.noise.seed=3 "
               "--samples 4 --stop-time 0.2 -o").split() + [str(out)]
    assert vars(_parser(handed[0]).parse_args(handed[0])) == vars(_parser(command).parse_args(command))
    assert rows == [{"plant.payload.m": "0.5", "status": "ok", "max |P_d - P| (m)": 0.25},
                    {"plant.payload.m": "1.0", "status": "failed", "max |P_d - P| (m)": ""}]


@pytest.mark.slow
def test_sweep_rows_are_those_of_single_runs(system, tmp_path):
    pytest.importorskip("distributed")
    rows = fjr_fmu.sweep(system, {"plant.noise.seed": "1:2"}, stop_time=0.2, workers=1,
                         output=tmp_path / "s.csv")
    assert sorted(row["plant.noise.seed"] for row in rows) == ["1", "2"]
    for row in rows:
        single = fjr_fmu.run(system, stop_time=0.2, set={"plant.noise.seed": int(row["plant.noise.seed"])})
        assert row["status"] == "ok"
        # the sweep's floats have 17 significant digits: they read back as the same double
        assert row["max |P_d - P| (m)"] == single.summary["max |P_d - P| (m)"]
