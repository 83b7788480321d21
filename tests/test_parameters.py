"""Parameters: Table I as printed, payload per the notes, clear errors."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sl

from fjr_fmu.model import arm as model
from fjr_fmu.model.parameters import Gains, Integration, Noise, Payload, Robot, Setup, Task, Wall
from fjr_fmu.model.validated import ParameterError, Range, describe

ALL = (Robot, Payload, Wall, Task, Gains, Noise, Integration)


def test_table_one_both_columns():
    # Values typed from Table I of the paper (not produced by the code).
    sweep = Robot.sine_sweep()
    assert (sweep.d1, sweep.d2, sweep.d3) == (2.087, 0.216, 0.084)
    assert (sweep.k1, sweep.k2, sweep.Im1, sweep.Im2) == (125.56, 31.27, 0.1224, 0.0168)
    assert (sweep.bl1, sweep.bl2, sweep.bm1, sweep.bm2) == (2.041, 0.242, 1.254, 0.119)
    ideas = Robot.ideas()
    assert (ideas.d1, ideas.d2, ideas.d3) == (2.110, 0.223, 0.085)
    assert (ideas.k1, ideas.k2, ideas.Im1, ideas.Im2) == (198.49, 51.11, 0.1226, 0.017)
    assert (ideas.l1, ideas.l2) == (sweep.l1, sweep.l2) == (0.400, 0.350)
    assert Robot.named("ideas") == ideas and Robot.named("sine_sweep") == sweep


def test_a_column_not_in_table_one_is_refused_naming_both():
    with pytest.raises(ParameterError) as refused:
        Robot.named("measured")
    assert str(refused.value) == ("Robot.column = 'measured' is outside the allowed range "
                                  "('sine_sweep', 'ideas'): a column of Table I")


def _joint_resonances_hz(robot):
    """Undamped eigenfrequencies of links + motors linearised at q2 = 90 deg."""
    Dq = model.D(robot, np.array([[0.0, np.pi / 2]]))[0]
    mass = sl.block_diag(Dq, robot.Im)
    stiffness = np.block([[robot.K, -robot.K], [-robot.K, robot.K]])
    w2 = sl.eigh(stiffness, mass, eigvals_only=True)
    return np.sqrt(w2[2:]) / (2 * np.pi)       # two rigid-body modes at 0


def test_sine_sweep_matches_the_measured_resonances():
    # Section 6.1: the robot resonates at 5.2 and 7.5 Hz; the notes give
    # 5.25 and 7.55 Hz for the sine-sweep set, 6.6 and 9.6 Hz for I-DEAS.
    np.testing.assert_allclose(_joint_resonances_hz(Robot.sine_sweep()), [5.25, 7.55], atol=0.01)
    np.testing.assert_allclose(_joint_resonances_hz(Robot.ideas()), [6.6, 9.6], atol=0.01)


def test_payload_increments_match_the_notes():
    # Notes section 1: dd = 0.1670, 0.0392, 0.0102 for 0.98 kg at a2 = 0.10 m
    # as a 5 cm cube; rounded there to 4 decimals.
    loaded = Robot.sine_sweep().with_payload(Payload())
    np.testing.assert_allclose([loaded.d1, loaded.d2, loaded.d3], [2.254, 0.2552, 0.0942], atol=6e-5)
    assert Robot().with_payload(Payload(m=0.0)) == Robot()


def test_payload_position_must_give_physical_links():
    lo, hi = Robot.ideas().a2_consistent_range()
    assert lo == pytest.approx(0.044, abs=5e-4) and hi == pytest.approx(0.152, abs=5e-4)
    with pytest.raises(ParameterError, match=r"Payload\.a2 = 0\.2 .*\(0\.04\d*, 0\.15\d*\)"):
        Robot().with_payload(Payload(a2=0.2))


@pytest.mark.parametrize("cls, name, value, pattern", [
    (Robot, "k1", -1.0, r"Robot\.k1 = -1\.0 .* \(0, inf\).*stiffness of joint 1"),
    (Robot, "Im2", 0.0, r"Robot\.Im2 = 0\.0 .* \(0, inf\)"),
    (Robot, "d3", float("nan"), r"Robot\.d3 = nan"),
    (Robot, "bl1", -0.1, r"Robot\.bl1 = -0\.1 .* \[0, inf\)"),
    (Payload, "m", -1.0, r"Payload\.m = -1\.0 .* \[0, 50\]"),
    (Wall, "model", "sticky", r"Wall\.model = 'sticky' .*'rigid', 'compliant', 'none'"),
    (Wall, "k_w", 0.0, r"Wall\.k_w = 0\.0"),
    (Task, "T_move", 0.0, r"Task\.T_move = 0\.0"),
    (Gains, "phi_p", -2.0, r"Gains\.phi_p = -2\.0"),
    (Noise, "sigma_q", -0.05, r"Noise\.sigma_q = -0\.05"),
    (Integration, "substeps", 0, r"Integration\.substeps = 0 .*\[1, 10000\]"),
    (Robot, "k2", "stiff", r"Robot\.k2 = 'stiff' .*not a number"),
])
def test_out_of_range_values_name_parameter_value_and_range(cls, name, value, pattern):
    with pytest.raises(ParameterError, match=pattern):
        cls(**{name: value})


def test_inertia_must_be_positive_definite_for_every_q2():
    # d1 d3 - d3^2 - d2^2 > 0 is det D at cos q2 = +-1.
    with pytest.raises(ParameterError, match=r"Robot\.d1 .*positive definite"):
        Robot(d1=0.5, d2=0.216, d3=0.084)   # 0.042 - 0.007 - 0.0467 < 0
    Robot(d1=0.7, d2=0.216, d3=0.084)       # 0.0588 - 0.0071 - 0.0467 > 0


@pytest.mark.parametrize("x_w, task", [
    (0.80, Task()),                            # beyond l1 + l2 = 0.75 m
    (-0.8, Task()),
    (0.03, Task(y_A=-0.02, y_B=0.02)),         # inside |l1 - l2| = 0.05 m
])
def test_wall_out_of_reach_is_refused(x_w, task):
    with pytest.raises(ParameterError, match=r"Wall\.x_w = .*out of reach"):
        Setup(wall=Wall(x_w=x_w), task=task)


def test_every_parameter_documents_symbol_unit_doc_and_range():
    for cls in ALL:
        for row in describe(cls):
            assert row["symbol"] and row["unit"] and row["doc"], row
            assert isinstance(row["allowed"], (Range, tuple)), row
            cls(**{row["name"]: row["default"]})       # every default is valid


def test_parameters_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Robot().k1 = 1.0


def test_docs_parameter_table_is_generated_from_the_code():
    from pathlib import Path

    from fjr_fmu.model.parameters import DOCUMENTED, markdown_table
    page = (Path(__file__).resolve().parents[1] / "docs" / "scenarios-and-parameters.md").read_text()
    assert markdown_table(DOCUMENTED) in page, \
        "docs/scenarios-and-parameters.md's parameter table is stale: paste `python -m fjr_fmu.model.parameters`"


@pytest.mark.parametrize("make, message", [
    (lambda: Robot(k2="stiff"), "Robot.k2 = 'stiff' is outside the allowed range (0, inf): not a number"),
    (lambda: Robot(k2=True), "Robot.k2 = True is outside the allowed range (0, inf): not a number"),
    (lambda: Robot(d3=float("nan")),
     "Robot.d3 = nan is outside the allowed range (0, inf): not a finite number"),
    (lambda: Noise(sigma_q=float("inf")),
     "Noise.sigma_q = inf is outside the allowed range [0, inf): not a finite number"),
    (lambda: Payload(m=50.5), "Payload.m = 50.5 is outside the allowed range [0, 50]: "
                              + dict((r["name"], r["doc"]) for r in describe(Payload))["m"]),
    (lambda: Wall(model="sticky"), "Wall.model = 'sticky' is outside the allowed range "
                                   "('rigid', 'compliant', 'none'): "
                                   + dict((r["name"], r["doc"]) for r in describe(Wall))["model"]),
])
def test_each_kind_of_refusal_says_the_whole_sentence(make, message):
    # the one sentence a user reads: owner.name = value, the range, the reason
    with pytest.raises(ParameterError) as e:
        make()
    assert str(e.value) == message
