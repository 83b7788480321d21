"""fjr-cosim sweep (issue 14): rows equal single runs whatever the workers
or the scheduler, failed runs are rows, finished work survives a killed
worker and an interrupted client, --resume completes without re-running.

Runs are short (--stop-time 0.3: exp2's noise sets the errors apart from
one seed to the next well within it), so each sweep takes seconds."""

import csv
import gc
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from fjr_fmu.app.cli import main
from fjr_fmu.cosim.results import load_csv
from fjr_fmu.app.summary import robot_summary
from fjr_fmu.app.sweep.run import STATUS, WALL

# every test here is an integration run (processes, a whole system): not in the quick loop
pytestmark = pytest.mark.slow

STOP = "0.3"
SEEDS_X_PAYLOADS = ["--vary", "plant.noise.seed=1:4", "--vary", "plant.payload.m=0,0.98"]
NAMES = ("plant.noise.seed", "plant.payload.m")
DASK = str(Path(sys.executable).parent / "dask")


def rows_of(path) -> dict[tuple, dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    by_key = {tuple(r[n] for n in NAMES if n in r): r for r in rows}
    assert len(by_key) == len(rows), "a run is in the output twice"
    return by_key


def rows_of_varied(path, *names) -> dict[tuple, dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {tuple(r[n] for n in names): r for r in rows}


def without_wall_time(rows: dict) -> dict:
    return {k: {c: v for c, v in r.items() if c != "wall time (s)"} for k, r in rows.items()}


def sweep(system, out, *options) -> int:
    return main(["sweep", str(system), "--stop-time", STOP, "-o", str(out), *options])


@pytest.fixture(scope="module")
def two_workers(system, tmp_path_factory):
    """4 seeds x 2 payloads on a LocalCluster of 2 workers, with its table and plots."""
    import contextlib
    import io
    folder = tmp_path_factory.mktemp("sweep")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert sweep(system, folder / "sweep.csv", *SEEDS_X_PAYLOADS, "--workers", "2",
                     "--plot", str(folder / "figures")) == 0
    return folder / "sweep.csv", printed.getvalue(), folder / "figures"


def test_a_sweep_equals_single_runs_row_by_row(system, two_workers, tmp_path, capsys):
    rows = rows_of(two_workers[0])
    assert set(rows) == {(str(s), m) for s in range(1, 5) for m in ("0", "0.98")}
    seen = set()
    for (seed, m), row in rows.items():
        out = tmp_path / "run.csv"
        capsys.readouterr()
        assert main(["run", str(system), "--stop-time", STOP, "-o", str(out),
                     "--set", f"plant.noise.seed={seed}", "--set", f"plant.payload.m={m}"]) == 0
        printed = {line[:26].strip(): line[26:].strip()
                   for line in capsys.readouterr().out.splitlines() if line.startswith("  ")}
        expected = robot_summary(*load_csv(out))       # from the run's 17-digit CSV
        assert set(expected) == set(printed) and len(expected) == 6
        for name, value in expected.items():
            assert float(row[name]) == value, (seed, m, name)     # the same double
            assert f"{float(row[name]):.6g}" == printed[name]     # so the same printed digits
        assert row["status"] == "ok" and row["contact lost"] == "0"
        seen.add(row["max |P_d - P| (m)"])
    assert len(seen) == 8, "the varied values did not reach the runs"


def test_one_and_two_workers_give_identical_rows(system, two_workers, tmp_path, scratch, capsys):
    out = tmp_path / "one.csv"
    assert sweep(system, out, *SEEDS_X_PAYLOADS, "--workers", "1") == 0
    assert without_wall_time(rows_of(out)) == without_wall_time(rows_of(two_workers[0]))


def test_an_unpacked_system_folder_runs_as_its_archive(unpacked, two_workers, tmp_path, scratch):
    out = tmp_path / "folder.csv"
    assert sweep(unpacked, out, "--vary", "plant.noise.seed=3", "--workers", "1") == 0
    (row,) = rows_of(out).values()
    expected = rows_of(two_workers[0])[("3", "0.98")]       # exp2's payload is 0.98 kg
    figures = [c for c in row if c.startswith(("max", "min"))]
    assert len(figures) == 6 and all(row[c] == expected[c] for c in figures)


def test_the_table_gives_median_p95_max_and_the_bounds(two_workers):
    rows = rows_of(two_workers[0])
    line = next(l for l in two_workers[1].splitlines() if l.startswith("plant.payload.m = 0.98"))
    p = np.array([float(r["max |P_d - P| (m)"]) for (s, m), r in rows.items() if m == "0.98"]) * 1e3
    v = np.array([float(r["max |P_d' - P'| (m/s)"]) for (s, m), r in rows.items() if m == "0.98"])
    cells = line[40:].split()
    assert cells[:2] == ["4", "0"]
    assert cells[2:7] == [f"{np.median(p):.4g}", "/", f"{np.percentile(p, 95):.4g}", "/", f"{p.max():.4g}"]
    inside = np.mean((p < 4) & (v < 0.04))
    assert cells[-2:] == [f"{inside:.0%}", "0%"]      # no exp2 run meets the simulation bounds
    figures = sorted(p.name for p in two_workers[2].iterdir())
    assert figures == ["sweep-heatmap.png", "sweep-histograms.png", "sweep-plant.noise.seed.png",
                       "sweep-plant.payload.m.png"]


def test_a_failing_run_is_a_row_and_the_next_run_is_unharmed(system, tmp_path, scratch, capsys):
    out, kept = tmp_path / "sweep.csv", tmp_path / "runs"
    # a switching gain of 1e9 (1050 the default) drives the loop past omega_max
    # in the first step: the run fails inside the plant FMU, in fmi2DoStep
    assert sweep(system, out, "--vary", "controller.gains.Kd_p=1e9,1050", "--workers", "1",
                 "--keep-runs", str(kept)) == 0
    rows = {k[0]: r for k, r in rows_of_varied(out, "controller.gains.Kd_p").items()}
    assert rows["1050"]["status"] == "ok"
    assert "the loop diverged" in rows["1e9"]["status"]
    assert "exceeds integration.omega_max" in rows["1e9"]["status"]
    assert rows["1e9"]["max |P_d - P| (m)"] == ""
    assert sorted(p.name for p in kept.iterdir()) == ["run-00000.csv", "run-00001.csv"]
    failed = (kept / "run-00000.csv").read_text().splitlines()
    assert len(failed) == 3 and failed[-1].startswith("# incomplete: ")      # header, t = 0, why
    assert "the loop diverged" in failed[-1]
    columns, data = load_csv(kept / "run-00001.csv")
    assert len(data) == round(float(STOP) / 1e-3) + 1
    assert float(rows["1050"]["max |P_d - P| (m)"]) == robot_summary(columns, data)["max |P_d - P| (m)"]


def test_fresh_states_and_fmi2reset_give_the_same_rows(system, monkeypatch, scratch):
    """A worker goes back to each instance's state as instantiated; an FMU
    that cannot give its state gets fmi2Reset: both make the same rows."""
    from fjr_fmu.app.sweep import run as sweep_run
    from fjr_fmu.fmu.components import DIAGNOSTICS
    settings = sweep_run.Settings(None, (), float(STOP), None, "gauss-seidel", tuple(DIAGNOSTICS))
    ssp = Path(system).read_bytes()

    def rows():
        try:
            return [{k: v for k, v in sweep_run.run_point(ssp, settings, 0, NAMES, values).items()
                     if k != WALL} for values in [("3", "0.98"), ("4", "0"), ("3", "0.98")]]
        finally:
            sweep_run._drop_system()
            gc.unfreeze()             # the worker's gc.freeze(), here in the test process
    restored = rows()
    assert restored[0] == restored[2] and restored[0] != restored[1]
    assert {r[STATUS] for r in restored} == {"ok"}
    resets = []
    monkeypatch.setattr(sweep_run, "_fresh_state", lambda slave: resets.append(slave.name))
    assert rows() == restored and len(resets) == 3


def test_a_sweep_runs_the_variant_its_parameter_set_names(system, tmp_path, scratch, capsys):
    # a worker reads the variant named (exp1-payload.ssd: no noise), as
    # fjr-cosim run --parameter-set does: the same doubles
    from fjr_fmu.app.sweep import run as sweep_run
    from fjr_fmu.fmu.components import DIAGNOSTICS
    ssp = Path(system).read_bytes()
    rows = {}
    try:
        for name in ("exp1-payload", None):
            settings = sweep_run.Settings(name, (), float(STOP), None, "gauss-seidel",
                                          tuple(DIAGNOSTICS))
            rows[name] = sweep_run.run_point(ssp, settings, 0, NAMES, ("3", "0.98"))
            sweep_run._drop_system()
    finally:
        gc.unfreeze()             # the worker's gc.freeze(), here in the test process
    out = tmp_path / "run.csv"
    assert main(["run", str(system), "--parameter-set", "exp1-payload", "--stop-time", STOP,
                 "-o", str(out), "--set", "plant.noise.seed=3", "--set", "plant.payload.m=0.98"]) == 0
    expected = robot_summary(*load_csv(out))
    assert rows["exp1-payload"][STATUS] == "ok" and len(expected) == 6
    for figure, value in expected.items():
        assert rows["exp1-payload"][figure] == value, figure
    # exp2 (the default) has sensor noise: a position error far above the noise-free one
    assert rows[None]["max |P_d - P| (m)"] > 10 * rows["exp1-payload"]["max |P_d - P| (m)"]


# --- a real scheduler and workers, as separate processes ---------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaskProcesses:
    """`dask scheduler` and `dask worker` processes on 127.0.0.1, the
    scheduler retrying a run whose worker died once (as the sweep's own
    LocalCluster does)."""

    def __init__(self, scratch: str):
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        # TMPDIR: what a worker killed with -9 leaves (its extracted FMUs) goes with scratch
        env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1", "TMPDIR": scratch}
        self.options = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        self.scratch, self.workers = scratch, []
        self.scheduler = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port",
                                           self.address.rsplit(":", 1)[1], "--no-dashboard"],
                                          **self.options)

    def add_workers(self, n: int) -> None:
        from distributed import Client
        self.workers += [subprocess.Popen([DASK, "worker", self.address, "--nthreads", "1",
                                           "--no-nanny", "--no-dashboard", "--local-directory",
                                           self.scratch], **self.options) for _ in range(n)]
        alive = sum(w.poll() is None for w in self.workers)
        with Client(self.address, timeout="60s") as client:
            client.wait_for_workers(alive, timeout=60)

    def processing(self) -> int:
        """How many runs the scheduler sees its workers processing."""
        from distributed import Client
        with Client(self.address, timeout="60s") as client:
            return sum(len(keys) for keys in client.processing().values())

    def stop(self) -> None:
        for p in self.workers + [self.scheduler]:     # the workers first: without a scheduler they linger
            p.terminate()
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@contextmanager
def dask_processes(n_workers: int):
    """A scheduler and n workers as separate processes, stopped at the end."""
    import shutil
    scratch = tempfile.mkdtemp(prefix="fjr_test_dask_")
    cluster = None
    try:
        cluster = DaskProcesses(scratch)
        cluster.add_workers(n_workers)
        yield cluster
    finally:
        if cluster is not None:
            cluster.stop()
        shutil.rmtree(scratch, ignore_errors=True)


