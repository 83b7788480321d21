"""x' = u by Euler (exact for a constant u), x held while the Boolean input
hold is true; reports fmi2Error once x > x_max, raises once x > x_raise (a bug
in an FMU), and x cannot be read once it exceeds x_unreadable. The Integer
output m_seen is the Integer input m of the last step, the Integer output
label_length the length of the String input label."""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status


class TrivialIntegrator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.x, self.hold = 0.0, 0.0, False
        self.x_max = self.x_raise = self.x_unreadable = 1e300
        self.register_variable(Real("x_max", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("x_raise", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("x_unreadable", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Boolean("hold", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete))
        self.register_variable(Real("x", causality=Fmi2Causality.output, getter=self._read_x))
        self.m, self.m_seen, self.label = 0, 0, ""
        self.register_variable(Integer("m", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete))
        self.register_variable(Integer("m_seen", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(String("label", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete))
        self.register_variable(Integer("label_length", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete, getter=lambda: len(self.label)))

    def do_step(self, current_time, step_size):
        self.m_seen = self.m
        if not self.hold:
            self.x += self.u * step_size
        if self.x > self.x_max:
            self.log(f"x = {self.x} exceeds x_max = {self.x_max}", Fmi2Status.error)
            return False
        if self.x > self.x_raise:
            raise ZeroDivisionError(f"x = {self.x} ran past x_raise")
        return True

    def _read_x(self):
        if self.x > self.x_unreadable:
            raise OSError(f"x = {self.x}: sensor unreadable")
        return self.x
