"""The end of a sweep: the table of its error figures against the paper's
bounds, and the plots, both read from the sweep's CSV (so they cover the
rows of earlier, resumed sessions too).

For each varied parameter the runs are grouped by its value (by quantile
bins of five when it takes more than MAX_GROUPS numbers, as draws do); each
group gives the median, 95th percentile and max of each error figure over
its runs that finished, and the fraction of its runs inside the paper's
experimental bounds (P < 4 mm, P' < 0.04 m/s) and simulation bounds
(0.25 mm, 1.25 mm/s, 0.006 N). A failed run is inside no bound.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..summary import F_ERR, FIGURES, P_ERR, V_ERR
from .rows import read_rows
from .run import CONTACT_LOST, STATUS

# The paper's bounds on the error figures (RobotSummary's labels)
EXPERIMENT_BOUNDS = {P_ERR: 4e-3, V_ERR: 0.04}
SIMULATION_BOUNDS = {P_ERR: 0.25e-3, V_ERR: 1.25e-3, F_ERR: 0.006}

ERRORS = {P_ERR: ("P err (mm)", 1e3), V_ERR: ("P' err (mm/s)", 1e3), F_ERR: ("f err (N)", 1.0)}
MAX_GROUPS = 20
MAX_BOXES = 50       # box plots per value up to this many values, when each holds several runs
BINS = 5


def varied_names(header: list[str]) -> tuple[str, ...]:
    """The varied parameters of a sweep CSV: the columns before its first
    figure (a row is the varied values, then the figures the system's
    columns give, if any, then contact lost, status, wall time)."""
    if STATUS not in header:
        raise ValueError("not a sweep's CSV: it has no status column")
    known = [c for c in FIGURES + (CONTACT_LOST, STATUS) if c in header]
    return tuple(header[:min(header.index(c) for c in known)])


def unit_of(name: str) -> str:
    """The unit of a robot parameter (``plant.payload.m``: kg), else ''."""
    from ...model.parameters import DOCUMENTED
    from ...model.validated import describe
    group, _, field = name.partition(".")[2].partition(".")
    for cls in DOCUMENTED:
        if cls.__name__.lower() == group:
            unit = next((row["unit"] for row in describe(cls) if row["name"] == field), "-")
            return "" if unit == "-" else unit
    return ""


def title_of(path: Path) -> str:
    """The scenario a sweep ran, from its record (``<output>.json``), or ''."""
    from ..sidecar import read
    from .record import FORMAT
    record = read(path, FORMAT)
    if record is None:
        return ""
    fixed = ", ".join(f"{k}={v}" for k, v in (record.get("set") or {}).items())
    return (f"sweep of {record.get('parameter set') or 'the default variant'}"
            + (f" with {fixed}" if fixed else ""))


def plot_sweep_csv(path: Path, outdir: str | Path) -> list[Path]:
    """``fjr-cosim plot`` of a sweep's CSV: the figures ``sweep --plot`` draws."""
    header, _ = read_rows(Path(path))
    return plot(Path(path), varied_names(header), outdir, title_of(path))


def axis_label(name: str) -> str:
    unit = unit_of(name)
    return f"{name} ({unit})" if unit else name


class Sweep:
    """The varied values (texts) and the error figures (floats; NaN where a
    run failed) of a sweep CSV."""

    def __init__(self, path: Path, names: tuple[str, ...]):
        header, rows = read_rows(path)
        at = {c: i for i, c in enumerate(header)}
        self.errors = [e for e in ERRORS if e in at]
        values, figures, ok = [], [], []
        for row in rows:
            values.append(row[:len(names)])
            good = row[at[STATUS]] == "ok"
            ok.append(good)
            figures.append([float(row[at[e]]) if good else np.nan for e in self.errors])
        self.names = names
        self.values = np.array(values, dtype=object).reshape(len(values), len(names))
        self.figures = np.array(figures, dtype=float).reshape(len(values), len(self.errors))
        self.ok = np.array(ok, dtype=bool)

    def inside(self, bounds: dict[str, float]) -> np.ndarray:
        keep = self.ok.copy()
        for name, bound in bounds.items():
            if name in self.errors:
                keep &= np.nan_to_num(self.figures[:, self.errors.index(name)], nan=np.inf) < bound
        return keep

    def per_value(self, j: int) -> list[tuple[str, np.ndarray]]:
        """(value, mask) per distinct value of parameter j, in numeric order
        where the values are numbers."""
        texts = self.values[:, j]
        distinct = list(dict.fromkeys(texts))
        try:
            distinct.sort(key=float)
        except ValueError:
            pass
        return [(v, texts == v) for v in distinct]

    def numeric(self, j: int) -> bool:
        """Whether parameter j's values are numbers (not a String's texts)."""
        try:
            self.values[:, j].astype(float)
        except ValueError:
            return False
        return True

    def boxes(self, j: int) -> bool:
        """Box plots per value: few values, or a grid's (each value several
        runs), or texts (no axis to plot them along)."""
        n = len(set(self.values[:, j]))
        return n <= MAX_GROUPS or (n <= MAX_BOXES and len(self.values) >= 2 * n) or not self.numeric(j)

    def groups(self, j: int) -> list[tuple[str, np.ndarray]]:
        """(label, mask) per value of parameter j, or per quantile bin of
        more than MAX_GROUPS numbers."""
        texts = self.values[:, j]
        if len(set(texts)) <= MAX_GROUPS or not self.numeric(j):
            return self.per_value(j)
        x = texts.astype(float)
        edges = np.quantile(x, np.linspace(0, 1, BINS + 1))
        which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, BINS - 1)
        # ties (a value many runs share) make edges equal and bins empty: no group
        return [(f"[{edges[b]:.3g}, {edges[b + 1]:.3g}]", which == b) for b in range(BINS)
                if (which == b).any()]


