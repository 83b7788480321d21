"""``fjr-cosim sweep``: the options checked, the output claimed (created
exclusively before the set-up, or opened for --resume and checked to be
this sweep's), the system checked once on the client (:mod:`.prepare`),
the runs done on the cluster (:mod:`.engine`), the table and plots at the
end (:mod:`.report`)."""

from __future__ import annotations

import collections
import itertools
import os
import signal
import sys
import tempfile
from pathlib import Path
from typing import Iterator

from . import record
from .engine import Progress, _client, execute
from .prepare import archive_bytes, prepare
from .rows import RowFile, done_runs, read_rows
from .run import CONTACT_LOST, STATUS, WALL
from .spec import SpecError, Vary, in_grid, parse_vary, points, run_count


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


def _read_options(args) -> list[Vary]:
    """The --vary specs read, and the options that need no system checked."""
    output = Path(args.output)
    suffix = output.suffix.lower()             # as `run` takes -o R.CSV
    if suffix == ".parquet":
        raise SpecError("-o: .parquet needs pyarrow, which fjr-cosim does not depend on; "
                        "write a .csv (pandas.read_csv reads it)")
    if suffix != ".csv":
        raise SpecError(f"-o {output}: the sweep is written as .csv")
    if output.is_dir():
        raise SpecError(f"-o {output}: it is a folder")
    varies = [parse_vary(item) for item in args.vary]
    if not varies:
        raise SpecError("give at least one --vary COMPONENT.VARIABLE=SPEC")
    names = [v.name for v in varies]
    if len(set(names)) < len(names):
        raise SpecError("a variable is varied twice")
    if args.samples is not None and args.samples < 1:
        raise SpecError(f"--samples {args.samples}: give at least one run")
    if args.workers is not None and args.workers < 1:
        raise SpecError(f"--workers {args.workers}: give at least one worker")
    total = run_count(varies, args.samples)
    if total > args.max_runs:
        raise SpecError(f"the sweep has {total} runs, more than --max-runs {args.max_runs} "
                        f"allows (give a larger --max-runs to run it all)")
    return varies


def _sweep(args) -> int:
    output = Path(args.output)
    varies = _read_options(args)
    names = tuple(v.name for v in varies)
    total = run_count(varies, args.samples)
    claimed = _claim(output, args.resume)
    try:
        prepared = prepare(args, varies)
        _check_keep_runs(args)
        ssp = archive_bytes(Path(args.ssp))
        columns = list(names) + prepared.figures + [CONTACT_LOST, STATUS, WALL]
        settings = record.record_of(ssp, prepared.settings, prepared.stop, prepared.step, columns)
        writer, done = _open(output, claimed, args.resume, columns, names, settings)
    except BaseException:
        if claimed is not None:
            claimed.close()                        # created here, no row: it goes
        raise
    left = total - min(total, sum(done.values()) if args.samples is not None else
                       sum(n for point, n in done.items() if in_grid(varies, point)))
    progress = Progress(total)
    previous = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        todo = _todo(points(varies, args.samples, args.seed), done, progress)
        first = next(todo, None)
        if first is not None:
            with _client(args.workers, args.scheduler) as client:
                execute(client, ssp, prepared.settings, names, itertools.chain([first], todo),
                        writer, progress, left)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        progress.end()
        writer.close()
    from .report import plot, table, title_of
    print(f"sweep: {output} ({progress.done} of {total} runs; this time "
          f"{progress.done - progress.skipped} run, {progress.failed} failed)")
    print(table(output, names))
    if args.plot:
        for path in plot(output, names, args.plot, title_of(output)):
            print(f"figure: {path}")
    return 0


def _claim(output: Path, resume: bool) -> RowFile | None:
    """The output, created (O_EXCL) before the set-up if it is new, so a
    second sweep to the same -o fails at once; None if it exists."""
    if resume and output.exists():
        return None
    try:
        return RowFile.create(output)
    except FileExistsError:
        return None


def _open(output: Path, claimed: RowFile | None, resume: bool, columns: list[str],
          names: tuple[str, ...], settings: dict) -> tuple[RowFile, collections.Counter]:
    """The output to append to, and how many rows it holds of each point:
    a new file gets its record and header; an existing one is resumed only
    if it is this sweep's (same columns, same record), its unfinished last
    line cut off."""
    if claimed is not None:
        claimed.companions.append(record.sidecar(output))
        record.write(output, settings)
        claimed.header(columns)
        return claimed, collections.Counter()
    if not resume:
        raise SpecError(_exists(output, columns, settings))
    writer = RowFile.resume(output)
    try:
        done = done_runs(output, columns, names)
        record.check_resumable(output, settings)
        writer.cut_unfinished()
    except BaseException:
        writer.close()
        raise
    writer.columns = columns
    return writer, done


def _exists(output: Path, columns: list[str], settings: dict) -> str:
    """Why an existing output is not written: --resume is the hint only for
    a file of this very sweep."""
    header, _ = read_rows(output)
    found = (["it is empty"] if not header else ["other columns"] if header != columns
             else record.differences(output, settings))
    if not found:
        return f"{output} exists: --resume completes it, or remove it"
    return (f"{output} exists and is another sweep's ({'; '.join(found)}): remove it or "
            f"give another -o")


def _todo(points: Iterator[tuple[str, ...]], done: collections.Counter,
          progress: Progress) -> Iterator[tuple[int, tuple[str, ...]]]:
    """(index, values) of each point not done yet; a point the file holds
    n rows of is skipped n times (draws can repeat a point), each skip
    counted by the progress as it is passed: nothing walked ahead."""
    for i, point in enumerate(points):
        if done[point] > 0:
            done[point] -= 1
            progress.skip()
            continue
        yield i, point


def _check_keep_runs(args) -> None:
    """--keep-runs DIR: a folder the sweep can write (made if missing);
    a new sweep's holds no run-NNNNN.csv (a kept run is never overwritten:
    such a run would fail)."""
    if not args.keep_runs:
        return
    folder = Path(args.keep_runs)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".fjr-write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise SpecError(f"--keep-runs {folder}: cannot write there ({e.strerror})") from None
    if not args.resume and next(folder.glob("run-*.csv"), None) is not None:
        raise SpecError(f"--keep-runs {folder}: it holds run-NNNNN.csv files already, which "
                        f"are never overwritten: give an empty folder")
