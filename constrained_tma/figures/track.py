"""The figure of ``ctma estimate``: a contact track estimated window by window from a recording,
with its uncertainty over time.

Left, the plan view (x east, y north, equal aspect; metres, km when the extent exceeds
``KM_EXTENT_M``): the observer's recorded track (grey, a triangle at its last position pointing
along its last leg, grey dots at the window times when ``times_s`` is given), the true contact
track when known (black dashed: ``truth_m``, else the table's ``true_east_m``/``true_north_m``
at the windows), and per solver its estimated positions, one marker per window joined in time
order, each with its 95 % position ellipse (chi-square with 2 dof: semi-axes ``ELLIPSE_SCALE``
= sqrt(chi2.ppf(0.95, 2)) = 2.4477 times the square roots of the covariance's eigenvalues).
Right, four panels sharing the time axis (``at_s``, minutes when the windows span more than
``MINUTES_SPAN_S``): range, bearing, speed and course, each estimate with its +-1.96 std error
bar, the truth as a black line when the table has it, and the windows whose consistency test
rejected them (``consistent`` false; None/NaN: untested) marked by a red x.

Solver ``i`` is drawn in ``MODE_COLORS[i]`` with the line style and marker of
``SOLVER_STYLES[i]`` (cycling). A failed window (``success`` false) is a hollow grey marker at
what it gives, its ellipse grey and dotted, and the solver's legend entry counts them
("(k failed)"). Bearings and courses are drawn unwrapped about their median (:func:`unwrapped`),
so that a track crossing north does not jump by 360 deg. Every mark carries a ``gid`` saying
what it is, so that its data can be read back: in the plan view ``"observer"``,
``"observer-end"``, ``"observer-at-windows"``, ``"truth"``, ``"truth-at-windows"``,
``"estimate:<solver>"``, ``"failed:<solver>"``, ``"inconsistent"`` (lines) and
``"ellipse:<solver>"`` (:class:`~matplotlib.patches.Ellipse`); in the time panels
``"<quantity>:<solver>"``, ``"failed:<solver>"``, ``"truth"`` and ``"inconsistent"``. Built on
a :class:`matplotlib.figure.Figure` (no pyplot), one legend below the axes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from scipy.stats import chi2

from ..model.geometry import wrap_deg
from .common import DPI, FIGSIZE, MODE_COLORS, SOLVER_STYLES, plain, wrapped

__all__ = ["BAND_Z", "ELLIPSE_LEVEL", "ELLIPSE_SCALE", "KM_EXTENT_M", "MINUTES_SPAN_S", "QUANTITIES", "REQUIRED",
           "save_track_figure", "track_figure", "unwrapped"]

ELLIPSE_LEVEL = 0.95
ELLIPSE_SCALE = float(np.sqrt(chi2.ppf(ELLIPSE_LEVEL, 2)))  # 2.4477: the 95 % ellipse of a 2-D Gaussian
BAND_Z = 1.96            # error bars: estimate +- BAND_Z std (95 % of a Gaussian)
KM_EXTENT_M = 20_000.0   # lengths in km beyond this extent (plan view) or range (range panel)
MINUTES_SPAN_S = 1800.0  # the time axis in minutes when the windows span more than this
TRACK_FIGSIZE = (FIGSIZE[0] * 1.45, FIGSIZE[1] * 1.8)  # plan view left, four panels right, legend below
REQUIRED = ("solver", "window", "at_s", "success", "east_m", "north_m")
# (quantity, column, std column, truth column, axis label without its unit, an angle)
QUANTITIES = (("range", "range_m", "range_std_m", "true_range_m", "range", False),
              ("bearing", "bearing_deg", "bearing_std_deg", "true_bearing_deg",
               "bearing (deg, clockwise\nfrom north)", True),
              ("speed", "speed_mps", "speed_std_mps", "true_speed_mps", "speed (m/s)", False),
              ("course", "course_deg", "course_std_deg", "true_course_deg", "course (deg, clockwise\nfrom north)",
               True))
FAILED_COLOR = "0.6"
FAILED_LABEL = "failed window (hollow, grey)"
INCONSISTENT_STYLE = dict(marker="x", ms=8, mew=1.8, ls="none", color="red", zorder=6)
INCONSISTENT_LABEL = "inconsistent window (consistency test rejected)"


# -- the table ------------------------------------------------------------------------------------
def _column(rows: pd.DataFrame, name: str) -> np.ndarray:
    """``rows[name]`` as floats: NaN where not a number, everywhere when there is no such column."""
    if name not in rows.columns:
        return np.full(len(rows), np.nan)
    return pd.to_numeric(rows[name], errors="coerce").to_numpy(dtype=float)


def _is(rows: pd.DataFrame, name: str, value: bool) -> np.ndarray:
    """Where the flag column ``name`` is ``value``; None/NaN (untested) or no column is neither."""
    if name not in rows.columns:
        return np.zeros(len(rows), dtype=bool)
    return np.array([bool(pd.notna(v)) and bool(v) == value for v in rows[name]], dtype=bool)


def _checked(table) -> pd.DataFrame:
    if table is None or len(table) == 0:
        raise ValueError("no estimates to draw")
    missing = [c for c in REQUIRED if c not in table.columns]
    if missing:
        raise ValueError(f"the estimate table lacks the columns {missing}")
    return table


def _points(array, name: str, n: int | None = None) -> np.ndarray | None:
    """An optional (n, 2) track as floats (None stays None)."""
    if array is None:
        return None
    points = np.asarray(array, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or (n is not None and len(points) != n):
        raise ValueError(f"{name} must be an array of shape (n, 2){'' if n is None else f' with n = {n}'}, "
                         f"got shape {points.shape}")
    return points


def _solver_parts(table: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Solver name -> its rows in time order (``at_s``, then ``window``), solvers in table order."""
    names = table["solver"].astype(str)
    return {name: table[names == name].sort_values(["at_s", "window"], kind="stable")
            for name in pd.unique(names)}


