"""The named scenarios: one definition each (reused by the SSP parameter sets).

=====================  ==========================================================
name                   what it shows
=====================  ==========================================================
exp1                   paper's simulation: noise-free, transform estimator,
                       nominal plant = controller model
exp1-payload           plant carries the 0.98 kg block, controller nominal
exp1-payload-nosmc     the same with Kd = 0: what the switching term buys
exp1-payload-lqe       the same plant, x estimated without the model: the LQE
                       on the noise-free q, q' (what eq 19's model error costs)
exp1-mismatch          controller uses the I-DEAS column, plant the sine sweep
exp2                   the paper's full system: payload, sensor noise, LQE
free                   no wall: both coordinates position-controlled
=====================  ==========================================================
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .parameters import (NOISE_FREE, Estimation, Gains, Integration, Noise,
                         ParameterError, Payload, Robot, Sampling, Setup, Wall)


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop run needs."""

    name: str
    doc: str
    setup: Setup = field(default_factory=Setup)              # the plant's world
    controller_robot: Robot = field(default_factory=Robot)   # the "hat" model
    gains: Gains = field(default_factory=Gains)
    noise: Noise = NOISE_FREE
    estimation: Estimation = Estimation(mode="transform")
    sampling: Sampling = field(default_factory=Sampling)
    integration: Integration = field(default_factory=Integration)

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)

    @property
    def steps(self) -> int:
        """Samples in the task; the task must be a whole number of them."""
        n = round(self.setup.task.duration / self.sampling.h)
        if abs(n * self.sampling.h - self.setup.task.duration) > 1e-9 * self.sampling.h:
            raise ParameterError(f"Sampling.h = {self.sampling.h!r} does not divide the "
                                 f"task duration {self.setup.task.duration:g} s")
        return n


_PAYLOAD = Setup(payload=Payload())

SCENARIOS = {s.name: s for s in [
    Scenario("exp1", "noise-free, transform estimator, nominal plant"),
    Scenario("exp1-payload", "plant with the 0.98 kg block, controller nominal", setup=_PAYLOAD),
    Scenario("exp1-payload-nosmc", "exp1-payload without the switching term (Kd = 0)",
             setup=_PAYLOAD, gains=Gains(Kd_p=0.0, Kd_f=0.0)),
    Scenario("exp1-payload-lqe", "exp1-payload with the LQE on noise-free q, q' instead of eq 19",
             setup=_PAYLOAD, estimation=Estimation(mode="lqe", q_f1=1e4, q_f2=1e4,
                                                   r_q=1e-6, r_qd=1e-6)),
    Scenario("exp1-mismatch", "controller I-DEAS parameters, plant sine sweep",
             controller_robot=Robot.ideas()),
    Scenario("exp2", "payload, sensor noise, LQE estimator (the paper's full system)",
             setup=_PAYLOAD, noise=Noise(), estimation=Estimation(mode="lqe")),
    Scenario("free", "no wall: both end-effector coordinates position-controlled",
             setup=Setup(wall=Wall(model="none"))),
]}

DEFAULT = "exp2"


def scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def component_groups(sc: Scenario) -> dict[str, dict[str, object]]:
    """Each FMU's parameter groups for this scenario (the same dataclasses the
    in-process loop uses): plant, estimator, controller."""
    s = sc.setup
    return {
        "plant": {"robot": s.robot, "payload": s.payload, "wall": s.wall, "task": s.task,
                  "noise": sc.noise, "integration": sc.integration},
        "estimator": {"estimation": sc.estimation, "robot": sc.controller_robot,
                      "wall": s.wall, "task": s.task, "sampling": sc.sampling},
        "controller": {"robot": sc.controller_robot, "wall": s.wall, "task": s.task,
                       "gains": sc.gains, "sampling": sc.sampling},
    }


def parameter_values(sc: Scenario) -> dict[str, dict[str, object]]:
    """FMU parameter name -> value for each component (``group.field``)."""
    return {component: {f"{g}.{f.name}": getattr(obj, f.name)
                        for g, obj in groups.items() for f in dataclasses.fields(obj)}
            for component, groups in component_groups(sc).items()}
