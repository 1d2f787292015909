"""Figures of the paper's section 7, one function per figure: results in, Figure out.

Every function takes a campaign :class:`xarray.Dataset` (the ``results.nc`` written by
:mod:`bearingsonly.montecarlo`) or a mapping of scenario name to such a dataset, and
returns a :class:`matplotlib.figure.Figure`. Nothing is computed here beyond selecting
cases and reducing arrays over runs (means, root-mean-squares, cumulative sums); the
bound variables shown come from the dataset: plotting stays thin.

Dataset layout read here (dims ``case, run, step, state, xy``)::

    strategy, filter (case)             coordinates: the case's strategy and filter names
    time_s (step)                       coordinate: step times (s)
    truth, estimate (case, run, step, state)   [x, y, vx, vy] (km, km/s)
    observer (case, run, step, xy)      observer positions (km)
    bearings (case, run, step)          measured bearings (rad, clockwise from north)
    information (case, run, step)       information (19) of the leg ending at each step
    rmse, pcrlb (case, step)            position RMSE (33) and its PCRLB (km)
    pcrlb_x, pcrlb_y (case, step)       per-axis PCRLB (km), for the X/Y error figures

Colours are the same for the same strategy, filter or scenario in every figure
(:data:`STRATEGY_COLOURS` follows the paper: green optimal, orange random, purple fixed).
The PCRLB of a case is drawn dashed in the case's colour.

Figures and their paper counterparts:

* :func:`plot_trajectories` — figures 2, 4, 5, 6, 8, 9, 10;
* :func:`plot_xy_error` — figures 3, 7, 11;
* :func:`plot_fisher_information` — figure 12;
* :func:`plot_strategy_trajectories` — figure 13;
* :func:`plot_rmse` — figures 14 (``by="strategy"``) and 15 (``by="filter"``);
* :func:`plot_bound_ratio` and :func:`plot_nees` — beyond the paper: each filter's
  RMSE against the PCRLB (as a ratio) and its NEES with the 95 % χ² band.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")  # files only, never a window: reports are written headless

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from bearingsonly.config import Scenario
from bearingsonly.metrics import axis_rmse, nees_band, position_rmse, rms_bound
from bearingsonly.threats import potential_grid

__all__ = [
    "BEARING_COLOUR",
    "ESTIMATE_COLOUR",
    "FILTER_COLOURS",
    "KEEPOUT_COLOUR",
    "SCENARIO_COLOURS",
    "STRATEGY_COLOURS",
    "TRUTH_COLOUR",
    "case_index",
    "case_label",
    "cases_by",
    "information_label",
    "plot_bound_ratio",
    "plot_fisher_information",
    "plot_nees",
    "plot_planning_limit",
    "plot_rmse",
    "plot_strategy_trajectories",
    "plot_targets",
    "plot_tradeoff",
    "plot_trajectories",
    "plot_xy_error",
    "primary_case",
    "target_names",
    "target_view",
]

#: Observer path / RMSE colour of each strategy (paper figure 13: green optimal,
#: orange random, purple fixed).
STRATEGY_COLOURS: dict[str, str] = {
    "mdp": "#2ca02c",
    "random": "#ff7f0e",
    "fixed": "#9467bd",
    "greedy": "#17becf",
    "dopt": "#bcbd22",
    "perpendicular": "#e377c2",
    "oracle": "#000000",
}

#: RMSE colour of each filter (figure 15).
FILTER_COLOURS: dict[str, str] = {
    "ckf": "#1f77b4",
    "ukf": "#e377c2",
    "ekf": "#8c564b",
    "gsckf": "#d62728",
    "pf": "#2ca02c",
}

#: Line colour of each built-in scenario in the cross-scenario figures (3, 7, 11, 12);
#: chosen apart from the strategy colours.
SCENARIO_COLOURS: dict[str, str] = {
    "scenario1": "#1f77b4",
    "scenario2": "#d62728",
    "scenario3": "#17becf",
    "scenario4": "#8c564b",
    "scenario4b": "#e377c2",
    "scenario5": "#7f7f7f",
    "scenario6": "#bcbd22",
}

#: True target path (the paper draws the target in red).
TRUTH_COLOUR = "#d62728"
#: Filter estimate of the target path.
ESTIMATE_COLOUR = "#000000"
#: Bearing lines (the paper's blue "direction vectors of bearings").
BEARING_COLOUR = "#1f77b4"
#: Keep-out discs.
KEEPOUT_COLOUR = "#555555"
#: The mission's final waypoint.
GOAL_COLOUR = "#e6ab02"

# Fallback colours for names missing from the tables above (custom scenarios, strategies).
_FALLBACK = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd")

_FIGSIZE_MAP = (7.5, 6.5)
_FIGSIZE_TIME = (7.5, 4.8)


# --------------------------------------------------------------------------- selection


def _colour(table: Mapping[str, str], name: str, k: int = 0) -> str:
    return table.get(name, _FALLBACK[k % len(_FALLBACK)])


def _names(ds: xr.Dataset, coord: str) -> list[str]:
    return [str(v) for v in np.atleast_1d(ds[coord].values)]


def case_label(ds: xr.Dataset, case: int) -> str:
    """``"mdp × ckf"``: the strategy and filter of case ``case``."""
    return f"{_names(ds, 'strategy')[case]} × {_names(ds, 'filter')[case]}"


def case_index(ds: xr.Dataset, strategy: str, filter: str) -> int | None:
    """Index of the case flying ``strategy`` with ``filter``, or None if absent."""
    for k, (s, f) in enumerate(zip(_names(ds, "strategy"), _names(ds, "filter"), strict=True)):
        if s == strategy and f == filter:
            return k
    return None


def target_names(ds: xr.Dataset) -> list[str]:
    """The targets' names: the ``target`` coordinate, or ``["target"]`` for a
    single-target file (which has no ``target`` dimension)."""
    return _names(ds, "target") if "target" in ds.dims else ["target"]


def target_view(ds: xr.Dataset, target: int) -> xr.Dataset:
    """The results of target ``target`` alone, in the single-target layout.

    ``ds.isel(target=target)`` with the attributes ``target_motion`` (that target's) and
    ``target_name``; a single-target file is returned as it is (for ``target = 0``).
    Every figure of one target (RMSE, NEES, information) draws such a view.
    """
    if "target" not in ds.dims:
        if target != 0:
            raise IndexError(f"target index {target} out of range (1 target)")
        return ds
    view = ds.isel(target=target)
    motions = str(ds.attrs.get("target_motion", "")).split(",")
    view.attrs = {**ds.attrs, "target_name": target_names(ds)[target],
                  "target_motion": motions[target] if target < len(motions) else ""}
    return view


def _by_target(ds: xr.Dataset, name: str, axis: int) -> np.ndarray:
    """``ds[name]`` as an array with a target axis at ``axis`` (length 1 for one target)."""
    a = np.asarray(ds[name].values)
    return a if "target" in ds[name].dims else np.expand_dims(a, axis)


def primary_case(ds: xr.Dataset) -> int:
    """The case a per-scenario figure shows: ``mdp × ckf`` if present, else case 0."""
    k = case_index(ds, "mdp", "ckf")
    return 0 if k is None else k


def _minutes(ds: xr.Dataset) -> np.ndarray:
    return np.asarray(ds["time_s"].values, dtype=float) / 60.0


def _axis_rmse(ds: xr.Dataset, case: int, axis: int) -> np.ndarray:
    """Root-mean-square over runs of the ``axis`` (0 = x, 1 = y) position error (km)."""
    order = ("run", "step", "state")
    truth = ds["truth"].isel(case=case).transpose(*order).values
    estimate = ds["estimate"].isel(case=case).transpose(*order).values
    return axis_rmse(truth, estimate, axis=0)[:, axis]


def _axis_bound(ds: xr.Dataset, case: int, axis: int) -> np.ndarray:
    """Per-axis bound over the runs of ``ds`` (``pcrlb_axis_run``), so that a run subset
    (``ds.isel(run=...)``) draws its own bound beside its own RMSE; the stored all-run
    ``pcrlb_x``/``pcrlb_y`` only for files without the per-run bounds."""
    if "pcrlb_axis_run" in ds:
        per_run = ds["pcrlb_axis_run"].isel(case=case).transpose("run", "step", "xy").values
        return rms_bound(np.asarray(per_run, dtype=float)[..., axis], axis=0)
    name = ("pcrlb_x", "pcrlb_y")[axis]
    if name not in ds:
        raise KeyError(
            f"dataset has no {name!r}: add the per-axis PCRLB first "
            "(bearingsonly.report.with_axis_bounds)"
        )
    return np.asarray(ds[name].isel(case=case).values, dtype=float)


def _rmse_and_bound(ds: xr.Dataset, case: int) -> tuple[np.ndarray, np.ndarray]:
    """Position RMSE (33) and RMS bound of ``case`` over the runs of ``ds`` (km, ``(K+1,)``).

    From the per-run variables, so that a run subset draws its own curves; the stored
    all-run ``rmse``/``pcrlb`` only for files without them.
    """
    if "estimate" not in ds or "pcrlb_run" not in ds:
        return (np.asarray(ds["rmse"].isel(case=case).values, dtype=float),
                np.asarray(ds["pcrlb"].isel(case=case).values, dtype=float))
    order = ("run", "step", "state")
    truth = ds["truth"].isel(case=case).transpose(*order).values
    estimate = ds["estimate"].isel(case=case).transpose(*order).values
    bound = ds["pcrlb_run"].isel(case=case).transpose("run", "step").values
    return position_rmse(truth, estimate), rms_bound(np.asarray(bound, dtype=float))


def _title(ds: xr.Dataset, what: str) -> str:
    """``"<scenario>: <what>"``, with the target's name for one target of several."""
    name = ds.attrs.get("target_name")
    where = str(ds.attrs.get("scenario", ""))
    return f"{where}, target {name}: {what}" if name else f"{where}: {what}"


def _positive(y: np.ndarray) -> np.ndarray:
    """Zeros (e.g. an exact static truth at step 0) hidden on a log axis."""
    y = np.asarray(y, dtype=float)
    return np.where(y > 0.0, y, np.nan)


# --------------------------------------------------------------------------- map layers


def _extent(points: Sequence[np.ndarray], margin: float = 0.06) -> tuple[tuple, tuple]:
    xy = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in points])
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = margin * max(float(np.max(hi - lo)), 1.0)
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def _threat_points(scenario: Scenario) -> np.ndarray:
    field = scenario.threat_field()
    r = field.keepout[:, None]
    # Centre and the four extreme points of each keep-out circle, so the discs fit.
    offsets = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=float)
    points = (field.centres[:, None, :] + r[:, :, None] * offsets[None]).reshape(-1, 2)
    goal = scenario.goal()
    if goal is not None:  # the final waypoint and its radius fit too
        points = np.vstack([points, goal + scenario.goal_radius_km() * offsets])
    return points


