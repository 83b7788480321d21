"""An FMU of a system, from its archive to its instance, in one place: the
cache of unpacked FMUs (:mod:`.cache`) and the loading of an FMU's folder
into an instance (:mod:`.load`).

Not :mod:`fjr_fmu.fmu`, which builds this project's FMUs: this package
loads any FMU for the master.

The rest of the code comes in here, never through the modules: the names
below. Each is imported from its module when first used, so that reading
the command line's options does not load the cache's neighbours
(fjr_fmu.native and numpy).
"""

from __future__ import annotations

from importlib import import_module

# name -> the module of this package that defines it
_HOMES = {
    "Slave": "load", "instantiate": "load", "callbacks_logging_to": "load",
    "enabled": "cache", "untrusted": "cache",
}
__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(import_module(f"{__name__}.{_HOMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