def _truth_rows(table: pd.DataFrame, columns) -> pd.DataFrame:
    """One row per window time with a finite value in one of the truth ``columns``, in time order."""
    present = [c for c in columns if c in table.columns]
    if not present:
        return table.iloc[0:0]
    rows = table[table[present].apply(pd.to_numeric, errors="coerce").notna().any(axis=1)]
    return rows.drop_duplicates("at_s").sort_values("at_s", kind="stable")


# -- units and angles -----------------------------------------------------------------------------
def _length_unit(extent_m: float) -> tuple[float, str]:
    """(factor from metres, unit): km when ``extent_m`` exceeds ``KM_EXTENT_M``."""
    return (1e-3, "km") if np.isfinite(extent_m) and extent_m > KM_EXTENT_M else (1.0, "m")


def _extent(*arrays) -> float:
    """The larger of the east and north spans of the finite points of the (n, 2) ``arrays``."""
    points = [a[np.isfinite(a).all(axis=1)] for a in arrays if a is not None and len(a)]
    points = np.concatenate(points) if points else np.empty((0, 2))
    return float(np.max(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0


def unwrapped(values: list) -> list:
    """Angle arrays (deg) as drawn: each value within 180 deg of the median of all of them (the
    median taken about their circular mean, so 359 and 1 are 2 deg apart, drawn -1 and 1); NaN
    stays NaN; an array of None stays None."""
    arrays = [None if v is None else np.asarray(v, dtype=float) for v in values]
    finite = [a[np.isfinite(a)] for a in arrays if a is not None]
    finite = np.concatenate(finite) if finite else np.empty(0)
    if not finite.size:
        return arrays
    rad = np.radians(finite)
    mean = float(np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean())))
    center = round(float(np.median(wrap_deg(finite - mean))) + mean, 6) % 360.0
    return [None if a is None else center + wrap_deg(a - center) for a in arrays]


def _style(i: int) -> tuple[str, object, str]:
    """(colour, line style, marker) of solver ``i``."""
    ls, marker = SOLVER_STYLES[i % len(SOLVER_STYLES)]
    return MODE_COLORS[i % len(MODE_COLORS)], ls, marker


