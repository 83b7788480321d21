"""FjrPlant: the flexible-joint arm against the wall, with its sensors.

Input tau (held over the step); outputs the true state, the end effector,
the contact force and the noisy sensor readings at the end of the step.
"""

import numpy as np

from fjr_fmu.closedloop import plant_signals
from fjr_fmu.fmi import Component, Var, flatten, vector
from fjr_fmu.parameters import Integration, Noise, Payload, Robot, Setup, Task, Wall
from fjr_fmu.plant import Plant, PlantState, advance, initial_state
from fjr_fmu.sensors import Sensors

_AT_A = initial_state(Setup())
_HOLD = Robot().K @ (_AT_A.qm - _AT_A.q)          # the torque that holds it at A


class FjrPlant(Component):
    description = "Two-link flexible-joint arm (eqs 1-2) against a rigid or compliant wall, with seeded sensor noise"
    groups = (("robot", Robot), ("payload", Payload), ("wall", Wall), ("task", Task),
              ("noise", Noise), ("integration", Integration))
    start_outputs_use_inputs = False
    inputs = vector("tau", "N m", "motor torque", _HOLD)
    outputs = (vector("q", "rad", "link angle") + vector("qd", "rad/s", "link velocity")
               + vector("qm", "rad", "motor angle") + vector("qmd", "rad/s", "motor velocity")
               + [Var("x", "m", "end-effector x"), Var("y", "m", "end-effector y"),
                  Var("xd", "m/s", "end-effector velocity x"), Var("yd", "m/s", "end-effector velocity y"),
                  Var("f", "N", "normal contact force (pressing > 0)"),
                  Var("contact", "-", "1 in contact, 0 free")]
               + vector("q_meas", "rad", "measured link angle")
               + vector("qd_meas", "rad/s", "measured link velocity")
               + vector("qm_meas", "rad", "measured motor angle")
               + vector("qmd_meas", "rad/s", "measured motor velocity")
               + [Var("f_meas", "N", "measured normal force")])

    def build(self, p):
        setup = Setup(robot=p["robot"], payload=p["payload"], wall=p["wall"], task=p["task"])
        start = initial_state(setup)
        # the state in arrays the compiled step shares (fast_arrays)
        return {"plant": Plant.from_setup(setup, p["integration"]), "sensors": Sensors(p["noise"]),
                "Y": start.Y.copy(), "contact": np.array([float(start.contact)])}

    def _state(self) -> PlantState:
        return PlantState(self.model["Y"].copy(), bool(self.model["contact"][0]))

    def outputs_at_start(self):
        return self._signals()

    def advance(self, t, h):
        state, _ = advance(self.model["plant"], self._state(), self.vec("tau"), h)
        self.model["Y"][:] = state.Y
        self.model["contact"][0] = state.contact
        return self._signals()

    def _signals(self):
        plant, state = self.model["plant"], self._state()
        f = plant.contact_force(state.Y, state.contact)
        return flatten(plant_signals(plant, state, f, self.model["sensors"].measure(state.Y, f)))

    def fast_arrays(self):
        plant, draws = self.model["plant"], self.model["sensors"].draws
        return "FJR_PLANT", {"params": plant.kernel_buffers.params, "Y": self.model["Y"],
                             "contact": self.model["contact"], "scale": draws.scale,
                             "rows": draws.rows, "cursor": draws.cursor}
