"""The error of a failed run."""


class MasterError(RuntimeError):
    """A failed run; ``time`` and ``component`` say where."""

    def __init__(self, message: str, component: str | None = None, time: float | None = None):
        super().__init__(message)
        self.component, self.time = component, time
