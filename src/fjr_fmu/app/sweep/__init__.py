"""fjr-cosim sweep: many runs of one SSP system, a row per run.

The way in: :func:`add_options` (the ``sweep`` sub-command's options, light:
the CLI builds its parser without importing the rest) and :func:`sweep`
(the command). Nothing here imports the CLI.

Each run is a run of :class:`fjr_fmu.cosim.execution.Execution`, as ``fjr-cosim
run`` does it (the same parameter set, overrides, recorded signals and
:class:`~fjr_fmu.app.summary.RobotSummary`): no second simulation path.

- The points (:mod:`.spec`): ``--vary C.V=SPEC`` (a list ``0,0.5,0.98``, an
  integer range ``1:100``, a float range ``start:stop:count``, or a
  distribution ``normal(mu,sd)``, ``uniform(a,b)``), their product
  (``--grid``) or N draws from one seeded generator (``--samples N --seed
  S``). Every value is a text, as ``--set`` takes it; a float is written
  with ``repr``, so ``fjr-cosim run --set C.V=<that text>`` sets the same
  double.
- The engine (:mod:`.engine`, :mod:`.worker`, :mod:`.run`): dask.distributed,
  a LocalCluster of single-threaded worker processes or an existing
  scheduler. The SSP reaches the workers as the archive's bytes (in a
  worker plugin); each worker thread extracts and instantiates the system
  once and runs every later point after
  :meth:`~fjr_fmu.cosim.execution.Execution.reset` (back to each
  instance's state as instantiated, fmi2SetFMUstate). A task is a chunk of
  runs (:class:`.engine.Chunks`: about CHUNK_SECONDS of them), as dask's
  per-task cost asks.
- The output (:mod:`.rows`): one CSV line per finished run, the lines of a
  chunk appended in one write and fsync'ed as the chunk finishes, so the
  file holds every finished chunk's rows at any moment; a reader (and
  ``--resume``) drops a last line cut short by a crash in the middle of a
  write.
- The end (:mod:`.report`): the table of the error figures against the
  paper's bounds, and the plots.
"""

from __future__ import annotations

from .options import add_options

__all__ = ["add_options", "sweep", "is_sweep_csv", "plot_sweep_csv"]


def is_sweep_csv(path) -> bool:
    """A sweep's CSV: its first line names a status column (a run's CSV
    starts with time and holds numbers only)."""
    from .run import STATUS
    try:
        with open(path, "rb") as f:
            first = f.readline(1 << 20)
    except OSError:
        return False                  # the run's plot says what is wrong with it
    return not first.startswith(b"time") and STATUS.encode() in first


def plot_sweep_csv(path, outdir):
    """``fjr-cosim plot`` of a sweep's CSV: the figures ``sweep --plot`` draws."""
    from .report import plot_sweep_csv as draw
    return draw(path, outdir)


def sweep(args) -> int:
    """The ``fjr-cosim sweep`` command (:func:`.command.sweep`)."""
    from .command import sweep as command
    return command(args)
