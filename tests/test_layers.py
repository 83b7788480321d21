"""The layers of src/fjr_fmu: imports only point down, and the generic
co-simulation layer knows nothing of the robot."""

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "fjr_fmu"
# bottom to top: a module may import its own layer and the ones below it
LAYERS = ("native", "model", "fmu", "cosim", "app")
RANK = {layer: rank for rank, layer in enumerate(LAYERS)}
COSIM_MAY_USE = {"native", "cosim"}        # the generic master: no robot, no FMU of ours


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def _layer(path: Path) -> str | None:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else None


def _imported_layers(path: Path) -> set[str]:
    """The layers of fjr_fmu that ``path`` imports (relative or absolute)."""
    here = list(path.relative_to(PACKAGE).parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1] if node.level > 1 else here
                target = base + (node.module.split(".") if node.module else [])
                names = [target + [a.name] for a in node.names] if not target else [target]
            elif node.module and node.module.startswith("fjr_fmu"):
                target = node.module.split(".")[1:]
                names = [target] if target else [[a.name] for a in node.names]
            else:
                continue
            found |= {n[0] for n in names if n and n[0] in RANK}
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names
                      if a.name.startswith("fjr_fmu.") and a.name.split(".")[1] in RANK}
    return found


def test_every_module_lives_in_a_layer():
    loose = [p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    assert not loose
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"} == set(LAYERS)


@pytest.mark.parametrize("path", [p for p in _modules() if _layer(p)],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_only_point_down(path):
    layer = _layer(path)
    above = {l for l in _imported_layers(path) if RANK[l] > RANK[layer]}
    assert not above, f"{path.relative_to(PACKAGE)} ({layer}) imports {sorted(above)}"
    if layer == "cosim":
        assert _imported_layers(path) <= COSIM_MAY_USE, path


@pytest.mark.parametrize("path", sorted((PACKAGE / "cosim").rglob("*.py")),
                         ids=lambda p: str(p.relative_to(PACKAGE / "cosim")))
def test_the_cosim_layer_names_no_part_of_the_robot(path):
    # code, not docs: strings and names outside docstrings and comments
    tree = ast.parse(path.read_text())
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef)) and n.body
                  and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    robot = re.compile(r"\b(plant|estimator|controller|robot|tau|P_d)\b")
    hits = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str) and id(n) not in docstrings and robot.search(n.value)]
    hits += [n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and robot.search(n.id)]
    assert not hits, hits


def test_the_sweep_is_one_package_without_a_circle_through_the_cli():
    """Issue 23, item 11: app/sweep/ is a package entered through its
    __init__ (add_parser, sweep); none of its modules imports the CLI
    (which imports the package: a circle), and each stays small."""
    import subprocess
    import sys
    sweep = PACKAGE / "app" / "sweep"
    CLI = {"cli", "cli_parser"}                  # the CLI: its commands, its parser
    assert (sweep / "__init__.py").is_file()
    assert not list((PACKAGE / "app").glob("sweep_*.py")) and not (PACKAGE / "app" / "sweep.py").exists()
    for path in sweep.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert not CLI & set((node.module or "").split(".")) and \
                    all(a.name not in CLI for a in node.names), f"{path.name} imports the CLI"
        assert len(path.read_text().splitlines()) <= 350, f"{path.name} has over 350 lines"
    # the way in: the CLI reaches the package through its __init__ only,
    # and building the parser loads the options, not the engine
    cli = "".join((PACKAGE / "app" / f"{name}.py").read_text() for name in sorted(CLI))
    assert re.findall(r"from \.sweep(\.\w+)? import", cli) == ["", "", ""]
    loaded = subprocess.run([sys.executable, "-c", "import sys; from fjr_fmu.app import cli; "
                             "cli._parser(); print(sorted(m for m in sys.modules if 'sweep' in m))"],
                            capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "['fjr_fmu.app.sweep', 'fjr_fmu.app.sweep.options']"


def test_loading_an_fmu_is_one_package_entered_through_its_init():
    """Issue 23, item 2: cosim/fmu/ unpacks an archive, caches unpacked FMUs
    and loads an FMU's folder; the rest of src/ comes in through its
    __init__ only, whose names are its modules' own, and what needs only
    the unpacking (ssp_read, the CLI's parser) does not import the cache."""
    import importlib
    import subprocess
    import sys

    from fjr_fmu.cosim import fmu
    for name, module in fmu._HOMES.items():
        assert getattr(fmu, name) is getattr(importlib.import_module(f"fjr_fmu.cosim.fmu.{module}"), name)
    inside = PACKAGE / "cosim" / "fmu"
    for path in _modules():
        if inside in path.parents:
            continue
        here = list(path.relative_to(PACKAGE).parts[:-1])
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = here[:len(here) - node.level + 1] if node.level > 1 else here
                target, names = base + (node.module or "").split("."), [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("fjr_fmu."):
                target, names = node.module.split(".")[1:], [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                target, names = None, [a.name for a in node.names]
                assert not any(n.startswith("fjr_fmu.cosim.fmu.") for n in names), path
                continue
            else:
                continue
            if target[:2] == ["cosim", "fmu"]:
                where = f"{path.relative_to(PACKAGE)} imports {'.'.join(target)}: {names}"
                assert target == ["cosim", "fmu"] and set(names) <= set(fmu.__all__), where
    loaded = subprocess.run([sys.executable, "-c", "import sys; from fjr_fmu.cosim import ssp_read; "
                             "from fjr_fmu.app import cli; cli._parser(); "
                             "print(sorted(m for m in sys.modules if 'cosim.fmu' in m))"],
                            capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "['fjr_fmu.cosim.fmu', 'fjr_fmu.cosim.fmu.unpack']"


# numpy's ziggurat tables, copied as numbers: data, not code to read
TABLES = {PACKAGE / "native" / "noise_tables.h"}


def test_every_source_file_is_short_enough_to_read():
    """Small files with one job each: every .py, .c and .h of the package
    under 350 lines (the project's rule), numpy's tables apart."""
    long = {str(p.relative_to(PACKAGE)): n for p in sorted(PACKAGE.rglob("*.[pch]*"))
            if p.suffix in (".py", ".c", ".h") and "__pycache__" not in p.parts
            and p not in TABLES and (n := len(p.read_text().splitlines())) > 350}
    assert not long, f"split these along a seam: {long}"
