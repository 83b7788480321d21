"""fjr-cosim: build the FMUs and system.ssp, run an SSP system, validate files.

``main(argv) -> exit code``; commands import what they need when they run.
User mistakes give one line on stderr and a non-zero exit (``--debug``
shows the traceback). The parser of the command line:
:mod:`fjr_fmu.app.cli_parser`.
"""

from __future__ import annotations

import os
import sys

from .cli_parser import _parser


def entry() -> None:
    """The console command (``fjr-cosim``, ``python -m fjr_fmu``): :func:`main`;
    after ``run``, the process then ends at once (os._exit, stdout and
    stderr flushed): the interpreter's teardown of numpy and the FMUs'
    Python took 60 - 120 ms, a third of a whole short run, and by then
    everything the run wrote is closed and in place, its FMUs freed.

    The BLAS libraries get one thread unless the environment says
    otherwise (as dask's nannies do for their workers): the maths is 2 x 2
    to 8 x 8 matrices, and OpenBLAS's pool of a thread per core spun after
    each call, 0.12 s of a second core in a 0.3 s run, for no speed."""
    for name in BLAS_THREADS:                   # before anything imports numpy
        os.environ.setdefault(name, "1")
    sys.stdout = _ClosableStdout(sys.stdout)
    code = main()
    if _ended[-1:] == ["run"]:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):      # a closed pipe: nothing more to say
                pass
        os._exit(code)
    sys.exit(code)


class _ClosableStdout:
    """stdout that its reader may close (``fjr-cosim run ... | head``):
    that is the reader's choice, not a failure, so what is written after it
    goes to /dev/null and the command ends as it would have (its files
    whole, its exit code its own), without "Broken pipe"."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        try:
            return self.stream.write(text)
        except BrokenPipeError:
            self._to_devnull()
            return len(text)

    def flush(self) -> None:
        try:
            self.stream.flush()
        except BrokenPipeError:
            self._to_devnull()

    def _to_devnull(self) -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self.stream.fileno())       # the buffered rest goes there too
        os.close(devnull)

    def __getattr__(self, name):
        return getattr(self.stream, name)


_ended: list[str] = []           # the commands main has run (for entry)
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main(argv: list[str] | None = None) -> int:
    from ..cosim.errors import UsageError
    args = _parser(argv).parse_args(argv)
    _ended.append(args.command)
    try:
        return {"build": _build, "run": _run, "validate": _validate, "plot": _plot,
                "sweep": _sweep, "info": _info}[args.command](args)
    except KeyboardInterrupt:
        print(f"fjr-cosim {args.command}: interrupted", file=sys.stderr)
        return 130
    except UsageError as e:                  # a name or text the system does not take
        if args.debug:
            raise
        print(f"fjr-cosim {args.command}: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:
        if args.debug:
            raise
        from ..cosim.results import one_line
        print(f"fjr-cosim {args.command}: error: {one_line(str(e)) or type(e).__name__}",
              file=sys.stderr)                    # MemoryError() says nothing
        return 1


def _build(args) -> int:
    """One line per FMU, its path as it is written (a build takes seconds
    each), then system.ssp's; a platform left out on stderr."""
    from .system import build_system

    def written(path):
        print(path, flush=True)

    def notice(line):
        print(f"fjr-cosim build: warning: {line}", file=sys.stderr, flush=True)
    if args.standalone:
        ssp = build_system(args.standalone, standalone=True, progress=written, notice=notice)
    else:
        ssp = build_system(args.dest, progress=written)
    print(ssp)
    return 0


def _validate(args) -> int:
    from ..cosim.validate import problems
    found = problems(args.file, args.max_extract_mb * 1e6, args.parameter_set,
                     warn=lambda m: print(f"warning: {m}"))
    for p in found:
        print(p)
    print(f"{args.file}: {len(found)} problem{'s' if len(found) != 1 else ''}")
    return min(len(found), 255)


def _info(args) -> int:
    from .info import info
    print(info(args.ssp, args.parameter_set, args.max_extract_mb * 1e6))
    return 0


def _needs(module: str, extra: str, what: str) -> None:
    """An optional dependency, or one line saying which extra brings it."""
    import importlib.util
    if importlib.util.find_spec(module) is None:
        raise RuntimeError(f"{what} needs {module}, which is not installed: "
                           f"pip install -e \".[{extra}]\" (or pip install {module})")


def _plot(args) -> int:
    _needs("matplotlib", "plot", "plotting")
    from .plot import plot_run_csv
    from .sweep import is_sweep_csv, plot_sweep_csv
    draw = plot_sweep_csv if is_sweep_csv(args.results) else plot_run_csv
    for path in draw(args.results, args.outdir):
        print(f"figure: {path}")
    return 0


def _sweep(args) -> int:
    _needs("distributed", "sweep", "fjr-cosim sweep")
    if args.plot:
        _needs("matplotlib", "plot", "--plot")
    from .sweep import sweep
    return sweep(args)


