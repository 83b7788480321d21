"""A sweep checked against its system once, on the client, before any
run: the parameter set, --set, the times and every --vary; then the
system initialised with the fixed settings and with each varied variable
at each of its extremes, so a value the FMU refuses (below a parameter's
range, say) is a usage mistake up front, not a failed row per run."""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .run import Settings
from .spec import SpecError, Vary, check_vary, extremes

# a folder's files zipped with one fixed time: the bytes (and the sha256
# the output's record holds) depend on the names and contents only
ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def archive_bytes(ssp: Path) -> bytes:
    """The SSP archive's bytes; a folder is zipped in memory."""
    if not ssp.is_dir():
        return ssp.read_bytes()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as z:
        for p in sorted(ssp.rglob("*")):
            if p.is_file():
                z.writestr(zipfile.ZipInfo(p.relative_to(ssp).as_posix(), ZIP_TIME), p.read_bytes())
    return out.getvalue()


@dataclass(frozen=True)
class Prepared:
    settings: Settings
    figures: list[str]           # what a run's row reports
    stop: float                  # the stop time and step size as the runs resolve them
    step: float


def prepare(args, varies: list[Vary]) -> Prepared:
    """The settings and figures of the sweep; errors of the system itself
    are raised as `run` raises them, a mistake in the options is a
    SpecError."""
    from ...cosim.execution import Execution
    from ...cosim.ssp_read import load
    from ...cosim.values import parse_overrides
    from ...fmu.components import DIAGNOSTICS
    from ..summary import RobotSummary
    try:
        fixed = parse_overrides(args.set)
    except ValueError as e:
        raise SpecError(str(e)) from None
    config = load(args.ssp, variant=args.parameter_set)
    execution = None
    try:
        execution = Execution(config, args.parameter_set, args.step_size, args.stop_time,
                              args.algorithm, overrides=fixed)
        variables = {f"{s.name}.{n}": v for s in execution.slaves for n, v in s.variables.items()}
        for vary in varies:
            check_vary(vary, variables, args.samples is None)
            if vary.name in fixed:
                raise SpecError(f"--vary {vary.name}: it is also fixed by --set")
        _initialise_at_extremes(execution, fixed, varies)
        record = tuple(s for s in DIAGNOSTICS if s in variables)      # as run records them
        columns = execution.columns()
        stop, step = execution.stop, execution.h
    finally:
        if execution is not None:
            execution.close()
        config.close()
    columns += [s for s in record if s not in columns]
    summary = RobotSummary(columns)                 # the figures it gives for these columns
    block = np.zeros((3, len(columns)))
    block[:, 0] = range(3)
    summary.rows(block)
    settings = Settings(args.parameter_set, tuple(fixed.items()), args.stop_time, args.step_size,
                        args.algorithm, record,
                        str(Path(args.keep_runs).resolve()) if args.keep_runs else None)
    return Prepared(settings, list(summary.result()), stop, step)


def _initialise_at_extremes(execution, fixed: dict[str, str], varies: list[Vary]) -> None:
    """Initialise the system as set up (the fixed settings), then again
    (after fmi2Reset) with each varied variable at each of its extremes,
    the others as fixed: the first the system refuses is a SpecError.
    (A normal distribution has no extremes: a draw the FMU refuses is a
    failed row.)"""
    from ...cosim.results import one_line
    trials = [(None, None)] + [(v.name, text) for v in varies for text in extremes(v)]
    for name, text in trials:
        try:
            if name is not None:
                execution.reset({**fixed, name: text})
            execution.initialise()
        except Exception as e:
            what = f"--vary {name}={text} is" if name else "the fixed settings (--parameter-set, --set) are"
            raise SpecError(f"{what} refused: {one_line(str(e))}") from None