def _arrival_step(observer: np.ndarray, scenario: Scenario) -> int | None:
    """First step (at or before the deadline) inside the goal radius, or None."""
    goal = scenario.goal()
    if goal is None:
        return None
    last = round(scenario.arrive_by_s() / scenario.dt_s)
    inside = np.hypot(*(observer[: last + 1] - goal).T) <= scenario.goal_radius_km()
    return int(np.argmax(inside)) if inside.any() else None


def _draw_goal(ax: plt.Axes, scenario: Scenario, paths: Sequence[np.ndarray],
               colours: Sequence[str]) -> list[Line2D]:
    """The final waypoint (★ and its radius) and each path's arrival (●); legend handles."""
    goal = scenario.goal()
    if goal is None:
        return []
    ax.add_patch(Circle(goal, scenario.goal_radius_km(), fill=False, edgecolor=GOAL_COLOUR,
                        lw=1.4, zorder=4))
    ax.plot(*goal, marker="*", color=GOAL_COLOUR, ms=13, ls="none", zorder=8)
    handles = [Line2D([], [], marker="*", color=GOAL_COLOUR, ms=11, ls="none",
                      label=f"goal (radius {scenario.goal_radius_km():g} km, by "
                            f"{scenario.arrive_by_s():g} s)")]
    arrived = False
    for path, colour in zip(paths, colours, strict=True):
        k = _arrival_step(path, scenario)
        if k is not None:
            arrived = True
            ax.plot(*path[k], marker="o", color=colour, mec="black", ms=6, ls="none", zorder=9)
    if arrived:
        handles.append(Line2D([], [], marker="o", color="white", mec="black", ms=6, ls="none",
                              label="arrival (first step inside the goal radius)"))
    return handles


