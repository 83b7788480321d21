"""The dask side of a sweep, on the client: the cluster (a LocalCluster
or an existing scheduler), the chunks of runs submitted a few per worker
ahead, each finished chunk's rows written, the progress line."""

from __future__ import annotations

import collections
import itertools
import os
import shutil
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager, suppress
from typing import Iterator

from .rows import RowFile
from .run import STATUS, WALL, Settings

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
# Dask's Client waits for the scheduler's handshake without a timeout: a
# listener that accepts and never answers held the sweep for good
SCHEDULER_TIMEOUT = 10.0        # s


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
            _answers(scheduler, SCHEDULER_TIMEOUT)
            with Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT}s") as client:
                yield client
            return
        with _local_cluster(workers) as cluster, Client(cluster) as client:
            yield client


def _answers(address: str, timeout: float) -> None:
    """Connect to the scheduler and wait for its handshake, ``timeout`` s
    at most; else an OSError saying so."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security
    options = Security().get_connection_args("client")     # as the Client's (dask's config: TLS)

    async def handshake():
        comm = await asyncio.wait_for(connect(address, timeout=timeout, **options), timeout)
        await comm.close()
    try:
        asyncio.run(handshake())
    except (asyncio.TimeoutError, OSError) as e:
        raise OSError(f"--scheduler {address}: no dask scheduler answered in {timeout:g} s "
                      f"({e or 'connected, but no handshake'})") from None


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
    """One line on stderr: runs done, failed, time left. The rate is
    measured from the first row on, and not given before ESTIMATE_AFTER
    seconds of rows: the cluster's start and each worker's first run
    (extracting and instantiating the system) are no guide to the rest."""

    ESTIMATE_AFTER = 2.0

    def __init__(self, total: int, skipped: int = 0):
        self.total, self.done, self.failed = total, skipped, 0
        self.start, self.skipped, self.shown = time.perf_counter(), skipped, 0.0
        self.tty = sys.stderr.isatty()
        self.first = None               # (time, runs done) at the first row

    def skip(self) -> None:
        """A run that --resume found done (counted as the points are walked)."""
        self.done += 1
        self.skipped += 1

    def count(self, ok: bool) -> None:
        self.done += 1
        self.failed += not ok
        now = time.perf_counter()
        if now - self.shown < (0.2 if self.tty else 10.0) and self.done < self.total:
            return
        self.shown = now
        print(f"{chr(13) if self.tty else ''}{self.done}/{self.total} runs, {self.failed} failed, "
              f"{self.time_left(now)}  ", end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def time_left(self, now: float) -> str:
        if self.first is None:
            self.first = (now, self.done)
        since, done_then = self.first
        if self.done >= self.total:
            return "0 s left"
        if now - since < self.ESTIMATE_AFTER or self.done <= done_then:
            return "time left: estimating"
        rate = (self.done - done_then) / (now - since)
        return f"{(self.total - self.done) / rate:.0f} s left"

    def end(self) -> None:
        if self.tty and self.shown:
            print(file=sys.stderr)


def execute(client, ssp: bytes, settings: Settings, names: tuple[str, ...],
            todo: Iterator[tuple[int, tuple[str, ...]]], writer: RowFile,
            progress: Progress, left: int | None = None) -> None:
    """Run ``todo`` (``left`` runs, if known better than the progress
    knows) on the client's cluster, the SSP's bytes given to its workers in
    a worker plugin (see :mod:`fjr_fmu.app.sweep.worker`)."""
    from .worker import SystemBytes
    plugin = SystemBytes(ssp)
    client.register_plugin(plugin)
    try:
        _stream(client, plugin.name, settings, names, todo, writer, progress,
                progress.total - progress.done if left is None else left)
    finally:
        with suppress(Exception):        # a client cut off by an interrupt: the cluster goes anyway
            client.unregister_worker_plugin(plugin.name)


def _stream(client, plugin: str, settings: Settings, names: tuple[str, ...],
            todo: Iterator[tuple[int, tuple[str, ...]]], writer: RowFile,
            progress: Progress, left: int) -> None:
    """Submit the runs in chunks, a few per worker ahead, write each chunk's
    rows as it finishes (in the order they finish), forget them."""
    from distributed import as_completed

    from .worker import run_on_worker
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    chunks = Chunks(todo, workers, left)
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

    from ...cosim.results import one_line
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
