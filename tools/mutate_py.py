"""Mutation testing of the Python (src/fjr_fmu) with mutmut, one layer at a
time against the tests that cover it: each layer's run happens in a scratch
copy of the tracked files, whose pyproject.toml [tool.mutmut] gets the
layer's files (only_mutate) and tests; mutmut then runs, for each mutant,
the tests that reached the mutated function. Prints the kill rate per layer
and the survivors (``mutmut show NAME`` in the kept folder gives a diff).

    pip install -e ".[mutation]"
    nice -n 19 python tools/mutate_py.py --layer model          # one layer
    python tools/mutate_py.py --layer model --only src/fjr_fmu/model/validated.py

For the model the compiled kernels are switched off (FJR_KERNELS=python):
a mutant of a Python reference is then what the tests run. Not in CI (a
layer takes minutes to an hour); tools/mutate_c.py does the C."""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

from mutate_c import scratch_tree            # tools/, the script's folder

ROOT = Path(__file__).resolve().parents[1]

# layer -> (its files, the tests that cover it). The model's tests are those
# of its maths, not only of its module names: the noise, the plant's steps,
# the set-up, the kernels against their references. The layers above it are
# tested through systems of FMUs, built once per mutation run
# (FJR_TEST_BUILDS, tests/conftest.py): what an FMU carries (model/, fmu/,
# native/: fmu/build.py CARRIED) is not in those layers, so a mutant of
# theirs runs in the test's own process or in the processes it starts
# (which tests/conftest.py points at the mutated copy). fmu/ is carried:
# inside an FMU its code is the vendored copy (fjr_fmu_<digest>), which
# tests/mutmut_vendored.py names after fjr_fmu as the test's process imports
# it, so the FMUs instantiated there run each mutant (those in processes a
# test starts do not). The build (build.py, standalone.py) is a layer of its
# own: its code runs when a system is built, which the other layers do once
# per mutation run, so its tests build their systems in every session.
MODEL_TESTS = ["tests/test_parameters.py", "tests/test_trajectory.py", "tests/test_model.py",
               "tests/test_plant.py", "tests/test_controller.py", "tests/test_estimator.py",
               "tests/test_closedloop.py", "tests/test_plant_advance.py", "tests/test_noise.py",
               "tests/test_setup.py", "tests/test_kernels.py", "tests/test_jets.py"]
HOST_TESTS = ["tests/test_api.py", "tests/test_bad_cli.py", "tests/test_bad_fmu.py",
              "tests/test_bad_output.py", "tests/test_bad_parameters.py", "tests/test_bad_ssp.py",
              "tests/test_bad_sweep.py", "tests/test_bad_systems.py", "tests/test_bad_types.py",
              "tests/test_compiled_loop.py", "tests/test_cosim.py", "tests/test_faults.py",
              "tests/test_fmu_cache.py", "tests/test_fmu_edges.py", "tests/test_hostile_fmus.py",
              "tests/test_hostile_states.py", "tests/test_info.py", "tests/test_variants.py",
              "tests/test_plot.py", "tests/test_sweep_parts.py"]
FMU_RUNTIME = ("components", "declaration", "description", "fast", "fmi", "lifecycle",
               "snapshot", "state", "values")           # fmu/ but the build
FMU_TESTS = ["tests/test_noise.py", "tests/test_fast.py", "tests/test_layout.py",
             "tests/test_fmus.py", "tests/test_standalone.py", "tests/test_other_hosts.py"]
LAYERS = {
    "model": (["src/fjr_fmu/model/*"], MODEL_TESTS),
    "cosim": (["src/fjr_fmu/cosim/ssp_read.py", "src/fjr_fmu/cosim/ssp_config.py",
               "src/fjr_fmu/cosim/ssp_xml.py", "src/fjr_fmu/cosim/ssp_archive.py",
               "src/fjr_fmu/cosim/fmu/unpack.py",
               "src/fjr_fmu/cosim/values.py", "src/fjr_fmu/cosim/rules.py",
               "src/fjr_fmu/cosim/validate.py"], HOST_TESTS),
    "master": (["src/fjr_fmu/cosim/execution.py", "src/fjr_fmu/cosim/stepping.py",
                "src/fjr_fmu/cosim/initial_values.py", "src/fjr_fmu/cosim/transfer.py",
                "src/fjr_fmu/cosim/results.py", "src/fjr_fmu/cosim/output.py",
                "src/fjr_fmu/cosim/algorithm.py", "src/fjr_fmu/cosim/compiled.py",
                "src/fjr_fmu/cosim/errors.py", "src/fjr_fmu/cosim/fmu/cache.py",
                "src/fjr_fmu/cosim/fmu/load.py"], HOST_TESTS),
    "app": (["src/fjr_fmu/app/*", "src/fjr_fmu/app/sweep/*"], HOST_TESTS),
    # test_description first: mutmut's check that a failing mutant fails a
    # test (every trampoline raising) must fail in this process, not inside
    # a pythonfmu FMU's constructor, whose vendored copy has the trampolines
    # too: a second instantiation raising there crashed the process
    "fmu": ([f"src/fjr_fmu/fmu/{name}.py" for name in FMU_RUNTIME],
            ["tests/test_description.py"] + HOST_TESTS + FMU_TESTS),
    "build": (["src/fjr_fmu/fmu/build.py", "src/fjr_fmu/fmu/standalone.py"],
              ["tests/test_description.py"] + FMU_TESTS + ["tests/test_cosim.py"]),
}
SHARED_BUILDS = ("cosim", "master", "app", "fmu")    # built once per run (FJR_TEST_BUILDS)
BUILD_SECONDS = 20      # mutmut's timeout_constant for the build layer: limits of >= 600 s CPU


