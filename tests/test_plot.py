"""fjr-cosim plot (plot_results, plot_run_csv): each figure's panels plot the
signals their labels name, from a results CSV written here of closed-form
signals, read from the matplotlib figures themselves (no PNG is drawn)."""

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from fjr_fmu.app.plot import plot_results, plot_run_csv      # noqa: E402
from fjr_fmu.app.sidecar import RUN_FORMAT                     # noqa: E402
from fjr_fmu.model import arm                                  # noqa: E402
from fjr_fmu.model.parameters import Robot, Wall               # noqa: E402

H = 0.01                                    # the CSV's sample period (s)
T = H * np.arange(41)                       # its times t_0 .. t_40; the figures show t_0 .. t_39


def _q(i, t, order=0):
    """d^order/dt^order of link angle i: q1 = 0.3 + 0.2 sin 2t, q2 = 1.2 + 0.1 cos 3t."""
    if i == 1:
        return (0.3 if order == 0 else 0.0) + 0.2 * 2.0 ** order * np.sin(2 * t + order * np.pi / 2)
    return (1.2 if order == 0 else 0.0) + 0.1 * 3.0 ** order * np.cos(3 * t + order * np.pi / 2)


# every signal a figure draws, as a function of time (two joints that differ everywhere)
SIGNALS = {
    "plant.y": lambda t: 0.4 + 0.05 * np.sin(5 * t),
    "plant.yd": lambda t: 0.25 * np.cos(5 * t),
    "plant.f": lambda t: 5.0 + np.sin(t),
    "plant.f_meas": lambda t: 5.0 + np.sin(t) + 0.01,
    "controller.P_d": lambda t: 0.4 + 0.05 * np.sin(6 * t),
    "controller.P_d_dot": lambda t: 0.3 * np.cos(6 * t),       # P_d's own derivative
    "controller.f_d": lambda t: 6.0 + 0 * t,
    "controller.tau[1]": lambda t: 2.0 + t,
    "controller.tau[2]": lambda t: -1.0 + t ** 2,
    "estimator.fd_hat": lambda t: np.cos(t),
    **{f"plant.q[{i}]": (lambda t, i=i: _q(i, t)) for i in (1, 2)},
    **{f"plant.qd[{i}]": (lambda t, i=i: _q(i, t, 1)) for i in (1, 2)},
    **{f"plant.q_meas[{i}]": (lambda t, i=i: _q(i, t) + 0.001 * i) for i in (1, 2)},
    **{f"plant.qd_meas[{i}]": (lambda t, i=i: _q(i, t, 1) - 0.002 * i) for i in (1, 2)},
    **{f"plant.qm[{i}]": (lambda t, i=i: _q(i, t) + 0.01 * i) for i in (1, 2)},
    **{f"plant.qmd[{i}]": (lambda t, i=i: _q(i, t, 1) + 0.02 * i) for i in (1, 2)},
    # the estimate: the exact jet of the link angles, slightly off
    **{f"estimator.{n}[{i}]": (lambda t, i=i, o=o: _q(i, t, o) * 1.01)
       for o, n in enumerate(("q_hat", "qd_hat", "qdd_hat", "qddd_hat")) for i in (1, 2)},
}


def write_csv(path, names):
    """A results CSV of ``names`` on T as the master records them: a sampler's
    (controller's, estimator's) value in row k+1 is what it computed at t_k."""
    columns = [T]
    for n in names:
        f = SIGNALS[n]
        columns.append(np.concatenate([[f(T[0])], f(T[:-1])]) if n.startswith(
            ("controller.", "estimator.")) else f(T))
    np.savetxt(path, np.stack(columns, axis=1), delimiter=",", header=",".join(["time", *names]),
               comments="", fmt="%.17g")
    return path


def drawn(plot, *args):
    """plot(*args)'s figures as {file name: figure}, caught at savefig
    (which then draws nothing, nor lays the panels out: what they plot is
    what is checked here, and drawing would take most of a second)."""
    from matplotlib.figure import Figure
    figures = {}
    with pytest.MonkeyPatch.context() as m:
        m.setattr(Figure, "savefig", lambda fig, path, **kw: figures.setdefault(path.name, fig))
        m.setattr(Figure, "tight_layout", lambda fig, **kw: None)
        written = plot(*args)
    assert [p.name for p in written] == list(figures)
    return figures


