"""fjr_fmu: the FMI co-simulation of a flexible-joint robot under robust
hybrid position/force control (after a 1999 J. Intelligent and Robotic
Systems paper): the maths, three FMI 2.0 co-simulation FMUs made of it, a
master for SSP systems of any FMUs, and the ``fjr-cosim`` command.

Layers, each importing only those below it: :mod:`fjr_fmu.native` (the
compiled maths and its named interface), :mod:`fjr_fmu.model` (the maths,
pure), :mod:`fjr_fmu.fmu` (the FMI layer and the component declarations),
:mod:`fjr_fmu.cosim` (SSP and the master: generic) and :mod:`fjr_fmu.app`
(the command line, summary, figures, system file and studies).
"""

__version__ = "0.1.0"

__all__ = ["run", "sweep"]


def __getattr__(name):
    """``fjr_fmu.run`` and ``fjr_fmu.sweep`` (:mod:`fjr_fmu.app.api`),
    imported when first used: ``import fjr_fmu`` stays light (each FMU
    carries a copy of this package and imports it)."""
    if name in __all__:
        from .app import api
        return getattr(api, name)
    raise AttributeError(f"module 'fjr_fmu' has no attribute {name!r}")
