"""The options of ``fjr-cosim sweep`` (light: the CLI builds its parser
without importing the sweep; :mod:`.command` does the work)."""

from __future__ import annotations

MAX_RUNS = 10_000_000           # a sweep of more runs is refused unless --max-runs says so


def add_options(p, parameter_set_help: str) -> None:
    """The ``sweep`` sub-command's options, on its parser ``p``."""
    p.add_argument("ssp", help="an .ssp archive or a folder with SystemStructure.ssd")
    p.add_argument("--parameter-set", metavar="NAME", help=parameter_set_help)
    p.add_argument("--set", action="append", default=[], metavar="COMPONENT.VARIABLE=VALUE",
                   help="a fixed override of every run, as in run (repeatable)")
    p.add_argument("--vary", action="append", default=[], metavar="COMPONENT.VARIABLE=SPEC",
                   help="values to sweep: a list 0,0.5,0.98, an integer range 1:100, a float "
                        "range START:STOP:COUNT, normal(MU,SD) or uniform(A,B) (repeatable)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--grid", action="store_true", help="every combination (default)")
    how.add_argument("--samples", type=int, metavar="N", help="N random draws (Monte Carlo)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--stop-time", type=float, help="s (default: the SSD's DefaultExperiment)")
    p.add_argument("--step-size", type=float, help="s (default: the SSD's, else 0.001)")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    p.add_argument("-o", "--output", default="sweep.csv", help="one row per run (.csv)")
    p.add_argument("--resume", action="store_true",
                   help="complete an existing output: skip the runs it holds")
    p.add_argument("--keep-runs", metavar="DIR", help="also keep each run's time series in DIR")
    p.add_argument("--plot", metavar="DIR", help="draw the error figures into DIR")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on an existing dask scheduler")
    p.add_argument("--max-runs", type=int, default=MAX_RUNS, metavar="N",
                   help=f"refuse a sweep of more runs (default {MAX_RUNS})")