def _draw_threats(fig: Figure, ax: plt.Axes, scenario: Scenario) -> list[Line2D]:
    """Potential contours (20)-(22) and keep-out discs; returns legend handles."""
    field = scenario.threat_field()
    if field.n_threats == 0:
        return []
    X, Y, V = potential_grid(field, ax.get_xlim(), ax.get_ylim(), n=300)
    # Contours at V = 2/d_lim, 4/d_lim, 8/d_lim: for an isolated threat, circles at d_lim/2,
    # d_lim/4, d_lim/8 (10, 5, 2.5 km by default). The cut-off d = d_lim itself is a jump
    # of V from 0 to 1/d_lim, which a sampled contour draws as a staircase: it is drawn
    # exactly, as a dotted circle per threat.
    base = 1.0 / float(np.max(field.d_lim))
    levels = base * np.array([2.0, 4.0, 8.0])
    # Greys: the potential is background, and no strategy, filter or target uses grey.
    colours = [str(matplotlib.colors.to_hex(plt.get_cmap("Greys")(v)))
               for v in np.linspace(0.45, 0.9, len(levels))]
    cs = ax.contour(X, Y, V, levels=levels, colors=colours, linewidths=0.9, zorder=1)
    ax.clabel(cs, fmt="%.3g", fontsize=6)
    cbar = fig.colorbar(cs, ax=ax, shrink=0.8, pad=0.02)
    cbar.set_label("threat potential V (km⁻¹)")
    for centre, d_lim in zip(field.centres, field.d_lim, strict=True):
        ax.add_patch(Circle(centre, d_lim, fill=False, ls=":", lw=0.9, edgecolor=colours[0],
                            zorder=1))
    for centre, r in zip(field.centres, field.keepout, strict=True):
        ax.plot(*centre, marker="x", color=KEEPOUT_COLOUR, ms=6, zorder=3)
        if r > 0:
            ax.add_patch(
                Circle(centre, r, facecolor=KEEPOUT_COLOUR, edgecolor="black", alpha=0.35,
                       lw=0.8, zorder=2)
            )
    handles = [Line2D([], [], color=colours[1], lw=0.9, label="threat potential V contours"),
               Line2D([], [], color=colours[0], lw=0.9, ls=":",
                      label="cut-off d_lim (V = 0 beyond)"),
               Line2D([], [], marker="x", color=KEEPOUT_COLOUR, ls="none", label="threat")]
    if np.any(field.keepout > 0):
        handles.append(
            Line2D([], [], marker="o", ms=10, color=KEEPOUT_COLOUR, alpha=0.35, ls="none",
                   label="keep-out radius")
        )
    return handles


