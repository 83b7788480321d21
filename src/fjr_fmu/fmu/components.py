"""The robot system's three components, each declared once
(:class:`~fjr_fmu.fmu.declaration.Declaration`): the estimator, the controller
and the plant, in their Gauss-Seidel order (:data:`LOOP`, notes 6).

Every input's start value is the rest state at A of the default task; an
input's ``source`` is the component that feeds it (the closed loop of
``ssp/README.md``).
"""

from __future__ import annotations

import numpy as np

from .declaration import Declaration, Var, unconnected_outputs, vector
from ..model.parameters import (Estimation, Gains, Integration, Noise, Payload, Robot, Sampling, Setup,
                         Task, Wall)
from ..model.plant import initial_state

_AT_A = initial_state(Setup())
_HOLD = Robot().K @ (_AT_A.qm - _AT_A.q)          # the torque that holds it at A
_F0 = Setup().task.f0

ESTIMATOR = Declaration(
    "estimator", "FjrEstimator", "fjr_estimator",
    "Estimator of the linearised state: inverse of T (transform) or Kalman filter (lqe), section 5.3",
    groups=(("estimation", Estimation), ("robot", Robot), ("wall", Wall), ("task", Task),
            ("sampling", Sampling)),
    inputs=tuple(vector("q_meas", "rad", "measured link angle", _AT_A.q, "plant")
                 + vector("qd_meas", "rad/s", "measured link velocity", _AT_A.qd, "plant")
                 + vector("qm_meas", "rad", "measured motor angle", _AT_A.qm, "plant")
                 + vector("qmd_meas", "rad/s", "measured motor velocity", _AT_A.qmd, "plant")
                 + [Var("f_meas", "N", "measured normal force", _F0, "plant")]
                 + vector("v", "rad/s4", "commanded q'''' of the last sample", np.zeros(2),
                          "controller")),
    # the start estimate is the first sample's, which has no last v yet
    start_inputs=("q_meas", "qd_meas", "qm_meas", "qmd_meas", "f_meas"),
    outputs=tuple(vector("q_hat", "rad", "estimated link angle")
                  + vector("qd_hat", "rad/s", "estimated link velocity")
                  + vector("qdd_hat", "rad/s2", "estimated link acceleration")
                  + vector("qddd_hat", "rad/s3", "estimated link jerk")
                  + [Var("f_hat", "N", "estimated normal force"),
                     Var("fd_hat", "N/s", "estimated rate of the normal force")]),
    sampler=True)

CONTROLLER = Declaration(
    "controller", "FjrController", "fjr_controller",
    "Robust sliding-mode hybrid position/force controller with exact feedback linearisation "
    "(sections 3-5)",
    groups=(("robot", Robot), ("wall", Wall), ("task", Task), ("gains", Gains),
            ("sampling", Sampling)),
    inputs=tuple(vector("q_hat", "rad", "estimated link angle", _AT_A.q, "estimator")
                 + vector("qd_hat", "rad/s", "estimated link velocity", np.zeros(2), "estimator")
                 + vector("qdd_hat", "rad/s2", "estimated link acceleration", np.zeros(2),
                          "estimator")
                 + vector("qddd_hat", "rad/s3", "estimated link jerk", np.zeros(2), "estimator")
                 + [Var("f_meas", "N", "measured normal force", _F0, "plant"),
                    Var("fd_hat", "N/s", "estimated rate of the normal force", 0.0, "estimator")]),
    outputs=tuple(vector("tau", "N m", "motor torque") + vector("v", "rad/s4", "commanded q''''")
                  + [Var("P_d", "m", "desired position along the wall"),
                     Var("f_d", "N", "desired normal force"),
                     Var("S_p", "m/s3", "position sliding surface"),
                     Var("S_f", "N/s", "force sliding surface"),
                     Var("e_P", "m", "position error (desired - estimated) along the wall"),
                     Var("e_f", "N", "force error (desired - measured)"),
                     Var("P_d_dot", "m/s", "desired velocity along the wall")]),
    tunable=("gains",), sampler=True)

PLANT = Declaration(
    "plant", "FjrPlant", "fjr_plant",
    "Two-link flexible-joint arm (eqs 1-2) against a rigid or compliant wall, with seeded "
    "sensor noise",
    groups=(("robot", Robot), ("payload", Payload), ("wall", Wall), ("task", Task),
            ("noise", Noise), ("integration", Integration)),
    inputs=tuple(vector("tau", "N m", "motor torque", _HOLD, "controller")),
    outputs=tuple(vector("q", "rad", "link angle") + vector("qd", "rad/s", "link velocity")
                  + vector("qm", "rad", "motor angle") + vector("qmd", "rad/s", "motor velocity")
                  + [Var("x", "m", "end-effector x"), Var("y", "m", "end-effector y"),
                     Var("xd", "m/s", "end-effector velocity x"),
                     Var("yd", "m/s", "end-effector velocity y"),
                     Var("f", "N", "normal contact force (pressing > 0)"),
                     Var("contact", "-", "1 in contact, 0 free")]
                  + vector("q_meas", "rad", "measured link angle")
                  + vector("qd_meas", "rad/s", "measured link velocity")
                  + vector("qm_meas", "rad", "measured motor angle")
                  + vector("qmd_meas", "rad/s", "measured motor velocity")
                  + [Var("f_meas", "N", "measured normal force")]),
    start_inputs=())

LOOP = (ESTIMATOR, CONTROLLER, PLANT)                 # the Gauss-Seidel order
BY_NAME = {d.name: d for d in LOOP}
BY_IDENTIFIER = {d.identifier: d for d in LOOP}

# recorded by default where present (plots, summary): every output no
# connection carries (the connected ones always are), the plant's first
DIAGNOSTICS = unconnected_outputs((PLANT, CONTROLLER, ESTIMATOR))
SAMPLERS = tuple(d.name for d in LOOP if d.sampler)
