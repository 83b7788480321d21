"""One FMU instance of a system and what the master needs of it: the FMU
unpacked (within a size limit), checked and instantiated with a logger of
its own."""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SSPError
from ..rules import feedthrough, start_dependencies
from . import cache as fmu_cache
from .unpack import EXTRACT_LIMIT, extract, refuse_dtd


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
    at_start: set[str] | None = None                   # start_inputs(), once
    by_vr: dict = field(default_factory=dict)         # (type, value reference) -> variable
    cached: bool = False     # folder is a copy in fjr_fmu.cosim.fmu.cache, not a temporary one

    def last_error(self) -> str:
        errors = [m for s, m in self.logs if s >= 2]
        return errors[-1] if errors else (self.logs[-1][1] if self.logs else "no message")

    def give_back_folder(self, reusable: bool) -> None:
        """The unpacked FMU handed back once the instance is gone (see
        :func:`_give_back`)."""
        _give_back(self.folder, self.cached, reusable)

    def feedthrough(self) -> set[str]:
        """Inputs that some output depends on directly."""
        if self.direct is None:
            self.direct = feedthrough(self.md)
        return self.direct

    def start_inputs(self) -> set[str]:
        """Inputs whose start values some output is computed from in
        initialisation mode."""
        if self.at_start is None:
            self.at_start = start_dependencies(self.md)
        return self.at_start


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


def instantiate(name: str, path, limit: float = EXTRACT_LIMIT, cached: bool = True) -> Slave:
    """The FMU ``path`` unpacked (at most ``limit`` bytes; into a copy of
    the cache, fjr_fmu.cosim.fmu.cache, or a temporary folder if not
    ``cached``), read and instantiated as component ``name``."""
    if not path.is_file():
        raise SSPError(f"component {name!r}: FMU {path.name} is missing from the system")
    with _component_errors(name, path):
        folder = fmu_cache.checkout(path, limit) if cached else _unpacked(path, limit)
    try:
        with fmu_cache.read_only() if cached else contextlib.nullcontext():
            slave = _load(name, path, folder)
    except BaseException:
        _give_back(folder, cached, reusable=True)
        raise
    slave.cached = cached
    return slave


def _unpacked(path, limit: float) -> Path:
    """The FMU ``path`` unpacked into a new temporary folder."""
    folder = Path(tempfile.mkdtemp(prefix="fjr_fmu_"))
    try:
        extract(path, folder, limit)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return folder


def _give_back(folder, cached: bool, reusable: bool) -> None:
    """An FMU's folder after its instance: a copy in the cache stays there
    (free for another instance of this process if ``reusable``: not after
    fmi2Fatal, its library may still hold the instance); a temporary
    folder is removed."""
    if not cached:
        shutil.rmtree(folder, ignore_errors=True)
    elif reusable:
        fmu_cache.release(Path(folder))


@contextlib.contextmanager
def _component_errors(name: str, path):
    """An FMU that cannot be unpacked or read: an SSPError naming the
    component and why."""
    try:
        yield
    except SSPError as e:
        raise SSPError(f"component {name!r}: {e}") from None
    except Exception as e:
        raise SSPError(f"component {name!r}: {path.name} is not a usable FMU: {e}") from None


def _load(name: str, path, folder: Path) -> Slave:
    """The FMU ``path``, unpacked in ``folder``, read and instantiated."""
    from fmpy import platform, read_model_description, sharedLibraryExtension, supported_platforms
    from fmpy.fmi2 import FMU2Slave
    with _component_errors(name, path):
        refuse_dtd(Path(folder, "modelDescription.xml").read_bytes(), f"{path.name}: modelDescription.xml")
        md = read_model_description(str(folder), validate=True)
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SSPError(f"component {name!r}: {path.name} is FMI {md.fmiVersion} "
                       f"{'co-simulation' if md.coSimulation else 'model exchange only'}; "
                       f"the master runs FMI 2.0 co-simulation FMUs")
    library = Path(folder, "binaries", platform,
                   md.coSimulation.modelIdentifier + sharedLibraryExtension)
    if not library.is_file():            # which platforms it has: a walk of the folder
        with _component_errors(name, path):
            platforms = supported_platforms(str(folder))
        if platform not in platforms:
            raise SSPError(f"component {name!r}: {path.name} has binaries for "
                           f"{', '.join(platforms) or 'no platform'} only; this machine is "
                           f"{platform}")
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