def _map_axes(ax: plt.Axes, xlim: tuple, ylim: tuple) -> None:
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x, east (km)")
    ax.set_ylabel("y, north (km)")
    ax.grid(True, lw=0.3, alpha=0.5)


# --------------------------------------------------------------------------- figures


def plot_trajectories(
    ds: xr.Dataset,
    scenario: Scenario,
    case: int | None = None,
    runs: Sequence[int] = (0,),
    bearing_lines: int = 8,
    title: str | None = None,
) -> Figure:
    """Observer and target paths over the threat potential (paper figures 2, 4-6, 8-10).

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results (module notes).
    scenario : Scenario
        For the threat layout: contours of V (20)-(22) and keep-out circles.
    case : int, optional
        Case to draw; default :func:`primary_case` (``mdp × ckf``).
    runs : sequence of int
        Monte Carlo runs whose observer path, truth and estimate are drawn.
    bearing_lines : int
        Number of bearing lines, evenly spread over the mission, drawn for the first run
        from the observer along the measured bearing θ (clockwise from north, direction
        ``(sin θ, cos θ)``) out to the true range at that step.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    case = primary_case(ds) if case is None else case
    runs = list(runs)
    sel = ds.isel(case=case, run=runs)
    obs = np.asarray(sel["observer"].values)  # (R, K+1, 2)
    truth = _by_target(sel, "truth", 1)[..., :2]  # (R, T, K+1, 2)
    est = _by_target(sel, "estimate", 1)[..., :2]
    bearings = _by_target(sel, "bearings", 1)  # (R, T, K+1)
    names = target_names(ds)
    strategy = _names(ds, "strategy")[case]
    colour = _colour(STRATEGY_COLOURS, strategy)

    fig, ax = plt.subplots(figsize=_FIGSIZE_MAP, layout="constrained")
    xlim, ylim = _extent([obs, truth, est, _threat_points(scenario)])
    _map_axes(ax, xlim, ylim)
    handles = _draw_threats(fig, ax, scenario)

    if bearing_lines > 0:
        for t in range(truth.shape[1]):  # every target's bearings, run 0
            theta = bearings[0, t]
            steps = np.flatnonzero(np.isfinite(theta))
            pick = steps[np.unique(
                np.linspace(0, len(steps) - 1, bearing_lines).round().astype(int))]
            rng_km = np.hypot(*(truth[0, t, pick] - obs[0, pick]).T)
            ends = obs[0, pick] + rng_km[:, None] * np.stack(
                [np.sin(theta[pick]), np.cos(theta[pick])], axis=-1
            )
            for p, q in zip(obs[0, pick], ends, strict=True):
                ax.plot([p[0], q[0]], [p[1], q[1]], color=BEARING_COLOUR, lw=0.7, alpha=0.6,
                        zorder=3)
        handles.append(Line2D([], [], color=BEARING_COLOUR, lw=0.7, alpha=0.6,
                              label="measured bearings"))

    for r in range(len(runs)):
        for t in range(truth.shape[1]):
            ax.plot(*est[r, t].T, color=ESTIMATE_COLOUR, lw=0.8, ls="--", zorder=4)
            ax.plot(*truth[r, t].T, color=TRUTH_COLOUR, lw=1.6, zorder=5)
        ax.plot(*obs[r].T, color=colour, lw=1.8, zorder=6)
    ax.plot(*obs[0, 0], marker="^", color=colour, ms=8, ls="none", zorder=7)
    for t in range(truth.shape[1]):
        ax.plot(*truth[0, t, 0], marker="o", mfc="none", color=TRUTH_COLOUR, ms=8, zorder=7)
        ax.plot(*truth[0, t, -1], marker="o", color=TRUTH_COLOUR, ms=5, zorder=7)
        if len(names) > 1:
            ax.annotate(names[t], truth[0, t, -1], textcoords="offset points",
                        xytext=(6, 6), fontsize=8, color=TRUTH_COLOUR, zorder=8)
    runs_txt = f"run {runs[0]}" if len(runs) == 1 else f"{len(runs)} runs"
    handles = [
        Line2D([], [], color=colour, lw=1.8, marker="^",
               label=f"observer ({strategy}, {runs_txt})"),
        Line2D([], [], color=TRUTH_COLOUR, lw=1.6, marker="o", mfc="none",
               label="target truth (○ start, ● end)"),
        Line2D([], [], color=ESTIMATE_COLOUR, lw=0.8, ls="--",
               label=f"target estimate ({_names(ds, 'filter')[case]})"),
        *_draw_goal(ax, scenario, list(obs), [colour] * len(runs)),
        *handles,
    ]
    ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.85)
    ax.set_title(title or f"{scenario.name}: trajectories, {case_label(ds, case)}")
    return fig


def plot_xy_error(
    datasets: Mapping[str, xr.Dataset], case: Mapping[str, int] | None = None
) -> Figure:
    """X and Y position RMSE against time for several scenarios (figures 3, 7, 11).

    Parameters
    ----------
    datasets : mapping of str to xarray.Dataset
        Scenario name -> campaign results; each needs ``pcrlb_x`` and ``pcrlb_y``.
    case : mapping of str to int, optional
        Case per scenario; default :func:`primary_case` of each.

    Returns
    -------
    matplotlib.figure.Figure
        Two panels (x, y), log scale; RMSE solid, PCRLB dashed, one colour per scenario.
    """
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 7.5), layout="constrained")
    for k, (name, ds) in enumerate(datasets.items()):
        c = primary_case(ds) if case is None or name not in case else case[name]
        colour = _colour(SCENARIO_COLOURS, name, k)
        t = _minutes(ds)
        for axis, ax in enumerate(axes):
            ax.plot(t, _positive(_axis_rmse(ds, c, axis)), color=colour, lw=1.6,
                    label=f"{name} RMSE ({case_label(ds, c)})")
            ax.plot(t, _positive(_axis_bound(ds, c, axis)), color=colour, lw=1.0, ls="--",
                    label=f"{name} PCRLB")
    for axis, ax in enumerate(axes):
        label = "xy"[axis]
        ax.set_yscale("log")
        ax.set_ylabel(f"{label.upper()} error RMSE (km)")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
        ax.legend(fontsize=8, ncol=2)
        ax.set_title(f"{label.upper()} position error (solid RMSE, dashed PCRLB)", fontsize=10)
        ax.set_xlabel("time (min)")
    return fig


def plot_fisher_information(datasets: Mapping[str, xr.Dataset]) -> Figure:
    """Accumulated Fisher information (19) against time, mean over runs (figure 12).

    Parameters
    ----------
    datasets : mapping of str to xarray.Dataset
        Scenario name -> campaign results; the :func:`primary_case` of each is drawn.

    Returns
    -------
    matplotlib.figure.Figure
        Log y: the scenarios span orders of magnitude (the paper notes the same).
    """
    fig, ax = plt.subplots(figsize=_FIGSIZE_TIME, layout="constrained")
    for k, (name, ds) in enumerate(datasets.items()):
        c = primary_case(ds)
        info = ds["information"].isel(case=c).fillna(0.0)  # step 0 has no leg
        acc = info.cumsum("step").mean("run").values
        ax.plot(_minutes(ds), _positive(acc), color=_colour(SCENARIO_COLOURS, name, k), lw=1.6,
                label=f"{name} ({case_label(ds, c)})")
    ax.set_yscale("log")
    ax.set_xlabel("time (min)")
    ax.set_ylabel(f"accumulated {information_label(datasets)}")
    ax.set_title(f"{_information_name(datasets)} of the scenarios (mean over runs)")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    return fig


def _information_name(datasets: Mapping[str, xr.Dataset]) -> str:
    """A title's name of what the ``information`` variable holds (:func:`information_label`)."""
    names = {str(ds.attrs.get("reward_name", "information")) for ds in datasets.values()}
    if names == {"information"}:
        return "Fisher information"
    return "Log-det information gain" if names == {"logdet"} else "Information term"