def _label(solver: str, failed: int) -> str:
    return plain(solver) + (f" ({failed} failed)" if failed else "")


def _no_data(ax) -> None:
    ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")


# -- the plan view --------------------------------------------------------------------------------
def ellipse_axes(cov_ee: float, cov_en: float, cov_nn: float) -> tuple[float, float, float] | None:
    """(width, height, angle in deg counterclockwise from east) of the 95 % ellipse of an
    east/north position covariance (m^2); width along the major axis; None if not finite."""
    cov = np.array([[cov_ee, cov_en], [cov_en, cov_nn]], dtype=float)
    if not np.isfinite(cov).all():
        return None
    lam, vec = np.linalg.eigh(cov)
    minor, major = 2.0 * ELLIPSE_SCALE * np.sqrt(np.clip(lam, 0.0, None))
    return float(major), float(minor), float(np.degrees(np.arctan2(vec[1, 1], vec[0, 1])))


def _ellipses(ax, rows: pd.DataFrame, solver: str, color: str, ok: np.ndarray, scale: float) -> int:
    """The 95 % ellipse of every window with a finite position and covariance; returns how many."""
    east, north = _column(rows, "east_m"), _column(rows, "north_m")
    covs = zip(_column(rows, "cov_ee_m2"), _column(rows, "cov_en_m2"), _column(rows, "cov_nn_m2"))
    drawn = 0
    for k, cov in enumerate(covs):
        axes = ellipse_axes(*cov)
        if axes is None or not (np.isfinite(east[k]) and np.isfinite(north[k])):
            continue
        width, height, angle = axes
        ax.add_patch(Ellipse((east[k] * scale, north[k] * scale), width * scale, height * scale, angle=angle,
                             fill=False, ec=color if ok[k] else FAILED_COLOR, ls="-" if ok[k] else ":", lw=0.9,
                             alpha=0.8, gid=f"ellipse:{solver}", label=f"_ellipse: {solver}"))
        drawn += 1
    return drawn


def _observer(ax, observer: np.ndarray, times, at_s: np.ndarray, scale: float) -> None:
    """The observer's track, a triangle at its end along its last leg, dots at the window times."""
    track = observer[np.isfinite(observer).all(axis=1)] * scale
    if not len(track):
        return
    ax.plot(track[:, 0], track[:, 1], color="0.5", lw=1.5, label="observer track", gid="observer")
    steps = np.flatnonzero(np.any(track != track[-1], axis=1))
    marker = "o"
    if steps.size:
        dx, dy = track[-1] - track[steps[-1]]
        marker = (3, 0, float(np.degrees(np.arctan2(dy, dx))) - 90.0)  # the triangle's tip along the last leg
    ax.plot(track[-1:, 0], track[-1:, 1], ls="none", marker=marker, ms=9, color="0.4",
            label="observer at the end", gid="observer-end")
    if times is not None:
        ok = np.isfinite(times) & np.isfinite(observer).all(axis=1)
        at = np.unique(at_s[np.isfinite(at_s)])
        if ok.sum() >= 1 and at.size:
            order = np.argsort(times[ok])
            t, points = times[ok][order], observer[ok][order]
            at = at[(at >= t[0]) & (at <= t[-1])]
            east, north = np.interp(at, t, points[:, 0]) * scale, np.interp(at, t, points[:, 1]) * scale
            ax.plot(east, north, ls="none", marker=".", ms=5, color="0.5", label="observer at the window times",
                    gid="observer-at-windows")


def _truth_plan(ax, table: pd.DataFrame, truth: np.ndarray | None, scale: float) -> None:
    """The true contact track (``truth_m``, else through the truth at the windows), its window points."""
    rows = _truth_rows(table, ("true_east_m", "true_north_m"))
    east, north = _column(rows, "true_east_m") * scale, _column(rows, "true_north_m") * scale
    if truth is not None:
        ax.plot(truth[:, 0] * scale, truth[:, 1] * scale, "k--", lw=1.2, label="true contact track", gid="truth")
    elif len(rows):
        ax.plot(east, north, "k--", lw=1.2, marker="." if len(rows) < 2 else "", label="true contact track",
                gid="truth")
    if len(rows):
        ax.plot(east, north, ls="none", marker="+", ms=7, color="k", label="true position at the window times",
                gid="truth-at-windows")


