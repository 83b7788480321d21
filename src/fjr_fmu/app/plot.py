"""The paper's figures from a results CSV of the robot system, as PNGs.

=================  ==========================================  ==============
file               what                                        paper
=================  ==========================================  ==============
trajectories.png   desired and actual position along the      Figs 3-5
                   wall, its velocity, the normal force
errors.png         position, velocity and force errors         Figs 6-11
joint_angles.png   link angles: desired, actual, estimate,     Fig 12
                   measured
joint_rates.png    link velocities: actual, estimate,          Fig 13
                   measured
motors.png         motor angles and velocities: actual and     Figs 14-15
                   reconstructed from x_hat through eq 1
torques.png        motor torques                               Fig 16
=================  ==========================================  ==============

A sampler's value recorded at t_k+1 is what it computed at t_k: estimates,
desired values and torques are drawn at the time they were computed. The
motor reconstruction uses the default (nominal) controller model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fmu.components import SAMPLERS
from ..cosim.results import Aligned, load_csv


def plot_run_csv(csv: str | Path, outdir: str | Path) -> list[Path]:
    """``fjr-cosim plot`` of a run's CSV: the figures ``run --plot`` draws,
    titled with the scenario its record beside it (``<csv>.json``) names;
    without a record, titled without one."""
    from .sidecar import scenario_of
    return plot_results(csv, outdir, scenario_of(Path(csv)))


def plot_results(csv: str | Path, outdir: str | Path, scenario: str = "") -> list[Path]:
    """The figures of a run's CSV into ``outdir``; their titles name ``scenario`` if given."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns, data = load_csv(csv)
    if len(data) < 3:
        raise ValueError(f"{csv}: too few rows to plot ({len(data)})")
    s = Aligned(columns, data, SAMPLERS)
    outdir = Path(outdir)
    written = []

    def figure(name, panels, title):
        panels = [p for p in panels if p[1]]
        if not panels:
            return
        fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels)), sharex=True,
                                 squeeze=False)
        for ax, (ylabel, lines) in zip(axes[:, 0], panels):
            for label, values, style in lines:
                ax.plot(s.t, values, style, label=label, linewidth=1)
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axes[-1, 0].set_xlabel("time (s)")
        fig.suptitle(f"{title}: {scenario}" if scenario else title)
        fig.tight_layout()
        outdir.mkdir(parents=True, exist_ok=True)
        path = outdir / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    h = s.t[1] - s.t[0]
    P_d = s["controller.P_d"] if s.has("controller.P_d") else None
    # the trajectory's own P_d' where recorded (a difference quotient of P_d else)
    V_d = s["controller.P_d_dot"] if s.has("controller.P_d_dot") else \
        np.gradient(P_d, h) if P_d is not None else None
    figure("trajectories", [
        ("P (m)", [("desired", P_d, "--"), ("actual", s["plant.y"], "-")] if s.has("controller.P_d", "plant.y") else []),
        ("P' (m/s)", [("desired", V_d, "--"), ("actual", s["plant.yd"], "-")]
         if s.has("controller.P_d", "plant.yd") else []),
        ("f (N)", [("desired", s["controller.f_d"], "--"), ("actual", s["plant.f"], "-")]
         if s.has("controller.f_d", "plant.f") else []),
    ], "Desired and actual trajectories")
    figure("errors", [
        ("P_d - P (mm)", [("position", 1e3 * (P_d - s["plant.y"]), "-")] if s.has("controller.P_d", "plant.y") else []),
        ("P_d' - P' (mm/s)", [("velocity", 1e3 * (V_d - s["plant.yd"]), "-")]
         if s.has("controller.P_d", "plant.yd") else []),
        ("f_d - f (N)", [("force", s["controller.f_d"] - s["plant.f"], "-")] if s.has("controller.f_d", "plant.f") else []),
    ], "Tracking errors")
    for name, true, est, meas, unit, title in (
            ("joint_angles", "plant.q", "estimator.q_hat", "plant.q_meas", "rad", "Link angles"),
            ("joint_rates", "plant.qd", "estimator.qd_hat", "plant.qd_meas", "rad/s", "Link velocities")):
        figure(name, [(f"{true[6:]}{i} ({unit})",
                       [(lab, s[f"{n}[{i}]"], st) for lab, n, st in
                        (("measured", meas, ":"), ("actual", true, "-"), ("estimate", est, "-."))
                        if s.has(f"{n}[{i}]")]) for i in (1, 2)], title)
    figure("motors", _motor_panels(s), "Motor angles and velocities: actual and estimated (eq 1)")
    figure("torques", [(f"tau{i} (N m)", [("torque", s[f"controller.tau[{i}]"], "-")]
                        if s.has(f"controller.tau[{i}]") else []) for i in (1, 2)], "Motor torques")
    if not written:
        from ..fmu.components import DIAGNOSTICS
        missing = [n for n in DIAGNOSTICS if n not in columns]
        raise ValueError(f"{csv}: nothing to plot: none of the robot's signals is in it "
                         f"(missing: {', '.join(missing[:5])}, ... {len(missing)} in all)")
    return written


def _motor_panels(s: Aligned):
    names = [f"estimator.{n}[{i}]" for n in ("q_hat", "qd_hat", "qdd_hat", "qddd_hat") for i in (1, 2)]
    if not s.has(*names, "plant.qm[1]", "plant.qmd[1]", "plant.f_meas", "estimator.fd_hat"):
        return []
    from ..model import arm as model
    from ..model.parameters import Robot, Wall
    robot, n = Robot(), Wall.n
    x = np.stack([np.stack([s[f"estimator.{q}[1]"], s[f"estimator.{q}[2]"]], axis=1)
                  for q in ("q_hat", "qd_hat", "qdd_hat", "qddd_hat")], axis=1)
    F = np.stack([np.outer(s["plant.f_meas"], n), np.outer(s["estimator.fd_hat"], n)], axis=1)
    jets = np.array([model.motor_jet(robot, x[k], F[k]) for k in range(len(x))])
    panels = []
    for order, (label, unit) in enumerate((("qm", "rad"), ("qmd", "rad/s"))):
        for i in (1, 2):
            panels.append((f"{label}{i} ({unit})", [("actual", s[f"plant.{label}[{i}]"], "-"),
                                                    ("estimate", jets[:, order, i - 1], "--")]))
    return panels
