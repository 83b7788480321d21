"""fjr-cosim sweep: many runs of one SSP system, a row per run.

Each run is a run of :class:`fjr_fmu.cosim.execution.Execution`, as ``fjr-cosim
run`` does it (the same parameter set, overrides, recorded signals and
:class:`~fjr_fmu.app.summary.RobotSummary`): no second simulation path.

- The points: ``--vary C.V=SPEC`` (a list ``0,0.5,0.98``, an integer
  range ``1:100``, a float range ``start:stop:count``, or a distribution
  ``normal(mu,sd)``, ``uniform(a,b)``), their product (``--grid``) or N
  draws from one seeded generator (``--samples N --seed S``). Every value
  is a text, as ``--set`` takes it; a float is written with ``repr``, so
  ``fjr-cosim run --set C.V=<that text>`` sets the same double.
- The engine: dask.distributed, a LocalCluster of single-threaded worker
  processes or an existing scheduler. The SSP reaches the workers as the
  archive's bytes (in a worker plugin); each worker thread extracts and
  instantiates the system once and runs every later point after
  :meth:`~fjr_fmu.cosim.execution.Execution.reset` (back to each
  instance's state as instantiated, fmi2SetFMUstate). A task
  is a chunk of runs (:class:`Chunks`: about CHUNK_SECONDS of them), as
  dask's per-task cost asks.
- The output: one CSV line per finished run, the lines of a chunk appended
  in one write and fsync'ed as the chunk finishes, so the file holds every
  finished chunk's rows at any moment; a reader (and ``--resume``) drops a
  last line cut short by a crash in the middle of a write.
"""

from __future__ import annotations

import collections
import io
import itertools
import math
import os
import shutil
import signal
import statistics
import sys
import tempfile
import time
import zipfile
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Iterator

import numpy as np

from .sweep_rows import RowWriter, resumable
from .sweep_run import CONTACT_LOST, STATUS, WALL, Settings
from .sweep_spec import SpecError, Vary, check_vary, parse_vary, points, run_count
from .summary import F_ERR, P_ERR, V_ERR

# The paper's bounds on the error figures (RobotSummary's labels)
EXPERIMENT_BOUNDS = {P_ERR: 4e-3, V_ERR: 0.04}
SIMULATION_BOUNDS = {P_ERR: 0.25e-3, V_ERR: 1.25e-3, F_ERR: 0.006}
IN_FLIGHT_PER_WORKER = 2        # chunks queued per worker: it never waits for the client
# A task runs a chunk of runs: dask costs about 10 ms of CPU a task here
# (scheduler, client and worker), a quarter of an exp2 run. A chunk lasts
# about CHUNK_SECONDS, and shrinks towards the end of the sweep so that the
# workers finish together (guided self-scheduling). The client and its
# scheduler took 10.4-11.2 / 6.5-9.8 / 4.6-4.8 ms of CPU per exp2 run at
# 0.1 / 0.25 / 1 s; a chunk is also what a killed worker or Ctrl-C costs.
CHUNK_SECONDS = 0.5
RECENT = 64                     # the runs whose wall times size the next chunk
LOW_LEVEL_LOG_LENGTH = 50       # dask's debugging logs, per connection (see _client)
QUIET = {"distributed.worker.memory.monitor-interval": "1s",       # dask: 100 ms
         "distributed.admin.system-monitor.interval": "2s",        # 500 ms
         "distributed.admin.tick.interval": "200ms"}               # 20 ms


# --- the output -------------------------------------------------------------------------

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
    from .cli import parse_overrides
    from ..fmu.components import DIAGNOSTICS
    from ..cosim.execution import Execution
    from ..cosim.ssp_read import load
    from .summary import RobotSummary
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


@contextmanager
def _client(workers: int | None, scheduler: str | None):
    """A dask client: on an existing scheduler, or on a LocalCluster of
    single-threaded worker processes (one per core unless ``workers``),
    whose scheduler retries a run whose worker died once (allowed-failures
    1), then reports it failed. The cluster's scratch folder goes with it.
    On an existing cluster both are the cluster's own settings."""
    import dask
    from dask.distributed import Client
    # dask's logs of recent messages, transitions and events (1000 entries
    # each by default, per connection) hold the chunks' task specs and rows:
    # filling them grew the client by about 1 MiB per 1000 runs up to 10 000
    with dask.config.set({"distributed.admin.low-level-log-length": LOW_LEVEL_LOG_LENGTH}):
        if scheduler:
            with Client(scheduler, timeout="10s") as client:
                yield client
            return
        with _local_cluster(workers) as cluster, Client(cluster) as client:
            yield client


@contextmanager
def _local_cluster(workers: int | None):
    import logging

    import dask
    from dask.distributed import LocalCluster
    scratch = tempfile.mkdtemp(prefix="fjr_dask_")      # the cluster's files; its HTTP
    # server on a free port (another cluster on this machine may hold 8787)
    try:
        # the workers' statistical profiler samples their stacks every 10 ms
        # under the GIL: it made each run about 40 % slower; and an idle
        # cluster of two took 10 % of a core polling (nannies' memory
        # monitors, system monitors, event-loop ticks), 3 % at QUIET
        with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                              "distributed.worker.profile.enabled": False,
                              "temporary-directory": scratch, **QUIET}):
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.CRITICAL, local_directory=scratch)
        with cluster:
            yield cluster
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


