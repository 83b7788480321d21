"""fjr-cosim: build the FMUs and system.ssp, run an SSP system, validate files.

``main(argv) -> exit code``; commands import what they need when they run.
User mistakes give one line on stderr and a non-zero exit (``--debug``
shows the traceback).
"""

from __future__ import annotations

import argparse
import os
import sys


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage mistake in one line (exit code 2); an
    epilog may be a function, called only when the help is shown."""

    argv: list[str] | None = None

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}{_equals_hint(self.argv)} (see {self.prog} --help)\n")

    def format_help(self):
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()


def _equals_hint(argv) -> str:
    """For ``--set plant.payload.m 0``: the value belongs after an '='."""
    argv = list(sys.argv[1:] if argv is None else argv)
    for option, item in zip(argv, argv[1:]):
        if option in ("--set", "--vary") and "=" not in item:
            return f"; {option} takes COMPONENT.VARIABLE=VALUE: write {option} {item}=..."
    return ""


PARAMETER_SET_HELP = ("a variant of the system by name (default: its SystemStructure.ssd), "
                      "each component's bindings applied in order as SSP 1.0 says; in an older "
                      "system with several named sets in one SSD, the sets of that name")


def _variants_epilog() -> str:
    """The variants of build/system.ssp (imported only for --help: the
    scenarios import numpy)."""
    from .system import variants_help
    return variants_help()


def _with_variants(sub, name: str, **kw):
    """A sub-command whose help ends with the variants of build/system.ssp."""
    return sub.add_parser(name, epilog=_variants_epilog,
                          formatter_class=argparse.RawDescriptionHelpFormatter, **kw)


def _parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = _Parser(prog="fjr-cosim", description=__doc__.splitlines()[0])
    parser.argv = argv
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="build the three FMUs and system.ssp")
    build.add_argument("dest", nargs="?", default="build", help="output folder (default: build)")
    build.add_argument("--standalone", nargs="?", const="build/standalone", metavar="DIR",
                       help="build the standalone C FMUs instead (nothing to install on the "
                            "host; linux64, and win64 where x86_64-w64-mingw32-gcc is present) "
                            "and their system.ssp into DIR (default: build/standalone)")
    run = _with_variants(sub, "run", help="co-simulate an SSP system")
    run.add_argument("ssp", help="an .ssp archive or a folder with SystemStructure.ssd")
    run.add_argument("--parameter-set", metavar="NAME", help=PARAMETER_SET_HELP)
    run.add_argument("--stop-time", type=float, help="s (default: the SSD's DefaultExperiment)")
    run.add_argument("--step-size", type=float, help="s (default: the SSD's, else 0.001)")
    run.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    run.add_argument("--time-base", choices=("float", "nanoseconds"), default="float",
                     help="t_k = t0 + k h, or from integer nanoseconds as libcosim computes it")
    run.add_argument("-o", "--output", default="results.csv", help="results file, .csv or .mat")
    run.add_argument("--record", nargs="*", default=[], metavar="COMPONENT.VARIABLE",
                     help="more variables to record (every connected output always is)")
    run.add_argument("--set", action="append", default=[], metavar="COMPONENT.VARIABLE=VALUE",
                     help="set a parameter on top of the parameter set, e.g. "
                          "controller.gains.kp=30 (repeatable)")
    run.add_argument("--plot", metavar="DIR", help="also draw the paper's figures into DIR")
    run.add_argument("--no-cache", action="store_true",
                     help="unpack the FMUs into temporary folders, not the cache of unpacked "
                          "FMUs (also FJR_NO_CACHE=1)")
    _extract_limit_option(run)
    plot = sub.add_parser("plot", help="draw the figures of a results CSV (run) or a sweep's CSV")
    plot.add_argument("results", help="a results CSV of fjr-cosim run, or the CSV of fjr-cosim sweep")
    plot.add_argument("-o", "--outdir", default="figures", help="folder for the PNGs (default: figures)")
    from .sweep import add_options as add_sweep_options
    add_sweep_options(_with_variants(sub, "sweep", help="many runs of an SSP system: a grid or "
                                    "Monte Carlo"), PARAMETER_SET_HELP)
    check = _with_variants(sub, "validate", help="check an FMU or an SSP; exit code = problems found")
    check.add_argument("file", help="an .fmu, an .ssp or a folder with SystemStructure.ssd")
    check.add_argument("--parameter-set", metavar="NAME",
                       help="check only this variant of a system (default: every variant)")
    _extract_limit_option(check)
    about = _with_variants(sub, "info", help="what a system holds: variants, components, their "
                                            "inputs, outputs and parameters (value, default, range, unit)")
    about.add_argument("ssp", help="an .ssp archive or a folder with SystemStructure.ssd")
    about.add_argument("--parameter-set", metavar="NAME", help="show this variant's values")
    _extract_limit_option(about)
    return parser


def _extract_limit_option(command) -> None:
    from ..cosim.fmu import EXTRACT_LIMIT
    command.add_argument("--max-extract-mb", type=float, default=EXTRACT_LIMIT / 1e6, metavar="MB",
                         help="most an archive (.ssp, .fmu) may unpack to, "
                              f"declared and actual (default: {EXTRACT_LIMIT / 1e6:g})")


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