def table(path: Path, names: tuple[str, ...]) -> str:
    s = Sweep(Path(path), names)
    heads = [f"{ERRORS[e][0]} med / p95 / max" for e in s.errors]
    lines = [f"{'group':40s} {'runs':>5s} {'failed':>6s}  " + "  ".join(f"{h:>30s}" for h in heads)
             + "  in exp bounds  in sim bounds"]
    every = [("all runs", np.ones(len(s.ok), dtype=bool))]
    for label, mask in every + [(f"{n} = {v}", m) for j, n in enumerate(names)
                                for v, m in s.groups(j)]:
        lines.append(_line(s, label, mask))
    return "\n".join(lines)


def _line(s: Sweep, label: str, mask: np.ndarray) -> str:
    n = int(mask.sum())
    cells = []
    for k, e in enumerate(s.errors):
        x = s.figures[mask & s.ok, k] * ERRORS[e][1]
        cells.append(" / ".join(f"{v:8.4g}" for v in (np.median(x), np.percentile(x, 95), x.max()))
                     if len(x) else f"{'-':>30s}")
    exp, sim = (s.inside(b)[mask].mean() if n else np.nan for b in (EXPERIMENT_BOUNDS, SIMULATION_BOUNDS))
    return (f"{label[:40]:40s} {n:5d} {int((mask & ~s.ok).sum()):6d}  "
            + "  ".join(f"{c:>30s}" for c in cells) + f"  {exp:13.0%}  {sim:13.0%}")


def plot(path: Path, names: tuple[str, ...], outdir: str | Path, title: str = "") -> list[Path]:
    """Each error figure against each varied parameter (box plots per value,
    a strip of points for draws), a heat map of the median position error
    for two parameters, and histograms of the error figures over all runs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    s = Sweep(Path(path), names)
    if not len(s.ok):               # a header alone (a client killed before a chunk finished)
        raise ValueError(f"{path}: no runs to plot")
    written = []
    if not s.errors:                # a system without the robot's error figures: nothing to draw
        return written
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)

    def save(fig, name):
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(outdir / name, dpi=110)
        plt.close(fig)
        written.append(outdir / name)
    for j, name in enumerate(names):
        fig, axes = plt.subplots(1, len(s.errors), figsize=(4.5 * len(s.errors), 3.6), squeeze=False)
        boxes = s.boxes(j)
        for k, e in enumerate(s.errors):
            ax, scale = axes[0, k], ERRORS[e][1]
            if boxes:
                groups = s.per_value(j)
                ax.boxplot([s.figures[m & s.ok, k] * scale for _, m in groups],
                           tick_labels=[v for v, _ in groups])
                ax.tick_params(axis="x", labelrotation=45)
            else:
                ax.plot(s.values[s.ok, j].astype(float), s.figures[s.ok, k] * scale, ".", ms=3)
            ax.set_xlabel(axis_label(name))
            ax.set_ylabel(ERRORS[e][0])
        save(fig, f"sweep-{name.replace('[', '_').replace(']', '')}.png")
    if len(names) == 2 and P_ERR in s.errors and all(len(s.groups(j)) <= MAX_GROUPS for j in (0, 1)):
        rows, cols = s.groups(0), s.groups(1)
        k = s.errors.index(P_ERR)
        grid = np.array([[np.nanmedian(np.where(a & b & s.ok, s.figures[:, k], np.nan)) * 1e3
                          if (a & b & s.ok).any() else np.nan for _, b in cols] for _, a in rows])
        fig, ax = plt.subplots(figsize=(6, 4.5))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(cols)), [v for v, _ in cols], rotation=45)
        ax.set_yticks(range(len(rows)), [v for v, _ in rows])
        ax.set_xlabel(axis_label(names[1]))
        ax.set_ylabel(axis_label(names[0]))
        fig.colorbar(im, label=f"median {ERRORS[P_ERR][0]}")
        save(fig, "sweep-heatmap.png")
    fig, axes = plt.subplots(1, len(s.errors), figsize=(4.5 * len(s.errors), 3.4), squeeze=False)
    for k, e in enumerate(s.errors):
        axes[0, k].hist(s.figures[s.ok, k] * ERRORS[e][1], bins=30)
        axes[0, k].set_xlabel(ERRORS[e][0])
        axes[0, k].set_ylabel("runs")
    save(fig, "sweep-histograms.png")
    return written
