"""The sweep's parts, quick, in this process and without a dask cluster
(issue 25): a worker's run of a point (its row is what ``fjr-cosim run``
summarises, after a reset too; a failed run is a row and the next one runs
right; kept runs), the contact watch, a worker's chunk, and the table and
plots of a sweep CSV written here by hand, read back from matplotlib.
tests/test_sweep.py runs the same parts through real clusters (slow).

Expected values come from elsewhere than the code under test: a single
run through the API (``fjr_fmu.run``, as ``fjr-cosim run`` runs it),
numpy on the numbers written, the bounds and units as the docs give them."""

import csv
import dataclasses
import gc
import hashlib
import json
import re
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import fjr_fmu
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
    failed = run.run_point(worker, settings, 12, KD_P, (DIVERGES,))
    lines = (kept / "run-00012.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[-1] == f"# incomplete: {failed[STATUS]}"   # header, t = 0, why
    before = (kept / "run-00007.csv").read_bytes()
    clash = run.run_point(worker, settings, 7, SEED, ("3",))
    assert "run-00007.csv" in clash[STATUS] and "exists (not replaced)" in clash[STATUS]
    assert (kept / "run-00007.csv").read_bytes() == before
    assert sorted(p.name for p in kept.iterdir()) == ["run-00007.csv", "run-00012.csv"]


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
    assert robot_figures(columns, data) == single(system, **{SEED[0]: "3"}).summary


def robot_figures(columns, data):
    from fjr_fmu.app.summary import robot_summary
    return robot_summary(columns, data)


def test_each_sweeps_plugin_is_named_apart_with_the_systems_digest():
    from fjr_fmu.app.sweep.worker import SystemBytes
    archive, other = b"PK\x05\x06" + bytes(18), b"another archive"
    a, b, c = SystemBytes(archive), SystemBytes(archive), SystemBytes(other)
    assert a.ssp is archive and c.ssp is other
    assert len({a.name, b.name, c.name}) == 3          # two sweeps of one system on one cluster
    for plugin, data in ((a, archive), (b, archive), (c, other)):
        digest = hashlib.sha256(data).hexdigest()[:16]
        assert re.fullmatch(rf"fjr-sweep-{digest}-[0-9a-f]{{12}}", plugin.name), plugin.name
