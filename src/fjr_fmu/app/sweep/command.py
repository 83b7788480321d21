"""``fjr-cosim sweep``: the options checked, the system checked once on
the client, the output opened (or resumed), the runs done on the cluster
(:mod:`.engine`), the table and plots at the end (:mod:`.report`)."""

from __future__ import annotations

import io
import signal
import sys
import zipfile
from pathlib import Path

import numpy as np

from .engine import Progress, execute, _client
from .rows import RowWriter, resumable
from .run import CONTACT_LOST, STATUS, WALL, Settings
from .spec import SpecError, Vary, check_vary, parse_vary, points, run_count


def _archive_bytes(ssp: Path) -> bytes:
    """The SSP archive's bytes; a folder is zipped in memory."""
    if not ssp.is_dir():
        return ssp.read_bytes()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as z:
        for p in sorted(ssp.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(ssp).as_posix())
    return out.getvalue()


def _prepare(args, varies: list[Vary]) -> tuple[Settings, list[str]]:
    """Check the sweep against the system once on the client (parameter
    set, --set, times, every --vary) and give the settings and the figures
    a run reports. Errors of the system itself are raised as `run` raises
    them; a bad --vary is a SpecError."""
    from ...cosim.execution import Execution
    from ...cosim.ssp_read import load
    from ...cosim.values import parse_overrides
    from ...fmu.components import DIAGNOSTICS
    from ..summary import RobotSummary
    try:
        fixed = parse_overrides(args.set)
    except ValueError as e:
        raise SpecError(str(e)) from None
    config = load(args.ssp)
    execution = None
    try:
        execution = Execution(config, args.parameter_set, args.step_size, args.stop_time,
                              args.algorithm, overrides=fixed)
        variables = {f"{s.name}.{n}": v for s in execution.slaves for n, v in s.variables.items()}
        for vary in varies:
            check_vary(vary, variables, args.samples is None)
            if vary.name in fixed:
                raise SpecError(f"--vary {vary.name}: it is also fixed by --set")
        record = tuple(s for s in DIAGNOSTICS if s in variables)      # as run records them
        columns = execution.columns()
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
    return settings, list(summary.result())




def _interrupt(signum, frame):
    """Ctrl-C and SIGTERM end the sweep (also when the shell started it with
    SIGINT ignored); the client runs no FMU code, so raising here is safe.
    Every finished row is on disk already."""
    raise KeyboardInterrupt


def sweep(args) -> int:
    """The ``fjr-cosim sweep`` command; a usage mistake is exit code 2."""
    try:
        return _sweep(args)
    except SpecError as e:
        print(f"fjr-cosim sweep: error: {e}", file=sys.stderr)
        return 2


def _sweep(args) -> int:
    output = Path(args.output)
    if output.suffix == ".parquet":
        raise SpecError("-o: .parquet needs pyarrow, which fjr-cosim does not depend on; "
                        "write a .csv (pandas.read_csv reads it)")
    if output.suffix != ".csv":
        raise SpecError(f"-o {output}: the sweep is written as .csv")
    varies = [parse_vary(item) for item in args.vary]
    if not varies:
        raise SpecError("give at least one --vary COMPONENT.VARIABLE=SPEC")
    names = tuple(v.name for v in varies)
    if len(set(names)) < len(names):
        raise SpecError("a variable is varied twice")
    if args.samples is not None and args.samples < 1:
        raise SpecError(f"--samples {args.samples}: give at least one run")
    if args.workers is not None and args.workers < 1:
        raise SpecError(f"--workers {args.workers}: give at least one worker")
    if output.exists() and not args.resume:
        raise SpecError(f"{output} exists: --resume completes it, or remove it")
    settings, figures = _prepare(args, varies)
    columns = list(names) + figures + [CONTACT_LOST, STATUS, WALL]
    done = resumable(output, columns, names) if output.exists() else set()
    total = run_count(varies, args.samples)
    todo = ((i, p) for i, p in enumerate(points(varies, args.samples, args.seed)) if p not in done)
    ssp = _archive_bytes(Path(args.ssp))
    writer = RowWriter(output, columns)
    progress = Progress(total, sum(p in done for p in points(varies, args.samples, args.seed)))
    previous = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if progress.done < total:
            with _client(args.workers, args.scheduler) as client:
                execute(client, ssp, settings, names, todo, writer, progress)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        progress.end()
        writer.close()
    from .report import plot, table
    print(f"sweep: {output} ({progress.done} of {total} runs; this time "
          f"{progress.done - progress.skipped} run, {progress.failed} failed)")
    print(table(output, names))
    if args.plot:
        for path in plot(output, names, args.plot):
            print(f"figure: {path}")
    return 0