def information_label(datasets: Mapping[str, xr.Dataset]) -> str:
    """What the ``information`` variable of these campaigns holds, with its unit.

    The stage reward's information term: (19) with ``[reward] name = "information"``
    (files written before ``reward_name`` existed), the log-det gain of the bearings
    (nats) with ``"logdet"``.
    """
    names = {str(ds.attrs.get("reward_name", "information")) for ds in datasets.values()}
    if names == {"information"}:
        return f"information (19) ({_reward_angle_unit(datasets)}⁻¹ km⁻²)"
    if names == {"logdet"}:
        return "log-det information gain (nats)"
    return "information term of each reward"


def _reward_angle_unit(datasets: Mapping[str, xr.Dataset]) -> str:
    units = {str(ds.attrs.get("reward_angle_unit", "deg")) for ds in datasets.values()}
    return units.pop() if len(units) == 1 else "angle unit"


def plot_strategy_trajectories(
    ds: xr.Dataset, scenario: Scenario, run: int = 0, filter: str | None = None
) -> Figure:
    """One run of every strategy on the same draws (figure 13).

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results with several strategies; the cases with ``filter`` are drawn
        (:func:`cases_by`). Run ``run`` of every case shares its truth, initial
        estimate and noise (seeded per run), so the paths differ only by the maneuvers.
    scenario : Scenario
        For the threat layout.
    run : int
    filter : str, optional
        Default: :func:`cases_by`'s.

    Returns
    -------
    matplotlib.figure.Figure
    """
    cases = cases_by(ds, "strategy", filter=filter)
    sel = ds.isel(run=run)
    obs = np.asarray(sel["observer"].values)[cases]
    truth = _by_target(sel, "truth", 1)[cases[0], ..., :2]  # (T, K+1, 2)
    names = target_names(ds)
    fig, ax = plt.subplots(figsize=_FIGSIZE_MAP, layout="constrained")
    xlim, ylim = _extent([obs, truth, _threat_points(scenario)])
    _map_axes(ax, xlim, ylim)
    handles = _draw_threats(fig, ax, scenario)
    for t, path in enumerate(truth):
        ax.plot(*path.T, color=TRUTH_COLOUR, lw=1.6, zorder=5)
        ax.plot(*path[0], marker="o", mfc="none", color=TRUTH_COLOUR, ms=8, zorder=7)
        if len(names) > 1:
            ax.annotate(names[t], path[-1], textcoords="offset points", xytext=(6, 6),
                        fontsize=8, color=TRUTH_COLOUR, zorder=8)
    own = [Line2D([], [], color=TRUTH_COLOUR, lw=1.6, marker="o", mfc="none",
                  label="target truth (○ start)")]
    for k, c in enumerate(cases):
        strategy = _names(ds, "strategy")[c]
        colour = _colour(STRATEGY_COLOURS, strategy, k)
        ax.plot(*obs[k].T, color=colour, lw=1.8, zorder=6)
        own.append(Line2D([], [], color=colour, lw=1.8, label=f"observer, {case_label(ds, c)}"))
    ax.plot(*obs[0, 0], marker="^", color="black", ms=8, ls="none", zorder=7)
    own.append(Line2D([], [], marker="^", color="black", ls="none", label="observer start"))
    own += _draw_goal(ax, scenario, list(obs), [
        _colour(STRATEGY_COLOURS, _names(ds, "strategy")[c], k) for k, c in enumerate(cases)])
    ax.legend(handles=own + handles, loc="best", fontsize=8, framealpha=0.85)
    ax.set_title(f"{scenario.name}: trajectories of the strategies (run {run})")
    return fig


