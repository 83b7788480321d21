"""The errors of the master: a failed run, a system file that cannot be
used, a name the user gave that the system does not take."""


class MasterError(RuntimeError):
    """A failed run; ``time`` and ``component`` say where."""

    def __init__(self, message: str, component: str | None = None, time: float | None = None):
        super().__init__(message)
        self.component, self.time = component, time


class UsageError(ValueError):
    """A name or text the user gave that the system does not take (an
    unknown variable, parameter set, a --set without '='): exit code 2 in
    every command, as argparse's own usage mistakes."""


class SSPError(ValueError):
    """A system file that cannot be used; the message says where and why."""


def did_you_mean(name: str, known) -> str:
    """'; did you mean X?' for the known names closest to ``name`` (a name
    given without its component, ``gains.kp``, finds ``controller.gains.kp``),
    or ''."""
    from difflib import get_close_matches
    known = sorted(known)
    close = [k for k in known if k.partition(".")[2] == name]
    if not close:
        tail = {k.partition(".")[2]: k for k in known}
        close = get_close_matches(name, known, n=3, cutoff=0.75) or \
            [tail[t] for t in get_close_matches(name, list(tail), n=3, cutoff=0.75)]
    return f"; did you mean {' or '.join(close[:3])}?" if close else ""
