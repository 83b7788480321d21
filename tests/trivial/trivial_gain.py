"""y = k u: an FMU with direct feedthrough, for the master's tests; also
an Integer output n (steps taken), a Boolean output positive (y > 0) and a
String output label ("positive" or "not positive")."""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String


class TrivialGain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k, self.u, self.y = 0.5, 3.0, 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=lambda: self.k * self.u))
        self.n = 0
        self.register_variable(Integer("n", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("positive", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       getter=lambda: self.k * self.u > 0))
        self.register_variable(String("label", causality=Fmi2Causality.output,
                                      variability=Fmi2Variability.discrete,
                                      getter=lambda: "positive" if self.k * self.u > 0 else "not positive"))

    def do_step(self, current_time, step_size):
        self.n += 1
        return True