def test_on_a_dask_scheduler_and_worker_processes(system, two_workers, tmp_path):
    out = tmp_path / "sweep.csv"
    with dask_processes(2) as cluster:
        assert sweep(system, out, *SEEDS_X_PAYLOADS, "--scheduler", cluster.address) == 0
    assert without_wall_time(rows_of(out)) == without_wall_time(rows_of(two_workers[0]))


def _client_process(system, out, runs: int, *options) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fjr_fmu", "sweep", str(system), "--stop-time",
                             STOP, "-o", str(out), "--vary", f"plant.noise.seed=1:{runs}", *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(out: Path, n: int, client: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while not (out.exists() and out.read_text().count("\n") > n):
        assert client.poll() is None, client.communicate()
        assert time.monotonic() < deadline, "no rows in two minutes"
        time.sleep(0.05)


def test_a_killed_worker_costs_nothing_the_run_is_retried(system, tmp_path):
    out, runs = tmp_path / "sweep.csv", 300
    with dask_processes(2) as cluster:
        client = _client_process(system, out, runs, "--scheduler", cluster.address)
        _wait_for_rows(out, 5, client)
        cluster.workers[0].send_signal(signal.SIGKILL)
        rows_at_kill = out.read_text().count("\n") - 1
        assert client.poll() is None and rows_at_kill < runs      # killed mid-sweep
        stdout, stderr = client.communicate(timeout=300)
    assert client.returncode == 0, stderr
    rows = rows_of(out)
    assert set(rows) == {(str(s),) for s in range(1, runs + 1)}
    assert {r["status"] for r in rows.values()} == {"ok"}, "the killed worker's runs were not retried"


def test_a_run_whose_worker_dies_twice_is_a_failed_row(system, tmp_path):
    out = tmp_path / "sweep.csv"
    with dask_processes(1) as cluster:
        # one long run (3000 s simulated: seconds of wall time), killed under it twice
        client = subprocess.Popen([sys.executable, "-m", "fjr_fmu", "sweep", str(system),
                                   "--stop-time", "3000", "-o", str(out), "--vary",
                                   "plant.noise.seed=1", "--scheduler", cluster.address],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for attempt in range(2):
            deadline = time.monotonic() + 120
            while not cluster.processing():
                assert client.poll() is None, client.communicate()
                assert time.monotonic() < deadline, "the run never started"
                time.sleep(0.1)
            time.sleep(0.5)                 # inside the run (extraction, instantiation or steps)
            cluster.workers[-1].send_signal(signal.SIGKILL)
            cluster.workers[-1].wait()
            if attempt == 0:
                cluster.add_workers(1)
        stdout, stderr = client.communicate(timeout=120)
    assert client.returncode == 0, stderr
    rows = rows_of(out)
    assert rows[("1",)]["status"] == "its worker died twice (retried once)", rows


def test_an_interrupted_sweep_keeps_its_rows_and_resume_completes_it(system, tmp_path):
    out, runs = tmp_path / "sweep.csv", 300
    client = _client_process(system, out, runs, "--workers", "2")
    _wait_for_rows(out, 5, client)
    client.send_signal(signal.SIGINT)
    stdout, stderr = client.communicate(timeout=120)
    assert client.returncode == 130 and "interrupted" in stderr, stderr
    kept = out.read_text()
    finished = kept.count("\n") - 1
    assert kept.endswith("\n") and 5 <= finished < runs
    assert len(rows_of(out)) == finished and {r["status"] for r in rows_of(out).values()} == {"ok"}
    resumed = _client_process(system, out, runs, "--workers", "2", "--resume")
    stdout, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr
    assert out.read_text().startswith(kept)      # the finished rows, byte for byte (wall times too)
    assert set(rows_of(out)) == {(str(s),) for s in range(1, runs + 1)}
    assert f"this time {runs - finished} run" in stdout
