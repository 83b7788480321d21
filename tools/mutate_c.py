"""Mutation testing of the C sources (src/fjr_fmu/native/*.c): a list of
realistic source edits, applied one at a time to a scratch copy of the
tree, each compiled and then tested with the tests that cover its layer.
Prints each mutant's fate, the kill rate per layer and the survivors.

    nice -n 19 python tools/mutate_c.py              # every mutant (~15 min, 2 cores)
    python tools/mutate_c.py --list                  # the mutants, nothing run
    python tools/mutate_c.py --only plant.c --only fmi2.c

A mutant is *killed* when its layer's tests fail (or hang past --timeout),
*survives* when they pass, and is *stillborn* when it does not compile with
the project's flags (not counted: the compile test would kill it for the
wrong reason). Not in CI: it takes minutes per layer. The Python side is
mutmut's (pyproject.toml [tool.mutmut]; docs/architecture.md)."""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
NATIVE = Path("src/fjr_fmu/native")


class Mutant(NamedTuple):
    file: str          # in src/fjr_fmu/native
    why: str           # the class of bug it stands for
    old: str           # must occur exactly once in the file
    new: str


# the tests that cover each layer (-m "not slow": each mutant a single run)
LAYERS = {
    "C kernels": (("plant.c", "plant_advance.c", "kernels.c", "arm.c", "setup.c", "noise.c",
                   "fast.c"),
                  ["tests/test_plant_advance.py", "tests/test_kernels.py", "tests/test_setup.py",
                   "tests/test_noise.py", "tests/test_fast.py", "tests/test_compiled_loop.py",
                   "tests/test_fmu_edges.py"]),
    "C FMI layer": (("fmi2.c", "fmi2_states.c", "instance.c", "instance_variables.c",
                     "instance_state.c", "component.c", "component_step.c", "validate.c",
                     "validate_text.c", "validate_classes.c"),
                    ["tests/test_fmu_edges.py", "tests/test_standalone.py"]),
}

MUTANTS = [
    # --- C kernels --------------------------------------------------------------
    Mutant("plant.c", "a flipped sign (Coriolis term)",
           "+ r->d2 * s2 * (2 * w1 * w2 + w2 * w2)", "- r->d2 * s2 * (2 * w1 * w2 + w2 * w2)"),
    Mutant("plant.c", "a dropped term (link friction of joint 2)",
           "- r->d2 * s2 * w1 * w1 - r->bl2 * w2;", "- r->d2 * s2 * w1 * w1;"),
    Mutant("plant.c", "a dropped term (the constraint's velocity product in the contact force)",
           "t->Jn[1] * t->Dh1[1] + t->pen_dd0 + 2 * a", "t->Jn[1] * t->Dh1[1] + 2 * a"),
    Mutant("plant.c", "a wrong index (RK4's last stage)",
           "+ 2.0 * (k2[i] + k3[i]) + k4[i])", "+ 2.0 * (k2[i] + k3[i]) + k1[i])"),
    Mutant("plant_advance.c", "an off-by-one (divergence check skips the last speed)",
           "for (i = 4; i < 8; i++)\n        if (fabs(Y[i]) > omega_max)",
           "for (i = 4; i < 7; i++)\n        if (fabs(Y[i]) > omega_max)"),
    Mutant("plant_advance.c", "a check removed (an impact is always taken as staying in contact)",
           "*contact = fjr_plant_force(p, Y, 1) >= 0.0;", "*contact = 1;"),
    Mutant("plant_advance.c", "a value not corrected (impact keeps q2')",
           "    Y[5] = Y[5] - t.DJn[1] * Jn_qd / Jn_DJn;\n", ""),
    Mutant("plant_advance.c", "a value not stored (the contact mode after the step)",
           "    *contact = (double)c;\n", ""),
    Mutant("setup.c", "a dropped term (preload of motor 2)",
           "Y[3] = q2 + Jn[1] * f0 / r->k2;", "Y[3] = q2;"),
    Mutant("arm.c", "a flipped sign (switching term of the position law)",
           "+ g->Kd_p * sat(S_p[j] / g->phi_p)", "- g->Kd_p * sat(S_p[j] / g->phi_p)"),
    Mutant("noise.c", "a wrong mask (the ziggurat's layer index: 7 bits of 8)",
           "int idx = (int)(r & 0xff)", "int idx = (int)(r & 0x7f)"),
    Mutant("fast.c", "a check removed (a NaN input taken by the compiled step)",
           "        if (!isfinite(in.v[i])) return FJR_FAST_DECLINED;\n", ""),
    Mutant("fast.c", "an off-by-one (the last output not written)",
           "for (i = 0; i < f->n_out; i++) f->reals", "for (i = 0; i < f->n_out - 1; i++) f->reals"),
    # --- C FMI layer ------------------------------------------------------------
    Mutant("instance_state.c", "a value not restored (the core: time, counter, model)",
           "    s->core = saved->core;\n    s->start_valid = 0;", "    s->start_valid = 0;"),
    Mutant("instance_state.c", "a value not restored (start outputs kept valid)",
           "    s->start_valid = 0;             /* Python", "    /* Python"),
    Mutant("instance_state.c", "a check removed (a held count past the counter)",
           "if (from->held < 0 || from->held > from->k) return", "if (from->held < 0) return"),
    Mutant("fmi2_states.c", "a value not reset (the handle after fmi2FreeFMUstate)",
           "            *state = NULL;\n", ""),
    Mutant("fmi2_states.c", "a wrong status (freeing the null state is an error)",
           "if (!*state) return fmi2OK;", "if (!*state) return fmi2Error;"),
    Mutant("fmi2.c", "an off-by-one status (errors not logged with logging off)",
           "(status < fmi2Error && !logging)", "(status <= fmi2Error && !logging)"),
    Mutant("validate.c", "a bound loosened (an open lower bound taken as closed)",
           "var->lo_open ? x > var->lo : x >= var->lo", "var->lo_open ? x >= var->lo : x >= var->lo"),
    Mutant("validate.c", "a bound tightened (a closed upper bound taken as open)",
           "var->hi_open ? x < var->hi : x <= var->hi", "var->hi_open ? x < var->hi : x < var->hi"),
    Mutant("instance.c", "a check removed (a stretched arm after t0)",
           "        if (c->k != 0) return fjr_fail(s, what, \"%s\", fjr_stretched(s));\n", ""),
    Mutant("instance.c", "a check removed (a NaN input)",
           "if (isfinite(s->values[vr])) continue;", "continue;"),
    Mutant("instance.c", "a wrong count (one sample for a step of n sample times)",
           "*n = m < 1.0 ? 1 : (long long)m;", "*n = m < 1.0 ? 1 : 1;"),
]


