"""FjrPlant: the flexible-joint arm against the wall, with its sensors.

Input tau (held over the step); outputs the true state, the end effector,
the contact force and the noisy sensor readings at the end of the step.
"""

import numpy as np

from fjr_fmu.model.closedloop import plant_signals
from fjr_fmu.fmu.components import PLANT
from fjr_fmu.fmu.fmi import Component
from fjr_fmu.fmu.values import flatten
from fjr_fmu.model.parameters import Setup
from fjr_fmu.model.plant import Plant, PlantState, advance, initial_state
from fjr_fmu.model.sensors import Sensors


class FjrPlant(Component, declaration=PLANT):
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
                             "rows": draws.rows, "cursor": draws.cursor, "rng": draws.rng}