def _plan(ax, table: pd.DataFrame, parts: dict, observer, truth, times) -> None:
    estimates = table[["east_m", "north_m"]].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=float)
    true_at = np.column_stack([_column(table, "true_east_m"), _column(table, "true_north_m")])
    scale, unit = _length_unit(_extent(estimates, observer, truth, true_at))
    if observer is not None:
        _observer(ax, observer, times, _column(table, "at_s"), scale)
    _truth_plan(ax, table, truth, scale)
    ellipses = 0
    for i, (solver, rows) in enumerate(parts.items()):
        color, ls, marker = _style(i)
        east, north = _column(rows, "east_m") * scale, _column(rows, "north_m") * scale
        ok = _is(rows, "success", True)
        ax.plot(east[ok], north[ok], color=color, ls=ls, marker=marker, ms=5, lw=1.2,
                label=_label(solver, int((~ok).sum())), gid=f"estimate:{solver}")
        if (~ok).any():
            ax.plot(east[~ok], north[~ok], ls="none", marker=marker, ms=6, mfc="none", mec=FAILED_COLOR, mew=1.2,
                    label=FAILED_LABEL, gid=f"failed:{solver}")
        ellipses += _ellipses(ax, rows, solver, color, ok, scale)
        bad = _is(rows, "consistent", False)
        if bad.any():
            ax.plot(east[bad], north[bad], label=INCONSISTENT_LABEL, gid="inconsistent", **INCONSISTENT_STYLE)
    if ellipses:
        ax.plot([], [], color="0.3", lw=0.9, label=f"{100 * ELLIPSE_LEVEL:g} % position ellipse "
                f"(chi-square 2 dof, scale {ELLIPSE_SCALE:.4f}; failed: dotted)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"east ({unit})")
    ax.set_ylabel(f"north ({unit})")
    ax.set_title("plan view", fontsize=9)
    ax.grid(True, alpha=0.4)


# -- the time panels ------------------------------------------------------------------------------
def _quantity(ax, quantity: tuple, parts: dict, truth_rows: pd.DataFrame, time_scale: float) -> None:
    """One time panel: per solver the estimate with its +-1.96 std bars, failed and inconsistent
    windows marked; the truth as a black line when the table has its column."""
    name, column, std_column, true_column, label, angle = quantity
    values = [_column(rows, column) for rows in parts.values()]
    truth = _column(truth_rows, true_column) if true_column in truth_rows.columns else None
    if angle:
        *values, truth = unwrapped([*values, truth])
    scale = 1.0
    if name == "range":
        largest = max([np.nanmax(np.abs(v), initial=0.0) for v in [*values, truth] if v is not None])
        scale, unit = _length_unit(largest)
        label = f"range ({unit})"
    drawn = 0
    for i, ((solver, rows), y) in enumerate(zip(parts.items(), values)):
        color, ls, marker = _style(i)
        t, y = _column(rows, "at_s") / time_scale, y * scale
        spread = BAND_Z * _column(rows, std_column) * scale
        ok = _is(rows, "success", True)
        ax.plot(t[ok], y[ok], color=color, ls=ls, marker=marker, ms=4, lw=1.2,
                label=_label(solver, int((~ok).sum())), gid=f"{name}:{solver}")
        bars = ok & np.isfinite(t) & np.isfinite(y) & np.isfinite(spread)
        if bars.any():
            ax.errorbar(t[bars], y[bars], yerr=spread[bars], fmt="none", ecolor=color, elinewidth=0.9, capsize=2,
                        alpha=0.7, label=f"+-{BAND_Z:g} std (95 %)")
        if (~ok).any():
            ax.plot(t[~ok], y[~ok], ls="none", marker=marker, ms=5, mfc="none", mec=FAILED_COLOR, mew=1.2,
                    label=FAILED_LABEL, gid=f"failed:{solver}")
        bad = _is(rows, "consistent", False)
        if bad.any():
            ax.plot(t[bad], y[bad], label=INCONSISTENT_LABEL, gid="inconsistent", **INCONSISTENT_STYLE)
        drawn += int(np.isfinite(y).sum())
    if truth is not None and np.isfinite(truth).any():
        ax.plot(_column(truth_rows, "at_s") / time_scale, truth * scale, "k-", lw=1.2, label="truth", gid="truth",
                zorder=1.5, marker="." if len(truth_rows) < 2 else "")  # below the estimates; a point for one window
        drawn += 1
    ax.set_ylabel(label, fontsize=8)
    ax.grid(True, alpha=0.4)
    if not drawn:
        _no_data(ax)


def _time_panels(fig, grid, table: pd.DataFrame, parts: dict) -> list:
    at_s = _column(table, "at_s")
    span = float(np.nanmax(at_s) - np.nanmin(at_s)) if np.isfinite(at_s).any() else 0.0
    time_scale, unit = (60.0, "min") if span > MINUTES_SPAN_S else (1.0, "s")
    truth_rows = _truth_rows(table, [q[3] for q in QUANTITIES])
    axes = []
    for r, quantity in enumerate(QUANTITIES):
        ax = fig.add_subplot(grid[r, 1], sharex=axes[0] if axes else None)
        _quantity(ax, quantity, parts, truth_rows, time_scale)
        if r < len(QUANTITIES) - 1:
            ax.tick_params(labelbottom=False)
        axes.append(ax)
    axes[-1].set_xlabel(f"recording time of the state at_s ({unit})")
    return axes


# -- the figure -----------------------------------------------------------------------------------
def _title(table: pd.DataFrame, parts: dict, title: str | None) -> str:
    n = int(table["window"].nunique())
    text = title if title is not None else (f"Estimated track ({n} window{'s' if n != 1 else ''}, "
                                            f"solver{'s' if len(parts) != 1 else ''} {', '.join(parts)})")
    if not _is(table, "success", True).any():
        text += " (no successful window)"
    return wrapped(plain(text), 110)


def _legend(fig, axes) -> None:
    """One legend below the axes, one entry per label (the first handle of each)."""
    entries: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    if entries:
        fig.legend(list(entries.values()), list(entries), loc="outside lower center", ncols=min(3, len(entries)),
                   fontsize=7, frameon=False)


def track_figure(table: pd.DataFrame, observer_m=None, truth_m=None, times_s=None, title: str | None = None
                 ) -> Figure:
    """The estimated track of ``table`` (one row per solver and window: the columns of ``ctma
    estimate``, module docstring) over the observer's track ``observer_m`` (n, 2; east, north in
    m), the contact's true track ``truth_m`` (n, 2) and their times ``times_s`` (n,), each optional.
    Five axes: the plan view, then range, bearing, speed and course against time. ``title``: the
    figure's title (default "Estimated track (N windows, solvers ...)"); " (no successful
    window)" is added when every window failed. Raises ValueError on an empty table or one
    without the columns ``REQUIRED``."""
    table = _checked(table)
    times = None if times_s is None else np.asarray(times_s, dtype=float).ravel()
    n = None if times is None else len(times)
    observer, truth = _points(observer_m, "observer_m", n), _points(truth_m, "truth_m", n)
    parts = _solver_parts(table)
    fig = Figure(figsize=TRACK_FIGSIZE, dpi=DPI, layout="constrained")
    grid = fig.add_gridspec(len(QUANTITIES), 2, width_ratios=(1.15, 1.0))
    plan = fig.add_subplot(grid[:, 0])
    _plan(plan, table, parts, observer, truth, times)
    axes = _time_panels(fig, grid, table, parts)
    _legend(fig, [plan, *axes])
    fig.suptitle(_title(table, parts, title), fontsize=10)
    return fig


def save_track_figure(table: pd.DataFrame, path, **kwargs) -> Path:
    """Draw :func:`track_figure` (``kwargs`` passed on) and write it to ``path`` as a PNG at
    ``DPI``, creating its folder; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    track_figure(table, **kwargs).savefig(path, format="png", dpi=DPI)
    return path