def layer_of(file: str) -> str:
    return next(name for name, (files, _) in LAYERS.items() if file in files)


def apply(tree: Path, m: Mutant) -> str:
    """Writes the mutant into tree; returns the original text."""
    path = tree / NATIVE / m.file
    text = path.read_text()
    if text.count(m.old) != 1:
        raise SystemExit(f"mutate_c: stale mutant in {m.file} ({m.why}): its text occurs "
                         f"{text.count(m.old)} times, not once; update MUTANTS")
    path.write_text(text.replace(m.old, m.new))
    return text


def compiles(tree: Path, file: str) -> str | None:
    """None, or the compiler's first complaint (the standalone build's flags)."""
    import fmpy
    cc = os.environ.get("CC") or "cc"
    r = subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Werror",
                        "-D_POSIX_C_SOURCE=200809L", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                        "-fsyntax-only", str(tree / NATIVE / file)], capture_output=True, text=True)
    return None if r.returncode == 0 else r.stderr.strip().splitlines()[0]


def run_tests(tree: Path, tests: list[str], timeout: float) -> tuple[bool, str]:
    """(passed, the first failing test's line or pytest's last line)."""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    env.pop("FJR_KERNELS", None)                # the compiled kernels, always
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-m", "not slow",
                            "-p", "no:cacheprovider", *tests], cwd=tree, env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    lines = r.stdout.strip().splitlines() or [r.stderr.strip()]
    failed = [line for line in lines if line.startswith(("FAILED", "ERROR"))]
    return r.returncode == 0, (failed or lines)[-1 if not failed else 0][:200]


def scratch_tree(prefix: str = "fjr_mutate_c_") -> Path:
    """A copy of the tracked files as they are in the work tree (tools/mutate_py.py's too)."""
    tree = Path(tempfile.mkdtemp(prefix=prefix))
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split("\0")
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (tree / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, tree / name)
    return tree


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--list", action="store_true", help="print the mutants and stop")
    parser.add_argument("--only", action="append", default=[], metavar="FILE",
                        help="only the mutants of this .c file (repeatable)")
    parser.add_argument("--timeout", type=float, default=600, help="s per test run (a hang kills)")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m.file in args.only]
    if args.list:
        for i, m in enumerate(chosen):
            print(f"{i:2d} {layer_of(m.file):12s} {m.file:17s} {m.why}")
        return 0
    tree = scratch_tree()
    try:
        for layer in dict.fromkeys(layer_of(m.file) for m in chosen):   # the unmutated tree passes
            ok, why = run_tests(tree, LAYERS[layer][1], args.timeout)
            if not ok:
                raise SystemExit(f"mutate_c: the unmutated tree fails {layer}'s tests: {why}")
        fates = []
        for i, m in enumerate(chosen):
            start = time.monotonic()
            original = apply(tree, m)
            try:
                broken = compiles(tree, m.file)
                if broken:
                    fate, detail = "stillborn", broken
                else:
                    passed, detail = run_tests(tree, LAYERS[layer_of(m.file)][1], args.timeout)
                    fate = "SURVIVED" if passed else "killed"
            finally:
                (tree / NATIVE / m.file).write_text(original)
            fates.append((m, fate, detail))
            print(f"{i:2d} {fate:9s} {m.file:17s} {m.why} ({time.monotonic() - start:.0f} s)"
                  f"{'' if fate == 'SURVIVED' else ': ' + detail}", flush=True)
        report(fates)
        return 0
    finally:
        shutil.rmtree(tree, ignore_errors=True)


def report(fates) -> None:
    print("\nkill rate per layer (stillborn mutants not counted):")
    for layer in LAYERS:
        counted = [f for m, f, _ in fates if layer_of(m.file) == layer and f != "stillborn"]
        if counted:
            killed = counted.count("killed")
            print(f"  {layer:12s} {killed}/{len(counted)} = {100 * killed / len(counted):.0f} %")
    survivors = [(m, d) for m, f, d in fates if f == "SURVIVED"]
    print("survivors:" if survivors else "survivors: none")
    for m, _ in survivors:
        print(f"  {m.file}: {m.why}\n    - {m.old!r}\n    + {m.new!r}")


if __name__ == "__main__":
    sys.exit(main())