def cases_by(
    ds: xr.Dataset, by: Literal["strategy", "filter"], *, filter: str | None = None,
    strategy: str | None = None,
) -> list[int]:
    """The cases a comparison figure draws: those varying ``by`` with the other name held.

    The held name is ``filter`` (``by = "strategy"``) or ``strategy`` (``by =
    "filter"``) if given; by default the one the most cases share, the
    :func:`primary_case`'s on a tie (``mdp`` × every filter, every strategy × ``ckf``
    in the built-in reproduction). Used by :func:`plot_rmse`,
    :func:`plot_strategy_trajectories` (``"strategy"``), :func:`plot_bound_ratio` and
    :func:`plot_nees` (``"filter"``), so every drawn case differs from the others in
    ``by`` alone (and in its colour).

    Raises
    ------
    ValueError
        When no case uses the held name given.
    """
    strategies, filters = _names(ds, "strategy"), _names(ds, "filter")
    if by == "strategy":
        key, given, names = "filter", filter, filters
    elif by == "filter":
        key, given, names = "strategy", strategy, strategies
    else:
        raise ValueError(f"by must be 'strategy' or 'filter' (got {by!r})")
    if given is None:
        # The name held by the most cases; on a tie, the main case's.
        main = names[primary_case(ds)]
        counts = {n: names.count(n) for n in dict.fromkeys([main, *names])}
        given = max(counts, key=counts.__getitem__)
    cases = [k for k, n in enumerate(names) if n == given]
    if not cases:
        raise ValueError(f"{key} {given!r}: no case of this campaign uses it "
                         f"(its {key}s: {', '.join(dict.fromkeys(names))})")
    return cases


def plot_rmse(
    ds: xr.Dataset,
    by: Literal["strategy", "filter"] = "strategy",
    *,
    filter: str | None = None,
    strategy: str | None = None,
) -> Figure:
    """Position RMSE (33) and PCRLB against time per case (figures 14 and 15).

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results.
    by : {"strategy", "filter"}
        ``"strategy"`` compares the strategies flown with ``filter`` (figure 14);
        ``"filter"`` compares the filters driving ``strategy`` (figure 15).
    filter, strategy : str, optional
        The name held fixed; default :func:`cases_by`'s.

    Returns
    -------
    matplotlib.figure.Figure
        Log y; RMSE solid, the case's PCRLB dashed in the same colour, both over the
        runs of ``ds`` (a run subset draws its own).

    Raises
    ------
    ValueError
        When no case uses the ``filter`` or ``strategy`` given.
    """
    cases = cases_by(ds, by, filter=filter, strategy=strategy)
    table = STRATEGY_COLOURS if by == "strategy" else FILTER_COLOURS
    names = _names(ds, by)
    t = _minutes(ds)
    fig, ax = plt.subplots(figsize=_FIGSIZE_TIME, layout="constrained")
    for k, c in enumerate(cases):
        colour = _colour(table, names[c], k)
        rmse, bound = _rmse_and_bound(ds, c)
        ax.plot(t, _positive(rmse), color=colour, lw=1.6, label=f"RMSE {case_label(ds, c)}")
        ax.plot(t, _positive(bound), color=colour, lw=1.0, ls="--",
                label=f"PCRLB {case_label(ds, c)}")
    ax.set_yscale("log")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("position RMSE (km)")
    runs = ds.sizes["run"]
    what = "maneuver strategies" if by == "strategy" else "filters"
    ax.set_title(_title(ds, f"position RMSE of the {what} ({runs} runs)"))
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8, ncol=2)
    return fig


