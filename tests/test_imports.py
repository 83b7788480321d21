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
