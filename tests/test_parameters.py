"""Parameters: Table I as printed, payload per the notes, clear errors."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sl

from fjr_fmu.model import arm as model
from fjr_fmu.model.parameters import Gains, Integration, Noise, Payload, Robot, Setup, Task, Wall
from fjr_fmu.model.scenarios import Scenario, scenario
from fjr_fmu.model.validated import POSITIVE, ParameterError, Range, Validated, describe, fail, parameter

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


def test_a_cube_payload_adds_its_own_inertia_about_its_centre():
    # dd3 is the block's inertia about joint 2: the integral of r^2 dm over
    # a cube of side s centred at distance a2 (2-point Gauss-Legendre per
    # axis is exact for this quadratic integrand; rounding only: rel 1e-12).
    # dd1 - dd3 = m l1^2 and dd2 = m l1 a2 are the point-mass terms of eq 8.
    m, a2, side, l1 = 1.2, 0.15, 0.3, 0.4
    nodes, weights = np.polynomial.legendre.leggauss(2)
    x, y = np.meshgrid(a2 + side / 2 * nodes, side / 2 * nodes)
    w = np.outer(weights, weights) / 4                   # the cube's mass fractions
    about_joint2 = m * np.sum(w * (x * x + y * y))
    dd1, dd2, dd3 = Payload(m=m, a2=a2, side=side).inertia_increments(l1)
    assert dd3 == pytest.approx(about_joint2, rel=1e-12)
    assert dd1 - dd3 == pytest.approx(m * l1 * l1, rel=1e-12)
    assert dd2 == pytest.approx(m * l1 * a2, rel=1e-12)


# d1 - d3 = 1, d2 = d3 = 1/4, l1 = 1/2: the ends of a2's range are dyadic
# (lo = d2 l1 / (d1 - d3) = 1/8, hi = d3 l1 / d2 = 1/2) and exact.
DYADIC = Robot(l1=0.5, d1=1.25, d2=0.25, d3=0.25)


@pytest.mark.parametrize("a2", [0.125, 0.5])
def test_a_payload_at_either_end_of_its_range_leaves_a_massless_link(a2):
    # eq 8 with the payload at a2: I2 = d3 - d2 a2 / l1 and the link-1
    # inertia d1 - d3 - d2 l1 / a2; at an end of the range one is exactly 0,
    # not positive, so the payload is refused; just inside, accepted.
    r = DYADIC
    assert min(r.d3 - r.d2 * a2 / r.l1, r.d1 - r.d3 - r.d2 * r.l1 / a2) == 0.0
    with pytest.raises(ParameterError, match=r"Payload\.a2 = "):
        r.with_payload(Payload(a2=a2))
    inside = a2 * (1.01 if a2 == 0.125 else 0.99)
    assert r.with_payload(Payload(a2=inside)).d1 > r.d1


def test_no_payload_is_no_payload_wherever_its_a2_lies():
    # m = 0 is no payload (Payload's doc): a2 = 0.2, outside the range for
    # a 0.98 kg block, does not matter then.
    assert Robot().with_payload(Payload(m=0.0, a2=0.2)) == Robot()


def test_a_link_2_without_mass_offset_takes_a_payload_anywhere():
    # d2 = 0: I2 = d3 and the link-1 inertia d1 - d3 do not depend on a2.
    robot = Robot(d2=0.0)
    assert robot.a2_consistent_range() == (0.0, float("inf"))
    assert robot.with_payload(Payload(a2=5.0)).d3 > robot.d3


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
    with pytest.raises(ParameterError, match=r"Robot\.d1 .*positive definite"):
        Robot(d1=2.0, d2=1.0, d3=1.0)       # 2 - 1 - 1 = 0, exactly: D singular at q2 = 0


@pytest.mark.parametrize("x_w, task", [
    (0.80, Task()),                            # beyond l1 + l2 = 0.75 m
    (-0.8, Task()),
    (0.03, Task(y_A=-0.02, y_B=0.02)),         # inside |l1 - l2| = 0.05 m
])
def test_wall_out_of_reach_is_refused(x_w, task):
    with pytest.raises(ParameterError, match=r"Wall\.x_w = .*out of reach"):
        Setup(wall=Wall(x_w=x_w), task=task)


SHORT_ARM = Robot(l1=0.5, l2=0.25)           # reach (0.25, 0.75) m, both exact


@pytest.mark.parametrize("x_w, y", [(0.15, 0.2), (0.45, 0.6)])   # 3-4-5: r = 0.25, 0.75 exactly
def test_a_task_point_on_the_edge_of_the_workspace_is_refused(x_w, y):
    # At r = |l1 - l2| the arm is folded, at l1 + l2 stretched: q2 = pi or 0,
    # where the Jacobian is singular. The other point (y = 0.05) is inside.
    with pytest.raises(ParameterError, match=r"\(y_A\) .*out of reach"):
        Setup(robot=SHORT_ARM, wall=Wall(x_w=x_w), task=Task(y_A=y, y_B=0.05))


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
    # cross-field rules; numbers by hand: 0.4^2 + 0.3^2 = 0.25, 0.5 * 0.4 - 0.25 = -0.05
    (lambda: Robot(d1=0.5, d2=0.3, d3=0.4),
     "Robot.d1 = 0.5 is outside the allowed range ((0.25)/d3, inf): D(q) must be positive "
     "definite for every q2: d1 d3 - d3^2 - d2^2 = -0.05 <= 0"),
    (lambda: DYADIC.with_payload(Payload(a2=0.6)),
     "Payload.a2 = 0.6 is outside the allowed range (0.125, 0.5): link 2 centre of mass must "
     "give I2 > 0 and a positive link-1 inertia for this robot"),
    (lambda: Setup(robot=SHORT_ARM, wall=Wall(x_w=0.6), task=Task(y_A=-0.8, y_B=0.0)),
     "Wall.x_w = 0.6 is outside the allowed range (0.25, 0.75): task point (0.6, -0.8) (y_A) "
     "is at distance 1 m from the base, out of reach of the arm"),
    (lambda: Setup(robot=SHORT_ARM, wall=Wall(x_w=0.6), task=Task(y_A=0.0, y_B=0.8)),
     "Wall.x_w = 0.6 is outside the allowed range (0.25, 0.75): task point (0.6, 0.8) (y_B) "
     "is at distance 1 m from the base, out of reach of the arm"),
    (lambda: fail("Probe", "x", 2, Range(0, 1)), "Probe.x = 2 is outside the allowed range [0, 1]"),
])
def test_each_kind_of_refusal_says_the_whole_sentence(make, message):
    # the one sentence a user reads: owner.name = value, the range, the reason
    with pytest.raises(ParameterError) as e:
        make()
    assert str(e.value) == message


@pytest.mark.parametrize("value, allowed, printed, inside", [
    (1.0, Range(0.0, 1.0), "[0, 1]", True),
    (1.0, Range(0.0, 1.0, hi_open=True), "[0, 1)", False),
    (0.0, Range(0.0, 1.0), "[0, 1]", True),
    (0.0, Range(0.0, 1.0, lo_open=True), "(0, 1]", False),
])
def test_a_range_holds_an_end_exactly_when_it_prints_it_closed(value, allowed, printed, inside):
    assert str(allowed) == printed
    assert (value in allowed) is inside


def test_a_parameter_field_carries_its_default_and_metadata():
    @dataclasses.dataclass(frozen=True)
    class Probe(Validated):
        x: float = parameter(2.5, "x_p", "m", "probe length", POSITIVE)

    assert describe(Probe) == [{"name": "x", "default": 2.5, "symbol": "x_p", "unit": "m",
                                "doc": "probe length", "allowed": POSITIVE}]
    assert Probe().x == 2.5
    with pytest.raises(ParameterError, match=r"^Probe\.x = -1\.0 .* \(0, inf\): probe length$"):
        Probe(x=-1.0)


def test_an_unknown_scenario_or_transform_model_names_the_choices():
    with pytest.raises(ParameterError, match=r"^unknown scenario 'exp3'; choose one of "
                                             r"exp1, exp1-nosmc, .*, exp2, exp2-rest, free$"):
        scenario("exp3")
    with pytest.raises(ParameterError, match=r"^Scenario\.transform_model = 'estimator' is not "
                                             r"one of plant, controller$"):
        Scenario("probe", "a bad transform model", transform_model="estimator")
