"""Figures: the right data, the right colours, labelled axes, PCRLB on every RMSE plot."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from matplotlib.patches import Circle

import bearingsonly as bo
from bearingsonly import plots
from bearingsonly.montecarlo import load_results, run_campaign
from bearingsonly.units import wrap_angle

SCENARIO = {
    "name": "plotcheck",
    "duration_s": 200.0,
    "dt_s": 10.0,
    "target": {"motion": "constant_velocity", "position_km": [30.0, 40.0],
               "velocity_km_s": [-0.01, 0.0]},
    "observer": {"position_km": [0.0, 0.0]},
    "threats": [{"position_km": [8.0, 12.0], "keepout_km": 1.5},
                {"position_km": [20.0, 15.0]}],
}
CASES = [("fixed", "ckf"), ("random", "ckf"), ("random", "ekf")]
RUNS = 3


def campaign(out, scenario: bo.Scenario, cases=CASES, runs: int = RUNS) -> xr.Dataset:
    """A real campaign (bearingsonly.montecarlo) in ``out``, its results loaded."""
    run_campaign(scenario, runs=runs, seed=0, cases=cases, workers=1, out=out)
    with load_results(out) as ds:
        return ds.load()


@pytest.fixture(scope="module")
def scenario() -> bo.Scenario:
    return bo.parse_scenario(SCENARIO)


@pytest.fixture(scope="module")
def ds(scenario, tmp_path_factory) -> xr.Dataset:
    return campaign(tmp_path_factory.mktemp("campaign"), scenario)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _lines(ax, colour=None, ls=None):
    out = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]
    if colour is not None:
        out = [ln for ln in out if matplotlib.colors.same_color(ln.get_color(), colour)]
    if ls is not None:
        out = [ln for ln in out if ln.get_linestyle() == ls]
    return out


def _assert_readable(fig):
    """Every axes with data has both axis labels with a unit in brackets, and a legend."""
    for ax in fig.axes:
        if ax.get_label() == "<colorbar>":
            continue
        assert "(" in ax.get_xlabel() and ")" in ax.get_xlabel(), ax.get_xlabel()
        assert "(" in ax.get_ylabel() and ")" in ax.get_ylabel(), ax.get_ylabel()
        assert ax.get_legend() is not None


def test_colour_tables_follow_the_paper():
    # Paper section 7.3: "green line ... optimal, orange ... random, purple ... fixed".
    green, orange, purple = (matplotlib.colors.to_rgb(plots.STRATEGY_COLOURS[k])
                             for k in ("mdp", "random", "fixed"))
    assert green[1] > max(green[0], green[2])
    assert orange[0] > orange[1] > orange[2]
    assert purple[2] > purple[1] and purple[0] > purple[1]
    # No two strategies, and no two filters, share a colour.
    for table in (plots.STRATEGY_COLOURS, plots.FILTER_COLOURS, plots.SCENARIO_COLOURS):
        assert len(set(table.values())) == len(table)


def test_trajectories(ds, scenario):
    case, run = 1, 0  # random × ckf
    fig = plots.plot_trajectories(ds, scenario, case=case, runs=(run,), bearing_lines=6)
    _assert_readable(fig)
    ax = fig.axes[0]
    colour = plots.STRATEGY_COLOURS["random"]
    obs = ds["observer"].values[case, run]
    truth = ds["truth"].values[case, run, :, :2]
    # Selection only: the drawn observer and truth paths are the dataset's (exact).
    (path,) = [ln for ln in _lines(ax, colour) if len(ln.get_xdata()) == obs.shape[0]]
    np.testing.assert_array_equal(np.column_stack(path.get_data()), obs)
    assert any(np.array_equal(np.column_stack(ln.get_data()), truth)
               for ln in _lines(ax, plots.TRUTH_COLOUR))
    # Bearing lines: start on the observer, direction = measured bearing clockwise from
    # north (atan2(dx, dy), docs/design.rst), length = true range. The end point then lies
    # within r·|noise| of the true target; |noise| < 5σ = 2.5° for 6 draws (p ≈ 3e-6).
    blines = [ln for ln in ax.get_lines()
              if matplotlib.colors.same_color(ln.get_color(), plots.BEARING_COLOUR)
              and len(ln.get_xdata()) == 2]
    assert len(blines) == 6
    theta = ds["bearings"].values[case, run]
    for ln in blines:
        (x0, x1), (y0, y1) = ln.get_xdata(), ln.get_ydata()
        k = int(np.flatnonzero(np.all(obs == [x0, y0], axis=1))[0])
        assert k >= 1  # step 0 has no bearing
        np.testing.assert_allclose(wrap_angle(np.arctan2(x1 - x0, y1 - y0) - theta[k]), 0,
                                   atol=1e-12)
        r = np.hypot(*(truth[k] - obs[k]))
        assert np.hypot(x1 - truth[k, 0], y1 - truth[k, 1]) < r * np.deg2rad(2.5)
    # Threat layers: contours of the potential, one dotted cut-off circle per threat at its
    # d_lim (default 20 km) and one filled disc per keep-out radius > 0.
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    discs = [c for c in circles if c.get_fill()]
    assert [c.get_radius() for c in discs] == [1.5]
    np.testing.assert_array_equal(discs[0].center, [8.0, 12.0])
    cutoffs = [c for c in circles if not c.get_fill()]
    assert [c.get_radius() for c in cutoffs] == [20.0, 20.0]
    assert [tuple(c.center) for c in cutoffs] == [(8.0, 12.0), (20.0, 15.0)]
    assert any(c.__class__.__name__ == "QuadContourSet" for c in ax.collections)


def test_trajectories_without_threats(scenario, tmp_path):
    sc = scenario.with_overrides({"threats": [], "duration_s": 50.0})
    small = campaign(tmp_path, sc, [("fixed", "ckf")], 1)
    fig = plots.plot_trajectories(small, sc, bearing_lines=0)
    ax = fig.axes[0]
    assert not ax.patches and not ax.collections
    assert len(fig.axes) == 1  # no colour bar without a potential


def test_rmse_by_strategy_and_filter(ds):
    fig = plots.plot_rmse(ds, by="strategy")
    _assert_readable(fig)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    t = ds["time_s"].values / 60.0
    for case, name in ((0, "fixed"), (1, "random")):  # the ckf cases
        colour = plots.STRATEGY_COLOURS[name]
        (rmse,) = _lines(ax, colour, "-")
        (bound,) = _lines(ax, colour, "--")
        np.testing.assert_array_equal(rmse.get_xdata(), t)
        # Recomputed from the runs of ds: the stored reductions to round-off.
        np.testing.assert_allclose(rmse.get_ydata(), ds["rmse"].values[case], rtol=1e-12)
        np.testing.assert_allclose(bound.get_ydata(), ds["pcrlb"].values[case], rtol=1e-12)
    assert len(_lines(ax)) == 4  # random × ekf is not a strategy comparison at fixed ckf

    fig = plots.plot_rmse(ds, by="filter", strategy="random")
    ax = fig.axes[0]
    for case, name in ((1, "ckf"), (2, "ekf")):
        (rmse,) = _lines(ax, plots.FILTER_COLOURS[name], "-")
        np.testing.assert_allclose(rmse.get_ydata(), ds["rmse"].values[case], rtol=1e-12)
        assert len(_lines(ax, plots.FILTER_COLOURS[name], "--")) == 1
    with pytest.raises(ValueError, match="by must be"):
        plots.plot_rmse(ds, by="scenario")


def test_xy_error(ds):
    other = ds.isel(case=[1, 0, 2])
    fig = plots.plot_xy_error({"scenario3": ds, "scenario4": other})
    _assert_readable(fig)
    assert len(fig.axes) == 2 and all(ax.get_yscale() == "log" for ax in fig.axes)
    for axis, ax in enumerate(fig.axes):
        for name, d in (("scenario3", ds), ("scenario4", other)):
            colour = plots.SCENARIO_COLOURS[name]
            # Independent reduction: root mean square over runs of the axis error.
            err = d["estimate"].values[0, :, :, axis] - d["truth"].values[0, :, :, axis]
            expected = np.sqrt(np.mean(err**2, axis=0))
            (rmse,) = _lines(ax, colour, "-")
            np.testing.assert_allclose(rmse.get_ydata(), expected, rtol=1e-12)
            (bound,) = _lines(ax, colour, "--")
            name_b = ("pcrlb_x", "pcrlb_y")[axis]
            np.testing.assert_array_equal(bound.get_ydata(), d[name_b].values[0])
    with pytest.raises(KeyError, match="pcrlb_x"):
        plots.plot_xy_error({"s": ds.drop_vars(["pcrlb_x", "pcrlb_y", "pcrlb_axis_run"])})


def test_a_run_subset_draws_its_own_rmse_and_bound(ds):
    # ds.isel(run=[1]) still carries the campaign's all-run rmse, pcrlb and pcrlb_x: the
    # curves must be run 1's own (its error and its bound), not the 3-run reductions.
    one = ds.isel(run=[1])
    err = ds["estimate"].values[0, 1] - ds["truth"].values[0, 1]  # fixed × ckf, run 1
    ax = plots.plot_rmse(one, by="strategy").axes[0]
    colour = plots.STRATEGY_COLOURS["fixed"]
    (rmse,) = _lines(ax, colour, "-")
    (bound,) = _lines(ax, colour, "--")
    np.testing.assert_allclose(rmse.get_ydata(), np.hypot(err[:, 0], err[:, 1]), rtol=1e-12)
    np.testing.assert_allclose(bound.get_ydata(), ds["pcrlb_run"].values[0, 1], rtol=1e-12)
    assert not np.allclose(rmse.get_ydata()[1:], ds["rmse"].values[0, 1:])
    assert "(1 runs)" in ax.get_title()
    ax = plots.plot_xy_error({"s": one}).axes[0]
    (xbound,) = _lines(ax, plots._colour(plots.SCENARIO_COLOURS, "s"), "--")
    np.testing.assert_allclose(xbound.get_ydata(), ds["pcrlb_axis_run"].values[0, 1, :, 0],
                               rtol=1e-12)


def test_comparisons_hold_the_name_most_cases_share(ds):
    # fixed × ckf, random × ckf, random × ekf. The strategy comparison holds ckf (two
    # cases), the filter comparison random (two cases; fixed has one).
    assert plots.cases_by(ds, "strategy") == [0, 1]
    assert plots.cases_by(ds, "filter") == [1, 2]
    assert plots.cases_by(ds, "filter", strategy="fixed") == [0]
    # On a tie, the main case's: mdp × ckf with ekf × fixed compares nothing.
    two = ds.isel(case=[0, 2]).assign_coords(strategy=("case", ["mdp", "fixed"]))
    assert plots.cases_by(two, "strategy") == [0] and plots.cases_by(two, "filter") == [0]
    # The NEES and RMSE/PCRLB figures draw the filter comparison's cases.
    ax = plots.plot_nees(ds).axes[0]
    assert {ln.get_label() for ln in ax.get_lines()} >= {"random × ckf", "random × ekf"}
    assert "fixed × ckf" not in {ln.get_label() for ln in ax.get_lines()}
    # A held name no case uses is an error naming it, not every case drawn in one colour.
    with pytest.raises(ValueError, match="strategy 'mdp': no case"):
        plots.plot_rmse(ds, by="filter", strategy="mdp")
    with pytest.raises(ValueError, match="filter 'pf': no case"):
        plots.plot_strategy_trajectories(ds, None, filter="pf")


def test_fisher_information(ds):
    fig = plots.plot_fisher_information({"scenario4": ds})
    _assert_readable(fig)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    (line,) = _lines(ax)
    info = ds["information"].values[0]  # case 0, (runs, K+1), NaN at step 0
    expected = np.cumsum(np.nan_to_num(info), axis=1).mean(axis=0)
    # Step 0 accumulates nothing (0 is hidden on the log axis as NaN).
    assert np.isnan(line.get_ydata()[0])
    np.testing.assert_allclose(line.get_ydata()[1:], expected[1:], rtol=1e-12)


def test_strategy_trajectories(ds, scenario):
    fig = plots.plot_strategy_trajectories(ds, scenario, run=2)
    _assert_readable(fig)
    ax = fig.axes[0]
    for case, name in ((0, "fixed"), (1, "random")):
        (path,) = _lines(ax, plots.STRATEGY_COLOURS[name])
        np.testing.assert_array_equal(np.column_stack(path.get_data()),
                                      ds["observer"].values[case, 2])
    # Same draws: every case of a run shares its truth, so one truth line is drawn.
    np.testing.assert_array_equal(ds["truth"].values[0, 2], ds["truth"].values[1, 2])
    assert len(_lines(ax, plots.TRUTH_COLOUR)) == 1


def test_nees_draws_the_pointwise_and_the_joint_band(ds):
    # RUNS = 3 runs of a 4-state target over the 20 steps after the first: the shaded
    # band is nees_band(3, 4) and the dashed lines nees_band(3, 4, steps=20), wider.
    fig = plots.plot_nees(ds)
    ax = fig.axes[0]
    lo, hi = bo.metrics.nees_band(RUNS, 4)
    jlo, jhi = bo.metrics.nees_band(RUNS, 4, steps=20)
    assert jlo < lo and jhi > hi
    dashed = sorted(ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_linestyle() == "--")
    np.testing.assert_allclose(dashed, [jlo, jhi])
    (band,) = ax.patches
    np.testing.assert_allclose([band.get_y(), band.get_y() + band.get_height()], [lo, hi])


def test_case_selection(ds):
    assert plots.case_label(ds, 2) == "random × ekf"
    assert plots.case_index(ds, "random", "ekf") == 2
    assert plots.case_index(ds, "mdp", "ckf") is None
    assert plots.primary_case(ds) == 0  # no mdp × ckf: the first case


def test_titles_name_the_target_and_the_reward(ds):
    # A target's view (plots.target_view sets target_name): every per-target figure says
    # which target it shows; the information figure's title follows reward_name.
    view = ds.copy()
    view.attrs = {**ds.attrs, "target_name": "far"}
    for fig in (plots.plot_rmse(view), plots.plot_bound_ratio(view), plots.plot_nees(view)):
        assert "target far:" in fig.axes[0].get_title()
    assert "target" not in plots.plot_rmse(ds).axes[0].get_title()
    assert plots.plot_fisher_information({"s": ds}).axes[0].get_title().startswith(
        "Fisher information")
    logdet = ds.copy()
    logdet.attrs = {**ds.attrs, "reward_name": "logdet"}
    assert plots.plot_fisher_information({"s": logdet}).axes[0].get_title().startswith(
        "Log-det information gain")