def _run(args) -> int:
    from ..cosim.execution import Execution
    from ..cosim.output import check_output, results_format
    from ..cosim.results import Fanout, observer_for
    from ..cosim.ssp_read import load
    from ..cosim.values import parse_overrides
    from .api import recorded_signals
    from .sidecar import keep_run_record, run_record
    from .summary import RobotSummary

    overrides = parse_overrides(args.set)
    check_output(args.output, args.ssp)
    if args.plot and results_format(args.output) != ".csv":
        raise ValueError("--plot draws from a CSV results file (-o results.csv)")
    if args.plot:
        _needs("matplotlib", "plot", "--plot")
    from .guard import RunGuard
    stop = RunGuard(lambda line: print(f"fjr-cosim run: {line}", file=sys.stderr, flush=True))
    execution, config = None, None
    try:
        config = load(args.ssp, args.max_extract_mb * 1e6, args.parameter_set)
        if args.stop_time is None:
            _warn_if_the_task_is_cut(config, args.parameter_set, overrides)
        execution = Execution(config, args.parameter_set, args.step_size, args.stop_time,
                              args.algorithm, recorded_signals(config, args.record),
                              warn=_run_warning,
                              time_base=args.time_base, overrides=overrides,
                              extract_limit=args.max_extract_mb * 1e6,
                              cache=False if args.no_cache else None)
        if stop():                 # stopped during set-up: no results file is touched
            raise KeyboardInterrupt
        record = run_record(args.ssp, args.parameter_set or config.default_variant, execution,
                            overrides)
        observer = observer_for(args.output, execution.columns())
        summary = RobotSummary(execution.columns())
        failure = None
        try:
            with stop.watching(execution, _keeper(execution, observer, record)):
                execution.run(Fanout(observer, summary),
                              _progress() if sys.stderr.isatty() else None, stop)
        except (Exception, KeyboardInterrupt) as e:     # any failure: the file says incomplete
            failure = e
        finally:
            reason = None if failure is None else (
                "interrupted" if isinstance(failure, KeyboardInterrupt) else str(failure))
            path = observer.close(reason)
            keep_run_record(path, record, _run_warning)
        if sys.stderr.isatty():
            print(file=sys.stderr)
        if path is not None:
            print(f"results: {path} ({observer.count} rows"
                  f"{', incomplete' if failure else ''})")
        for name, value in summary.result().items():
            print(f"  {name:24s} {value:.6g}")
        if failure is not None:
            raise failure
        if args.plot:
            from .plot import plot_results
            for figure in plot_results(path, args.plot, record["variant"]):
                print(f"figure: {figure}")
        return 0
    finally:
        if execution is not None:
            execution.close()
        if config is not None:
            config.close()
        stop.restore()


def _run_warning(message: str) -> None:
    print(f"fjr-cosim run: warning: {message}", file=sys.stderr, flush=True)


def _keeper(execution, observer, record: dict):
    """What keeps the rows of a run that the process ends in the middle of
    (fjr_fmu.app.guard): those not yet handed over, then the file closed
    as incomplete, saying why, and the run's record beside it."""
    from .sidecar import keep_run_record

    def keep(why: str) -> None:
        observer.rows(execution.rows_so_far())
        path = observer.close(why)
        keep_run_record(path, record, _run_warning)
        if path is not None:
            print(f"fjr-cosim run: the rows so far are in {path} ({observer.count} rows, "
                  f"incomplete)", file=sys.stderr, flush=True)
    return keep


def _warn_if_the_task_is_cut(config, parameter_set: str | None, overrides: dict) -> None:
    """The robot's task lasts task.t_rest + 2 task.T_move (the controller's
    values in the chosen parameter set and --set); a system whose default
    stop time differs (each variant of system.ssp stops at the end of its
    scenario's task, which --set may move) would cut it or outlast it
    without a word."""
    import dataclasses

    from ..model.parameters import Task
    comp = config.components.get("controller")
    if comp is None or config.stop_time is None:
        return
    given = {name: value for name, (_, value) in config.parameters(parameter_set)["controller"].items()}
    given.update({n.partition(".")[2]: v for n, v in overrides.items() if n.startswith("controller.")})
    fields = {f: float(given[f"task.{f}"]) for f in ("t_rest", "T_move") if f"task.{f}" in given}
    length = dataclasses.replace(Task(), **fields).duration
    if abs(length - config.stop_time) > 1e-9 * length:
        print(f"fjr-cosim run: warning: the task of {parameter_set or config.name} lasts "
              f"{length:g} s (task.t_rest + 2 task.T_move), the system stops at "
              f"{config.stop_time:g} s: pass --stop-time {length:g} to run all of it",
              file=sys.stderr)


def _progress():
    import time
    start = time.perf_counter()

    def show(k, n):
        if k % max(1, n // 100) and k != n:
            return
        width = 30
        done = int(width * k / n)
        elapsed = time.perf_counter() - start
        print(f"\r[{'#' * done}{'.' * (width - done)}] {100 * k / n:5.1f} %  {elapsed:6.1f} s",
              end="", file=sys.stderr, flush=True)
    return show


if __name__ == "__main__":
    sys.exit(main())
