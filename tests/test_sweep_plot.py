"""fjr-cosim plot of a sweep's CSV: the sweep's figures, axes with units,
a grid's values as box plots."""

import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.app.sweep.report import Sweep, axis_label, varied_names
from fjr_fmu.app.sweep.rows import read_rows

# every test here is an integration run (processes, a whole system): not in the quick loop
pytestmark = pytest.mark.slow

pytest.importorskip("distributed")
pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def grid(system, tmp_path_factory):
    """A 21 x 2 grid of short runs (21 payload masses: more than the
    table's 20 groups)."""
    out = tmp_path_factory.mktemp("sweep") / "grid.csv"
    assert main(["sweep", str(system), "--stop-time", "0.02", "--workers", "1", "-o", str(out),
                 "--vary", "plant.payload.m=0:2:21", "--vary", "plant.noise.seed=1:2"]) == 0
    return out


def test_plot_draws_a_sweeps_csv(grid, tmp_path, capsys):
    capsys.readouterr()
    assert main(["plot", str(grid), "-o", str(tmp_path / "figs")]) == 0
    drawn = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert drawn == ["sweep-heatmap.png", "sweep-histograms.png", "sweep-plant.noise.seed.png",
                     "sweep-plant.payload.m.png"]
    assert capsys.readouterr().out.count("figure: ") == 4


def test_the_varied_names_and_their_units(grid):
    header, _ = read_rows(grid)
    assert varied_names(header) == ("plant.payload.m", "plant.noise.seed")
    assert axis_label("plant.payload.m") == "plant.payload.m (kg)"
    assert axis_label("plant.noise.seed") == "plant.noise.seed"          # no unit


def test_a_grids_21_values_are_box_plots(grid):
    s = Sweep(grid, ("plant.payload.m", "plant.noise.seed"))
    assert s.boxes(0) and len(s.per_value(0)) == 21
    assert [v for v, _ in s.per_value(0)][:3] == ["0.0", "0.1", "0.2"]     # numeric order