def panels(fig):
    """{y label: {line label: (y data, line style)}} of a figure's panels."""
    return {ax.get_ylabel(): {l.get_label(): (l.get_ydata(), l.get_linestyle()) for l in ax.get_lines()}
            for ax in fig.axes}


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    """The figures of a CSV of every signal they draw (made once: 16 panels)."""
    folder = tmp_path_factory.mktemp("plot")
    return drawn(plot_results, write_csv(folder / "r.csv", list(SIGNALS)), folder / "figures", "exp1")


def at(name):
    """``name``'s values on the figures' times t_0 .. t_39."""
    return SIGNALS[name](T[:-1])


def test_a_full_csv_draws_the_six_figures_titled_with_the_scenario(figures):
    titles = {name: fig.get_suptitle() for name, fig in figures.items()}
    assert titles == {"trajectories.png": "Desired and actual trajectories: exp1",
                      "errors.png": "Tracking errors: exp1",
                      "joint_angles.png": "Link angles: exp1",
                      "joint_rates.png": "Link velocities: exp1",
                      "motors.png": "Motor angles and velocities: actual and estimated (eq 1): exp1",
                      "torques.png": "Motor torques: exp1"}
    for fig in figures.values():
        assert np.array_equal(fig.axes[0].get_lines()[0].get_xdata(), T[:-1])
        assert fig.axes[-1].get_xlabel() == "time (s)"


def test_the_trajectories_are_desired_and_actual_with_the_recorded_desired_velocity(figures):
    drawn_ = panels(figures["trajectories.png"])
    assert list(drawn_) == ["P (m)", "P' (m/s)", "f (N)"]
    for label, desired, actual in (("P (m)", "controller.P_d", "plant.y"),
                                   ("P' (m/s)", "controller.P_d_dot", "plant.yd"),
                                   ("f (N)", "controller.f_d", "plant.f")):
        assert list(drawn_[label]) == ["desired", "actual"]
        # the recorded P_d', not a difference quotient of P_d (off by ~1e-3 at this H)
        assert np.array_equal(drawn_[label]["desired"][0], at(desired)), label
        assert np.array_equal(drawn_[label]["actual"][0], at(actual)), label


def test_without_a_recorded_desired_velocity_it_is_the_derivative_of_p_d(tmp_path):
    names = ["controller.P_d", "plant.y", "plant.yd"]
    figures = drawn(plot_results, write_csv(tmp_path / "r.csv", names), tmp_path)
    desired = panels(figures["trajectories.png"])["P' (m/s)"]["desired"][0]
    # np.gradient: second order inside, first order at the ends; |P_d''| <= 1.8,
    # |P_d'''| <= 10.8: errors below H/2 * 1.8 = 9e-3 at the ends, H^2/6 * 10.8 = 2e-4 inside
    assert np.allclose(desired[1:-1], at("controller.P_d_dot")[1:-1], atol=2e-4)
    assert np.allclose(desired, at("controller.P_d_dot"), atol=9e-3)


def test_the_errors_are_desired_minus_actual_in_mm_and_n(figures):
    drawn_ = panels(figures["errors.png"])
    # the same floating-point operations on the same doubles: equal to rounding
    assert np.allclose(drawn_["P_d - P (mm)"]["position"][0],
                       1e3 * (at("controller.P_d") - at("plant.y")), rtol=1e-12, atol=0)
    assert np.allclose(drawn_["P_d' - P' (mm/s)"]["velocity"][0],
                       1e3 * (at("controller.P_d_dot") - at("plant.yd")), rtol=1e-12, atol=0)
    assert np.allclose(drawn_["f_d - f (N)"]["force"][0],
                       at("controller.f_d") - at("plant.f"), rtol=1e-12, atol=0)


