"""Self-contained HTML reports of campaigns: figures, parameters, summary, observations.

A campaign's out directory (written by :mod:`bearingsonly.montecarlo`) holds
``results.nc``, ``summary.json`` and ``scenario.toml``. :func:`write_report` turns it
into ``report.html`` plus one PNG per figure beside it; the page embeds every image as
base64, so it can be mailed or archived alone. :func:`write_index` writes the
cross-scenario page of ``bearingsonly reproduce``: links to every scenario's report and
the figures that compare scenarios (paper figures 3, 7, 11, 12) or strategies and
filters (13, 14, 15).

The "observations" are measured facts, stated as numbers (docs/design.rst,
"Information term and weaving": whether the reward produces the paper's "S" shape is
to be seen, not forced):

* final position RMSE of the MDP against random and fixed maneuvers, and of random
  against fixed (same filter), with which is lower;
* two counts that show weaving, for every strategy: the number of reversals of the turn
  direction (sign changes of the commanded course change, straight legs skipped) per
  run, as the median and range over runs; and the number of sign changes of the bearing
  rate (the true bearing, without noise) along the run-mean observer and target paths,
  i.e. how often the observer's motion across the line of sight changes side.

Decisions (not fixed by the paper)
----------------------------------
* The X/Y error figures need a per-axis PCRLB; when the dataset lacks ``pcrlb_x`` and
  ``pcrlb_y``, :func:`with_axis_bounds` takes ``sqrt(mean over runs of [J⁻¹]_xx)``
  from the per-run bounds of ``results.nc``: the bound on the run-averaged squared x
  error. Nothing here recomputes a bound.
* Files are written atomically (:func:`bearingsonly.atomic.atomic_write`: a temporary
  file in the same directory, then :func:`os.replace`), so a reader never sees half a
  page.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import NDArray

from bearingsonly import plots
from bearingsonly.assembly import reward_model
from bearingsonly.atomic import atomic_write
from bearingsonly.config import Scenario, ScenarioError, load_scenario
from bearingsonly.replay import REQUIRED_VARIABLES, replay_section
from bearingsonly.units import bearing, wrap_angle

__all__ = [
    "TRAJECTORY_FIGURE",
    "XY_ERROR_FIGURES",
    "Campaign",
    "CampaignDirError",
    "RenderedFigure",
    "WeaveCounts",
    "atomic_write",
    "load_campaign",
    "make_figures",
    "make_index_figures",
    "observations",
    "render_report",
    "sign_changes",
    "target_cases",
    "weave_counts",
    "with_axis_bounds",
    "write_index",
    "write_report",
]

#: Paper figure number of each built-in scenario's trajectory figure.
TRAJECTORY_FIGURE: dict[str, int] = {
    "scenario1": 2,
    "scenario2": 4,
    "scenario3": 5,
    "scenario4": 6,
    "scenario4b": 8,
    "scenario5": 9,
    "scenario6": 10,
}

#: Paper figure number -> the scenarios whose X/Y errors it shows.
XY_ERROR_FIGURES: dict[int, tuple[str, ...]] = {
    3: ("scenario1", "scenario2"),
    7: ("scenario3", "scenario4"),
    11: ("scenario4b", "scenario5", "scenario6"),
}

_DPI = 110

# The files of a campaign directory.
_RESULTS = "results.nc"
_SUMMARY = "summary.json"
_SCENARIO = "scenario.toml"
_REPORT = "report.html"

# Turns smaller than this (rad) are "straight": the straight action is an exact zero, the
# tolerance only absorbs rounding in the wrapped course difference.
_STRAIGHT_RAD = 1e-9


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Campaign:
    """The contents of a campaign's out directory.

    Attributes
    ----------
    directory : Path
    dataset : xarray.Dataset
        ``results.nc``, loaded into memory, with ``pcrlb_x`` and ``pcrlb_y``
        (:func:`with_axis_bounds`).
    summary : dict
        ``summary.json``.
    scenario : Scenario
        ``scenario.toml``, validated.
    scenario_text : str
        ``scenario.toml`` as written.
    """

    directory: Path
    dataset: xr.Dataset
    summary: dict[str, Any]
    scenario: Scenario
    scenario_text: str

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.scenario.name


@dataclass(frozen=True)
class RenderedFigure:
    """One figure as written: file name, PNG bytes and caption.

    Attributes
    ----------
    key : str
        Short name, e.g. ``"trajectories"``; the file is ``fig_<key>.png``.
    png : bytes
    paper_figure : str
        The paper's figure number(s) it reproduces, e.g. ``"6"``; ``""`` if none.
    caption : str
    """

    key: str
    png: bytes
    paper_figure: str
    caption: str

    @property
    def filename(self) -> str:
        """``fig_<key>.png``."""
        return f"fig_{self.key}.png"


@dataclass(frozen=True)
class WeaveCounts:
    """Weaving counts of one case (module notes).

    Attributes
    ----------
    turn_reversals : ndarray of int, shape (runs,)
        Sign changes of the commanded course change in each run.
    bearing_rate_changes : int
        Sign changes of the true bearing rate along the run-mean paths.
    """

    turn_reversals: NDArray[np.int64]
    bearing_rate_changes: int


class CampaignDirError(ValueError):
    """A directory that is not a readable, finished campaign; ``str`` is ``"<dir>: <reason>"``."""

    def __init__(self, directory: Path, reason: str) -> None:
        self.directory = directory
        self.reason = " ".join(reason.split())
        super().__init__(f"{directory}: {self.reason}")


def load_campaign(out_dir: str | Path) -> Campaign:
    """Read a campaign directory (``results.nc``, ``summary.json``, ``scenario.toml``).

    Parameters
    ----------
    out_dir : str or Path

    Returns
    -------
    Campaign

    Raises
    ------
    CampaignDirError
        When the directory or one of its files is missing or unreadable (a truncated
        ``results.nc``, say), or ``results.nc`` does not match ``scenario.toml``.
    """
    d = Path(out_dir)
    if not d.is_dir():
        raise CampaignDirError(d, "not a directory" if d.exists() else "no such directory")
    missing = [n for n in (_RESULTS, _SUMMARY, _SCENARIO) if not (d / n).is_file()]
    if missing:
        raise CampaignDirError(d, f"no {', '.join(missing)} (not a finished campaign)")
    try:
        text = (d / _SCENARIO).read_text(encoding="utf-8")
        scenario = load_scenario(d / _SCENARIO)
    except ScenarioError as exc:  # its message names the file and the field
        raise CampaignDirError(d, str(exc)) from None
    except (OSError, UnicodeError) as exc:
        raise CampaignDirError(d, f"{_SCENARIO} cannot be read: {exc}") from None
    try:
        summary = json.loads((d / _SUMMARY).read_text(encoding="utf-8"))
    except (OSError, UnicodeError, ValueError) as exc:
        raise CampaignDirError(d, f"{_SUMMARY} cannot be read: {exc}") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("cases"), list):
        raise CampaignDirError(d, f"{_SUMMARY} is not a campaign summary (no list of cases)")
    try:
        with xr.open_dataset(d / _RESULTS) as ds:
            data = ds.load()
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        # netCDF4 reports a truncated HDF5 file as "NetCDF: HDF error".
        raise CampaignDirError(
            d, f"{_RESULTS} cannot be read (truncated or not netCDF?): {exc}"
        ) from None
    absent = [v for v in (*REQUIRED_VARIABLES, "information") if v not in data.variables]
    if absent:
        raise CampaignDirError(d, f"{_RESULTS} lacks {', '.join(absent)}")
    if data.sizes.get("step") != scenario.steps + 1:
        raise CampaignDirError(
            d, f"{_RESULTS} has {data.sizes.get('step')} steps, {_SCENARIO} "
            f"{scenario.steps + 1}"
        )
    return Campaign(d, with_axis_bounds(data, scenario), summary, scenario, text)


def with_axis_bounds(ds: xr.Dataset, scenario: Scenario | None = None) -> xr.Dataset:
    """``ds`` with per-axis PCRLB ``pcrlb_x``, ``pcrlb_y`` (case, step) in km.

    Kept as they are when present; otherwise taken from the bounds that every run
    carries (``pcrlb_axis_run``, :attr:`bearingsonly.simulation.RunResult.pcrlb_axis`)
    as ``sqrt(mean_runs [J_k⁻¹]_xx)`` (and ``yy``), the campaign's own reduction. The
    bound is never recomputed here: a run's prior (``P0``, or the bearing-range prior
    drawn along its first bearing) is known only to the run.

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results with ``pcrlb_x`` and ``pcrlb_y``, or ``pcrlb_axis_run``.
    scenario : Scenario, optional
        Unused; accepted so that earlier calls ``with_axis_bounds(ds, scenario)`` work.

    Returns
    -------
    xarray.Dataset
        A new dataset (the input is not modified), or ``ds`` itself when it already
        has both variables.

    Raises
    ------
    KeyError
        When ``ds`` has neither the per-axis bounds nor ``pcrlb_axis_run``.
    """
    if "pcrlb_x" in ds and "pcrlb_y" in ds:
        return ds
    if "pcrlb_axis_run" not in ds:
        raise KeyError("dataset has neither pcrlb_x/pcrlb_y nor pcrlb_axis_run")
    axis = np.asarray(ds["pcrlb_axis_run"].transpose("case", "run", "step", "xy").values)
    var = np.mean(axis * axis, axis=1)  # (case, K+1, 2): mean over runs
    return ds.assign(
        pcrlb_x=(("case", "step"), np.sqrt(var[..., 0]), {"units": "km"}),
        pcrlb_y=(("case", "step"), np.sqrt(var[..., 1]), {"units": "km"}),
    )


# --------------------------------------------------------------------------- observations

ArrayLike1D = Sequence[float] | NDArray[np.float64]


def _names(ds: xr.Dataset, coord: str) -> list[str]:
    return [str(v) for v in np.atleast_1d(ds[coord].values)]


def sign_changes(values: ArrayLike1D, tol: float = 0.0) -> int:
    """Number of sign changes in a sequence, entries with ``|v| <= tol`` skipped.

    ``[1, 0, 2, -1, -3, 4]`` has 2 (1 → 2 → −1 → −3 → 4, zero skipped); NaNs are skipped.

    Parameters
    ----------
    values : array_like, shape (K,)
    tol : float

    Returns
    -------
    int
    """
    v = np.asarray(values, dtype=float)
    s = np.sign(v[np.isfinite(v) & (np.abs(v) > tol)])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def weave_counts(ds: xr.Dataset, case: int) -> WeaveCounts:
    """Turn reversals per run and bearing-rate sign changes of the mean path (module notes).

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results with ``course``, ``observer`` and ``truth``.
    case : int

    Returns
    -------
    WeaveCounts
    """
    sel = ds.isel(case=case)
    turns = wrap_angle(np.diff(np.asarray(sel["course"].values), axis=-1))  # (runs, K)
    reversals = np.array([sign_changes(t, _STRAIGHT_RAD) for t in turns], dtype=np.int64)
    obs = np.asarray(sel["observer"].values).mean(axis=0)  # (K+1, 2)
    tgt = np.asarray(sel["truth"].values[..., :2]).mean(axis=0)
    rate = wrap_angle(np.diff(bearing(tgt, obs)))
    return WeaveCounts(reversals, sign_changes(rate))


def _case(summary: Mapping[str, Any], strategy: str, filter: str) -> Mapping[str, Any] | None:
    for c in summary.get("cases", []):
        if c.get("strategy") == strategy and c.get("filter") == filter:
            return c
    return None


def observations(campaign: Campaign) -> list[str]:
    """Measured facts of a campaign, one sentence each (module notes); HTML-free text."""
    out: list[str] = []
    s = campaign.summary
    for filt in sorted({str(c.get("filter")) for c in s.get("cases", [])}):
        cases = {k: _case(s, k, filt) for k in ("mdp", "random", "fixed")}
        for a, b in (("mdp", "random"), ("mdp", "fixed"), ("random", "fixed")):
            ca, cb = cases[a], cases[b]
            if ca is None or cb is None:
                continue
            ra, rb = float(ca["final_rmse_km"]), float(cb["final_rmse_km"])
            verdict = "lower" if ra < rb else ("equal" if ra == rb else "higher")
            out.append(
                f"{a} beats {b} ({filt}): {'yes' if ra < rb else 'no'}: final position RMSE "
                f"{a} {_km(ra)} km vs {b} {_km(rb)} km ({a} is {verdict}, ratio "
                f"{_ratio(ra, rb)}); mean RMSE {_km(ca.get('mean_rmse_km'))} vs "
                f"{_km(cb.get('mean_rmse_km'))} km."
            )
    ds = plots.target_view(campaign.dataset, 0)  # the S-shape about the first target
    for k in range(ds.sizes["case"]):
        w = weave_counts(ds, k)
        r = w.turn_reversals
        out.append(
            f"S-shape indicator, {plots.case_label(ds, k)}: turn-direction reversals per run "
            f"median {float(np.median(r)):g} (min {int(r.min())}, max {int(r.max())}, "
            f"{r.size} runs); bearing-rate sign changes along the run-mean path "
            f"{w.bearing_rate_changes}."
        )
    sc = campaign.scenario
    if sc.goal() is not None:
        runs = s.get("runs")
        out.append(
            f"Final waypoint ({sc.goal()[0]:g}, {sc.goal()[1]:g}) km, radius "
            f"{sc.goal_radius_km():g} km, by "
            f"{sc.arrive_by_s():g} s: "
            + ", ".join(f"{c['strategy']} × {c['filter']} {c.get('goal_reached_runs')}/{runs} "
                        f"runs (max miss {_km(c.get('goal_miss_max_km'))} km)"
                        for c in s.get("cases", []))
            + "."
        )
    if sc.standoff_km() > 0:
        out.append(
            f"Stand-off violations on the truth (range < {sc.standoff_km():g} km, run-steps): "
            + ", ".join(f"{c['strategy']} × {c['filter']}: {c.get('standoff_violations')}"
                        for c in s.get("cases", []))
            + "."
        )
    viol = [c for c in s.get("cases", []) if c.get("keepout_violations")]
    if campaign.scenario.threats:
        out.append(
            "Keep-out violations: "
            + (", ".join(f"{c['strategy']} × {c['filter']}: {c['keepout_violations']}"
                         for c in viol) if viol else "none in any case")
            + "."
        )
    return out


def _km(v: Any) -> str:
    if v is None:
        return "n/a"
    v = float(v)
    return "n/a" if not math.isfinite(v) else f"{v:.3g}"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3g}" if b > 0 and math.isfinite(a / b) else "n/a"


# --------------------------------------------------------------------------- figures


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    plt.close(fig)
    return buf.getvalue()


def _compared(ds: xr.Dataset, by: str) -> tuple[int, str, str]:
    """What a comparison figure over ``by`` draws (:func:`bearingsonly.plots.cases_by`):
    the number of cases, their ``by`` names listed, and the other name, held."""
    cases = plots.cases_by(ds, by)  # type: ignore[arg-type]
    other = "filter" if by == "strategy" else "strategy"
    names = _names(ds, by)
    listed = ", ".join(names[k].upper() if by == "filter" else names[k] for k in cases)
    held = _names(ds, other)[cases[0]]
    return len(cases), listed, held.upper() if other == "filter" else held


def _figure_plan(c: Campaign) -> list[tuple[str, str, str, Callable[[], Any]]]:
    """(key, paper figure, caption, builder) of every figure relevant to the campaign."""
    ds, sc, name = c.dataset, c.scenario, c.name
    runs = ds.sizes["run"]
    main = plots.primary_case(ds)
    label = plots.case_label(ds, main)
    traj_fig = TRAJECTORY_FIGURE.get(name)
    xy_fig = next((n for n, group in XY_ERROR_FIGURES.items() if name in group), None)
    names = plots.target_names(ds)
    if len(names) > 1:
        return _multi_target_plan(c, main, label)
    n_strategies, strategies, held_filter = _compared(ds, "strategy")
    n_filters, filters, held_strategy = _compared(ds, "filter")
    plan: list[tuple[str, str, str, Callable[[], Any]]] = [
        (
            "trajectories",
            _fig_no(traj_fig),
            f"Trajectories in {name}, {label}, run 0: observer path, true and estimated "
            "target paths, eight measured bearing lines from the observer out to the true "
            "range, threat potential contours V = 2, 4, 8 × 1/d_lim (km⁻¹), the cut-off circles "
            "d = d_lim (dotted) and keep-out discs (grey).",
            lambda: plots.plot_trajectories(ds, sc, case=main),
        ),
        (
            "xy_error",
            _fig_no(xy_fig),
            f"X and Y position error in {name}, {label}: RMSE over {runs} runs (solid) and "
            "per-axis PCRLB (dashed) against time"
            + (f"; this scenario's curves of paper figure {xy_fig}." if xy_fig else "."),
            lambda: plots.plot_xy_error({name: ds}),
        ),
    ]
    if n_strategies >= 2:
        plan.append((
            "strategy_trajectories", "13",
            f"Observer trajectories of the strategies flown with the {held_filter} in "
            f"{name} ({strategies}), run 0 (same truth, initial estimate and noise for "
            "every strategy).",
            lambda: plots.plot_strategy_trajectories(ds, sc),
        ))
        plan.append((
            "rmse_strategy", "14",
            f"Position RMSE over {runs} runs of the maneuver strategies flown with the "
            f"{held_filter} in {name} ({strategies}; solid), each with the PCRLB on its own "
            "trajectories (dashed).",
            lambda: plots.plot_rmse(ds, by="strategy"),
        ))
    if n_filters >= 2:
        plan.append((
            "rmse_filter", "15",
            f"Position RMSE over {runs} runs of the filters in {name} ({filters}), each "
            f"driving its own {held_strategy} strategy (solid), with the PCRLB on its "
            "trajectories (dashed).",
            lambda: plots.plot_rmse(ds, by="filter"),
        ))
    plan.append((
        "bound_ratio", "",
        f"Position RMSE over the PCRLB against time in {name}, per filter driving "
        f"{held_strategy} ({filters}; {runs} runs; 1 = at the bound).",
        lambda: plots.plot_bound_ratio(ds),
    ))
    plan.append((
        "nees", "",
        f"NEES per filter driving {held_strategy} in {name} ({filters}), mean over {runs} "
        "runs, with the 95 % χ² band of a "
        "consistent filter at one step (grey; a consistent filter leaves it at about one "
        "step in twenty), the 95 % band that holds at every step at once (dashed) and "
        "the state size (dotted).",
        lambda: plots.plot_nees(ds),
    ))
    plan.append((
        "fisher_information", "12",
        f"Accumulated {plots.information_label({name: ds})} along the observer path in "
        f"{name}, {label}, mean over {runs} runs; this scenario's curve of paper figure 12.",
        lambda: plots.plot_fisher_information({name: ds}),
    ))
    return plan


def _multi_target_plan(
    c: Campaign, main: int, label: str
) -> list[tuple[str, str, str, Callable[[], Any]]]:
    """The figures of a campaign with several targets: the maps with every target, then
    each target's own figures (RMSE, X/Y error, RMSE over the PCRLB, NEES, information)
    drawn from its single-target view (:func:`bearingsonly.plots.target_view`)."""
    ds, sc, name = c.dataset, c.scenario, c.name
    runs = ds.sizes["run"]
    names = plots.target_names(ds)
    plan: list[tuple[str, str, str, Callable[[], Any]]] = [(
        "trajectories", "",
        f"Trajectories in {name}, {label}, run 0: observer path, every target's true and "
        f"estimated path ({', '.join(names)}), eight measured bearing lines per target, "
        "threat potential contours V = 2, 4, 8 × 1/d_lim (km⁻¹), the cut-off circles "
        "d = d_lim (dotted) and keep-out discs (grey).",
        lambda: plots.plot_trajectories(ds, sc, case=main),
    )]
    n_strategies, strategies, held_filter = _compared(ds, "strategy")
    n_filters, filters, held_strategy = _compared(ds, "filter")
    if n_strategies >= 2:
        plan.append((
            "strategy_trajectories", "",
            f"Observer trajectories of the strategies flown with the {held_filter} in "
            f"{name} ({strategies}), run 0, with every target (same truth, initial "
            "estimates and noise for every strategy).",
            lambda: plots.plot_strategy_trajectories(ds, sc),
        ))
    for t, tname in enumerate(names):
        view = plots.target_view(ds, t)
        who = f"target {tname} of {name}"
        if n_strategies >= 2:
            plan.append((
                f"rmse_strategy_{tname}", "",
                f"Position RMSE over {runs} runs of the maneuver strategies flown with the "
                f"{held_filter} ({strategies}), {who} (solid), each with the PCRLB on its own "
                "trajectories (dashed).",
                lambda v=view: plots.plot_rmse(v, by="strategy")))
        if n_filters >= 2:
            plan.append((
                f"rmse_filter_{tname}", "",
                f"Position RMSE over {runs} runs of the filters ({filters}), {who}, each "
                f"driving its own {held_strategy} strategy (solid), with the PCRLB on its "
                "trajectories (dashed).",
                lambda v=view: plots.plot_rmse(v, by="filter")))
        plan += [
            (f"xy_error_{tname}", "",
             f"X and Y position error of {who}, {label}: RMSE over {runs} runs (solid) and "
             "per-axis PCRLB (dashed) against time.",
             lambda v=view, n=f"{name}/{tname}": plots.plot_xy_error({n: v})),
            (f"bound_ratio_{tname}", "",
             f"Position RMSE over the PCRLB against time, {who}, per filter driving "
             f"{held_strategy} ({filters}; {runs} runs).",
             lambda v=view: plots.plot_bound_ratio(v)),
            (f"nees_{tname}", "",
             f"NEES per filter driving {held_strategy} ({filters}), {who}, mean over {runs} "
             "runs, with the 95 % χ² "
             "band of one step (grey) and of every step at once (dashed).",
             lambda v=view: plots.plot_nees(v)),
            (f"fisher_information_{tname}", "",
             f"Accumulated {plots.information_label({who: view})} of {who} along the "
             f"observer path, {label}, mean over {runs} runs.",
             lambda v=view, n=f"{name}/{tname}": plots.plot_fisher_information({n: v})),
        ]
    return plan


def _fig_no(n: int | None) -> str:
    return "" if n is None else str(n)


def make_figures(out_dir: str | Path, campaign: Campaign | None = None) -> list[RenderedFigure]:
    """Draw a campaign's figures and write them as ``fig_<key>.png`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        A campaign directory.
    campaign : Campaign, optional
        Already loaded (default: :func:`load_campaign` of ``out_dir``).

    Returns
    -------
    list of RenderedFigure
        In report order: trajectories, X/Y error, strategy trajectories and RMSE
        (with ≥ 2 strategies flown with the main case's filter), filter RMSE (with ≥ 2
        filters driving the main case's strategy), RMSE over the PCRLB and NEES per
        filter, the information term. With several targets: trajectories and strategy
        trajectories with every target, then per target its strategy RMSE and filter
        RMSE (under the same rules), X/Y error, RMSE over the PCRLB, NEES and
        information term. The main case is :func:`bearingsonly.plots.primary_case`.
    """
    d = Path(out_dir)
    c = load_campaign(d) if campaign is None else campaign
    out = []
    for key, paper, caption, build in _figure_plan(c):
        fig = RenderedFigure(key, _png(build()), paper, caption)
        atomic_write(d / fig.filename, fig.png)
        out.append(fig)
    return out


# --------------------------------------------------------------------------- html

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1000px;
       color: #222; background: #fff; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }
th { background: #f0f0f0; } td.l, th.l { text-align: left; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #333; } pre { background: #f7f7f7; padding: 0.6em;
       overflow-x: auto; font-size: 0.8em; } .note { color: #555; font-size: 0.9em; }
"""

_SUMMARY_FIELDS = (
    ("strategy", "strategy", ""),
    ("filter", "filter", ""),
    ("final_rmse_km", "final RMSE", "km"),
    ("final_error_median_km", "median final error", "km"),
    ("final_error_p95_km", "p95 final error", "km"),
    ("final_error_max_km", "max final error", "km"),
    ("mean_rmse_km", "mean RMSE", "km"),
    ("final_rmse_x_km", "final RMSE x", "km"),
    ("final_rmse_y_km", "final RMSE y", "km"),
    ("final_pcrlb_km", "final PCRLB", "km"),
    ("planning_efficiency", "planning efficiency (PCRLB / limit)", ""),
    ("objective_median", "objective (23), median", ""),
    ("final_range_median_km", "final range, median", "km"),
    ("min_range_median_km", "closest range, median", "km"),
    ("diverged_runs", "diverged runs", ""),
    ("fisher_information", "information term of the reward ((19) or log-det gain)", ""),
    ("threat_cost", "threat cost", ""),
    ("min_threat_distance_km", "min threat distance", "km"),
    ("keepout_violations", "keep-out violations", ""),
    ("goal_reached_runs", "runs inside the goal radius by the deadline", ""),
    ("goal_miss_max_km", "goal miss, max over runs", "km"),
    ("standoff_violations", "stand-off violations (truth)", ""),
    ("nees_mean", "mean NEES", ""),
    ("plan_time_ms_median", "median planning time", "ms"),
)

_MISSION_FIELDS = frozenset({"goal_reached_runs", "goal_miss_max_km", "standoff_violations"})


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _cell(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return "n/a" if v is None else str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.4g}"
    if isinstance(v, list | tuple) and v and all(isinstance(t, Mapping) for t in v):
        # Several targets' entries (summary "targets"): one line each, numbers rounded.
        return "<br>".join(
            ", ".join(f"{_esc(k)} {_cell(x)}" for k, x in t.items()) for t in v)
    return _esc(v)


def _summary_table(summary: Mapping[str, Any]) -> str:
    cases = list(summary.get("cases", []))
    known = [f for f, _, _ in _SUMMARY_FIELDS]
    extra = sorted({k for c in cases for k in c} - set(known))
    present = {k for c in cases for k in c}
    # The mission's columns only for a scenario with a [mission].
    fields = [*(f for f in _SUMMARY_FIELDS if f[0] not in _MISSION_FIELDS or f[0] in present),
              *((k, k, "") for k in extra)]
    head = "".join(
        f'<th class="l">{_esc(t)}</th>' if f in ("strategy", "filter")
        else f"<th>{_esc(t)}{f' ({u})' if u else ''}</th>"
        for f, t, u in fields
    )
    rows = []
    for c in cases:
        # oracle knows the truth: it is the planning limit flown, not a strategy.
        c = {**c, "strategy": "oracle (limit)"} if c.get("strategy") == "oracle" else c
        cells = "".join(
            f'<td class="l">{_esc(c.get(f, ""))}</td>' if f in ("strategy", "filter")
            else f"<td>{_cell(c.get(f))}</td>"
            for f, _, _ in fields
        )
        rows.append(f"<tr>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.extend(_flatten(v, key + "."))
        elif isinstance(v, list | tuple) and v and isinstance(v[0], Mapping):
            for i, item in enumerate(v):
                out.extend(_flatten(item, f"{key}[{i}]."))
        else:
            out.append((key, v))
    return out


def _parameter_table(scenario: Scenario) -> str:
    rows = "".join(
        f'<tr><td class="l">{_esc(k)}</td><td class="l">{_esc(_show(v))}</td></tr>'
        for k, v in _flatten(scenario.model_dump())
    )
    return f'<table><tr><th class="l">key</th><th class="l">value</th></tr>{rows}</table>'


def _show(v: Any) -> str:
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return "" if v is None else str(v)


def _reward_text(scenario: Scenario) -> str:
    model = reward_model(scenario)
    p = scenario.planner
    if p.terminal == "cost_to_go":
        terminal = (
            "cost-to-go: J_N = v / (σ² r_N³) × remaining mission time, the information rate "
            "of flight perpendicular to the line of sight at the terminal node "
            "(documentation: design decisions, terminal value)"
        )
    elif p.terminal == "closing":
        terminal = (
            "closing: J_N = the information (19) of closing the distance still to fly "
            "(around keep-out discs) at 45° off the line of sight, then orbiting at "
            "max(orbit radius, 2σ of the belief), for the remaining mission time "
            "(documentation: design decisions, terminal value)"
        )
    else:
        terminal = "none: J_N = 0"
    which = "the paper's" if p.preset == "paper" else "the measured best"
    planner = (
        f"The MDP planner: preset {p.preset!r} ({which}), horizon {p.horizon_s:g} s "
        f"re-planned every {p.replan_every_s:g} s, "
        + ("exact tree" if p.lattice_km == 0 else f"{p.lattice_km:g} km merging lattice")
        + (f", approach cone {p.cone_deg:g}° between {p.cone_km[0]:g} and {p.cone_km[1]:g} km"
           if p.cone_deg > 0 else "")
        + ". "
        + ("The planning limit: beam width "
           f"{p.limit_width}, every bearing at least {scenario.limit_floor_km():g} km from "
           "the true target (it knows the truth; reports label it \"limit\")."
           if p.limit_width > 0 else "No planning limit was computed.")
        + _mission_text(scenario)
    )
    return (
        f"<p>Stage reward {scenario.reward.name!r}: "
        + ("information (19)" if scenario.reward.name == "information"
           else "log-determinant gain of the bearings (nats)")
        + " − ε × threat potential (20)–(22) with "
        f"ε = {scenario.reward.epsilon:g} and d_lim = {scenario.reward.d_lim_km:g} km. "
        f"Unit system of the reward: {_esc(model.unit_system)}. "
        f"Terminal reward used: <b>{_esc(terminal)}</b>. {_esc(planner)}</p>"
    )


def _mission_text(scenario: Scenario) -> str:
    """The ``[mission]`` in one or two sentences ("" without one)."""
    out = ""
    goal = scenario.goal()
    if goal is not None:
        out += (
            f" Final waypoint: within {scenario.goal_radius_km():g} km of "
            f"({goal[0]:g}, {goal[1]:g}) km by {scenario.arrive_by_s():g} s; every strategy "
            "takes only actions from which it stays reachable around the keep-out radii, "
            "and homes when none does (documentation: design decisions, final waypoint)."
        )
    if scenario.standoff_km() > 0:
        out += (
            f" Stand-off: {scenario.standoff_km():g} km from the target, kept by the "
            "planners from the estimate with a 2σ margin and by the planning limit on the "
            "truth; violations are counted on the truth."
        )
    return out


def _figure_html(f: RenderedFigure, number: int) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    paper = f"paper figure {f.paper_figure}" if f.paper_figure else "no paper counterpart"
    return (
        f'<figure id="{_esc(f.key)}"><img src="data:image/png;base64,{data}" '
        f'alt="{_esc(f.caption)}">'
        f"<figcaption><b>Figure {number} ({_esc(paper)}).</b> {_esc(f.caption)}</figcaption>"
        "</figure>"
    )


def _page(title: str, body: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{_esc(title)}</title><style>{_CSS}</style></head>"
        f"<body>\n{body}\n</body></html>\n"
    )


def render_report(
    out_dir: str | Path,
    figures: Sequence[RenderedFigure],
    campaign: Campaign | None = None,
) -> Path:
    """Write ``report.html`` into ``out_dir`` from already drawn figures.

    Parameters
    ----------
    out_dir : str or Path
        A campaign directory.
    figures : sequence of RenderedFigure
        From :func:`make_figures`; embedded as base64 PNG in this order.
    campaign : Campaign, optional
        Already loaded (default: :func:`load_campaign` of ``out_dir``).

    Returns
    -------
    Path
        The report.
    """
    d = Path(out_dir)
    c = load_campaign(d) if campaign is None else campaign
    s = c.summary
    facts = "".join(f"<li>{_esc(t)}</li>" for t in observations(c))
    figs = "".join(_figure_html(f, i + 1) for i, f in enumerate(figures))
    body = (
        f"<h1>bearingsonly: {_esc(c.name)}</h1>"
        f"<p>{_esc(c.scenario.description)}</p>"
        f"<p>{_esc(s.get('runs', c.dataset.sizes['run']))} Monte Carlo runs, root seed "
        f"{_esc(s.get('seed', 'n/a'))}, {len(s.get('cases', []))} cases (strategy × filter); "
        f"{c.scenario.steps} steps of {c.scenario.dt_s:g} s.</p>"
        "<h2>Reward</h2>" + _reward_text(c.scenario)
        + "<h2>Summary</h2>" + _summary_table(s)
        + "<h2>Observations</h2>"
        '<p class="note">Measured, not judged: an "S" needs turn reversals on the scale '
        "of the mission; the per-run counts include every step-level reversal.</p>"
        f"<ul>{facts}</ul>"
        + "<h2>Replay</h2>" + replay_section(c.dataset, c.scenario)
        + "<h2>Figures</h2>" + figs
        + "<h2>Scenario parameters</h2>" + _parameter_table(c.scenario)
        + f"<h3>{_SCENARIO}</h3><pre>{_esc(c.scenario_text)}</pre>"
    )
    path = d / _REPORT
    atomic_write(path, _page(f"bearingsonly report: {c.name}", body).encode("utf-8"))
    return path


def write_report(out_dir: str | Path) -> Path:
    """Figures and ``report.html`` of one campaign directory.

    Parameters
    ----------
    out_dir : str or Path
        Holds ``results.nc``, ``summary.json`` and ``scenario.toml``.

    Returns
    -------
    Path
        ``out_dir/report.html``; the PNGs are written beside it.
    """
    c = load_campaign(out_dir)
    return render_report(out_dir, make_figures(out_dir, c), c)


# --------------------------------------------------------------------------- index


def _comparison_campaign(campaigns: Sequence[Campaign]) -> Campaign | None:
    """scenario4 if present, else the first one-target campaign with several strategies or
    filters (the comparison figures draw one target's curves)."""
    for c in campaigns:
        if c.name == "scenario4":
            return c
    for c in campaigns:
        ds = c.dataset
        if ds.sizes["case"] >= 2 and ds.sizes.get("target", 1) == 1:
            return c
    return None


def _target_views(c: Campaign) -> dict[str, xr.Dataset]:
    """``{name: dataset}`` of a campaign; ``{"name/target": view}`` per target with several."""
    names = plots.target_names(c.dataset)
    if len(names) == 1:
        return {c.name: c.dataset}
    return {f"{c.name}/{n}": plots.target_view(c.dataset, t) for t, n in enumerate(names)}


def target_cases(*summaries: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """``{"mdp, worst": case, ...}``: the multi-target cases of campaigns, labelled by
    strategy and ``[reward] targets`` (``summary["reward_targets"]``; the limit flown
    and the baselines without a criterion left out)."""
    out: dict[str, Mapping[str, Any]] = {}
    for summary in summaries:
        crit = summary.get("reward_targets", "")
        for case in summary.get("cases", []):
            if case.get("filter") == "ckf" and case.get("strategy") in ("mdp", "greedy", "dopt"):
                out[f"{case['strategy']}, {crit}"] = case
    return out


def make_index_figures(
    out: str | Path,
    campaigns: Sequence[Campaign],
    sweep: Mapping[str, Sequence[tuple[float, float, float]]] | None = None,
    targets: Sequence[Mapping[str, Any]] = (),
    sweep_runs: int | None = None,
) -> list[RenderedFigure]:
    """Cross-scenario figures (3, 7, 11, 12), scenario 4's comparisons (13, 14, 15),
    the planning limit of every scenario, the ε trade-off (``sweep``, if given; its
    caption states ``sweep_runs``, the runs per ε, when given) and the
    sum/worst trade-off of several targets (``targets``: the ``summary.json`` of the
    three-target campaigns, one per ``[reward] targets``).

    Written as ``fig_<key>.png`` into ``out``. Figures 3, 7 and 11 are drawn from
    whichever of their scenarios are present; figure 12 from every campaign (every
    target of a multi-target one).
    """
    d = Path(out)
    by_name = {c.name: c for c in campaigns}
    plan: list[tuple[str, str, str, Callable[[], Any]]] = []
    for number, group in XY_ERROR_FIGURES.items():
        present = {n: by_name[n].dataset for n in group if n in by_name}
        if present:
            plan.append((
                f"xy_error_{number}", str(number),
                f"X and Y position RMSE (solid) and per-axis PCRLB (dashed) against time in "
                f"{', '.join(present)} (MDP × CKF).",
                lambda p=present: plots.plot_xy_error(p),
            ))
    if campaigns:
        allds = {k: v for c in campaigns for k, v in _target_views(c).items()}
        plan.append((
            "fisher_information", "12",
            f"Accumulated {plots.information_label(allds)} of every scenario (MDP × CKF), "
            "mean over runs.",
            lambda: plots.plot_fisher_information(allds),
        ))
    limited = {c.name: c.summary for c in campaigns if c.summary.get("limit_final_pcrlb_km")}
    if limited:
        plan.append((
            "planning_limit", "",
            "Final position PCRLB of each strategy (× CKF) against the planning limit — the "
            "best trajectory found knowing the true target path, with every bearing at least "
            "[planner] limit_floor_km from the target (black) — in every scenario; hatched: "
            "the CKF's RMSE when flying the limit's trajectory. Strategies are not held to the "
            "floor, so they can end below the limit.",
            lambda: plots.plot_planning_limit(limited),
        ))
    if sweep:
        plan.append((
            "tradeoff", "",
            "Final position RMSE against threat exposure as the threat weight ε of (23) "
            "sweeps (scenario 4, mdp and greedy with the CKF"
            + (f"; runs per ε: {sweep_runs}, and where the two curves are close their order "
               "is within these runs' noise" if sweep_runs else "")
            + ").",
            lambda: plots.plot_tradeoff(sweep),
        ))
    picked = target_cases(*targets)
    if picked:
        plan.append((
            "targets_tradeoff", "",
            "Several targets (three_targets): every target's final RMSE under the two "
            "criteria of [reward] targets, mdp, greedy and dopt × CKF; 'sum' (hatched) lets "
            "the nearest target take the information, 'worst' serves the least-known one. "
            "Black ticks: the final PCRLB.",
            lambda: plots.plot_targets(picked),
        ))
    comp = _comparison_campaign(campaigns)
    if comp is not None:
        ds, sc = comp.dataset, comp.scenario
        n_strategies, strategies, held_filter = _compared(ds, "strategy")
        n_filters, filters, held_strategy = _compared(ds, "filter")
        if n_strategies >= 2:
            plan.append((
                "strategy_trajectories", "13",
                f"Observer trajectories of the strategies flown with the {held_filter} in "
                f"{comp.name} ({strategies}), run 0, on the same draws.",
                lambda: plots.plot_strategy_trajectories(ds, sc),
            ))
            plan.append((
                "rmse_strategy", "14",
                f"Position RMSE of the strategies flown with the {held_filter} in "
                f"{comp.name} ({strategies}) with their PCRLB.",
                lambda: plots.plot_rmse(ds, by="strategy"),
            ))
        if n_filters >= 2:
            plan.append((
                "rmse_filter", "15",
                f"Position RMSE of the filters {filters} (each driving its own "
                f"{held_strategy} strategy) in {comp.name} with their PCRLB.",
                lambda: plots.plot_rmse(ds, by="filter"),
            ))
    figures = []
    for key, paper, caption, build in plan:
        f = RenderedFigure(key, _png(build()), paper, caption)
        atomic_write(d / f.filename, f.png)
        figures.append(f)
    return figures


def _index_table(out: Path, campaigns: Sequence[Campaign]) -> str:
    head = (
        '<tr><th class="l">scenario</th><th class="l">report</th><th class="l">case</th>'
        "<th>final RMSE (km)</th><th>final PCRLB (km)</th><th>min threat distance (km)</th>"
        "<th>keep-out violations</th><th>goal reached (runs)</th>"
        "<th>goal miss, max (km)</th><th>turn reversals per run (median)</th>"
        "<th>bearing-rate sign changes (mean path)</th></tr>"
    )
    rows = []
    for c in campaigns:
        ds = plots.target_view(c.dataset, 0)  # the S-shape about the first target
        link = os.path.relpath(c.directory / _REPORT, out).replace(os.sep, "/")
        for k, case in enumerate(c.summary.get("cases", [])):
            w = weave_counts(ds, k)
            worst = (f" (worst: {_esc(case['worst_target'])})" if case.get("worst_target")
                     else "")
            rows.append(
                f'<tr><td class="l">{_esc(c.name)}</td>'
                f'<td class="l"><a href="{_esc(link)}">{_esc(link)}</a></td>'
                f'<td class="l">{_esc(case.get("strategy"))} × {_esc(case.get("filter"))}</td>'
                f"<td>{_cell(case.get('final_rmse_km'))}{worst}</td>"
                f"<td>{_cell(case.get('final_pcrlb_km'))}</td>"
                f"<td>{_cell(case.get('min_threat_distance_km'))}</td>"
                f"<td>{_cell(case.get('keepout_violations'))}</td>"
                f"<td>{_cell(case.get('goal_reached_runs'))}</td>"
                f"<td>{_cell(case.get('goal_miss_max_km'))}</td>"
                f"<td>{float(np.median(w.turn_reversals)):g}</td>"
                f"<td>{w.bearing_rate_changes}</td></tr>"
            )
    return f"<table>{head}{''.join(rows)}</table>"


def write_index(
    out: str | Path,
    scenario_dirs: Sequence[str | Path],
    figures: Sequence[RenderedFigure] | None = None,
    timings: Mapping[str, Any] | None = None,
    campaigns: Sequence[Campaign] | None = None,
) -> Path:
    """Write ``out/report.html``: links to every scenario's report and the cross figures.

    Parameters
    ----------
    out : str or Path
        The reproduction directory.
    scenario_dirs : sequence of str or Path
        Campaign directories (each with its own ``report.html``).
    figures : sequence of RenderedFigure, optional
        Already drawn by :func:`make_index_figures` (default: drawn here).
    timings : mapping, optional
        Stage wall times to show (``timings.json`` of :func:`bearingsonly.reproduce`).
    campaigns : sequence of Campaign, optional
        ``scenario_dirs`` already loaded (default: :func:`load_campaign` of each).

    Returns
    -------
    Path
        ``out/report.html``.
    """
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    if campaigns is None:
        campaigns = [load_campaign(p) for p in scenario_dirs]
    figs = make_index_figures(d, campaigns) if figures is None else figures
    facts = []
    for c in campaigns:
        facts.extend(f"<li><b>{_esc(c.name)}</b>: {_esc(t)}</li>" for t in observations(c))
    body = (
        "<h1>bearingsonly: reproduction of the paper's section 7</h1>"
        f"<p>{len(campaigns)} scenarios. Each scenario's own report has its parameters, "
        "summary and figures; this page compares them.</p>"
        "<h2>Scenarios</h2>" + _index_table(d, campaigns)
        + "<h2>Observations</h2>"
        '<p class="note">Measured, not judged: an "S" needs turn reversals on the scale '
        "of the mission; the per-run counts include every step-level reversal.</p>"
        f"<ul>{''.join(facts)}</ul>"
        + "<h2>Figures</h2>" + "".join(_figure_html(f, i + 1) for i, f in enumerate(figs))
    )
    if timings:
        body += "<h2>Wall time</h2>" + _timings_table(timings)
    path = d / _REPORT
    atomic_write(path, _page("bearingsonly: reproduction", body).encode("utf-8"))
    return path


def _timings_table(timings: Mapping[str, Any]) -> str:
    stages = list(timings.get("stages", []))
    total = float(timings.get("total_s", sum(float(s["wall_s"]) for s in stages)) or 0.0)
    rows = "".join(
        f'<tr><td class="l">{_esc(s.get("stage"))}</td><td class="l">'
        f'{_esc(s.get("scenario", ""))}</td><td>{float(s["wall_s"]):.1f}</td>'
        f"<td>{100 * float(s['wall_s']) / total if total > 0 else 0:.1f}</td></tr>"
        for s in stages
    )
    return (
        '<table><tr><th class="l">stage</th><th class="l">scenario</th><th>wall time (s)</th>'
        f"<th>share (%)</th></tr>{rows}<tr><td class=\"l\">total</td><td></td>"
        f"<td>{total:.1f}</td><td>100</td></tr></table>"
    )