def _toml_list(items) -> str:
    return "[" + ", ".join(f'"{i}"' for i in items) + "]"


def configure(tree: Path, files: list[str], tests: list[str], slow_too: bool = False,
              timeout_constant: float | None = None) -> None:
    """The layer's files and tests into the copy's [tool.mutmut]; with
    ``slow_too`` its slow tests as well (no -m "not slow"); mutmut's
    ``timeout_constant`` (s, added to a mutant's tests' time before its
    limits are set) if given."""
    path = tree / "pyproject.toml"
    text = path.read_text()
    if "[tool.mutmut]" not in text:
        raise SystemExit("mutate_py: pyproject.toml has no [tool.mutmut] section")
    extra = f"timeout_constant = {timeout_constant}\n" if timeout_constant is not None else ""
    text = text.replace("[tool.mutmut]\n", f"[tool.mutmut]\nonly_mutate = {_toml_list(files)}\n"
                        f"pytest_add_cli_args_test_selection = {_toml_list(tests)}\n{extra}", 1)
    if slow_too:
        text = text.replace(', "-m", "not slow"]', "]", 1)
    path.write_text(text)


def results(tree: Path, env) -> dict[str, str]:
    """mutant name -> its fate, from ``mutmut results --all true``."""
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=tree,
                         env=env, capture_output=True, text=True).stdout
    return dict(re.findall(r"^\s*(\S+): (.+?)\s*$", out, re.M))


def all_mutants(tree: Path, env) -> list[str]:
    """Every mutant's name, as mutmut writes them (it stops at once when
    asked for a mutant that does not exist, after writing them all)."""
    subprocess.run([sys.executable, "-m", "mutmut", "run", "no such mutant"], cwd=tree, env=env,
                   capture_output=True, text=True)
    return sorted(name for meta in (tree / "mutants").rglob("*.meta")
                  for name in json.loads(meta.read_text())["exit_code_by_key"])


def _interval(k: int, n: int) -> str:
    """Wilson's 95 % interval of a kill rate k/n measured on a random sample."""
    if n == 0:
        return ""
    z, p = 1.96, k / n
    mid, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    low, high = (max(0.0, 100 * (mid + s * half) / (1 + z * z / n)) for s in (-1, 1))
    return f", 95 % interval {low:.0f}-{high:.0f} %"


def run_layer(layer: str, only: list[str], keep: bool, slow_too: bool = False,
              sample: int = 0, seed: int = 1) -> tuple[int, int, list[str]]:
    files, tests = LAYERS[layer]
    tree = scratch_tree("fjr_mutate_py_")
    # a build layer's session builds its systems first, which mutmut's
    # limits (from the tests' own times) do not count: 18 of a sample's 28
    # kills were its CPU limit, not a test
    configure(tree, only or files, tests, slow_too, BUILD_SECONDS if layer == "build" else None)
    env = dict(os.environ)
    if layer == "model":
        env["FJR_KERNELS"] = "python"
    elif layer in SHARED_BUILDS:
        env["FJR_TEST_BUILDS"] = str(tree / "builds")
        (tree / "builds").mkdir()
    start = time.monotonic()
    names = []
    if sample:
        every = all_mutants(tree, env)
        names = sorted(random.Random(seed).sample(every, min(sample, len(every))))
        print(f"{layer}: a random sample of {len(names)} of its {len(every)} mutants (seed {seed})")
    done = subprocess.run([sys.executable, "-m", "mutmut", "run", *names], cwd=tree, env=env,
                          capture_output=True, text=True)
    fates = results(tree, env)
    if names:
        chosen = set(names)
        fates = {n: f for n, f in fates.items() if n in chosen}
    if done.returncode or not fates:
        tail = (done.stdout + done.stderr).replace("\r", "\n").strip().splitlines()[-5:]
        raise SystemExit(f"mutate_py: mutmut failed on layer {layer}:\n" + "\n".join(tail))
    killed = sum(1 for f in fates.values() if f in ("killed", "timeout", "segfault"))
    survivors = sorted(n for n, f in fates.items() if f == "survived")
    counted = killed + len(survivors)                 # "no tests" mutants are reported apart
    untested = sum(1 for f in fates.values() if f == "no tests")
    print(f"{layer}: {killed}/{counted} killed = {100 * killed / max(counted, 1):.0f} %"
          f"{_interval(killed, counted) if names else ''}"
          f" ({untested} reached by no test of the layer, {killed}/{counted + untested} ="
          f" {100 * killed / max(counted + untested, 1):.0f} % with them;"
          f" {time.monotonic() - start:.0f} s)")
    if keep:
        print(f"  kept: {tree} (mutmut show NAME there)")
    else:
        shutil.rmtree(tree, ignore_errors=True)
    return killed, counted, survivors


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layer", action="append", choices=list(LAYERS),
                        help="a layer (repeatable; default: all)")
    parser.add_argument("--only", action="append", default=[], metavar="GLOB",
                        help="only these files of the layer (a sample)")
    parser.add_argument("--keep", action="store_true", help="keep the scratch copy")
    parser.add_argument("--sample", type=int, default=0, metavar="N",
                        help="only N mutants of each layer drawn at random: an estimate, with "
                             "its 95 %% interval, in a fraction of the time")
    parser.add_argument("--seed", type=int, default=1, help="the sample's seed (default 1)")
    parser.add_argument("--slow-too", action="store_true",
                        help="the layer's slow tests as well (for the model, mutmut's "
                             "stats phase alone ran over 8 min here)")
    args = parser.parse_args(argv)
    for layer in args.layer or list(LAYERS):
        _, _, survivors = run_layer(layer, args.only, args.keep, args.slow_too,
                                    args.sample, args.seed)
        print("  survivors:" if survivors else "  survivors: none")
        for name in survivors:
            print(f"    {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
