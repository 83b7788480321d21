"""y = k u: an FMU with direct feedthrough, for the master's tests."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class TrivialGain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k, self.u, self.y = 0.5, 3.0, 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=lambda: self.k * self.u))

    def do_step(self, current_time, step_size):
        return True