class Progress:
    """One line on stderr: runs done, failed, time left."""

    def __init__(self, total: int, skipped: int):
        self.total, self.done, self.failed = total, skipped, 0
        self.start, self.skipped, self.shown = time.perf_counter(), skipped, 0.0
        self.tty = sys.stderr.isatty()

    def count(self, ok: bool) -> None:
        self.done += 1
        self.failed += not ok
        now = time.perf_counter()
        if now - self.shown < (0.2 if self.tty else 10.0) and self.done < self.total:
            return
        self.shown = now
        rate = (self.done - self.skipped) / (now - self.start)
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        print(f"{chr(13) if self.tty else ''}{self.done}/{self.total} runs, {self.failed} failed, "
              f"{left:.0f} s left  ", end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def end(self) -> None:
        if self.tty and self.shown:
            print(file=sys.stderr)


def execute(client, ssp: bytes, settings: Settings, names: tuple[str, ...],
            todo: Iterator[tuple[int, tuple[str, ...]]], writer: RowWriter,
            progress: Progress) -> None:
    """Run ``todo`` on the client's cluster, the SSP's bytes given to its
    workers in a worker plugin (see :mod:`fjr_fmu.app.sweep_worker`)."""
    from .sweep_worker import SystemBytes
    plugin = SystemBytes(ssp)
    client.register_plugin(plugin)
    try:
        _stream(client, plugin.name, settings, names, todo, writer, progress)
    finally:
        with suppress(Exception):        # a client cut off by an interrupt: the cluster goes anyway
            client.unregister_worker_plugin(plugin.name)


def _stream(client, plugin: str, settings: Settings, names: tuple[str, ...],
            todo: Iterator[tuple[int, tuple[str, ...]]], writer: RowWriter,
            progress: Progress) -> None:
    """Submit the runs in chunks, a few per worker ahead, write each chunk's
    rows as it finishes (in the order they finish), forget them."""
    from distributed import as_completed

    from .sweep_worker import run_on_worker
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    chunks = Chunks(todo, workers, progress.total - progress.done)
    flying: dict[str, tuple[tuple[int, tuple[str, ...]], ...]] = {}
    finished = as_completed()

    def submit() -> None:
        chunk = chunks.next()
        if chunk:
            future = client.submit(run_on_worker, plugin, settings, names, chunk, pure=False)
            flying[future.key] = chunk
            finished.add(future)
    for _ in range(IN_FLIGHT_PER_WORKER * workers):
        submit()
    for future in finished:
        chunk = flying.pop(future.key)
        rows = _rows_of(future, chunk, chunks)
        future.release()
        writer.rows([{**dict(zip(names, values)), **row} for (_, values), row in rows])
        for _, row in rows:
            chunks.ran(row)
            progress.count(row[STATUS] == "ok")
        submit()


def _rows_of(future, chunk, chunks: "Chunks") -> list[tuple[tuple[int, tuple[str, ...]], dict]]:
    """The (point, row) of each run of a finished chunk. A chunk whose
    worker died twice (the scheduler retries it once): a single run is a
    failed row; a longer chunk goes back as single runs, each retried once
    again, so only the run that kills its worker fails."""
    from distributed import KilledWorker

    from ..cosim.results import one_line
    try:
        return list(zip(chunk, future.result()))
    except KilledWorker:
        if len(chunk) > 1:
            chunks.again(chunk)
            return []
        return [(chunk[0], {STATUS: "its worker died twice (retried once)"})]
    except Exception as e:
        return [(point, {STATUS: one_line(str(e)) or type(e).__name__}) for point in chunk]


class Chunks:
    """The next chunk of runs to submit: as many as last about
    CHUNK_SECONDS (from the median wall time of the RECENT last runs; one
    run until a run has finished), at most a 1 / (2 x in flight) share
    of what is left, at least one run."""

    def __init__(self, todo: Iterator[tuple[int, tuple[str, ...]]], workers: int, left: int):
        self.todo, self.workers, self.left = todo, workers, left
        self.walls: collections.deque[float] = collections.deque(maxlen=RECENT)
        self.single: collections.deque[tuple[int, tuple[str, ...]]] = collections.deque()

    def size(self) -> int:
        if not self.walls:
            return 1
        wall = statistics.median(self.walls)
        share = self.left // (2 * IN_FLIGHT_PER_WORKER * self.workers)
        return max(1, min(share, int(CHUNK_SECONDS / wall) if wall > 0 else share))

    def next(self) -> tuple[tuple[int, tuple[str, ...]], ...]:
        if self.single:
            return (self.single.popleft(),)
        chunk = tuple(itertools.islice(self.todo, self.size()))
        self.left -= len(chunk)
        return chunk

    def ran(self, row: dict) -> None:
        if WALL in row:
            self.walls.append(row[WALL])

    def again(self, chunk) -> None:
        self.single.extend(chunk)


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
    from .sweep_report import plot, table
    print(f"sweep: {output} ({progress.done} of {total} runs; this time "
          f"{progress.done - progress.skipped} run, {progress.failed} failed)")
    print(table(output, names))
    if args.plot:
        for path in plot(output, names, args.plot):
            print(f"figure: {path}")
    return 0
