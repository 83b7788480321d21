"""What makes a sweep's rows comparable, kept beside its output in
``<output>.json`` (the CSV stays a plain table): the system's sha256 and
every setting a run's figures depend on. ``--resume`` goes on only where
they are the same, so rows of two sweeps never mix; what points are run
(the --vary specs, --samples, --seed) may change: a row's varied values
say which point it is."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..sidecar import sidecar, write  # noqa: F401 (record.sidecar, record.write: command's)
from .run import Settings
from .spec import SpecError

FORMAT = "fjr-cosim sweep settings 1"
# the record's keys, as the options that set them are named
LABELS = {"system sha256": "the system (its sha256)", "parameter set": "--parameter-set",
          "set": "--set", "stop time": "--stop-time", "step size": "--step-size",
          "algorithm": "--algorithm", "recorded": "the recorded signals", "columns": "the columns"}


def record_of(system: bytes, settings: Settings, stop: float, step: float,
              columns: list[str]) -> dict:
    """The record of a sweep: ``stop`` and ``step`` as the run resolves
    them (the SSD's, unless given), so giving the default changes nothing."""
    return {"format": FORMAT, "system sha256": hashlib.sha256(system).hexdigest(),
            "parameter set": settings.parameter_set, "set": dict(settings.fixed),
            "stop time": stop, "step size": step, "algorithm": settings.algorithm,
            "recorded": list(settings.record), "columns": columns}


def differences(output: Path, record: dict) -> list[str]:
    """How the sweep that wrote ``output`` differs from ``record`` (empty:
    the same sweep), each difference a phrase naming the option."""
    path = sidecar(output)
    try:
        old = json.loads(path.read_text())
    except FileNotFoundError:
        return [f"it has no {path.name} (the settings of the sweep that wrote it)"]
    except (OSError, ValueError) as e:
        return [f"its {path.name} cannot be read ({e})"]
    if not isinstance(old, dict) or old.get("format") != FORMAT:
        return [f"its {path.name} is not a record of fjr-cosim sweep's"]
    return [f"{LABELS[key]}: {_text(old.get(key))} there, {_text(value)} here"
            for key, value in record.items() if key in LABELS and old.get(key) != value]


def _text(value) -> str:
    if value is None:
        return "the default"
    if isinstance(value, dict):
        return " ".join(f"{k}={v}" for k, v in value.items()) or "none"
    if isinstance(value, list):
        return ",".join(map(str, value)) if len(value) <= 4 else f"{len(value)} of them"
    return str(value)


def check_resumable(output: Path, record: dict) -> None:
    if found := differences(output, record):
        raise SpecError(f"--resume: {output} is not this sweep's, its rows would mix: "
                        + "; ".join(found))
