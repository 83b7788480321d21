"""fjr-cosim: build the FMUs and system.ssp, run an SSP system, validate files.

The command line's parser (the line above is its description, taken from
``__doc__``): every sub-command of ``fjr-cosim`` with its arguments and
help (the sweep's from :mod:`fjr_fmu.app.sweep`); a usage mistake is one
line and exit code 2; the variants of build/system.ssp end a command's
help, read only when it is shown. Building it imports no command.
"""

from __future__ import annotations

import argparse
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
