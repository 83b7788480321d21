"""The README is a front page, the docs are user docs, and every command
they print runs as written.

The commands are the README's main-job line and every fenced ``sh`` and
``python`` block of README.md and docs/*.md, run in order in a fresh copy
of the repository (a block as one script: its ``cd`` carries over). Lines
that install (``python3 -m venv``, ``pip install``) are what this test's
own environment did already (``.ci/run``); they are skipped."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md"] + [f"docs/{name}.md" for name in (
    "running-and-results", "scenarios-and-parameters", "sweeps", "fmus-in-other-tools",
    "python-api", "guarantees", "performance", "architecture")]
INSTALLS = re.compile(r"^\s*(python3 -m venv|pip install|\. \.venv/bin/activate)")


def _text(page: str) -> str:
    return (ROOT / page).read_text()


def blocks(text: str) -> list[tuple[str, str]]:
    """The fenced ``sh`` and ``python`` blocks of a page, in order."""
    return re.findall(r"^```(sh|python)\n(.*?)^```$", text, flags=re.S | re.M)


def main_job_line() -> str:
    readme = _text("README.md")
    return next(line.strip() for line in readme.splitlines() if "fjr-cosim build &&" in line)


def test_every_page_exists_and_the_readme_links_it():
    readme = _text("README.md")
    for page in PAGES[1:]:
        assert (ROOT / page).is_file(), page
        assert f"]({page})" in readme, f"the README does not link {page}"


def test_the_readme_is_a_front_page():
    lines = _text("README.md").splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines: move text into docs/"
    # the two commands come first
    assert lines[0] == "# fjr-cosim" and "fjr-cosim run build/system.ssp --plot figures" in lines[4]
    assert "python -m pytest" in lines[8]


def test_ci_runs_the_readmes_test_command():
    readme_line = _text("README.md").splitlines()[8]
    extra = re.search(r'pip install -e "(\.\[\w+\])"', readme_line).group(1)
    ci = (ROOT / ".ci" / "run").read_text()
    assert f'-e "{extra}"' in ci and "python -m pytest" in readme_line
    assert re.search(r"^python -m pytest$", ci, flags=re.M)


HISTORY = [re.compile(p, flags=re.I) for p in (
    r"\bissues? ?#?\d+", r"\bissue-\d+", r"\bas before\b", r"\bthe issue\b",
    # a commit hash: 7 to 40 hex digits with a letter and a digit among them
    # (not inside a number: 1.2345678901234568e+17)
    r"(?<![\w.])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}(?![\w.+-])")]


@pytest.mark.parametrize("page", PAGES)
def test_no_development_history_in_the_user_docs(page):
    found = [(n, line) for n, line in enumerate(_text(page).splitlines(), 1)
             for p in HISTORY if p.search(line)]
    assert not found, f"{page}: development history belongs in git log: {found[:5]}"


def test_the_readmes_figures_are_a_fresh_runs(system):
    import fjr_fmu
    readme = _text("README.md")
    printed = dict(re.findall(r"^      (max .*?|min f \(N\))\s+(\S+)$", readme, flags=re.M))
    assert len(printed) == 6, printed
    summary = fjr_fmu.run(system).summary
    assert {name: f"{value:.6g}" for name, value in summary.items()} == printed


def test_the_pages_have_commands_to_run():
    # the blocks the slow test runs exist: a page that lost its fences would pass it silently
    for page in ("README.md", "docs/running-and-results.md", "docs/sweeps.md",
                 "docs/fmus-in-other-tools.md", "docs/python-api.md"):
        assert blocks(_text(page)), page


@pytest.fixture(scope="module")
def copy(tmp_path_factory):
    """A fresh copy of the repository (its tracked files), and a PATH whose
    fjr-cosim runs the copy's package with this interpreter."""
    dest = tmp_path_factory.mktemp("repo")
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True)
    names = listed.stdout.splitlines() if listed.returncode == 0 else None
    if names:
        for name in names:
            if (ROOT / name).is_file():
                (dest / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(ROOT / name, dest / name)
    else:                                        # not a git checkout
        shutil.copytree(ROOT, dest, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns(".git", ".venv", "build", "__pycache__"))
    bin_dir = tmp_path_factory.mktemp("bin")
    (bin_dir / "fjr-cosim").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m fjr_fmu "$@"\n')
    (bin_dir / "fjr-cosim").chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
               PYTHONPATH=str(dest / "src"))
    return dest, env


def _run(kind: str, code: str, cwd: Path, env: dict, where: str) -> None:
    if kind == "sh":
        code = "\n".join(line for line in code.splitlines() if not INSTALLS.match(line))
        argv = ["bash", "-euo", "pipefail", "-c", code]
    else:
        argv = [sys.executable, "-c", code]
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, (f"{where}: exit {done.returncode}\n{code}\n"
                                  f"stdout: {done.stdout[-2000:]}\nstderr: {done.stderr[-2000:]}")


@pytest.mark.slow
def test_the_commands_run_as_written_page_after_page(copy):
    """In one test, so that the pages run in order in one copy whichever
    worker takes it (the README's main job builds what the others use).
    About 2 min here (2 cores): the build, a dozen runs, seven sweeps."""
    dest, env = copy
    line = main_job_line()              # the main job, past its installs
    _run("sh", line[line.index("fjr-cosim build"):], dest, env, "README main job")
    assert (dest / "figures" / "trajectories.png").is_file()
    for page in PAGES:
        for n, (kind, code) in enumerate(blocks(_text(page)), 1):
            _run(kind, code, dest, env, f"{page}, block {n}")


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@pytest.mark.parametrize("page", PAGES + ["bench/README.md"])
def test_every_link_between_the_pages_lands(page):
    here = (ROOT / page).parent
    for target, anchor in re.findall(r"\]\(([^)#:\s]*)(?:#([^)\s]*))?\)", _text(page)):
        path = (here / target).resolve() if target else ROOT / page
        assert path.exists(), f"{page}: link to {target} that does not exist"
        if anchor:
            headings = re.findall(r"^#+ (.*)$", path.read_text(), flags=re.M)
            assert anchor in {_slug(h) for h in headings}, f"{page}: no heading #{anchor} in {target}"
