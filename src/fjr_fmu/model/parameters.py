"""All parameters of the system, in one place.

Every number the maths uses lives here as a field of a frozen dataclass whose
metadata carries the paper's symbol, the unit, a description and the allowed
range. FMU variables, SSP parameter sets, docs and tests are generated from or
checked against these fields; nothing else defines a default.

Sources: Table I of the paper (both columns), engineering notes sections 1-5.

=============  ==========  ======================================  ========
identifier     symbol      meaning                                 source
=============  ==========  ======================================  ========
l1, l2         l_i         link lengths                            Table I
d1, d2, d3     d_i         inertia constants of D(q)               eq 5, 8
bl1, bl2       b_li        link (joint) viscous friction           Table I
bm1, bm2       b_mi        motor viscous friction                  Table I
k1, k2         k_i         joint stiffness                         Table I
Im1, Im2       I_mi        rotor inertia                           Table I
m, a2, side    -           payload block: mass, position, size     notes 1
x_w            x_w         wall position (plane x = x_w)           notes 2
kp, kf         kappa_p,f   sliding-surface gains                   eq 33-34
phi_p, phi_f   phi_s       boundary-layer thickness                eq 63
=============  ==========  ======================================  ========
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .validated import ANY, INF, NON_NEGATIVE, POSITIVE, Range, Validated, fail, markdown_table, parameter


# --- the robot (Table I) --------------------------------------------------

@dataclass(frozen=True)
class Robot(Validated):
    """Two-link flexible-joint arm, eqs 1-8. Defaults: Table I, sine sweep."""

    l1: float = parameter(0.400, "l_1", "m", "length of link 1", POSITIVE)
    l2: float = parameter(0.350, "l_2", "m", "length of link 2", POSITIVE)
    d1: float = parameter(2.087, "d_1", "kg m2", "inertia constant d1 of D(q)", POSITIVE)
    d2: float = parameter(0.216, "d_2", "kg m2", "inertia constant d2 of D(q)", NON_NEGATIVE)
    d3: float = parameter(0.084, "d_3", "kg m2", "inertia constant d3 of D(q)", POSITIVE)
    bl1: float = parameter(2.041, "b_l1", "N m s/rad", "viscous friction of joint 1 (link side)", NON_NEGATIVE)
    bl2: float = parameter(0.242, "b_l2", "N m s/rad", "viscous friction of joint 2 (link side)", NON_NEGATIVE)
    bm1: float = parameter(1.254, "b_m1", "N m s/rad", "viscous friction of motor 1", NON_NEGATIVE)
    bm2: float = parameter(0.119, "b_m2", "N m s/rad", "viscous friction of motor 2", NON_NEGATIVE)
    k1: float = parameter(125.56, "k_1", "N m/rad", "stiffness of joint 1", POSITIVE)
    k2: float = parameter(31.27, "k_2", "N m/rad", "stiffness of joint 2", POSITIVE)
    Im1: float = parameter(0.1224, "I_m1", "kg m2", "rotor inertia of motor 1", POSITIVE)
    Im2: float = parameter(0.0168, "I_m2", "kg m2", "rotor inertia of motor 2", POSITIVE)

    def check(self) -> None:
        # det D(q) = d1 d3 - d3^2 - d2^2 cos^2 q2 is smallest at cos^2 q2 = 1.
        # (Squares as products, here and in Payload: x ** 2 is the platform's
        # pow, whose last bit differs between C libraries; the C spells them alike.)
        det_min = self.d1 * self.d3 - self.d3 * self.d3 - self.d2 * self.d2
        if det_min <= 0:
            fail("Robot", "d1", self.d1, f"(({self.d3 * self.d3 + self.d2 * self.d2:g})/d3, inf)",
                 f"D(q) must be positive definite for every q2: "
                 f"d1 d3 - d3^2 - d2^2 = {det_min:g} <= 0")

    @classmethod
    def sine_sweep(cls) -> Robot:
        """Table I, sine-sweep identification: the nominal set."""
        return cls()

    @classmethod
    def ideas(cls) -> Robot:
        """Table I, I-DEAS solid model. It gives no dampings: those of the
        sine sweep are kept, so the two sets differ in inertia and stiffness."""
        return cls(d1=2.110, d2=0.223, d3=0.085, k1=198.49, k2=51.11,
                   Im1=0.1226, Im2=0.017)

    @classmethod
    def named(cls, name: str) -> Robot:
        """The Table I column called ``name``: 'sine_sweep' or 'ideas'."""
        columns = {"sine_sweep": cls.sine_sweep, "ideas": cls.ideas}
        if name not in columns:
            fail("Robot", "column", name, tuple(columns), "a column of Table I")
        return columns[name]()

    def with_payload(self, payload: Payload) -> Robot:
        """The arm carrying ``payload`` at the link-2 centre of mass (notes 1)."""
        lo, hi = self.a2_consistent_range()
        if payload.m > 0 and not lo < payload.a2 < hi:
            fail("Payload", "a2", payload.a2, Range(lo, hi, True, True),
                 "link 2 centre of mass must give I2 > 0 and a positive link-1 "
                 "inertia for this robot")
        dd1, dd2, dd3 = payload.inertia_increments(self.l1)
        return dataclasses.replace(self, d1=self.d1 + dd1, d2=self.d2 + dd2,
                                   d3=self.d3 + dd3)

    def a2_consistent_range(self) -> tuple[float, float]:
        """Link-2 centre-of-mass distances a2 for which eq 8 gives physical
        links: I2 = d3 - d2 a2 / l1 > 0 and I1 + m1 a1^2 + m_r2 l1^2 =
        d1 - d3 - d2 l1 / a2 > 0."""
        lo = self.d2 * self.l1 / (self.d1 - self.d3) if self.d1 > self.d3 else INF
        hi = self.d3 * self.l1 / self.d2 if self.d2 > 0 else INF
        return lo, hi

    @cached_property
    def K(self) -> np.ndarray:
        return np.diag([self.k1, self.k2])

    @cached_property
    def Im(self) -> np.ndarray:
        return np.diag([self.Im1, self.Im2])

    @cached_property
    def Bl(self) -> np.ndarray:
        return np.diag([self.bl1, self.bl2])

    @cached_property
    def Bm(self) -> np.ndarray:
        return np.diag([self.bm1, self.bm2])

    @cached_property
    def reach(self) -> tuple[float, float]:
        """Inner and outer radius of the workspace."""
        return abs(self.l1 - self.l2), self.l1 + self.l2


@dataclass(frozen=True)
class Payload(Validated):
    """A steel block at the centre of mass of link 2 (the paper's 0.98 kg).

    Modelled as a cube of side ``side`` at distance ``a2`` from joint 2, so
    dd1 = m (l1^2 + a2^2) + Ib, dd2 = m l1 a2, dd3 = m a2^2 + Ib, with
    Ib = m side^2 / 6 (notes 1). m = 0 is no payload."""

    m: float = parameter(0.98, "m_b", "kg", "payload mass", Range(0.0, 50.0))
    a2: float = parameter(0.10, "a_2", "m", "distance of the payload (= link-2 centre of mass) from joint 2", POSITIVE)
    side: float = parameter(0.05, "s_b", "m", "side of the cubic payload", NON_NEGATIVE)

    def inertia_increments(self, l1: float) -> tuple[float, float, float]:
        Ib = self.m * (self.side * self.side) / 6.0
        return (self.m * (l1 * l1 + self.a2 * self.a2) + Ib,
                self.m * l1 * self.a2,
                self.m * (self.a2 * self.a2) + Ib)


NO_PAYLOAD = Payload(m=0.0)


# --- the environment and the task ------------------------------------------

CONTACT_MODELS = ("rigid", "compliant", "none")


@dataclass(frozen=True)
class Wall(Validated):
    """The straight frictionless wall x = x_w with normal n = [1, 0] (notes 2).

    ``model`` is 'rigid' (unilateral constraint), 'compliant' (spring-damper
    k_w, c_w acting only while pressing) or 'none' (free motion; the task
    then runs along the line x = x_w where the wall would be)."""

    model: str = parameter("rigid", "-", "-", "contact model", CONTACT_MODELS)
    x_w: float = parameter(0.50, "x_w", "m", "wall position: the plane x = x_w", ANY)
    k_w: float = parameter(1.0e5, "k_w", "N/m", "stiffness of the compliant wall", POSITIVE)
    c_w: float = parameter(50.0, "c_w", "N s/m", "damping of the compliant wall", NON_NEGATIVE)

    n = np.array([1.0, 0.0])   # normal, from the robot into the wall
    t = np.array([0.0, 1.0])   # tangent: the direction of P


@dataclass(frozen=True)
class Task(Validated):
    """The contact task of notes section 3.

    The end effector moves along the wall x = x_w from A = (x_w, y_A) to
    B = (x_w, y_B) in ``T_move`` seconds and back in as long, with the
    9th-order rest-to-rest profile, while the normal force rises from the
    preload f0 to f_max during the first move and is then held."""

    y_A: float = parameter(-0.20, "y_A", "m", "start and end point A along the wall", ANY)
    y_B: float = parameter(0.20, "y_B", "m", "turning point B along the wall", ANY)
    T_move: float = parameter(1.5, "T", "s", "duration of each of the two moves", POSITIVE)
    f0: float = parameter(1.0, "f_0", "N", "preload: normal force at rest at A", NON_NEGATIVE)
    f_max: float = parameter(12.0, "f_max", "N", "normal force held after the first move", NON_NEGATIVE)
    t_rest: float = parameter(0.0, "t_r", "s", "rest at A before the first move (the estimator "
                              "converges while the controller holds the preload)", NON_NEGATIVE)

    @property
    def duration(self) -> float:
        return self.t_rest + 2.0 * self.T_move


# --- controller and sensors --------------------------------------------------

@dataclass(frozen=True)
class Gains(Validated):
    """Sliding-mode controller gains (section 5, paper values for kp, kf,
    phi_p, phi_f). The switching gains Kd_p, Kd_f default to the bound of
    eq 52 for the paper's uncertainty, the 0.98 kg block
    (:func:`fjr_fmu.model.controller.switching_gains`; a test keeps them there)."""

    # The sliding surfaces use kp^4 and kf^2 (eqs 33, 34): bounded so they stay finite.
    kp: float = parameter(25.0, "kappa_p", "1/s", "position sliding-surface gain",
                          Range(0.0, 1e76, lo_open=True))
    kf: float = parameter(60.0, "kappa_f", "1/s", "force sliding-surface gain",
                          Range(0.0, 1e150, lo_open=True))
    phi_p: float = parameter(2.0, "phi_p", "m/s3", "position boundary-layer thickness", POSITIVE)
    phi_f: float = parameter(5.0, "phi_f", "N/s", "force boundary-layer thickness", POSITIVE)
    Kd_p: float = parameter(1050.0, "K_d,p", "m/s4", "position switching gain (0: no switching term)", NON_NEGATIVE)
    Kd_f: float = parameter(400.0, "K_d,f", "N/s2", "force switching gain (0: no switching term)", NON_NEGATIVE)


@dataclass(frozen=True)
class Noise(Validated):
    """Gaussian sensor noise, given as standard deviations (the paper's
    N(0, 0.05) and N(0, 0.01) read as std). Seeded: same seed, same run."""

    sigma_q: float = parameter(0.05, "sigma_q", "rad", "std of link-angle noise", NON_NEGATIVE)
    sigma_qd: float = parameter(0.01, "sigma_qd", "rad/s", "std of link-velocity noise", NON_NEGATIVE)
    sigma_qm: float = parameter(0.05, "sigma_qm", "rad", "std of motor-angle noise", NON_NEGATIVE)
    sigma_qmd: float = parameter(0.01, "sigma_qmd", "rad/s", "std of motor-velocity noise", NON_NEGATIVE)
    sigma_f: float = parameter(0.0, "sigma_f", "N", "std of force-sensor noise", NON_NEGATIVE)
    seed: int = parameter(1, "-", "-", "seed of the noise generator",
                          Range(0, 2 ** 31 - 1))      # an fmi2Integer (C int) holds it all


NOISE_FREE = Noise(sigma_q=0.0, sigma_qd=0.0, sigma_qm=0.0, sigma_qmd=0.0, sigma_f=0.0)


ESTIMATOR_MODES = ("transform", "lqe")


@dataclass(frozen=True)
class Estimation(Validated):
    """State estimation (section 5.3). ``transform``: experiment 1, the
    inverse of T on noise-free link and motor measurements. ``lqe``:
    experiment 2, Kalman filters on q'''' = v + w (per joint) and f'' = w.

    q_f1, q_f2 (the paper's Qf) are the spectral densities of w: how far the
    true q'''' may stray from the commanded v (model mismatch). r_q, r_qd,
    r_f (Rf) are the sensor noise std the filter assumes; r_q and r_qd
    default to the Noise defaults. The prior std of q'', q''' (and f') is
    the spread of the unknown initial state beyond the first measurement."""

    mode: str = parameter("lqe", "-", "-", "estimator: transform (exp 1) or lqe (exp 2)", ESTIMATOR_MODES)
    q_f1: float = parameter(0.1, "Q_f1", "rad2/s7", "process-noise density on q1''''", POSITIVE)
    q_f2: float = parameter(0.1, "Q_f2", "rad2/s7", "process-noise density on q2''''", POSITIVE)
    r_q: float = parameter(0.05, "R_q", "rad", "link-angle noise std assumed by the filter", POSITIVE)
    r_qd: float = parameter(0.01, "R_qd", "rad/s", "link-velocity noise std assumed by the filter", POSITIVE)
    prior_qdd: float = parameter(10.0, "-", "rad/s2", "prior std of the initial q''", POSITIVE)
    prior_qddd: float = parameter(100.0, "-", "rad/s3", "prior std of the initial q'''", POSITIVE)
    q_force: float = parameter(1.0e6, "Q_ff", "N2/s3", "process-noise density on f''", POSITIVE)
    r_f: float = parameter(0.01, "R_f", "N", "force noise std assumed by the f, f' filter", POSITIVE)
    prior_fd: float = parameter(10.0, "-", "N/s", "prior std of the initial f'", POSITIVE)


@dataclass(frozen=True)
class Sampling(Validated):
    """The 1 kHz digital controller: sample time = communication step."""

    h: float = parameter(1.0e-3, "h", "s", "sample time of sensors, estimator and controller",
                         Range(0.0, 1.0, lo_open=True))


# --- numerics ------------------------------------------------------------------

@dataclass(frozen=True)
class Integration(Validated):
    """How the plant integrates inside one communication step.

    Sub-steps of the fixed-step integrator per step, the Baumgarte gains
    that keep the rigid contact constraint from drifting
    (phi'' + 2 alpha phi' + beta^2 phi = 0), and the speed beyond which the
    loop is taken to have diverged (the task moves the joints at well under
    1 rad/s; absurd gains drive them past any physical speed long before
    the numbers overflow)."""

    substeps: int = parameter(1, "-", "-", "integrator sub-steps per communication step", Range(1, 10000))
    alpha: float = parameter(50.0, "alpha", "1/s", "Baumgarte velocity gain", NON_NEGATIVE)
    beta: float = parameter(50.0, "beta", "1/s", "Baumgarte position gain", NON_NEGATIVE)
    omega_max: float = parameter(1000.0, "omega_max", "rad/s",
                                 "link or motor speed taken as divergence", POSITIVE)


# --- the whole set-up -----------------------------------------------------

@dataclass(frozen=True)
class Setup:
    """Plant, environment and task together, with the checks that need them
    all: the task must lie inside the workspace. (The parts validated
    themselves.)"""

    robot: Robot = field(default_factory=Robot)
    payload: Payload = field(default_factory=lambda: NO_PAYLOAD)
    wall: Wall = field(default_factory=Wall)
    task: Task = field(default_factory=Task)

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        r_in, r_out = self.robot.reach
        for name, y in (("y_A", self.task.y_A), ("y_B", self.task.y_B)):
            r = math.hypot(self.wall.x_w, y)
            if not r_in < r < r_out:
                fail("Wall", "x_w", self.wall.x_w,
                     Range(r_in, r_out, True, True),
                     f"task point ({self.wall.x_w:g}, {y:g}) ({name}) is at "
                     f"distance {r:g} m from the base, out of reach of the arm")
        self.robot.with_payload(self.payload)

    @cached_property
    def plant_robot(self) -> Robot:
        """The arm the plant simulates: Table I set plus payload."""
        return self.robot.with_payload(self.payload)


DOCUMENTED = (Robot, Payload, Wall, Task, Gains, Noise, Estimation, Sampling, Integration)

if __name__ == "__main__":
    print(markdown_table(DOCUMENTED))
