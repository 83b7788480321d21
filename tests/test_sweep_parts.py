"""The sweep's parts, quick, in this process and without a dask cluster
(issue 25): a worker's run of a point (its row is what ``fjr-cosim run``
summarises, after a reset too; a failed run is a row and the next one runs
right; kept runs), the contact watch, a worker's chunk, the table and
plots of a sweep CSV written here by hand (read back from matplotlib), the
API's rows, the points, the chunks, the settings record and the rows on
disk. tests/test_sweep.py runs the parts together through real clusters
(slow).

Expected values come from elsewhere than the code under test: a single
run through the API (``fjr_fmu.run``, as ``fjr-cosim run`` runs it),
numpy on the numbers written, the bounds and units as the docs give them."""

import csv
import dataclasses
import gc
import hashlib
import json
import re
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import fjr_fmu
from fjr_fmu.app.summary import robot_summary
from fjr_fmu.app.sweep import run
from fjr_fmu.app.sweep.run import CONTACT_LOST, STATUS, WALL, ContactWatch
from fjr_fmu.cosim.results import load_csv
from fjr_fmu.fmu.components import DIAGNOSTICS

STOP = 0.08        # s: 81 rows, a fraction of a second a run; the contact below is lost at 0.061 s
SEED = ("plant.noise.seed",)
KD_P = ("controller.gains.Kd_p",)
DIVERGES = "1e9"   # a switching gain of 1e9 (1050 the default) drives the loop past omega_max at once
FIXED = (("plant.payload.m", "0.5"),)                               # --set plant.payload.m=0.5
SETTINGS = run.Settings(None, FIXED, STOP, None, "gauss-seidel", tuple(DIAGNOSTICS))


@pytest.fixture
def worker(system, scratch):
    """This thread as a sweep's worker thread, given the system's bytes;
    afterwards its system dropped (its folder must be gone: scratch) and
    the worker's gc.freeze() undone, here in the test process."""
    try:
        yield Path(system).read_bytes()
    finally:
        run._drop_system()
        gc.unfreeze()


def single(system, **overrides):
    """The same run as ``fjr-cosim run --stop-time STOP --set ...`` (the API's)."""
    return fjr_fmu.run(system, stop_time=STOP, set={**dict(FIXED), **overrides})


def contact_lost(contact: np.ndarray) -> int:
    """1 if the contact was made and broken after that (the column's own reading)."""
    made = np.flatnonzero(contact > 0.5)
    return int(len(made) > 0 and bool((contact[made[0]:] <= 0.5).any()))


def row_of(result) -> dict:
    """The row a sweep should give for a single run's result, but its wall time."""
    return {**result.summary, CONTACT_LOST: contact_lost(result["plant.contact"]), STATUS: "ok"}


def error_line(error: Exception) -> str:
    """An error's message as one line: its non-blank lines, stripped, joined by '; '."""
    return "; ".join(line.strip() for line in str(error).splitlines() if line.strip())


def timed_point(ssp, settings, index, names, values):
    start = time.perf_counter()
    row = run.run_point(ssp, settings, index, names, values)
    return row, time.perf_counter() - start


# --- run_point: a worker's run of one point ------------------------------------------------

@pytest.mark.parametrize("names, values, lost", [
    (SEED, ("4",), 0),
    # no preload and no force asked for: the arm leaves the wall at 0.061 s
    (("controller.task.f0", "controller.task.f_max"), ("0", "0"), 1),
])
def test_a_point_is_the_summary_of_a_single_run_of_the_same_settings(system, worker, names, values,
                                                                     lost):
    row, took = timed_point(worker, SETTINGS, 0, names, values)
    wall = row.pop(WALL)
    expected = row_of(single(system, **dict(zip(names, values))))
    assert expected[CONTACT_LOST] == lost and len(expected) == 6 + 2      # the case is what it says
    assert row == expected                    # every figure the same double as the single run's
    assert 0 < wall <= took                   # the run's own time, on this clock


def test_later_points_on_the_same_thread_equal_fresh_runs(system, worker):
    first, _ = timed_point(worker, SETTINGS, 0, SEED, ("3",))
    system_made = run._local.system
    # the worker went back to each instance's state as instantiated (fmi2SetFMUstate):
    # the three FMUs can give it
    assert all(state is not None for state in system_made.fresh)
    second, _ = timed_point(worker, SETTINGS, 1, SEED, ("4",))
    again, _ = timed_point(worker, SETTINGS, 2, SEED, ("3",))
    assert run._local.system is system_made           # reset, not extracted and instantiated again
    rows = [{k: v for k, v in r.items() if k != WALL} for r in (first, second, again)]
    assert rows[1] == row_of(single(system, **{SEED[0]: "4"}))
    assert rows[0] == rows[2] == row_of(single(system, **{SEED[0]: "3"}))
    assert rows[0] != rows[1]                         # the seed reached the runs


def test_a_failed_run_is_its_errors_line_and_the_next_point_runs_on_new_instances(system, worker):
    ok, _ = timed_point(worker, SETTINGS, 0, KD_P, ("900",))
    before = run._local.system
    failed, took = timed_point(worker, SETTINGS, 1, KD_P, (DIVERGES,))
    with pytest.raises(Exception) as single_run:
        single(system, **{KD_P[0]: DIVERGES})
    assert set(failed) == {STATUS, WALL}              # no figure of a run that did not finish
    assert failed[STATUS] == error_line(single_run.value)
    assert "the loop diverged" in failed[STATUS]
    assert 0 < failed[WALL] <= took
    assert run._local.system is None and not Path(before.folder).exists()      # dropped
    after, _ = timed_point(worker, SETTINGS, 2, KD_P, ("900",))
    assert run._local.system is not before
    expected = row_of(single(system, **{KD_P[0]: "900"}))
    assert {k: v for k, v in after.items() if k != WALL} == expected
    assert {k: v for k, v in ok.items() if k != WALL} == expected


@pytest.mark.parametrize("error, status", [
    (RuntimeError("the first line\n   the second  \n\n"), "the first line; the second"),
    (ValueError(), "ValueError"),                     # no message: the error's type
])
def test_a_failed_runs_status_is_one_line_or_the_errors_type(worker, monkeypatch, error, status):
    def fails(self, overrides, keep):
        raise error
    monkeypatch.setattr(run.WorkerSystem, "run", fails)
    row = run.run_point(worker, SETTINGS, 0, SEED, ("1",))
    assert row[STATUS] == status and set(row) == {STATUS, WALL}
    assert run._local.system is None


def test_a_system_that_cannot_be_read_is_a_failed_row_and_leaves_no_folder(scratch):
    try:
        row = run.run_point(b"not an archive", SETTINGS, 0, SEED, ("1",))
    finally:
        run._drop_system()
    assert "not an SSP archive (a zip file)" in row[STATUS], row
    assert set(row) == {STATUS, WALL}
    # (scratch: the folder it was extracted to is gone)


