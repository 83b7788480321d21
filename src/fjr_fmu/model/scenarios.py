"""The named scenarios: one definition each (reused by the SSP parameter sets).

Experiment 1's premise is the full state of the plant as it is (notes 5):
its transform estimator (eq 19) reads the plant through the plant's true
parameters, payload included, while the controller keeps its own nominal
("hat") model, against which its robustness is judged. The ``-nominal``
scenarios give the transform the controller's model instead: a separate,
worse case (under the 0.98 kg block it misreads q'' and q''' by about 8 %).

=======================  ==========================================================
name                     what it shows
=======================  ==========================================================
exp1                     paper's simulation: noise-free, transform estimator,
                         nominal plant = controller model
exp1-nosmc               exp1 with Kd = 0: what the switching term buys without
                         any model error
exp1-payload             plant carries the 0.98 kg block, controller nominal,
                         transform with the true parameters (true state)
exp1-payload-nosmc       the same with Kd = 0: what the switching term buys
exp1-payload-nominal     the same plant, the transform through the controller's
                         nominal model (what eq 19's model error costs)
exp1-payload-lqe         the same plant, x estimated without the model: the LQE
                         on the noise-free q, q'
exp1-mismatch            controller uses the I-DEAS column, plant the sine sweep,
                         true state
exp1-mismatch-nominal    the same, the transform through the I-DEAS column
exp2                     the paper's full system: payload, sensor noise, LQE
exp2-rest                exp2 after 0.5 s at rest at A: the controller holds the
                         preload open loop while the filter converges (3.5 s:
                         run it with --stop-time 3.5)
free                     no wall: both coordinates position-controlled
=======================  ==========================================================
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .parameters import (NOISE_FREE, Estimation, Gains, Integration, Noise, Payload, Robot,
                         Sampling, Setup, Task, Wall)
from .validated import ParameterError

TRANSFORM_MODELS = ("plant", "controller")


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop run needs. ``transform_model`` names the
    robot the estimator reads the plant through: ``plant`` (its true
    parameters, experiment 1's premise) or ``controller`` (the nominal
    model, the ``-nominal`` scenarios)."""

    name: str
    doc: str
    setup: Setup = field(default_factory=Setup)              # the plant's world
    controller_robot: Robot = field(default_factory=Robot)   # the "hat" model
    gains: Gains = field(default_factory=Gains)
    noise: Noise = NOISE_FREE
    estimation: Estimation = Estimation(mode="transform")
    sampling: Sampling = field(default_factory=Sampling)
    integration: Integration = field(default_factory=Integration)
    transform_model: str = "plant"

    def __post_init__(self) -> None:
        if self.transform_model not in TRANSFORM_MODELS:
            raise ParameterError(f"Scenario.transform_model = {self.transform_model!r} is not "
                                 f"one of {', '.join(TRANSFORM_MODELS)}")

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)

    def group(self, name: str, component: str):
        """Parameter group ``name`` as ``component`` (plant, estimator,
        controller) sees it: the robot is each one's own, every other group
        is the scenario's one."""
        if name == "robot":
            return {"plant": self.setup.robot, "estimator": self.estimator_robot,
                    "controller": self.controller_robot}[component]
        s = self.setup
        return {"payload": s.payload, "wall": s.wall, "task": s.task, "noise": self.noise,
                "estimation": self.estimation, "gains": self.gains, "sampling": self.sampling,
                "integration": self.integration}[name]

    @property
    def estimator_robot(self) -> Robot:
        """The estimator's robot: the plant's own (the arm with its payload,
        as the plant adds it: :attr:`Setup.plant_robot`) or the controller's."""
        return self.setup.plant_robot if self.transform_model == "plant" else self.controller_robot

    @property
    def steps(self) -> int:
        """Samples in the task; the task must be a whole number of them."""
        n = round(self.setup.task.duration / self.sampling.h)
        if abs(n * self.sampling.h - self.setup.task.duration) > 1e-9 * self.sampling.h:
            raise ParameterError(f"Sampling.h = {self.sampling.h!r} does not divide the "
                                 f"task duration {self.setup.task.duration:g} s")
        return n


_PAYLOAD = Setup(payload=Payload())

_NO_SMC = Gains(Kd_p=0.0, Kd_f=0.0)

SCENARIOS = {s.name: s for s in [
    Scenario("exp1", "noise-free, transform estimator, nominal plant"),
    Scenario("exp1-nosmc", "exp1 without the switching term (Kd = 0)", gains=_NO_SMC),
    Scenario("exp1-payload", "plant with the 0.98 kg block, controller nominal, true state",
             setup=_PAYLOAD),
    Scenario("exp1-payload-nosmc", "exp1-payload without the switching term (Kd = 0)",
             setup=_PAYLOAD, gains=_NO_SMC),
    Scenario("exp1-payload-nominal", "exp1-payload with the transform through the "
             "controller's nominal model", setup=_PAYLOAD, transform_model="controller"),
    Scenario("exp1-payload-lqe", "exp1-payload with the LQE on noise-free q, q' instead of eq 19",
             setup=_PAYLOAD, estimation=Estimation(mode="lqe", q_f1=1e4, q_f2=1e4,
                                                   r_q=1e-6, r_qd=1e-6)),
    Scenario("exp1-mismatch", "controller I-DEAS parameters, plant sine sweep, true state",
             controller_robot=Robot.ideas()),
    Scenario("exp1-mismatch-nominal", "exp1-mismatch with the transform through the "
             "controller's I-DEAS model", controller_robot=Robot.ideas(),
             transform_model="controller"),
    Scenario("exp2", "payload, sensor noise, LQE estimator (the paper's full system)",
             setup=_PAYLOAD, noise=Noise(), estimation=Estimation(mode="lqe")),
    Scenario("exp2-rest", "exp2 after 0.5 s at A, the preload held while the filter converges",
             setup=Setup(payload=Payload(), task=Task(t_rest=0.5)), noise=Noise(),
             estimation=Estimation(mode="lqe")),
    Scenario("free", "no wall: both end-effector coordinates position-controlled",
             setup=Setup(wall=Wall(model="none"))),
]}

DEFAULT = "exp2"


def scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