@pytest.mark.parametrize("figure, true, est, meas, unit", [
    ("joint_angles.png", "q", "q_hat", "q_meas", "rad"),
    ("joint_rates.png", "qd", "qd_hat", "qd_meas", "rad/s")])
def test_each_links_panel_is_measured_actual_and_estimate_of_that_link(figures, figure, true, est,
                                                                       meas, unit):
    drawn_ = panels(figures[figure])
    assert list(drawn_) == [f"{true}1 ({unit})", f"{true}2 ({unit})"]
    for i in (1, 2):
        lines = drawn_[f"{true}{i} ({unit})"]
        assert list(lines) == ["measured", "actual", "estimate"]
        assert lines["measured"][1] == ":"                # dotted: the noisy one
        for label, name in (("measured", f"plant.{meas}[{i}]"), ("actual", f"plant.{true}[{i}]"),
                            ("estimate", f"estimator.{est}[{i}]")):
            assert np.array_equal(lines[label][0], at(name)), (i, label)


def test_the_motor_estimate_is_the_motor_angle_eq_1_gives_for_the_link_estimate(figures):
    drawn_ = panels(figures["motors.png"])
    assert list(drawn_) == ["qm1 (rad)", "qm2 (rad)", "qmd1 (rad/s)", "qmd2 (rad/s)"]
    for label, actual in (("qm", "plant.qm"), ("qmd", "plant.qmd")):
        for i in (1, 2):
            lines = drawn_[f"{label}{i} ({'rad' if label == 'qm' else 'rad/s'})"]
            assert list(lines) == ["actual", "estimate"]
            assert np.array_equal(lines["actual"][0], at(f"{actual}[{i}]"))
    qm = np.stack([drawn_["qm1 (rad)"]["estimate"][0], drawn_["qm2 (rad)"]["estimate"][0]], axis=1)
    qmd = np.stack([drawn_["qmd1 (rad/s)"]["estimate"][0], drawn_["qmd2 (rad/s)"]["estimate"][0]],
                   axis=1)
    hat = {n: np.stack([at(f"estimator.{n}[1]"), at(f"estimator.{n}[2]")], axis=1)
           for n in ("q_hat", "qd_hat", "qdd_hat", "qddd_hat")}
    robot = Robot()
    for k, t in enumerate(T[:-1]):
        # eq 1 solved the other way: these motor angles accelerate the links as estimated
        F = SIGNALS["plant.f_meas"](t) * Wall.n
        qdd = arm.link_acceleration(robot, hat["q_hat"][k], hat["qd_hat"][k], qm[k], F)
        assert np.allclose(qdd, hat["qdd_hat"][k], rtol=1e-9, atol=1e-9), t   # rounding of the solve
    # qmd is qm's time derivative along the estimate (a jet of a smooth
    # trajectory, F' = fd_hat n): a central difference, error ~ H^2/6 |qm'''| < 1e-3
    assert np.allclose(np.gradient(qm, H, axis=0)[1:-1], qmd[1:-1], atol=1e-3)


def test_the_torques_are_the_controllers(figures):
    drawn_ = panels(figures["torques.png"])
    assert {label: list(lines) for label, lines in drawn_.items()} == \
        {"tau1 (N m)": ["torque"], "tau2 (N m)": ["torque"]}
    for i in (1, 2):
        assert np.array_equal(drawn_[f"tau{i} (N m)"]["torque"][0], at(f"controller.tau[{i}]"))


@pytest.mark.parametrize("record, title", [
    ({"format": RUN_FORMAT, "variant": "exp1"}, "Motor torques: exp1"),
    ({"format": "fjr-cosim sweep settings 1", "variant": "exp1"}, "Motor torques"),
    (["exp1"], "Motor torques"),
])
def test_plot_titles_from_a_run_record_beside_the_csv_and_no_other(tmp_path, record, title):
    csv = write_csv(tmp_path / "r.csv", ["controller.tau[1]", "controller.tau[2]"])
    (tmp_path / "r.csv.json").write_text(json.dumps(record))
    figures = drawn(plot_run_csv, csv, tmp_path / "figures")
    assert [fig.get_suptitle() for fig in figures.values()] == [title]
