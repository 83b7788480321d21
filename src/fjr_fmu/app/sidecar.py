"""What made a results file, kept beside it in ``<output>.json`` so that
the file itself stays a plain table for other tools: a sweep's settings
(:mod:`fjr_fmu.app.sweep.record`) and a run's (:func:`run_record`, which
``fjr-cosim plot`` titles a run's figures from)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

RUN_FORMAT = "fjr-cosim run settings 1"


def sidecar(output: Path) -> Path:
    return output.with_name(output.name + ".json")


def write(output: Path, record: dict) -> None:
    """The record beside ``output``, whole or not at all (a temporary file renamed)."""
    path = sidecar(output)
    fd, temp = tempfile.mkstemp(prefix=f"{path.name}.", suffix=".part", dir=path.parent)
    try:
        with open(fd, "w") as f:
            json.dump(record, f, indent=1)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(temp, path)
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise


def read(output: Path, format: str) -> dict | None:
    """The record beside ``output`` if there is one of ``format``, else None."""
    try:
        record = json.loads(sidecar(Path(output)).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("format") == format else None


def run_record(system, variant: str, execution, overrides: dict[str, str]) -> dict:
    """What a run of ``system`` was: the variant (the one its figures are
    titled with), the parameter set asked for (None: the system's default),
    ``--set`` and the settings as the run resolved them."""
    return {"format": RUN_FORMAT, "system": str(Path(system).resolve()), "variant": variant,
            "parameter set": execution.parameter_set, "set": dict(overrides),
            "start time": execution.t0, "stop time": execution.stop, "step size": execution.h,
            "algorithm": execution.algorithm, "time base": execution.time_base}


def keep_run_record(results: Path | None, record: dict, warn) -> None:
    """The run's record beside its results file, where that is a regular
    file (not /dev/null, a FIFO). A record that cannot be written is a
    warning (the results are there), and an older one there is removed:
    it would name another run."""
    if results is None or not Path(results).is_file():
        return
    try:
        write(Path(results), record)
    except OSError as e:
        warn(f"cannot write {sidecar(Path(results))} (the run's settings, which fjr-cosim plot "
             f"titles the figures from): {e.strerror or e}")
        with contextlib.suppress(OSError):
            sidecar(Path(results)).unlink(missing_ok=True)


def scenario_of(results: Path) -> str:
    """The variant a run's results file holds, from its record, or ''."""
    record = read(results, RUN_FORMAT)
    return str(record.get("variant") or "") if record else ""
