"""x' = u by Euler (exact for a constant u); fails once x > x_max."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class TrivialIntegrator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.x, self.x_max = 0.0, 0.0, 1e300
        self.register_variable(Real("x_max", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.x += self.u * step_size
        if self.x > self.x_max:
            self.log(f"x = {self.x} exceeds x_max = {self.x_max}", Fmi2Status.error)
            return False
        return True
