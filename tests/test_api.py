"""The Python API (fjr_fmu.run, fjr_fmu.sweep): the CLI's master and results."""

import numpy as np
import pytest

import fjr_fmu
from fjr_fmu.app.cli import main
from fjr_fmu.cosim.results import load_csv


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


def test_bad_input_is_refused_as_the_cli_refuses_it(system):
    with pytest.raises(Exception, match="payload.m"):
        fjr_fmu.run(system, stop_time=0.01, set={"plant.payload.m": -1.0})


def test_to_pandas(system):
    pandas = pytest.importorskip("pandas")
    r = fjr_fmu.run(system, stop_time=0.01)
    df = r.to_pandas()
    assert isinstance(df, pandas.DataFrame) and list(df.columns) == r.columns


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
