"""What a plain run loads: no dask, matplotlib or scipy (extras, or used
only by .mat results), so `pip install -e .` is enough for `fjr-cosim run`."""

import json
import subprocess
import sys

HEAVY = ("dask", "distributed", "matplotlib", "scipy")


def _loaded_after(code: str) -> list[str]:
    # a fresh interpreter: this test process has imported them all already
    probe = code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return [m for m in json.loads(out.stdout.splitlines()[-1]) if m.split(".")[0] in HEAVY]


def test_a_cli_run_imports_no_dask_matplotlib_or_scipy(system, tmp_path):
    code = (f"from fjr_fmu.app.cli import main\n"
            f"assert main(['run', {str(system)!r}, '--stop-time', '0.05', '-o', {str(tmp_path / 'r.csv')!r}]) == 0")
    assert _loaded_after(code) == []


def test_the_api_run_imports_no_dask_matplotlib_or_scipy(system):
    assert _loaded_after(f"import fjr_fmu\nfjr_fmu.run({str(system)!r}, stop_time=0.05)") == []


def test_a_missing_extra_is_named_in_one_line(system, tmp_path, capsys, monkeypatch):
    import importlib.util

    from fjr_fmu.app.cli import main
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name in ("distributed", "matplotlib") else real(name, *a))
    assert main(["sweep", str(system), "--vary", "plant.noise.seed=1:2", "-o", str(tmp_path / "s.csv")]) == 1
    assert capsys.readouterr().err == ("fjr-cosim sweep: error: fjr-cosim sweep needs distributed, which "
                                       "is not installed: pip install -e \".[sweep]\" (or pip install distributed)\n")
    assert main(["plot", str(tmp_path / "r.csv")]) == 1
    assert 'pip install -e ".[plot]"' in capsys.readouterr().err
    assert not (tmp_path / "s.csv").exists()
