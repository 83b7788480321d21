"""fjr_fmu: a flexible-joint robot under robust hybrid position/force control,
as reusable maths (this package) and, later, FMI components.

Modules: :mod:`parameters` (every number, one place), :mod:`jets` (time
derivatives), :mod:`model` (kinematics, dynamics, inverse dynamics),
:mod:`plant` (the arm against the wall), :mod:`trajectory` (the task).
"""

__version__ = "0.1.0"