def test_kept_runs_are_the_runs_time_series_and_never_replaced(system, worker, tmp_path):
    kept = tmp_path / "runs"
    kept.mkdir()
    settings = dataclasses.replace(SETTINGS, keep_runs=str(kept))
    assert run.run_point(worker, settings, 7, SEED, ("4",))[STATUS] == "ok"
    r = single(system, **{SEED[0]: "4"})
    columns, data = load_csv(kept / "run-00007.csv")
    assert columns == r.columns
    assert np.array_equal(data.view(np.int64), r.data.view(np.int64))       # the same doubles
    text = (kept / "run-00007.csv").read_text()
    assert "#" not in text and len(text.splitlines()) == len(r.data) + 1    # complete: no marker
    failed = run.run_point(worker, settings, 12, KD_P, (DIVERGES,))
    lines = (kept / "run-00012.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[-1] == f"# incomplete: {failed[STATUS]}"   # header, t = 0, why
    before = (kept / "run-00007.csv").read_bytes()
    clash = run.run_point(worker, settings, 7, SEED, ("3",))
    assert "run-00007.csv" in clash[STATUS] and "exists (not replaced)" in clash[STATUS]
    assert (kept / "run-00007.csv").read_bytes() == before
    assert sorted(p.name for p in kept.iterdir()) == ["run-00007.csv", "run-00012.csv"]


def test_a_point_runs_the_parameter_set_and_step_size_of_the_sweep(system, worker):
    # exp1-payload: no noise, the transform; a step of 2 ms (the SSD's is 1 ms)
    settings = run.Settings("exp1-payload", FIXED, STOP, 0.002, "gauss-seidel", tuple(DIAGNOSTICS))
    row = run.run_point(worker, settings, 0, SEED, ("4",))
    r = fjr_fmu.run(system, parameter_set="exp1-payload", stop_time=STOP, step_size=0.002,
                    set={**dict(FIXED), SEED[0]: "4"})
    assert len(r.data) == round(STOP / 0.002) + 1
    assert {k: v for k, v in row.items() if k != WALL} == row_of(r)
    assert row_of(r)[P] < row_of(single(system, **{SEED[0]: "4"}))[P] / 10   # not exp2's noisy run


def test_a_later_point_restores_each_fresh_state_without_fmi2reset(worker, monkeypatch):
    assert run.run_point(worker, SETTINGS, 0, SEED, ("3",))[STATUS] == "ok"
    calls = []
    for slave in run._local.system.execution.slaves:
        fmu = slave.fmu
        monkeypatch.setattr(fmu, "reset", lambda fmu=fmu: calls.append(("reset", fmu)))
        restore = fmu.setFMUstate
        monkeypatch.setattr(fmu, "setFMUstate", lambda state, restore=restore, fmu=fmu: (
            calls.append(("restore", fmu)), restore(state))[1])
    assert run.run_point(worker, SETTINGS, 1, SEED, ("4",))[STATUS] == "ok"
    # fmi2SetFMUstate of the state as instantiated: 0.13 ms for the three, fmi2Reset 1.9 ms
    assert sorted(what for what, _ in calls) == ["restore"] * 3


def test_a_new_worker_threads_first_point_runs_on_a_system_of_its_own(system, worker):
    rows, mine = [], run._system(worker, SETTINGS)

    def first_point():
        try:
            rows.append(run.run_point(worker, SETTINGS, 0, SEED, ("4",)))
        finally:
            rows.append(run._local.system)
            run._drop_system()
    thread = threading.Thread(target=first_point)
    thread.start()
    thread.join()
    (row, theirs) = rows
    assert {k: v for k, v in row.items() if k != WALL} == row_of(single(system, **{SEED[0]: "4"}))
    assert theirs is not mine and run._local.system is mine and Path(mine.folder).is_dir()


def test_the_plugins_bytes_are_hashed_once_per_thread_not_at_every_run(worker, monkeypatch):
    hashed = []
    sha256 = hashlib.sha256
    monkeypatch.setattr(run, "hashlib", SimpleNamespace(sha256=lambda data: (hashed.append(len(data)),
                                                                            sha256(data))[1]))
    system = run._system(worker, SETTINGS)
    for _ in range(3):                    # the same bytes object (the plugin's) and settings
        assert run._system(worker, SETTINGS) is system
    assert len(hashed) == 1


def test_a_thread_keeps_one_system_per_archive_and_settings(worker, unpacked, monkeypatch):
    from fjr_fmu.app.sweep.prepare import archive_bytes
    registered = []                       # what the worker process closes at its exit
    monkeypatch.setattr(run, "atexit", SimpleNamespace(register=registered.append,
                                                       unregister=registered.remove))
    a = run._system(worker, SETTINGS)
    assert run._system(worker, SETTINGS) is a
    assert run._system(bytes(bytearray(worker)), SETTINGS) is a      # equal bytes, another object
    assert registered == [a.close] and Path(a.folder).is_dir()
    b = run._system(worker, dataclasses.replace(SETTINGS, stop_time=STOP / 2))
    assert b is not a and not Path(a.folder).exists() and registered == [b.close]
    c = run._system(archive_bytes(unpacked), dataclasses.replace(SETTINGS, stop_time=STOP / 2))
    assert c is not b and not Path(b.folder).exists() and registered == [c.close]
    run._drop_system()
    assert registered == [] and not Path(c.folder).exists()
    assert run._system(worker, SETTINGS) is not a         # made again after a drop


def test_closing_a_worker_system_frees_each_fresh_state(worker, monkeypatch):
    assert run.run_point(worker, SETTINGS, 0, SEED, ("1",))[STATUS] == "ok"
    system = run._local.system
    freed = []
    for slave in system.execution.slaves:
        monkeypatch.setattr(slave.fmu, "freeFMUstate", freed.append)
    fresh = list(system.fresh)
    run._drop_system()
    assert len(freed) == 3 and all(f is s for f, s in zip(freed, fresh))
    assert system.execution is None and not Path(system.folder).exists()


def test_a_state_that_cannot_be_freed_or_an_instance_past_fmi2fatal_does_not_stop_the_close(
        worker, monkeypatch):
    assert run.run_point(worker, SETTINGS, 0, SEED, ("1",))[STATUS] == "ok"
    system = run._local.system
    freed = []

    def refuses(state):
        freed.append(state)
        raise RuntimeError("fmi2FreeFMUstate failed")
    plant, *others = system.execution.slaves
    plant.fatal = True                        # after fmi2Fatal no call may reach the instance
    for slave in system.execution.slaves:
        monkeypatch.setattr(slave.fmu, "freeFMUstate", refuses)
    run._drop_system()
    assert len(freed) == 2 and not Path(system.folder).exists()


# --- the contact watch ---------------------------------------------------------------------

def lost(*blocks, columns=("time", "plant.y", "plant.contact", "plant.f")) -> int:
    """Whether the watch calls the contact lost, fed ``blocks`` of contact values; the
    other columns hold the opposite (a watch reading one of them sees another contact)."""
    watch = ContactWatch(list(columns))
    at = list(columns).index("plant.contact") if "plant.contact" in columns else None
    for contact in blocks:
        contact = np.asarray(contact, dtype=float)
        block = np.repeat((1 - contact)[:, None], len(columns), axis=1)
        if at is not None:
            block[:, at] = contact
        watch.rows(block)
    return int(watch.lost)


@pytest.mark.parametrize("blocks, expected", [
    (([0, 0], [0]), 0),                       # never made
    (([1, 1], [1, 1]), 0),                    # made and kept
    (([0, 0, 1], [1]), 0),                    # made late, kept
    (([0, 0], [0, 1, 1]), 0),                 # made in a later block, kept
    (([1, 1], [1, 0]), 1),                    # made, lost in a later block
    (([0, 1], [0, 0]), 1),                    # made late, lost as the next block starts
    (([1, 1], [0, 1]), 1),                    # lost as a block starts, made again in it
    (([1, 0, 1],), 1),                        # lost inside the first block (made again after)
    (([0, 1, 0],), 1),
    (([0], [0, 1, 0]), 1),                    # made and lost inside a later block
    (([1], [0], [1]), 1),                     # lost stays lost
    (([1], [], [1]), 0),                      # an empty block changes nothing
    (([], [1, 0]), 1),
])
def test_contact_lost_is_a_contact_made_then_broken(blocks, expected):
    assert lost(*blocks) == expected


def test_without_a_contact_column_the_contact_is_never_lost():
    assert lost([1, 0, 1], [0], columns=("time", "plant.y")) == 0


# --- run_on_worker: a chunk of points on a worker ------------------------------------------

def test_a_chunk_is_its_points_rows_in_order_on_the_plugins_bytes(system, worker, tmp_path,
                                                                 monkeypatch):
    from fjr_fmu.app.sweep import worker as on_worker
    plugin = on_worker.SystemBytes(worker)
    dask_worker = SimpleNamespace(plugins={"another sweep's": on_worker.SystemBytes(b"not a system"),
                                           plugin.name: plugin})
    monkeypatch.setattr(on_worker, "get_worker", lambda: dask_worker)
    kept = tmp_path / "runs"
    kept.mkdir()
    settings = dataclasses.replace(SETTINGS, keep_runs=str(kept))
    chunk = ((5, ("4",)), (2, ("3",)), (9, ("4",)))
    rows = on_worker.run_on_worker(plugin.name, settings, SEED, chunk)
    expected = {seed: row_of(single(system, **{SEED[0]: seed})) for seed in ("3", "4")}
    assert [{k: v for k, v in r.items() if k != WALL} for r in rows] == \
        [expected["4"], expected["3"], expected["4"]]
    assert sorted(p.name for p in kept.iterdir()) == ["run-00002.csv", "run-00005.csv", "run-00009.csv"]
    columns, data = load_csv(kept / "run-00002.csv")          # the point at index 2: seed 3
    assert robot_summary(columns, data) == single(system, **{SEED[0]: "3"}).summary


def test_each_sweeps_plugin_is_named_apart_with_the_systems_digest():
    from fjr_fmu.app.sweep.worker import SystemBytes
    archive, other = b"PK\x05\x06" + bytes(18), b"another archive"
    a, b, c = SystemBytes(archive), SystemBytes(archive), SystemBytes(other)
    assert a.ssp is archive and c.ssp is other
    assert len({a.name, b.name, c.name}) == 3          # two sweeps of one system on one cluster
    for plugin, data in ((a, archive), (b, archive), (c, other)):
        digest = hashlib.sha256(data).hexdigest()[:16]
        assert re.fullmatch(rf"fjr-sweep-{digest}-[0-9a-f]{{12}}", plugin.name), plugin.name


# --- the table and plots of a sweep CSV written here ----------------------------------------

P, V, F = "max |P_d - P| (m)", "max |P_d' - P'| (m/s)", "max |f_d - f| (N)"
FIGURES = [P, V, F, "max |tau[1]| (N m)", "max |tau[2]| (N m)", "min f (N)"]
IN_MM = (1e3, 1e3, 1.0)                    # the table's units: mm, mm/s, N
LABELS = ("P err (mm)", "P' err (mm/s)", "f err (N)")
# the paper's bounds (docs/sweeps.md): experimental P < 4 mm, P' < 0.04 m/s;
# simulation 0.25 mm, 1.25 mm/s, 0.006 N
EXPERIMENT, SIMULATION = (4e-3, 0.04, None), (0.25e-3, 1.25e-3, 0.006)
FAILED = "plant: PlantError: the loop diverged"
NAMES = ("plant.payload.m", "plant.noise.seed")

# (payload, seed, (P, P', f) or None: a failed run), in the order the runs finished;
# the payloads not in numeric order, some figures on the bounds exactly (outside them)
RUNS = [("10", "1", (0.10e-3, 1.0e-3, 0.005)),        # inside both bounds
        ("10", "2", (0.25e-3, 1.0e-3, 0.005)),        # P on the simulation bound
        ("10", "1", (4.0e-3, 0.01, 0.1)),             # P on the experimental bound
        ("10", "2", None),
        ("0.5", "1", (3.9e-3, 0.039, 0.2)),
        ("0.5", "2", (1.0e-3, 0.04, 0.05)),           # P' on the experimental bound
        ("0.5", "1", (0.2e-3, 1.2e-3, 0.0059)),
        ("0.5", "2", (0.2e-3, 1.25e-3, 0.001)),       # P' on the simulation bound
        ("2", "1", (0.2e-3, 1.0e-3, 0.006)),          # f on the simulation bound
        ("2", "2", (7.0e-3, 0.05, 0.3)),
        ("2", "1", None),
        ("2", "2", (2.5e-3, 0.02, 0.01)),
        ("3", "1", None)]                              # a value whose every run failed


def write_sweep(path: Path, names, runs, record: dict | None = None) -> Path:
    """A sweep's CSV as fjr-cosim sweep writes it: the varied values, the
    figures (a failed run's empty), contact lost, status, wall time."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f, lineterminator="\n")
        out.writerow([*names, *FIGURES, CONTACT_LOST, STATUS, WALL])
        for *values, errors in runs:
            if errors is None:
                out.writerow([*values, *[""] * (len(FIGURES) + 1), FAILED, "0.011"])
            else:
                out.writerow([*values, *map(repr, errors), "20.5", "3.25", "0.75", "0", "ok", "0.021"])
    if record is not None:
        Path(f"{path}.json").write_text(json.dumps(record))
    return path


def inside(errors, bounds) -> bool:
    return errors is not None and all(b is None or e < b for e, b in zip(errors, bounds))


def expected_cells(runs) -> list[str]:
    """A table line's cells after its label, from numpy on the numbers written."""
    done = [errors for *_, errors in runs if errors is not None]
    cells = [str(len(runs)), str(len(runs) - len(done))]
    for k in range(3):
        x = np.array([e[k] for e in done]) * IN_MM[k]
        cells += [f"{np.median(x):.4g}", "/", f"{np.percentile(x, 95):.4g}", "/", f"{x.max():.4g}"] \
            if done else ["-"]
    for bounds in (EXPERIMENT, SIMULATION):
        cells.append(f"{np.mean([inside(e, bounds) for *_, e in runs]):.0%}")
    return cells


def table_lines(path, names) -> dict[str, list[str]]:
    from fjr_fmu.app.sweep.report import table
    header, *lines = table(path, names).splitlines()
    assert header.split() == ["group", "runs", "failed",
                              *" ".join(f"{l} med / p95 / max" for l in LABELS).split(),
                              "in", "exp", "bounds", "in", "sim", "bounds"]
    return {line[:40].rstrip(): line[40:].split() for line in lines}


def test_the_table_gives_each_values_median_p95_max_and_the_fractions_inside_the_bounds(tmp_path):
    lines = table_lines(write_sweep(tmp_path / "s.csv", NAMES, RUNS), NAMES)
    groups = {"all runs": RUNS}
    groups.update({f"plant.payload.m = {m}": [r for r in RUNS if r[0] == m]
                   for m in ("0.5", "2", "3", "10")})                   # in numeric order
    groups.update({f"plant.noise.seed = {s}": [r for r in RUNS if r[1] == s] for s in ("1", "2")})
    assert list(lines) == list(groups)
    for label, runs in groups.items():
        assert lines[label] == expected_cells(runs), label
    assert lines["plant.payload.m = 3"] == ["1", "1", "-", "-", "-", "0%", "0%"]
    assert lines["all runs"][-2:] == ["54%", "15%"]       # 7 and 2 of 13 runs, by hand


def draws(count: int, repeat: int = 1, failed=(3, 11)) -> list[tuple]:
    """``count`` payload values 0, 1, ..., each ``repeat`` times, in a shuffled
    order; P = (1 + value / 10) mm and so on; the values in ``failed`` failed."""
    order = np.random.default_rng(5).permutation(count * repeat) % count
    return [(str(v), None if v in failed else ((1 + v / 10) * 1e-3 + k * 1e-5, 0.01 + v * 1e-3, 0.05))
            for k, v in enumerate(order.tolist())]


def test_more_than_20_values_make_five_quantile_bins(tmp_path):
    runs = draws(22)
    lines = table_lines(write_sweep(tmp_path / "s.csv", NAMES[:1], runs), NAMES[:1])
    # the quantiles of 0..21 are 0, 4.2, 8.4, 12.6, 16.8 and 21: no value on an
    # edge inside (where the edge's rounding would say which bin it is in)
    bins = {"[0, 4.2]": range(0, 5), "[4.2, 8.4]": range(5, 9), "[8.4, 12.6]": range(9, 13),
            "[12.6, 16.8]": range(13, 17), "[16.8, 21]": range(17, 22)}
    assert list(lines) == ["all runs"] + [f"plant.payload.m = {b}" for b in bins]
    for label, members in bins.items():
        assert lines[f"plant.payload.m = {label}"] == \
            expected_cells([r for r in runs if int(r[0]) in members]), label
    lines = table_lines(write_sweep(tmp_path / "21.csv", NAMES[:1], draws(21)), NAMES[:1])
    assert len(lines) == 1 + 5 and "plant.payload.m = [0, 4]" in lines       # 21 values: bins too


def test_quantile_bins_that_ties_leave_empty_are_no_groups(tmp_path):
    # 100 runs at 0, one at each of 1..20: the quantiles 0, 0, 0, 0, 0, 20
    runs = [("0", (1e-3, 0.01, 0.05))] * 100 + [(str(v), (2e-3, 0.01, 0.05)) for v in range(1, 21)]
    lines = table_lines(write_sweep(tmp_path / "s.csv", NAMES[:1], runs), NAMES[:1])
    assert list(lines) == ["all runs", "plant.payload.m = [0, 20]"]
    assert lines["plant.payload.m = [0, 20]"] == expected_cells(runs)


def test_up_to_20_values_are_a_group_each_in_numeric_order(tmp_path):
    runs = draws(20)
    lines = table_lines(write_sweep(tmp_path / "s.csv", NAMES[:1], runs), NAMES[:1])
    assert list(lines) == ["all runs"] + [f"plant.payload.m = {v}" for v in range(20)]
    for v in range(20):
        assert lines[f"plant.payload.m = {v}"] == expected_cells([r for r in runs if r[0] == str(v)])


def test_more_than_20_texts_that_are_no_numbers_are_a_group_and_a_box_each(tmp_path):
    # a String parameter of another system (a file name, say): nothing to bin or plot along
    from fjr_fmu.app.sweep.report import plot
    names = ("setup.name",)
    runs = [(f"case-{v}", e) for v, e in draws(51, 2)]
    path = write_sweep(tmp_path / "s.csv", names, runs)
    lines = table_lines(path, names)
    order = list(dict.fromkeys(v for v, _ in runs))             # as the rows first name them
    assert list(lines) == ["all runs"] + [f"setup.name = {v}" for v in order]
    assert lines[f"setup.name = {order[0]}"] == expected_cells([r for r in runs if r[0] == order[0]])
    figures = drawn(plot, path, names, tmp_path)
    for ax in figures["sweep-setup.name.png"].axes:
        assert [t.get_text() for t in ax.get_xticklabels()] == order and len(boxes_of(ax)) == 51


def test_numbers_beside_texts_are_binned_and_plotted_as_numbers(tmp_path):
    from fjr_fmu.app.sweep.report import plot
    names = ("setup.name", "plant.payload.m")
    runs = [(f"case-{k % 21}", v, e) for k, (v, e) in enumerate(draws(22))]
    path = write_sweep(tmp_path / "s.csv", names, runs)
    lines = table_lines(path, names)
    assert [l for l in lines if l.startswith("plant.payload.m")] == [
        f"plant.payload.m = {b}" for b in ("[0, 4.2]", "[4.2, 8.4]", "[8.4, 12.6]", "[12.6, 16.8]",
                                           "[16.8, 21]")]
    assert len([l for l in lines if l.startswith("setup.name")]) == 21
    figures = drawn(plot, path, names, tmp_path)
    assert "sweep-heatmap.png" not in figures                 # 21 texts: too many rows for a heat map
    (line,) = figures["sweep-plant.payload.m.png"].axes[0].get_lines()      # 22 draws: points
    assert line.get_xdata().tolist() == [float(r[1]) for r in runs if r[2] is not None]


def test_a_label_past_40_characters_is_cut_the_columns_stay(tmp_path):
    names = ("estimator.estimation.prior_qddd",)
    runs = [("1000.125", (1e-3, 0.01, 0.05)), ("1000.25", None)]
    lines = table_lines(write_sweep(tmp_path / "s.csv", names, runs), names)
    assert list(lines) == ["all runs", "estimator.estimation.prior_qddd = 1000.1",
                           "estimator.estimation.prior_qddd = 1000.2"]        # 40 characters
    assert lines["estimator.estimation.prior_qddd = 1000.1"] == expected_cells(runs[:1])


def test_the_varied_names_are_the_columns_before_the_figures():
    from fjr_fmu.app.sweep.report import varied_names
    assert varied_names([*NAMES, *FIGURES, CONTACT_LOST, STATUS, WALL]) == NAMES
    # a system without the robot's figures: every sweep writes contact lost, status, wall time
    assert varied_names(["a.x", "b.y", CONTACT_LOST, STATUS, WALL]) == ("a.x", "b.y")
    # a system with the torques alone: its figures are the torques'
    assert varied_names(["a.x", *FIGURES[3:5], CONTACT_LOST, STATUS, WALL]) == ("a.x",)
    assert varied_names(["a.x", F, P, STATUS]) == ("a.x",)          # before the first figure
    with pytest.raises(ValueError) as refused:
        varied_names(["time", "plant.y"])
    assert str(refused.value) == "not a sweep's CSV: it has no status column"


@pytest.mark.parametrize("name, unit", [
    # as fjr-cosim info and docs/scenarios-and-parameters.md give them
    ("plant.payload.m", "kg"), ("controller.gains.kp", "1/s"), ("plant.robot.k1", "N m/rad"),
    ("estimator.estimation.q_f1", "rad2/s7"), ("plant.wall.x_w", "m"), ("controller.gains.Kd_f", "N/s2"),
    ("plant.noise.seed", ""),                 # unit "-": none
    ("plant.payload.nope", ""), ("plant.nope.m", ""), ("plant.tau[1]", ""), ("k", ""),
])
def test_the_unit_of_a_parameter_and_its_axis_label(name, unit):
    from fjr_fmu.app.sweep.report import axis_label, unit_of
    assert unit_of(name) == unit
    assert axis_label(name) == (f"{name} ({unit})" if unit else name)


@pytest.mark.parametrize("record, title", [
    (None, ""),
    ({"format": "fjr-cosim sweep settings 1", "parameter set": "exp1",
      "set": {"plant.payload.m": "0.5", "plant.noise.seed": "3"}},
     "sweep of exp1 with plant.payload.m=0.5, plant.noise.seed=3"),
    ({"format": "fjr-cosim sweep settings 1", "parameter set": None, "set": {}},
     "sweep of the default variant"),
    ({"format": "fjr-cosim run settings 1", "variant": "exp1"}, ""),      # a run's record
])
def test_the_title_is_the_scenario_of_the_sweeps_record(tmp_path, record, title):
    from fjr_fmu.app.sweep.report import title_of
    assert title_of(write_sweep(tmp_path / "s.csv", NAMES, RUNS, record)) == title


def drawn(plot, *args, draw: bool = False) -> dict:
    """plot(*args)'s figures as {file name: figure}, caught at savefig: not
    drawn (what the axes hold is what is checked), unless ``draw``."""
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure
    save, figures = Figure.savefig, {}

    def caught(fig, path, **kw):
        figures[Path(path).name] = fig
        if draw:
            save(fig, path, **kw)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(Figure, "savefig", caught)
        if not draw:
            m.setattr(Figure, "tight_layout", lambda fig, **kw: None)
        written = plot(*args)
    assert [p.name for p in written] == list(figures)
    return figures


def boxes_of(ax) -> list[tuple[float, float, float]]:
    """(median, least, greatest) of each box of a box plot, left to right, read
    from its lines: the box (5 points), its median (across the box), whiskers,
    caps, fliers (the least and greatest value among them)."""
    at = {}
    for line in ax.get_lines():
        x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        if len(x):
            at.setdefault(round(float(x.mean())), []).append((x, y))
    out = []
    for position in sorted(at):
        lines = at[position]
        box = next(x for x, y in lines if len(x) == 5)
        median = next(y[0] for x, y in lines if len(x) == 2 and x.min() == box.min() and x.max() == box.max())
        values = np.concatenate([y for _, y in lines])
        out.append((median, values.min(), values.max()) if not np.isnan(values).all() else (np.nan,) * 3)
    return out


def errors_of(runs, k: int) -> np.ndarray:
    """Error figure k of the runs that finished, in the table's units."""
    return np.array([e[k] for *_, e in runs if e is not None]) * IN_MM[k]


@pytest.mark.filterwarnings("error")            # a cell whose runs all failed: no numpy warning
def test_the_plots_hold_each_values_runs_the_heat_map_and_histograms(tmp_path):
    from fjr_fmu.app.sweep.report import plot
    figures = drawn(plot, write_sweep(tmp_path / "s.csv", NAMES, RUNS), NAMES, tmp_path / "figs",
                    "sweep of exp2")
    assert list(figures) == ["sweep-plant.payload.m.png", "sweep-plant.noise.seed.png",
                             "sweep-heatmap.png", "sweep-histograms.png"]
    assert {fig.get_suptitle() for fig in figures.values()} == {"sweep of exp2"}
    for name, unit, values in (("plant.payload.m", " (kg)", ("0.5", "2", "3", "10")),
                               ("plant.noise.seed", "", ("1", "2"))):
        axes = figures[f"sweep-{name}.png"].axes
        assert [(ax.get_xlabel(), ax.get_ylabel()) for ax in axes] == [(name + unit, l) for l in LABELS]
        j = NAMES.index(name)
        for k, ax in enumerate(axes):
            assert [t.get_text() for t in ax.get_xticklabels()] == list(values)     # numeric order
            expected = []
            for v in values:
                x = errors_of([r for r in RUNS if r[j] == v], k)
                expected.append((np.median(x), x.min(), x.max()) if len(x) else (np.nan,) * 3)
            # matplotlib's median of the same doubles: equal but for its rounding
            np.testing.assert_allclose(boxes_of(ax), expected, rtol=1e-12, err_msg=f"{name} {k}")
    heat = figures["sweep-heatmap.png"]
    ax, bar = heat.axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("plant.noise.seed", "plant.payload.m (kg)")
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0.5", "2", "3", "10"]
    bottom, top = ax.get_ylim()
    assert bottom < top                       # the first row at the bottom: payloads upwards
    assert bar.get_ylabel() == "median P err (mm)"
    grid = [[np.median(x) if len(x := errors_of([r for r in RUNS if r[:2] == (m, s)], 0)) else np.nan
             for s in ("1", "2")] for m in ("0.5", "2", "3", "10")]
    np.testing.assert_allclose(np.ma.filled(ax.get_images()[0].get_array(), np.nan), grid, rtol=1e-12)
    histograms = figures["sweep-histograms.png"].axes
    assert [(ax.get_xlabel(), ax.get_ylabel()) for ax in histograms] == [(l, "runs") for l in LABELS]
    for k, ax in enumerate(histograms):
        x = errors_of(RUNS, k)
        counts, edges = np.histogram(x, bins=30)
        bars = ax.patches
        assert [b.get_height() for b in bars] == counts.tolist()
        np.testing.assert_allclose([bars[0].get_x(), bars[-1].get_x() + bars[-1].get_width()],
                                   [edges[0], edges[-1]], rtol=1e-12)      # x.min() to x.max()


@pytest.mark.parametrize("count, repeat, boxes", [
    (20, 1, True),              # up to 20 values: a box each
    (21, 1, False),             # more, each once (draws): the runs as points
    (21, 2, True),              # up to 50, each at least twice (a grid's): boxes
    (50, 2, True),
    (51, 2, False),
    (25, 1, False)])
def test_a_parameters_runs_are_boxes_per_value_or_points(tmp_path, count, repeat, boxes):
    from fjr_fmu.app.sweep.report import plot
    runs = draws(count, repeat)
    figures = drawn(plot, write_sweep(tmp_path / "s.csv", NAMES[:1], runs), NAMES[:1], tmp_path)
    # one parameter: no heat map
    assert list(figures) == ["sweep-plant.payload.m.png", "sweep-histograms.png"]
    assert {fig.get_suptitle() for fig in figures.values()} == {""}
    for k, ax in enumerate(figures["sweep-plant.payload.m.png"].axes):
        if boxes:
            assert [t.get_text() for t in ax.get_xticklabels()] == [str(v) for v in range(count)]
            assert len(boxes_of(ax)) == count
        else:
            (line,) = ax.get_lines()
            finished = [r for r in runs if r[1] is not None]
            assert line.get_marker() == "." and line.get_linestyle() == "None"
            assert line.get_xdata().tolist() == [float(r[0]) for r in finished]
            np.testing.assert_allclose(line.get_ydata(), errors_of(runs, k), rtol=1e-15)


def test_a_heat_map_has_a_row_for_each_of_20_values(tmp_path):
    from fjr_fmu.app.sweep.report import plot
    runs = [(v, s, e) for (v, e), s in zip(draws(20, 2), ["1", "2"] * 20)]
    figures = drawn(plot, write_sweep(tmp_path / "s.csv", NAMES, runs), NAMES, tmp_path)
    ax = figures["sweep-heatmap.png"].axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == [str(v) for v in range(20)]
    assert ax.get_images()[0].get_array().shape == (20, 2)


def test_three_parameters_have_no_heat_map_and_a_file_name_without_brackets(tmp_path):
    from fjr_fmu.app.sweep.report import plot
    names = (*NAMES, "plant.tau[1]")
    runs = [(*r[:2], "0.5", r[2]) for r in RUNS]
    figures = drawn(plot, write_sweep(tmp_path / "s.csv", names, runs), names, tmp_path)
    assert list(figures) == ["sweep-plant.payload.m.png", "sweep-plant.noise.seed.png",
                             "sweep-plant.tau_1.png", "sweep-histograms.png"]


def test_a_sweep_of_a_system_without_the_robots_figures_plots_nothing_and_tables_its_runs(tmp_path):
    # as fjr-cosim sweep writes it for any other system: no figure column
    from fjr_fmu.app.sweep.report import plot_sweep_csv, table
    path = tmp_path / "s.csv"
    path.write_text(f"gain.k,integrator.x0,{CONTACT_LOST},{STATUS},{WALL}\n"
                    f"0.5,0,0,ok,0.01\n1.0,0,0,ok,0.01\n1.0,1,,{FAILED},0.01\n")
    assert drawn(plot_sweep_csv, path, tmp_path / "figs") == {}
    lines = table(path, ("gain.k", "integrator.x0")).splitlines()
    assert [line[:40].rstrip() for line in lines[1:]] == [
        "all runs", "gain.k = 0.5", "gain.k = 1.0", "integrator.x0 = 0", "integrator.x0 = 1"]
    assert [line[40:].split()[:2] for line in lines[1:]] == [["3", "1"], ["1", "0"], ["2", "1"],
                                                            ["2", "0"], ["1", "1"]]


def test_plot_of_a_sweeps_csv_without_rows_says_so(tmp_path, capsys):
    # a client killed (kill -9) after the header, before a chunk finished, leaves this file
    from fjr_fmu.app.cli import main
    path = write_sweep(tmp_path / "s.csv", NAMES, [])
    assert main(["plot", str(path), "-o", str(tmp_path / "figs")]) == 1
    assert capsys.readouterr().err == f"fjr-cosim plot: error: {path}: no runs to plot\n"
    assert not (tmp_path / "figs").exists()


def test_plot_of_a_sweeps_csv_writes_the_figures_titled_from_its_record(tmp_path):
    from fjr_fmu.app.sweep import is_sweep_csv, plot_sweep_csv
    record = {"format": "fjr-cosim sweep settings 1", "parameter set": "exp1", "set": {}}
    path = write_sweep(tmp_path / "s.csv", NAMES, RUNS, record)
    assert is_sweep_csv(path)
    figures = drawn(plot_sweep_csv, path, tmp_path / "figs" / "of" / "the sweep", draw=True)
    written = sorted((tmp_path / "figs" / "of" / "the sweep").iterdir())
    assert [p.name for p in written] == sorted(figures) == sorted(
        ["sweep-plant.payload.m.png", "sweep-plant.noise.seed.png", "sweep-heatmap.png",
         "sweep-histograms.png"])
    assert all(p.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") for p in written)
    assert {fig.get_suptitle() for fig in figures.values()} == {"sweep of exp1"}
    axes = figures["sweep-plant.payload.m.png"].axes
    assert [ax.get_xlabel() for ax in axes] == ["plant.payload.m (kg)"] * 3     # the names read from the CSV


def test_a_sweeps_csv_is_told_from_a_runs(tmp_path):
    from fjr_fmu.app.sweep import is_sweep_csv
    run_csv = tmp_path / "r.csv"
    run_csv.write_text("time,plant.y,status\n0,1,2\n")          # a run's: starts with time
    other = tmp_path / "o.csv"
    other.write_text("plant.payload.m,state\n0,ok\n")
    assert is_sweep_csv(write_sweep(tmp_path / "s.csv", NAMES, RUNS))
    assert not is_sweep_csv(run_csv) and not is_sweep_csv(other)
    assert not is_sweep_csv(tmp_path / "missing.csv")


# --- the API's rows of a sweep --------------------------------------------------------------

def test_the_apis_rows_keep_the_varied_values_and_status_as_texts(tmp_path, monkeypatch):
    from fjr_fmu.app import cli
    runs = [("10", "1", (0.1e-3, 1e-3, 0.005)), ("0.50", "2", None)]
    monkeypatch.setattr(cli, "main", lambda argv: write_sweep(Path(argv[argv.index("-o") + 1]),
                                                              NAMES, runs) and 0)
    rows = fjr_fmu.sweep("system.ssp", {NAMES[0]: ["10", "0.50"], NAMES[1]: "1:2"},
                         output=tmp_path / "s.csv")
    assert rows == [
        {NAMES[0]: "10", NAMES[1]: "1", P: 0.1e-3, V: 1e-3, F: 0.005, "max |tau[1]| (N m)": 20.5,
         "max |tau[2]| (N m)": 3.25, "min f (N)": 0.75, CONTACT_LOST: 0.0, STATUS: "ok", WALL: 0.021},
        {NAMES[0]: "0.50", NAMES[1]: "2", **dict.fromkeys(FIGURES, ""), CONTACT_LOST: "",
         STATUS: FAILED, WALL: 0.011}]                   # "0.50" as given, not 0.5


@pytest.mark.parametrize("said, message", [
    ("fjr-cosim sweep: warning: slow\nfjr-cosim sweep: error: --vary plant.nope: no such\n",
     "fjr-cosim sweep: error: --vary plant.nope: no such"),
    ("something went wrong\n", "exit code 2"),
])
def test_a_failed_api_sweep_raises_the_commands_last_error(monkeypatch, said, message):
    import sys
    from fjr_fmu.app import cli
    outputs = []

    def refuses(argv):
        outputs.append(Path(argv[argv.index("-o") + 1]))
        print(said, file=sys.stderr, end="")
        return 2
    monkeypatch.setattr(cli, "main", refuses)
    with pytest.raises(RuntimeError) as refused:
        fjr_fmu.sweep("system.ssp", {"plant.nope": "1:2"})
    assert str(refused.value) == message
    assert not outputs[0].parent.exists()             # the temporary output went with its folder


# --- the points: draws, ranges ---------------------------------------------------------------

def test_a_draw_from_values_takes_each_about_as_often():
    from collections import Counter

    from fjr_fmu.app.sweep.spec import FloatRange, IntegerRange, Vary
    for values, texts in ((("1", "2", "3"), {"1", "2", "3"}), (IntegerRange(5, 7), {"5", "6", "7"}),
                          (FloatRange(0.0, 1.0, 3), {"0.0", "0.5", "1.0"})):
        rng = np.random.default_rng(11)
        counts = Counter(Vary("plant.x", values).pick(rng) for _ in range(3000))
        assert set(counts) == texts
        # binomial(3000, 1/3): standard deviation 25.8; 5 of them
        assert all(abs(n - 1000) < 5 * 25.8 for n in counts.values()), counts


@pytest.mark.parametrize("kind, a, b, low, high, mean, sd", [
    ("normal", 10.0, 0.5, -np.inf, np.inf, 10.0, 0.5),
    ("uniform", 2.0, 3.0, 2.0, 3.0, 2.5, 1 / np.sqrt(12)),
])
def test_a_draw_from_a_distribution_is_a_floats_text(kind, a, b, low, high, mean, sd):
    from fjr_fmu.app.sweep.spec import Vary
    vary = Vary("plant.payload.m", distribution=(kind, a, b))
    texts = [vary.pick(np.random.default_rng(3)) for _ in range(2)]
    assert texts[0] == texts[1]                       # the same seed, the same draw
    rng = np.random.default_rng(4)
    texts = [vary.pick(rng) for _ in range(2000)]
    assert all(repr(float(t)) == t for t in texts)   # as --set takes a double, to the bit
    x = np.array([float(t) for t in texts])
    assert low <= x.min() and x.max() <= high
    assert abs(x.mean() - mean) < 4 * sd / np.sqrt(len(x))          # 4 standard errors
    assert abs(x.std() - sd) < 0.1 * sd                                # 2000 draws: within 10 %


@pytest.mark.parametrize("spec", ["normal(0.98,0)", "uniform(0.98,0.98)"])
def test_a_distribution_of_one_value_draws_it(spec):
    from fjr_fmu.app.sweep.spec import parse_vary
    vary = parse_vary(f"plant.payload.m={spec}")
    rng = np.random.default_rng(1)
    assert {vary.pick(rng) for _ in range(20)} == {"0.98"}


@pytest.mark.parametrize("spec, message", [
    ("normal(1,-0.5)", "the standard deviation -0.5 is negative"),
    ("uniform(2,1)", "the upper end 1 is below the lower end 2"),
    ("0,,1", "an empty value in the list"),
    ("0,1,0", "a value is listed twice"),
    ("a\nb,c", "a value holds a line break"),
    ("x:2", "'x' is not an integer"),
    ("1:2.5", "'2.5' is not an integer"),
    ("0:1:x", "'x' is not an integer"),
    ("1:1:2", "START = STOP gives one value 2 times"),
    ("0:2:1", "a COUNT of 1 gives START alone: give START:START:1, or a list"),
    ("1:2:3:4", "a range is FIRST:LAST (integers) or START:STOP:COUNT"),
    ("5:1", "the range is empty"),
    ("0:2:0", "the range is empty"),
    ("normal(1)", "normal() takes two numbers"),
    ("uniform(1,2,3)", "uniform() takes two numbers"),
    ("normal(a,1)", "'a,1' is not a list of numbers"),
    ("normal(INF,1)", "the numbers must be finite"),
    ("0:1e400:3", "the numbers must be finite"),              # beyond a double
    ("uniform(1,NaN)", "the numbers must be finite"),
])
def test_a_bad_range_or_distribution_is_refused_naming_the_spec(spec, message):
    from fjr_fmu.app.sweep.spec import SpecError, parse_vary
    with pytest.raises(SpecError) as refused:
        parse_vary(f"plant.payload.m = {spec}")
    assert str(refused.value) == f"--vary plant.payload.m={spec}: {message}"


@pytest.mark.parametrize("item", ["plant.payload.m", "plant.payload.m=", "payload=1", " =1"])
def test_a_vary_without_a_component_variable_or_spec_is_refused(item):
    from fjr_fmu.app.sweep.spec import SpecError, parse_vary
    with pytest.raises(SpecError) as refused:
        parse_vary(item)
    assert str(refused.value) == f"--vary {item!r}: expected COMPONENT.VARIABLE=SPEC"


@pytest.mark.parametrize("item, name, values", [
    ("plant.payload.m=0.5:0.5:1", "plant.payload.m", ("0.5",)),            # START:START:1
    ("a.b=2:3", "a.b", ("2", "3")),
    ("setup.filter = key=value,other", "setup.filter", ("key=value", "other")),   # texts with '='
    ("setup.name=Xa,bX", "setup.name", ("Xa", "bX")),
])
def test_a_vary_reads_its_name_and_values(item, name, values):
    from fjr_fmu.app.sweep.spec import parse_vary
    vary = parse_vary(item)
    assert vary.name == name and tuple(vary.values) == values and vary.distribution is None


def test_monte_carlo_draws_are_reproducible_and_distinct():
    from fjr_fmu.app.sweep.spec import parse_vary, points
    vary = [parse_vary("plant.payload.m=normal(1,0.1)"), parse_vary("plant.noise.seed=1,2,3")]
    a, b = list(points(vary, 50, seed=7)), list(points(vary, 50, seed=7))
    assert a == b and len(set(a)) == 50
    m = np.array([float(p[0]) for p in a])
    assert abs(m.mean() - 1) < 4 * 0.1 / np.sqrt(50)         # 4 standard errors of the mean
    assert {p[1] for p in a} == {"1", "2", "3"}
    assert list(points(vary, 50, seed=8)) != a


def test_ranges_and_lists():
    from fjr_fmu.app.sweep.spec import Vary, parse_vary
    assert tuple(parse_vary("plant.noise.seed=1:4").values) == ("1", "2", "3", "4")
    assert tuple(parse_vary("plant.payload.m=0:2:5").values) == ("0.0", "0.5", "1.0", "1.5", "2.0")
    assert parse_vary("plant.payload.m=0:2:11").values[3] == "0.6"     # not 3 x 0.2 = 0.6000000000000001
    assert parse_vary("plant.payload.m=0, 0.5,0.98").values == ("0", "0.5", "0.98")
    assert parse_vary("plant.payload.m=uniform(0,2)") == Vary("plant.payload.m",
                                                              distribution=("uniform", 0, 2))


@pytest.mark.parametrize("start, stop, count, texts", [
    (0.0, 2.0, 11, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0", "1.2", "1.4", "1.6", "1.8", "2.0"]),
    (1.0, 3.0, 5, ["1.0", "1.5", "2.0", "2.5", "3.0"]),
    (2.0, 0.0, 5, ["2.0", "1.5", "1.0", "0.5", "0.0"]),          # downwards
    (-1.0, 1.0, 2, ["-1.0", "1.0"]),
    (0.5, 0.5, 1, ["0.5"]),
])
def test_a_float_range_holds_the_texts_of_its_values_and_no_other(start, stop, count, texts):
    from fjr_fmu.app.sweep.spec import FloatRange
    r = FloatRange(start, stop, count)
    assert len(r) == count and list(r) == texts and r[-1] == texts[-1] and r[-count] == texts[0]
    for k in (count, -count - 1):
        with pytest.raises(IndexError):
            r[k]
    assert all(t in r for t in texts)
    step = (stop - start) / max(count - 1, 1)
    # between its values, past its ends, its values written otherwise, no number
    others = [repr(start + step * (k + 0.5)) for k in range(-2, count + 1)] + [
        repr(start - step), repr(stop + step), repr(start - 2 * step), f"{float(texts[0]):e}", "0.60",
        "x", None]
    assert not [t for t in others if t in r and t not in texts]


def test_0_to_2_in_11_holds_0_6_not_three_times_0_2():
    from fjr_fmu.app.sweep.spec import FloatRange
    assert "0.6" in FloatRange(0.0, 2.0, 11) and "0.6000000000000001" not in FloatRange(0.0, 2.0, 11)


@pytest.mark.parametrize("first, last", [(1, 4), (-3, 2), (7, 7)])
def test_an_integer_range_holds_the_texts_of_its_integers_and_no_other(first, last):
    from fjr_fmu.app.sweep.spec import IntegerRange
    r = IntegerRange(first, last)
    texts = [str(k) for k in range(first, last + 1)]
    assert len(r) == len(texts) and list(r) == texts and r[-1] == str(last)
    for k in (len(texts), -len(texts) - 1):
        with pytest.raises(IndexError):
            r[k]
    assert all(t in r for t in texts)
    for t in (str(first - 1), str(last + 1), f"0{first}" if first >= 0 else f"-0{-first}", f"{first}.0",
              " 1", "x", None):
        assert t not in r, t
    assert len(IntegerRange(5, 1)) == 0 and list(IntegerRange(5, 1)) == []


def test_a_point_is_in_the_grid_of_its_varies():
    from fjr_fmu.app.sweep.spec import in_grid, parse_vary
    varies = [parse_vary("a.x=1:3"), parse_vary("b.y=0.5,0.25"), parse_vary("c.z=0:1:3")]
    assert in_grid(varies, ("2", "0.25", "0.5")) and in_grid(varies, ("1", "0.5", "1.0"))
    for point in [("4", "0.25", "0.5"), ("2", "0.3", "0.5"), ("2", "0.25", "0.25"), ("2", "0.25"),
                  ("2", "0.25", "0.5", "1")]:
        assert not in_grid(varies, point), point


def test_a_grid_is_the_product_the_last_variable_fastest():
    from fjr_fmu.app.sweep.spec import parse_vary, points, run_count
    varies = [parse_vary("a.x=1:2"), parse_vary("b.y=0.5,0.25"), parse_vary("c.z=0:1:3")]
    expected = [(x, y, z) for x in ("1", "2") for y in ("0.5", "0.25") for z in ("0.0", "0.5", "1.0")]
    assert list(points(varies, None, seed=0)) == expected
    assert run_count(varies, None) == 12 and run_count(varies, 5) == 5
    assert len(list(points(varies, 4, seed=0))) == 4
    assert list(points([], None, seed=0)) == [()]


# --- the chunks of runs ----------------------------------------------------------------------

def chunks_of(runs: int, workers: int = 2):
    from fjr_fmu.app.sweep.engine import Chunks
    return Chunks(((i, (str(i),)) for i in range(runs)), workers, runs)


def test_a_chunk_lasts_about_half_a_second_and_shrinks_towards_the_end():
    chunks = chunks_of(1000)
    assert len(chunks.next()) == 1                   # no run's wall time known yet
    for _ in range(3):
        chunks.ran({WALL: 0.05})
    chunks.ran({WALL: 100.0})                        # a first run that instantiated: the median holds
    chunks.ran({STATUS: "its worker died twice (retried once)"})      # no wall time: not counted
    assert len(chunks.next()) == 10                  # 0.5 s of 0.05 s runs
    sizes = []
    while chunk := chunks.next():
        sizes.append(len(chunk))
    assert sum(sizes) + 11 == 1000                   # every run once
    assert sizes[0] == 10 and sizes[-8:] == [1] * 8  # the last ones one by one: workers end together
    assert sizes == sorted(sizes, reverse=True)


@pytest.mark.parametrize("walls, workers, left, size", [
    ([0.001], 2, 1000, 125),         # 500 runs last 0.5 s, but 1/8 of 1000 left (2 in flight x 2 workers)
    ([0.001], 1, 1000, 250),
    ([0.001], 3, 120000, 500),
    ([0.0], 2, 1000, 125),           # runs of no measurable time: the share
    ([10.0], 2, 1000, 1),            # slow runs: one at a time
    ([0.001], 2, 3, 1),              # few left: one at a time
    ([0.01] * 64 + [0.1] * 32, 1, 10 ** 6, 9),       # the median of the last 64: 0.055 s
    ([0.1] * 100 + [0.01] * 33, 1, 10 ** 6, 50),
])
def test_a_chunks_size(walls, workers, left, size):
    from fjr_fmu.app.sweep.engine import Chunks
    chunks = Chunks(iter([]), workers, left)
    for wall in walls:
        chunks.ran({WALL: wall})
    assert chunks.size() == size


def test_a_chunk_whose_worker_died_twice_comes_back_as_single_runs():
    import itertools

    from fjr_fmu.app.sweep.engine import _rows_of
    chunks = chunks_of(10)
    chunk = tuple(itertools.islice(chunks.todo, 3))
    assert _rows_of(Died(), chunk, chunks) == []        # no row: each run gets its own retry
    assert [chunks.next() for _ in range(3)] == [(p,) for p in chunk]
    assert chunks.next() == ((3, ("3",)),)           # then the rest of the sweep
    pair = ((5, ("5",)), (6, ("6",)))
    assert _rows_of(Died(), pair, chunks) == [] and [chunks.next() for _ in range(2)] == [
        (p,) for p in pair]                          # two runs: each retried on its own too
    single_run = ((7, ("7",)),)
    assert _rows_of(Died(), single_run, chunks) == [
        (single_run[0], {STATUS: "its worker died twice (retried once)"})]


class Died:
    """A future whose worker died twice (the scheduler gave up on it)."""

    def result(self):
        from distributed import KilledWorker
        raise KilledWorker("run_on_worker-x", "tcp://127.0.0.1:1", 1)


class Done:
    def __init__(self, result):
        self.value = result

    def result(self):
        if isinstance(self.value, BaseException):
            raise self.value
        return self.value


def test_a_finished_chunks_rows_go_with_its_points_and_an_error_is_each_points_row():
    from fjr_fmu.app.sweep.engine import _rows_of
    chunk = ((4, ("4",)), (9, ("9",)))
    rows = [{STATUS: "ok", WALL: 0.1}, {STATUS: "failed", WALL: 0.2}]
    assert _rows_of(Done(rows), chunk, chunks_of(0)) == list(zip(chunk, rows))
    error = OSError("the connection\n  was lost")
    assert _rows_of(Done(error), chunk, chunks_of(0)) == [
        (point, {STATUS: "the connection; was lost"}) for point in chunk]
    assert _rows_of(Done(OSError()), chunk[:1], chunks_of(0)) == [(chunk[0], {STATUS: "OSError"})]


class Terminal:
    """stderr as a terminal: what is written, and where it was flushed."""

    def __init__(self):
        self.text, self.flushed = "", []

    def isatty(self):
        return True

    def write(self, text):
        self.text += text

    def flush(self):
        self.flushed.append(len(self.text))


@pytest.mark.parametrize("tty, interval", [(True, 0.2), (False, 10.0)])
def test_the_progress_line_comes_every_interval_and_at_the_end(monkeypatch, capsys, tty, interval):
    import sys

    from fjr_fmu.app.sweep import engine
    terminal = Terminal()
    if tty:
        monkeypatch.setattr(sys, "stderr", terminal)
    clock = iter([100.0, 100.0, 100.0 + interval / 2, 100.0 + interval, 100.0 + interval * 1.5,
                  100.0 + interval * 1.75])
    monkeypatch.setattr(engine.time, "perf_counter", lambda: next(clock))
    progress = engine.Progress(5)                  # its start: the first time
    for ok in (True, True, False, True, True):     # rows at 100, +1/2, +1, +3/2, +7/4 intervals
        progress.count(ok)
    progress.end()
    shown = terminal.text if tty else capsys.readouterr().err
    # past 2 s of rows an estimate: 2 runs in the 10 s after the first row, 2 to go
    middle = "time left: estimating" if tty else "10 s left"
    lines = ["1/5 runs, 0 failed, time left: estimating  ", f"3/5 runs, 1 failed, {middle}  ",
             "5/5 runs, 1 failed, 0 s left  "]
    if tty:                                        # one line, rewritten in place, ended at the end
        assert shown == "".join("\r" + line for line in lines) + "\n"
        assert terminal.flushed[:3] == [len("".join("\r" + l for l in lines[:k])) for k in (1, 2, 3)]
    else:
        assert shown == "".join(line + "\n" for line in lines)
    assert capsys.readouterr().out == ""


def test_the_progress_line_without_a_terminal_at_the_first_row_and_the_last(capsys):
    from fjr_fmu.app.sweep.engine import Progress
    progress = Progress(4)
    progress.skip()                                   # one done by an earlier session
    for ok in (True, False, True):
        progress.count(ok)
    progress.end()
    assert capsys.readouterr().err == ("2/4 runs, 0 failed, time left: estimating  \n"
                                       "4/4 runs, 1 failed, 0 s left  \n")


# --- the settings record beside the rows -----------------------------------------------------

def test_the_record_holds_what_the_rows_depend_on(tmp_path):
    from fjr_fmu.app.sweep.record import check_resumable, differences, record_of, write
    from fjr_fmu.app.sweep.spec import SpecError
    settings = run.Settings("exp1", (("plant.payload.m", "0.5"),), 0.3, None, "jacobi", ("plant.f",))
    record = record_of(b"the archive", settings, 0.3, 0.001, ["plant.noise.seed", STATUS])
    assert record == {"format": "fjr-cosim sweep settings 1",
                      "system sha256": hashlib.sha256(b"the archive").hexdigest(),
                      "parameter set": "exp1", "set": {"plant.payload.m": "0.5"}, "stop time": 0.3,
                      "step size": 0.001, "algorithm": "jacobi", "recorded": ["plant.f"],
                      "columns": ["plant.noise.seed", STATUS]}
    out = tmp_path / "s.csv"
    write(out, record)
    assert json.loads(Path(f"{out}.json").read_text()) == record and differences(out, record) == []
    check_resumable(out, record)                          # the same sweep: no word
    other = {**record, "set": {}, "stop time": 0.5, "parameter set": None,
             "recorded": ["a", "b", "c", "d", "e"], "columns": ["x", "y"]}
    assert differences(out, other) == [
        "--parameter-set: exp1 there, the default here", "--set: plant.payload.m=0.5 there, none here",
        "--stop-time: 0.3 there, 0.5 here", "the recorded signals: plant.f there, 5 of them here",
        f"the columns: plant.noise.seed,{STATUS} there, x,y here"]
    other = {**record, "set": {"a.x": "1", "b.y": "2"}, "recorded": ["a", "b", "c", "d"]}
    assert differences(out, other) == ["--set: plant.payload.m=0.5 there, a.x=1 b.y=2 here",
                                       "the recorded signals: plant.f there, a,b,c,d here"]
    with pytest.raises(SpecError) as refused:
        check_resumable(out, other)
    assert str(refused.value) == (f"--resume: {out} is not this sweep's, its rows would mix: "
                                  "--set: plant.payload.m=0.5 there, a.x=1 b.y=2 here; "
                                  "the recorded signals: plant.f there, a,b,c,d here")


@pytest.mark.parametrize("text, found", [
    (None, "it has no s.csv.json (the settings of the sweep that wrote it)"),
    ("{not json", "its s.csv.json cannot be read ("),
    ('{"format": "fjr-cosim run settings 1"}', "its s.csv.json is not a record of fjr-cosim sweep's"),
    ('["fjr-cosim sweep settings 1"]', "its s.csv.json is not a record of fjr-cosim sweep's"),
])
def test_a_missing_or_foreign_record_is_a_difference(tmp_path, text, found):
    from fjr_fmu.app.sweep.record import check_resumable, differences
    from fjr_fmu.app.sweep.spec import SpecError
    out = tmp_path / "s.csv"
    if text is not None:
        Path(f"{out}.json").write_text(text)
    (said,) = differences(out, {"format": "fjr-cosim sweep settings 1"})
    assert said.startswith(found), said
    with pytest.raises(SpecError, match=rf"--resume: {re.escape(str(out))} is not this sweep's, "
                                        rf"its rows would mix: {re.escape(found)}"):
        check_resumable(out, {"format": "fjr-cosim sweep settings 1"})


# --- the rows on disk --------------------------------------------------------------------------

def test_rows_are_whole_lines_floats_to_the_bit_a_missing_figure_empty(tmp_path):
    from fjr_fmu.app.sweep.rows import RowFile, read_rows
    out = tmp_path / "s.csv"
    writer = RowFile.create(out)
    writer.header(["a.x", P, STATUS])
    writer.rows([{"a.x": "0.1", P: 0.1 + 0.2, STATUS: "ok"}, {"a.x": "2", STATUS: "failed, badly"}])
    writer.rows([])
    writer.rows([{"a.x": "3", P: 1e-300, STATUS: "ok"}])
    assert writer.count == 3
    writer.close()
    assert out.read_bytes() == (f'a.x,{P},status\n0.1,0.30000000000000004,ok\n2,,"failed, badly"\n'
                                f'3,1e-300,ok\n').encode()            # newlines alone, no \r
    header, rows = read_rows(out)
    assert header == ["a.x", P, STATUS]
    assert list(rows) == [["0.1", "0.30000000000000004", "ok"], ["2", "", "failed, badly"],
                          ["3", "1e-300", "ok"]]


def test_a_new_file_is_made_with_its_folders_not_executable_and_never_twice(tmp_path):
    import os
    import stat

    from fjr_fmu.app.sweep.rows import RowFile
    out = tmp_path / "a" / "b" / "s.csv"
    writer = RowFile.create(out)
    try:
        assert stat.S_IMODE(os.stat(out).st_mode) & 0o111 == 0          # rw for its owner, no x
        with pytest.raises(FileExistsError):
            RowFile.create(out)                      # O_EXCL: never two new sweeps in one file
    finally:
        writer.header(["a.x", STATUS])
        writer.rows([{"a.x": "1", STATUS: "ok"}])
        writer.close()
    assert out.read_text() == "a.x,status\n1,ok\n"


def test_a_file_a_session_writes_is_refused_to_a_second_and_free_after(tmp_path):
    from fjr_fmu.app.sweep.rows import RowFile
    from fjr_fmu.app.sweep.spec import SpecError
    out = tmp_path / "s.csv"
    out.write_text("a.x,status\n")
    first = RowFile.resume(out)
    with pytest.raises(SpecError) as refused:
        RowFile.resume(out)
    assert str(refused.value) == f"{out}: another sweep is writing it (it holds the file's lock)"
    first.close()
    RowFile.resume(out).close()


def test_a_file_that_cannot_be_made_or_opened_says_where(tmp_path):
    from fjr_fmu.app.sweep.rows import RowFile
    for open_it, path in ((RowFile.create, Path("/sys/fjr-sweep.csv")),       # refused even to root
                          (RowFile.resume, tmp_path / "missing.csv")):
        with pytest.raises(OSError) as refused:
            open_it(path)
        assert str(refused.value).startswith(f"cannot write the sweep to {path}: "), refused.value


def test_closing_a_new_file_without_rows_when_it_or_its_record_went_meanwhile(tmp_path):
    from fjr_fmu.app.sweep.rows import RowFile
    out, record, gone = tmp_path / "s.csv", tmp_path / "s.csv.json", tmp_path / "gone.json"
    writer = RowFile.create(out)
    writer.companions += [gone, record]
    record.write_text("{}")
    writer.close()
    assert list(tmp_path.iterdir()) == []            # the record went though another was missing
    writer = RowFile.create(out)
    out.unlink()                                     # someone removed it meanwhile
    writer.close()
    assert list(tmp_path.iterdir()) == []


def test_a_new_file_without_rows_goes_with_its_companions_an_older_one_stays(tmp_path):
    from fjr_fmu.app.sweep.rows import RowFile
    out, record = tmp_path / "s.csv", tmp_path / "s.csv.json"
    writer = RowFile.create(out)
    writer.companions.append(record)
    record.write_text("{}")
    writer.header(["a.x", STATUS])
    writer.close()
    assert list(tmp_path.iterdir()) == []
    out.write_text("a.x,status\n")
    record.write_text("{}")
    RowFile.resume(out).close()                        # resumed, no row: nothing goes
    assert out.read_text() == "a.x,status\n" and record.exists()


@pytest.mark.parametrize("whole, cut", [
    (b"a.x,status\n1,ok\n", b"2,o"),
    (b"a.x,status\n1,ok\n", "2,\u00e9".encode()[:-1]),           # inside a UTF-8 character
    (b"a.x,status\n1," + b"k" * 70_000 + b"\n", b"2," + b"9" * 140_000),   # lines past 64 KiB
    (b"", b"a.x,sta"),                                           # not even a header
    (b"a.x,status\n1,k\n", b"2," + b"9" * ((1 << 16) - 3)),      # the last newline a block back
    (b"a.x,status\n1,ok\n", b""),
])
def test_a_last_line_cut_short_is_dropped_and_cut_off_before_a_resume(tmp_path, whole, cut):
    from fjr_fmu.app.sweep.rows import RowFile, read_rows
    out = tmp_path / "s.csv"
    out.write_bytes(whole + cut)
    header, rows = read_rows(out)
    lines = whole.decode().splitlines()
    assert header == (lines[0].split(",") if lines else [])
    assert list(rows) == [line.split(",") for line in lines[1:]]
    writer = RowFile.resume(out)
    writer.cut_unfinished()
    writer.close()
    assert out.read_bytes() == whole


def test_a_line_that_is_not_utf8_is_an_error_naming_it(tmp_path):
    from fjr_fmu.app.sweep.rows import read_rows
    out = tmp_path / "s.csv"
    out.write_bytes(b"a.x,status\n1,ok\n2,\xff\n")
    header, rows = read_rows(out)
    with pytest.raises(ValueError) as refused:
        list(rows)
    assert str(refused.value) == f"{out}, line 3: not UTF-8 (the file was changed)"
    out.write_bytes(b"a.x,\xffstatus\n1,ok\n")
    with pytest.raises(ValueError) as refused:
        read_rows(out)
    assert str(refused.value) == f"{out}, line 1: not UTF-8 (the file was changed)"


def test_the_runs_done_count_each_points_rows(tmp_path):
    from fjr_fmu.app.sweep.rows import done_runs
    from fjr_fmu.app.sweep.spec import SpecError
    out = tmp_path / "s.csv"
    out.write_text("a.x,b.y,status\n1,2,ok\n1,3,ok\n1,2,failed\n")
    assert done_runs(out, ["a.x", "b.y", STATUS], ("a.x", "b.y")) == {("1", "2"): 2, ("1", "3"): 1}
    # the file's first columns, as many as this sweep varies
    with pytest.raises(SpecError, match=r"has other columns than this sweep \(a\.x,b\.y,status \.\.\.\)"):
        done_runs(out, ["a.x", "b.y", "c.z", STATUS], ("a.x", "b.y", "c.z"))
