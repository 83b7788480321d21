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
  :meth:`~fjr_fmu.cosim.execution.Execution.reset` (fmi2Reset).
- The output: one CSV line per finished run, appended in one write and
  fsync'ed as the run finishes, so the file holds every finished row at any
  moment; a reader (and ``--resume``) drops a last line cut short by a
  crash in the middle of a write.
"""

from __future__ import annotations

import atexit
import csv
import hashlib
import io
import itertools
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import zipfile
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

CONTACT_LOST = "contact lost"
STATUS = "status"
WALL = "wall time (s)"
# The paper's bounds on the error figures (RobotSummary's labels)
P_ERR, V_ERR, F_ERR = "max |P_d - P| (m)", "max |P_d' - P'| (m/s)", "max |f_d - f| (N)"
EXPERIMENT_BOUNDS = {P_ERR: 4e-3, V_ERR: 0.04}
SIMULATION_BOUNDS = {P_ERR: 0.25e-3, V_ERR: 1.25e-3, F_ERR: 0.006}
IN_FLIGHT_PER_WORKER = 2        # runs queued per worker: it never waits for the client


class SpecError(ValueError):
    """A usage mistake in the sweep's options (exit code 2)."""


# --- the points -------------------------------------------------------------------

_DISTRIBUTION = re.compile(r"^(normal|uniform)\((.*)\)$")


@dataclass(frozen=True)
class Vary:
    """One varied variable: its values (list, range) or a distribution."""

    name: str
    values: tuple[str, ...] = ()
    distribution: tuple[str, float, float] | None = None

    def pick(self, rng: np.random.Generator) -> str:
        """A random value: a draw of the distribution, or one of the values."""
        if self.distribution is None:
            return self.values[int(rng.integers(len(self.values)))]
        kind, a, b = self.distribution
        return repr(float(rng.normal(a, b) if kind == "normal" else rng.uniform(a, b)))


def parse_vary(item: str) -> Vary:
    name, sep, spec = (s.strip() for s in item.partition("="))
    if not sep or "." not in name or not spec:
        raise SpecError(f"--vary {item!r}: expected COMPONENT.VARIABLE=SPEC")
    where = f"--vary {name}={spec}"
    if m := _DISTRIBUTION.match(spec):
        args = _numbers(m.group(2), where)
        if len(args) != 2:
            raise SpecError(f"{where}: {m.group(1)}() takes two numbers")
        a, b = args
        if m.group(1) == "normal" and b < 0:
            raise SpecError(f"{where}: the standard deviation {b:g} is negative")
        if m.group(1) == "uniform" and b < a:
            raise SpecError(f"{where}: the upper end {b:g} is below the lower end {a:g}")
        return Vary(name, distribution=(m.group(1), a, b))
    parts = spec.split(":")
    if len(parts) == 1:
        values = tuple(v.strip() for v in spec.split(","))
        if not all(values):
            raise SpecError(f"{where}: an empty value in the list")
        if len(set(values)) < len(values):      # rows are told apart by their values
            raise SpecError(f"{where}: a value is listed twice")
    elif len(parts) == 2:
        first, last = (_integer(p, where) for p in parts)
        values = tuple(str(k) for k in range(first, last + 1))
    elif len(parts) == 3:
        start, stop = _numbers(",".join(parts[:2]), where)
        count = _integer(parts[2], where)
        # start + (stop - start) k / (count - 1): 0:2:11 gives 0.6, where
        # numpy.linspace's start + k step gives 0.6000000000000001
        values = tuple(repr(start + (stop - start) * k / (count - 1)) if count > 1 else repr(start)
                       for k in range(max(count, 0)))
    else:
        raise SpecError(f"{where}: a range is FIRST:LAST (integers) or START:STOP:COUNT")
    if not values:
        raise SpecError(f"{where}: the range is empty")
    return Vary(name, values)


