"""Every finite bound of every declared parameter, from the declarations
(fmu.components.LOOP): the bound itself (accepted where the range is closed
there, refused where open) and the next representable value outside it
(always refused). Used through the FMUs (test_standalone.py) and through
``fjr-cosim run --set`` (test_bad_parameters.py)."""

import math
from typing import NamedTuple

from fjr_fmu.fmu.components import LOOP
from fjr_fmu.fmu.description import rows
from fjr_fmu.model.validated import Range

# the component of system.ssp that carries each FMU
COMPONENT = {"FjrPlant": "plant", "FjrController": "controller", "FjrEstimator": "estimator"}


class Case(NamedTuple):
    identifier: str          # FjrPlant, ...
    parameter: str           # robot.k1
    value: float | int
    accepted: bool

    def __str__(self):
        return f"{self.identifier}.{self.parameter}={self.value!r}"


def parameters():
    """(identifier, row) of every declared parameter."""
    return [(d.identifier, r) for d in LOOP for r in rows(d) if r.causality == "FJR_C_PARAMETER"]


def _beside(bound, outward, integer):
    """The next value past ``bound`` in direction ``outward`` (+inf or -inf)."""
    if integer:
        return int(bound) + (1 if outward > 0 else -1)
    return math.nextafter(bound, outward)


def cases_of(identifier, row):
    """The cases of one parameter: two for each finite end of its Range."""
    allowed, integer = row.allowed, isinstance(row.start, int)
    if not isinstance(allowed, Range):
        return []
    out = []
    for bound, is_open, outward in ((allowed.lo, allowed.lo_open, -math.inf),
                                    (allowed.hi, allowed.hi_open, math.inf)):
        if math.isinf(bound):
            continue
        at = int(bound) if integer else float(bound)
        out.append(Case(identifier, row.name, at, not is_open))
        out.append(Case(identifier, row.name, _beside(bound, outward, integer), False))
    return out


CASES = [c for identifier, row in parameters() for c in cases_of(identifier, row)]
