"""An FMU of a system, from its archive to its instance, in one place: the
safe unpacking of an archive (:mod:`.unpack`; ssp_archive unpacks an
.ssp with it too), the cache of unpacked FMUs (:mod:`.cache`) and the
loading of an FMU's folder into an instance (:mod:`.load`).

Not :mod:`fjr_fmu.fmu`, which builds this project's FMUs: this package
loads any FMU, in the master.

The rest of the code comes in here, never through the modules: the names
below. Each is imported from its module when first used, so that what
needs only the unpacking (ssp_read and ssp_archive; the command line's
parser, for EXTRACT_LIMIT) does not import the cache, which imports
fjr_fmu.native and with it numpy.
"""

from __future__ import annotations

from importlib import import_module

# name -> the module of this package that defines it
_HOMES = {
    "EXTRACT_LIMIT": "unpack", "extract": "unpack", "checked_members": "unpack",
    "check_depth": "unpack", "refuse_dtd": "unpack", "model_description_problem": "unpack",
    "Slave": "load", "instantiate": "load", "callbacks_logging_to": "load",
    "enabled": "cache", "untrusted": "cache",
}
__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(import_module(f"{__name__}.{_HOMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
