"""One FMU instance of a system and what the master needs of it: the FMU
unpacked (within a size limit), checked and instantiated with a logger of
its own."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field

from .rules import feedthrough
from .ssp_read import EXTRACT_LIMIT, SSPError, extract


@dataclass
class Slave:
    """One FMU instance and what the master needs to know of it."""

    name: str
    md: object
    fmu: object
    folder: str
    variables: dict[str, object]
    logs: list[tuple[int, str]] = field(default_factory=list)
    fatal: bool = False      # after fmi2Fatal no function of it may be called (FMI 2.0)
    direct: set[str] | None = None                     # feedthrough(), once
    by_vr: dict = field(default_factory=dict)         # (type, value reference) -> variable

    def last_error(self) -> str:
        errors = [m for s, m in self.logs if s >= 2]
        return errors[-1] if errors else (self.logs[-1][1] if self.logs else "no message")

    def feedthrough(self) -> set[str]:
        """Inputs that some output depends on directly."""
        if self.direct is None:
            self.direct = feedthrough(self.md)
        return self.direct


def callbacks_logging_to(logs: list) -> object:
    """fmi2CallbackFunctions of one instance, its log messages appended to
    ``logs`` as (status, message). Each instance gets its own struct: fmpy's
    default struct is shared by all instances of a process. Messages come
    as the FMU formats them (pythonfmu passes them whole; printf arguments
    of other FMUs are not expanded)."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    def log(env, instance, status, category, message):
        logs.append((status, message.decode(errors="replace") if isinstance(message, bytes) else str(message)))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return callbacks


def instantiate(name: str, path, limit: float = EXTRACT_LIMIT) -> Slave:
    import tempfile
    from pathlib import Path

    if not path.is_file():
        raise SSPError(f"component {name!r}: FMU {path.name} is missing from the system")
    folder = tempfile.mkdtemp(prefix="fjr_fmu_")
    try:
        return _load(name, path, Path(folder), limit)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def _load(name: str, path, folder, limit: float = EXTRACT_LIMIT) -> Slave:
    """The FMU ``path`` unpacked into ``folder`` (at most ``limit`` bytes),
    read and instantiated."""
    from fmpy import platform, read_model_description, supported_platforms
    from fmpy.fmi2 import FMU2Slave
    try:
        extract(path, folder, limit)
        md = read_model_description(str(folder), validate=True)
        platforms = supported_platforms(str(folder))
    except SSPError as e:
        raise SSPError(f"component {name!r}: {e}") from None
    except Exception as e:
        raise SSPError(f"component {name!r}: {path.name} is not a usable FMU: {e}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SSPError(f"component {name!r}: {path.name} is FMI {md.fmiVersion} "
                       f"{'co-simulation' if md.coSimulation else 'model exchange only'}; "
                       f"the master runs FMI 2.0 co-simulation FMUs")
    if platform not in platforms:
        raise SSPError(f"component {name!r}: {path.name} has binaries for "
                       f"{', '.join(platforms) or 'no platform'} only; this machine is {platform}")
    slave = Slave(name, md, None, str(folder), {v.name: v for v in md.modelVariables},
                  by_vr={(v.type, v.valueReference): v for v in reversed(md.modelVariables)})
    try:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=callbacks_logging_to(slave.logs), loggingOn=True)
    except Exception as e:
        raise SSPError(f"component {name!r}: {path.name} cannot be loaded on this machine: {e}") from None
    slave.fmu = fmu          # fmu.callbacks keeps the struct (and its logger) alive
    return slave