def plot_bound_ratio(ds: xr.Dataset, strategy: str | None = None) -> Figure:
    """Position RMSE (33) over the PCRLB against time, one line per filter.

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results (``rmse``, ``pcrlb``).
    strategy : str, optional
        The strategy whose cases are drawn (default: :func:`cases_by`'s).

    Returns
    -------
    matplotlib.figure.Figure
        RMSE / PCRLB (1 = at the bound); the run count in the title (the ratio's
        sampling spread shrinks as one over its square root).
    """
    cases = cases_by(ds, "filter", strategy=strategy)
    filters = _names(ds, "filter")
    t = _minutes(ds)
    fig, ax = plt.subplots(figsize=_FIGSIZE_TIME, layout="constrained")
    for k, c in enumerate(cases):
        rmse, bound = _rmse_and_bound(ds, c)
        ratio = np.divide(rmse, bound, out=np.full_like(rmse, np.nan), where=bound > 0)
        ax.plot(t, _positive(ratio), color=_colour(FILTER_COLOURS, filters[c], k), lw=1.6,
                label=case_label(ds, c))
    ax.axhline(1.0, color="black", lw=0.8, ls="--", label="PCRLB")
    ax.set_yscale("log")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("position RMSE / PCRLB")
    ax.set_title(_title(ds, f"RMSE over the PCRLB per filter ({ds.sizes['run']} runs)"))
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    return fig


def plot_nees(ds: xr.Dataset, strategy: str | None = None, level: float = 0.95) -> Figure:
    """Run-averaged NEES against time per filter, with the χ² band of a consistent filter.

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results (``nees``); ``attrs["target_motion"]`` gives the state size
        (2 for a static target, else 4).
    strategy : str, optional
        As in :func:`plot_bound_ratio`.
    level : float
        Probability of the band (:func:`bearingsonly.metrics.nees_band`).

    Returns
    -------
    matplotlib.figure.Figure
        Log y; the pointwise band of one step shaded grey, the band that holds
        jointly over every step drawn dashed (``nees_band(…, steps=K)``: a consistent
        filter stays inside it at all ``K`` steps with probability ``level``; it
        leaves the pointwise one at about one step in twenty), the state size dotted.
    """
    cases = cases_by(ds, "filter", strategy=strategy)
    filters = _names(ds, "filter")
    motions = str(ds.attrs.get("target_motion", "")).split(",")
    n = 2 if all(m == "static" for m in motions) else 4
    runs = int(ds.sizes["run"])
    lo, hi = nees_band(runs, n, level)
    t = _minutes(ds)
    fig, ax = plt.subplots(figsize=_FIGSIZE_TIME, layout="constrained")
    ax.axhspan(lo, hi, color="#cccccc", alpha=0.6,
               label=f"{100 * level:g} % χ² band ({runs} runs, n = {n})")
    steps = int(ds.sizes["step"]) - 1
    for edge in nees_band(runs, n, level, steps=steps):
        ax.axhline(edge, color="#777777", lw=0.9, ls="--",
                   label=f"{100 * level:g} % band jointly over the {steps} steps"
                   if edge < n else None)
    ax.axhline(n, color="black", lw=0.8, ls=":")
    for k, c in enumerate(cases):
        nees = ds["nees"].isel(case=c).mean("run").values
        ax.plot(t[1:], _positive(nees[1:]), color=_colour(FILTER_COLOURS, filters[c], k),
                lw=1.4, label=case_label(ds, c))
    ax.set_yscale("log")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("NEES, mean over runs")
    ax.set_title(_title(ds, "filter consistency (NEES)"))
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    return fig


# --------------------------------------------------------------------------- planning limit


def _limit_bar(summary: Mapping[str, Any], case: Mapping[str, Any] | None, strategy: str
               ) -> float:
    """A case's bar beside the limit's: its final PCRLB measured as the limit's (with
    several targets the largest target's, ``planning_efficiency`` × the limit's; the
    case's own ``final_pcrlb_km`` is its worst-RMSE target's), or the filter's RMSE for
    ``oracle``."""
    if case is None:
        return np.nan
    if strategy == "oracle":
        value = case.get("final_rmse_km")
    elif len(case.get("targets", ())) > 1:
        eff = case.get("planning_efficiency")
        value = None if eff is None else eff * summary["limit_final_pcrlb_km"]
    else:
        value = case.get("final_pcrlb_km")
    return np.nan if value is None else float(value)


