"""The robustness studies of issue 14 (item 5), as fjr-cosim sweeps.

- exp2 over noise seeds 1..100: the distribution of every error figure;
- payload mass 0 to 2 kg, unknown to the controller: without noise
  (exp1-payload-nominal, the transform through the nominal model) and
  with exp2 (20 seeds per mass);
- the controller's model of the joint stiffness (k1, k2 scaled together
  0.5 to 1.5, the plant unchanged) with the transform on the true
  parameters (exp1-payload), with the LQE (exp1-payload-lqe), and with the
  transform through that model (exp1-payload-nominal), one noise-free run
  per scale;
- the LQE's Qf (estimator.estimation.q_f1 = q_f2) over 100 seeds each: the
  fraction of seeds inside the paper's experimental bounds;
- the filter's start: its priors on q'' and q''' (prior_qdd, prior_qddd)
  over 20 seeds each.

Each study is a sweep on one LocalCluster; its CSV, table and plots go to
the output folder (default: robustness/). Nothing here changes a default:
the tables say what a study suggests.

Run: python bench/robustness.py [-o robustness] [--seeds 100] [--only PREFIX ...]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import tempfile
from pathlib import Path

import numpy as np

from fjr_fmu.app.summary import F_ERR, P_ERR, V_ERR
from fjr_fmu.app.sweep.engine import _client
from fjr_fmu.app.sweep.report import EXPERIMENT_BOUNDS
from fjr_fmu.app.sweep.run import CONTACT_LOST
from fjr_fmu.app.system import build_system
from fjr_fmu.app.cli import main

K1, K2 = 125.56, 31.27       # Table I (sine sweep), the plant's and the controller's default
SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)
QF = ("0.001", "0.01", "0.1", "1", "10", "100", "1000")


def studies(seeds: int) -> list[tuple[str, list[str]]]:
    out = [
        ("exp2-seeds", ["--vary", f"plant.noise.seed=1:{seeds}"]),
        # the payload unknown to the controller and to the transform (its
        # -nominal model): in exp1-payload the transform reads the plant's
        # true parameters for 0.98 kg, whatever the plant's mass
        ("payload-exp1", ["--parameter-set", "exp1-payload-nominal", "--vary",
                          "plant.payload.m=0:2:11"]),
        ("payload-exp2", ["--vary", "plant.payload.m=0:2:11", "--vary", "plant.noise.seed=1:20"]),
        ("priors-exp2", ["--vary", "estimator.estimation.prior_qdd=1,10,100", "--vary",
                         "estimator.estimation.prior_qddd=10,100,1000", "--vary",
                         "plant.noise.seed=1:20"]),
    ]
    # the controller's model of k1, k2 (the transform of exp1-payload reads
    # the plant's true parameters, the LQE none; the -nominal transform
    # reads the controller's model, so it is scaled there too); one
    # noise-free run per scale
    cases = (("transform", "exp1-payload", ("controller",)),
             ("lqe", "exp1-payload-lqe", ("controller",)),
             ("nominal", "exp1-payload-nominal", ("controller", "estimator")))
    out += [(f"stiffness-{case}-{scale}", ["--parameter-set", parameter_set, "--vary",
                                           "plant.noise.seed=1"]
             + [o for c in scaled for k, K in (("k1", K1), ("k2", K2))
                for o in ("--set", f"{c}.robot.{k}={K * scale!r}")])
            for case, parameter_set, scaled in cases for scale in SCALES]
    out += [(f"qf-{qf}", ["--set", f"estimator.estimation.q_f1={qf}", "--set",
                          f"estimator.estimation.q_f2={qf}", "--vary", f"plant.noise.seed=1:{seeds}"])
            for qf in QF]
    return out


def run_study(ssp: Path, scheduler: str, folder: Path, name: str, options: list[str]) -> str:
    out = folder / f"{name}.csv"
    out.unlink(missing_ok=True)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["sweep", str(ssp), "-o", str(out), "--scheduler", scheduler,
                     "--plot", str(folder / name), *options])
    assert code == 0, printed.getvalue()
    return printed.getvalue()


def worst(path: Path, k: int = 3) -> list[tuple[str, float]]:
    """The varied values of the k runs with the largest P error, and that error."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        varied = reader.fieldnames[:reader.fieldnames.index(P_ERR)]
        rows = [r for r in reader if r["status"] == "ok"]
    rows.sort(key=lambda r: -float(r[P_ERR]))
    return [(" ".join(f"{v}={r[v]}" for v in varied), 1e3 * float(r[P_ERR])) for r in rows[:k]]


def figures_line(path: Path) -> str:
    """The figures of a one-run sweep."""
    with open(path, newline="") as f:
        (row,) = list(csv.DictReader(f))
    if row["status"] != "ok":
        return row["status"]
    return (f"P err {1e3 * float(row[P_ERR]):.4g} mm, P' err {1e3 * float(row[V_ERR]):.4g} mm/s, "
            f"f err {float(row[F_ERR]):.4g} N, contact lost {row[CONTACT_LOST]}")


def qf_line(path: Path) -> str:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    ok = [r for r in rows if r["status"] == "ok"]
    p = np.array([float(r[P_ERR]) for r in ok])
    v = np.array([float(r[V_ERR]) for r in ok])
    inside = int(np.sum((p < EXPERIMENT_BOUNDS[P_ERR]) & (v < EXPERIMENT_BOUNDS[V_ERR])))
    return (f"{inside:3d} of {len(rows)} inside the experimental bounds; P err median "
            f"{1e3 * np.median(p):.3g} mm, max {1e3 * p.max():.3g} mm; P' err median "
            f"{1e3 * np.median(v):.3g} mm/s, max {1e3 * v.max():.3g} mm/s")


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--outdir", default="robustness")
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--only", nargs="+", metavar="PREFIX", help="only the studies named so")
    args = parser.parse_args()
    folder = Path(args.outdir)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fjr_bench_") as tmp:
        ssp = build_system(Path(tmp) / "build")
        with _client(None, None) as client:
            address = client.scheduler.address
            for name, options in studies(args.seeds):
                if args.only and not name.startswith(tuple(args.only)):
                    continue
                text = run_study(ssp, address, folder, name, options)
                if name.startswith("qf-"):
                    print(f"Qf = {name[3:]:>6s}: {qf_line(folder / f'{name}.csv')}")
                    continue
                if name.startswith("stiffness-"):
                    estimator, scale = name.split("-")[1:]
                    print(f"model k1, k2 x {scale:5s} ({estimator:9s}): "
                          f"{figures_line(folder / f'{name}.csv')}")
                    continue
                print(f"== {name}: fjr-cosim sweep {' '.join(options)}")
                print("\n".join(line for line in text.splitlines() if not line.startswith("figure:")))
                if "seed" in " ".join(options):
                    print("largest P err:", "; ".join(f"{e:.3g} mm at {v}"
                                                      for v, e in worst(folder / f"{name}.csv")))
                print()


if __name__ == "__main__":
    main_()