def _numbers(text: str, where: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise SpecError(f"{where}: {text!r} is not a list of numbers") from None
    if not all(map(math.isfinite, values)):
        raise SpecError(f"{where}: the numbers must be finite")
    return values


def _integer(text: str, where: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise SpecError(f"{where}: {text.strip()!r} is not an integer") from None


def points(varies: list[Vary], samples: int | None, seed: int) -> Iterator[tuple[str, ...]]:
    """The varied values of each run, in order: the grid (product), or
    ``samples`` draws, each run's values drawn in the order of ``varies``."""
    if samples is None:
        yield from itertools.product(*(v.values for v in varies))
        return
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        yield tuple(v.pick(rng) for v in varies)


def run_count(varies: list[Vary], samples: int | None) -> int:
    return samples if samples is not None else math.prod(len(v.values) for v in varies)


def check_vary(vary: Vary, variables: dict[str, object], grid: bool) -> None:
    """Refuse a variable no component has, one that is not a parameter or
    an input, and values its type cannot take."""
    where = f"--vary {vary.name}"
    var = variables.get(vary.name)
    if var is None:
        raise SpecError(f"{where}: no such component.variable")
    if var.causality not in ("parameter", "input"):
        raise SpecError(f"{where}: it is an {var.causality}, not a parameter or input")
    if vary.distribution is not None:
        if grid:
            raise SpecError(f"{where}: a distribution needs --samples N (Monte Carlo)")
        if var.type != "Real":
            raise SpecError(f"{where}: a distribution draws Real values; it is {var.type}")
        return
    for text in vary.values:
        if not _fits(var.type, text):
            raise SpecError(f"{where}: {text!r} is not a {var.type} value")


def _fits(kind: str, text: str) -> bool:
    try:
        {"Real": float, "Integer": int}.get(kind, str)(text)
    except ValueError:
        return False
    return kind != "Boolean" or text.lower() in ("true", "false", "1", "0")


# --- one run, on a worker -----------------------------------------------------------

@dataclass(frozen=True)
class Settings:
    """What every run of a sweep shares."""

    parameter_set: str | None
    fixed: tuple[tuple[str, str], ...]           # --set
    stop_time: float | None
    step_size: float | None
    algorithm: str
    record: tuple[str, ...]
    keep_runs: str | None = None


class ContactWatch:
    """Whether the contact (``plant.contact``) was made and later lost."""

    def __init__(self, columns: list[str]):
        self.i = columns.index("plant.contact") if "plant.contact" in columns else None
        self.made = self.lost = False

    def rows(self, block: np.ndarray) -> None:
        if self.i is None or not len(block):
            return
        contact = block[:, self.i] > 0.5
        if self.made and not contact.all():
            self.lost = True
        elif contact.any():
            first = int(np.argmax(contact))
            self.made = True
            self.lost = self.lost or not contact[first:].all()


class WorkerSystem:
    """The system of one worker thread: extracted and instantiated once,
    reset for every further run."""

    def __init__(self, ssp: bytes, settings: Settings):
        from ..cosim.ssp_read import load
        self.settings, self.execution = settings, None
        self.folder = tempfile.mkdtemp(prefix="fjr_sweep_")
        try:
            path = Path(self.folder) / "system.ssp"
            path.write_bytes(ssp)
            self.config = load(path)
        except BaseException:
            shutil.rmtree(self.folder, ignore_errors=True)
            raise

    def run(self, overrides: dict[str, str], keep: Path | None) -> dict[str, object]:
        from ..cosim.execution import Execution
        from ..cosim.results import CSVObserver, Fanout
        from .summary import RobotSummary
        s = self.settings
        if self.execution is None:
            self.execution = Execution(self.config, s.parameter_set, s.step_size, s.stop_time,
                                       s.algorithm, s.record, overrides=overrides)
        else:
            self.execution.reset(overrides)
        columns = self.execution.columns()
        summary, contact = RobotSummary(columns), ContactWatch(columns)
        observers = [summary, contact] + ([CSVObserver(keep, columns)] if keep else [])
        failure = None
        try:
            self.execution.run(Fanout(*observers))
        except Exception as e:
            failure = e
            raise
        finally:
            if keep:
                observers[-1].close(None if failure is None else str(failure))
        return {**summary.result(), CONTACT_LOST: int(contact.lost)}

    def close(self) -> None:
        if self.execution is not None:
            self.execution.close()
            self.execution = None
        self.config.close()
        shutil.rmtree(self.folder, ignore_errors=True)


_local = threading.local()


def _system(ssp: bytes, settings: Settings) -> WorkerSystem:
    """This thread's system for ``ssp`` and ``settings``, made on first use."""
    if getattr(_local, "ssp", None) is ssp and _local.settings == settings:
        return _local.system          # the same bytes object (the plugin's): no hashing again
    key = (hashlib.sha256(ssp).hexdigest(), settings)
    if getattr(_local, "key", None) != key:
        _drop_system()
        _local.system, _local.key = WorkerSystem(ssp, settings), key
        atexit.register(_local.system.close)
    _local.ssp, _local.settings = ssp, settings
    return _local.system


def _drop_system() -> None:
    system = getattr(_local, "system", None)
    _local.system = _local.key = _local.ssp = _local.settings = None
    if system is not None:
        atexit.unregister(system.close)
        system.close()


def run_point(ssp: bytes, settings: Settings, index: int, names: tuple[str, ...],
              values: tuple[str, ...]) -> dict[str, object]:
    """One run (on a worker): the row's figures, status and wall time. A
    failed run is a row with the error's line; the instances it leaves are
    dropped (the next run makes fresh ones)."""
    from ..cosim.results import one_line
    start = time.perf_counter()
    overrides = {**dict(settings.fixed), **dict(zip(names, values))}
    keep = Path(settings.keep_runs) / f"run-{index:05d}.csv" if settings.keep_runs else None
    try:
        row = {**_system(ssp, settings).run(overrides, keep), STATUS: "ok"}
    except Exception as e:
        _drop_system()
        row = {STATUS: one_line(str(e)) or type(e).__name__}
    row[WALL] = time.perf_counter() - start
    return row


# --- the output -------------------------------------------------------------------------

def _line(values: list[object]) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(
        [repr(v) if isinstance(v, float) else v for v in values])
    return out.getvalue()


class RowWriter:
    """Appends whole lines: one os.write and one fsync per row."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns
        new = not path.exists()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        except OSError as e:
            raise OSError(f"cannot write the sweep to {path}: {e.strerror}") from None
        if new:
            self._write(_line(columns))

    def row(self, values: dict[str, object]) -> None:
        self._write(_line([values.get(c, "") for c in self.columns]))

    def _write(self, text: str) -> None:
        os.write(self.fd, text.encode())
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)


def read_rows(path: Path) -> tuple[list[str], Iterator[list[str]]]:
    """Header and rows of a sweep CSV (streamed); a last line cut short
    is dropped."""
    f = open(path, newline="")
    header = next(csv.reader([f.readline()]), [])

    def rows():
        with f:
            for line in f:
                if line.endswith("\n"):
                    yield next(csv.reader([line]))
    return header, rows()


def _resumable(path: Path, columns: list[str], names: tuple[str, ...]) -> set[tuple[str, ...]]:
    """The varied values of the rows already in ``path``; a cut last line
    is cut off the file, so the next row starts on a line of its own."""
    header, rows = read_rows(path)
    if header != columns:
        raise SpecError(f"--resume: {path} has other columns than this sweep "
                        f"({','.join(header[:len(names)])} ...)")
    done = {tuple(row[:len(names)]) for row in rows}
    with open(path, "rb+") as f:
        data_end = f.seek(0, os.SEEK_END)
        if data_end:
            f.seek(max(data_end - 65536, 0))
            tail = f.read()
            if not tail.endswith(b"\n"):
                f.truncate(data_end - len(tail) + tail.rfind(b"\n") + 1)
    return done


# --- the client ---------------------------------------------------------------------------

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
    from .cli import _overrides
    from ..fmu.components import DIAGNOSTICS
    from ..cosim.execution import Execution
    from ..cosim.ssp_read import load
    from .summary import RobotSummary
    try:
        fixed = _overrides(args.set)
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


@contextmanager
def _client(workers: int | None, scheduler: str | None):
    """A dask client: on an existing scheduler, or on a LocalCluster of
    single-threaded worker processes (one per core unless ``workers``),
    whose scheduler retries a run whose worker died once (allowed-failures
    1), then reports it failed. The cluster's scratch folder goes with it.
    On an existing cluster both are the cluster's own settings."""
    import logging

    import dask
    from dask.distributed import Client, LocalCluster
    if scheduler:
        with Client(scheduler, timeout="10s") as client:
            yield client
        return
    scratch = tempfile.mkdtemp(prefix="fjr_dask_")      # the cluster's files; its HTTP
    # server on a free port (another cluster on this machine may hold 8787)
    try:
        # the workers' statistical profiler samples their stacks every 10 ms
        # under the GIL: it made each run about 40 % slower
        with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                              "distributed.worker.profile.enabled": False,
                              "temporary-directory": scratch}):
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.CRITICAL, local_directory=scratch)
        with cluster, Client(cluster) as client:
            yield client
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
    """Submit the runs a few per worker ahead, write each row as its run
    finishes (in the order they finish), forget it."""
    from distributed import KilledWorker, as_completed

    from ..cosim.results import one_line
    from .sweep_worker import run_on_worker
    limit = IN_FLIGHT_PER_WORKER * max(1, len(client.scheduler_info().get("workers", {})))
    flying: dict[str, tuple[int, tuple[str, ...]]] = {}
    finished = as_completed()

    def submit() -> None:
        for index, values in itertools.islice(todo, 1):
            future = client.submit(run_on_worker, plugin, settings, index, names, values, pure=False)
            flying[future.key] = (index, values)
            finished.add(future)
    for _ in range(limit):
        submit()
    for future in finished:
        index, values = flying.pop(future.key)
        try:
            row = future.result()
        except KilledWorker:
            row = {STATUS: "its worker died twice (retried once)"}
        except Exception as e:
            row = {STATUS: one_line(str(e)) or type(e).__name__}
        future.release()
        writer.row({**dict(zip(names, values)), **row})
        progress.count(row[STATUS] == "ok")
        submit()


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
    done = _resumable(output, columns, names) if output.exists() else set()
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