def plot_planning_limit(summaries: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Each strategy's final PCRLB against the planning limit, every scenario.

    Parameters
    ----------
    summaries : mapping of scenario name to ``summary.json`` content
        Scenarios without a limit (``limit_final_pcrlb_km`` null) are skipped.

    Returns
    -------
    Figure
        One group of bars per scenario (log scale): each ``* × ckf`` case's final
        PCRLB (km; with several targets the largest target's, as the limit's), the
        limit as a black bar; ``oracle`` is drawn as "limit flown"
        (its filter's RMSE on the limit's trajectory, hatched).
    """
    names = [n for n, s in summaries.items() if s.get("limit_final_pcrlb_km")]
    strategies: list[str] = []
    for n in names:
        for c in summaries[n]["cases"]:
            if c["filter"] == "ckf" and c["strategy"] not in strategies:
                strategies.append(c["strategy"])
    fig, ax = plt.subplots(figsize=(max(7.5, 1.3 * len(names) + 2), 4.8), layout="constrained")
    width = 0.8 / (len(strategies) + 1)
    x = np.arange(len(names))
    ax.bar(x, [summaries[n]["limit_final_pcrlb_km"] for n in names], width,
           color="#000000", label="planning limit (knows the truth)")
    for j, strategy in enumerate(strategies, start=1):
        vals = []
        for n in names:
            case = next((c for c in summaries[n]["cases"]
                         if c["strategy"] == strategy and c["filter"] == "ckf"), None)
            vals.append(_limit_bar(summaries[n], case, strategy))
        label = "oracle × ckf: filter RMSE on the limit's path" if strategy == "oracle" else (
            f"{strategy} × ckf")
        ax.bar(x + j * width, vals, width, color=_colour(STRATEGY_COLOURS, strategy, j),
               label=label, hatch="//" if strategy == "oracle" else None,
               edgecolor="white" if strategy == "oracle" else None)
    ax.set_yscale("log")
    ax.set_xticks(x + 0.4 - width / 2, names)
    ax.set_ylabel("final position PCRLB (km)")
    ax.set_title("Final PCRLB of each strategy against the planning limit")
    ax.legend(fontsize="small", ncols=2)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    return fig


def plot_targets(cases: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Every target's final RMSE per case: the sum/worst trade-off of several targets.

    Parameters
    ----------
    cases : mapping of label to a case of ``summary.json``
        E.g. ``{"mdp, worst": {...}, "mdp, sum": {...}}``; each case's ``targets`` list
        (name, ``final_rmse_km``, ``final_pcrlb_km``) is drawn.

    Returns
    -------
    Figure
        One group of bars per target (log scale): each case's final RMSE, its final
        PCRLB as a black tick; the worst target of each case is what ``final_rmse_km``
        reports.
    """
    labels = list(cases)
    names = [t["name"] for t in next(iter(cases.values()))["targets"]] if cases else []
    fig, ax = plt.subplots(figsize=(max(7.5, 1.6 * len(names) + 3), 4.8), layout="constrained")
    width = 0.8 / max(len(labels), 1)
    x = np.arange(len(names))
    for j, label in enumerate(labels):
        targets = {t["name"]: t for t in cases[label]["targets"]}
        rmse = [targets[n]["final_rmse_km"] if n in targets else np.nan for n in names]
        bound = [targets[n]["final_pcrlb_km"] if n in targets else np.nan for n in names]
        strategy = str(cases[label].get("strategy", label))
        sum_case = "sum" in label
        ax.bar(x + j * width, [np.nan if v is None else v for v in rmse], width,
               color=_colour(STRATEGY_COLOURS, strategy, j), label=label,
               hatch="//" if sum_case else None, edgecolor="white" if sum_case else None)
        ax.plot(x + j * width, [np.nan if v is None else v for v in bound], "_", color="black",
                ms=10, mew=1.5, label="final PCRLB" if j == 0 else None)
    ax.set_yscale("log")
    ax.set_xticks(x + 0.4 - width / 2, names)
    ax.set_ylabel("final position RMSE (km)")
    ax.set_title("Several targets: each target's final RMSE (hatched: [reward] targets = sum)")
    ax.legend(fontsize="small", ncols=2)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    return fig


def plot_tradeoff(points: Mapping[str, Sequence[tuple[float, float, float]]]) -> Figure:
    """Final RMSE against threat exposure as ε sweeps, one curve per strategy.

    Parameters
    ----------
    points : mapping of strategy to sequence of ``(epsilon, threat_cost, final_rmse_km)``
        ``threat_cost`` is the mean over runs of ``ε ∫ V dτ`` divided by ε (the
        exposure ``∫ V dτ``, km⁻¹ s, comparable across ε).

    Returns
    -------
    Figure
    """
    fig, ax = plt.subplots(figsize=_FIGSIZE_TIME, layout="constrained")
    for j, (strategy, pts) in enumerate(points.items()):
        pts = sorted(pts)
        exposure = [p[1] for p in pts]
        rmse = [p[2] for p in pts]
        colour = _colour(STRATEGY_COLOURS, strategy, j)
        ax.plot(exposure, rmse, "o-", color=colour, label=f"{strategy} × ckf")
        for eps, xe, ye in pts:
            ax.annotate(f"ε={eps:g}", (xe, ye), textcoords="offset points", xytext=(4, 4),
                        fontsize="x-small", color=colour)
    ax.set_xlabel("threat exposure ∫V dτ, mean over runs (km⁻¹ s)")
    ax.set_ylabel("final position RMSE (km)")
    ax.set_yscale("log")
    ax.set_title("Accuracy against threat exposure as ε of (23) sweeps")
    ax.legend(fontsize="small")
    ax.grid(True, which="both", alpha=0.3)
    return fig
