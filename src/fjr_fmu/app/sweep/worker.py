"""The worker's side of fjr-cosim sweep on dask.distributed (imported on
the workers, and by the client only when a sweep runs)."""

from __future__ import annotations

import hashlib
import uuid

from distributed import WorkerPlugin, get_worker

from .run import Settings, run_point


class SystemBytes(WorkerPlugin):
    """The SSP archive's bytes as a worker plugin: the scheduler keeps it
    and gives it to every worker, those that join later too, so a worker
    that dies takes nothing with it that the others need (data scattered
    to the workers would be lost with the last worker holding it)."""

    def __init__(self, ssp: bytes):
        self.ssp = ssp
        # one name per sweep: another sweep of the same system on a shared
        # cluster keeps its own when this one unregisters at its end
        self.name = f"fjr-sweep-{hashlib.sha256(ssp).hexdigest()[:16]}-{uuid.uuid4().hex[:12]}"


def run_on_worker(plugin: str, settings: Settings, names: tuple[str, ...],
                  chunk: tuple[tuple[int, tuple[str, ...]], ...]) -> list[dict[str, object]]:
    """:func:`fjr_fmu.app.sweep.run.run_point` of each (index, values) of
    ``chunk`` in turn, on the bytes of the plugin ``plugin``: their rows."""
    ssp = get_worker().plugins[plugin].ssp
    return [run_point(ssp, settings, index, names, values) for index, values in chunk]
