"""HTML report: self-contained, complete, truthful observations, renders in Chromium."""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import bearingsonly as bo
import headless
from bearingsonly import metrics, report
from bearingsonly.bounds import pcrlb
from bearingsonly.montecarlo import load_results, run_campaign
from test_plots import CASES, RUNS, SCENARIO


@pytest.fixture(scope="module")
def scenario() -> bo.Scenario:
    return bo.parse_scenario(SCENARIO)


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory, scenario) -> Path:
    out = tmp_path_factory.mktemp("campaign")
    run_campaign(scenario, runs=RUNS, seed=0, cases=CASES, workers=1, out=out)
    return out


@pytest.fixture(scope="module")
def written(campaign_dir) -> Path:
    return report.write_report(campaign_dir)


def test_sign_changes_hand_cases():
    # Hand-counted: 1 -> 2 -> -1 -> -3 -> 4 (0 skipped) changes sign twice.
    assert report.sign_changes([1, 0, 2, -1, -3, 4]) == 2
    assert report.sign_changes([]) == 0
    assert report.sign_changes([np.nan, 1.0, -1.0, np.nan, 1.0]) == 2
    # Entries within the tolerance count as zero (skipped).
    assert report.sign_changes([1.0, -1e-12, 1.0], tol=1e-9) == 0
    assert report.sign_changes([1.0, -1e-12, 1.0]) == 2


def _one_run(xs, course) -> xr.Dataset:
    """One case, one run: observer along the x axis, static target at (0, 10)."""
    n = len(xs)
    obs = np.stack([np.asarray(xs, dtype=float), np.zeros(n)], axis=-1)[None, None]
    return xr.Dataset({
        "observer": (("case", "run", "step", "xy"), obs),
        "truth": (("case", "run", "step", "state"),
                  np.broadcast_to([0.0, 10.0, 0.0, 0.0], (1, 1, n, 4))),
        "course": (("case", "run", "step"), np.asarray(course, dtype=float)[None, None]),
    })


def test_weave_counts_hand_case():
    # Observer -3 -> -1 -> 1 -> 3 -> 1 with courses 0, 0, 0, 0, π: turns 0, 0, 0, π, a
    # single turn and no reversal. True bearing atan2(0 - x, 10): decreasing while x
    # increases, increasing on the way back: one sign change of the bearing rate.
    w = report.weave_counts(_one_run([-3, -1, 1, 3, 1], [0, 0, 0, 0, np.pi]), 0)
    assert w.turn_reversals.tolist() == [0]
    assert w.bearing_rate_changes == 1
    # Turns +0.3, +0.3, −0.3, 0, +0.3: two reversals (the straight leg is skipped);
    # the observer moves monotonically in x, so the bearing rate keeps its sign.
    course = np.cumsum([0.0, 0.3, 0.3, -0.3, 0.0, 0.3])
    w = report.weave_counts(_one_run([-5, -3, -1, 1, 3, 5], course), 0)
    assert w.turn_reversals.tolist() == [2]
    assert w.bearing_rate_changes == 0


def test_axis_bounds(campaign_dir, scenario):
    with load_results(campaign_dir) as ds:
        ds = ds.load()
    bare = ds.drop_vars(["pcrlb_x", "pcrlb_y"])
    out = report.with_axis_bounds(bare, scenario)
    # Step 0 is the prior: the bound is P0's position std exactly (10 km, docs/design.rst).
    np.testing.assert_allclose(out["pcrlb_x"].values[:, 0], 10.0, rtol=1e-12)
    np.testing.assert_allclose(out["pcrlb_y"].values[:, 0], 10.0, rtol=1e-12)
    # Three ways to the same bound: the campaign's streamed reduction (ds), this one
    # from the per-run bounds (out), and a batched recomputation here from the flown
    # paths with P0 (this scenario's runs start from P0: init = "gaussian"); and the
    # per-axis variances add up to the position bound of simulate() (root mean square
    # over runs).
    n = scenario.motion().ndim
    bound = pcrlb(ds["truth"].values[..., :n], ds["observer"].values, scenario.motion(),
                  scenario.sensor_model(), scenario.prior_cov())
    var = bound[..., [0, 1], [0, 1]].mean(axis=1)
    for i, name in enumerate(("pcrlb_x", "pcrlb_y")):
        np.testing.assert_allclose(out[name], ds[name], rtol=1e-12)  # rounding only
        np.testing.assert_allclose(out[name], np.sqrt(var[..., i]), rtol=1e-9)
    np.testing.assert_allclose(
        np.hypot(out["pcrlb_x"], out["pcrlb_y"]), metrics.rms_bound(ds["pcrlb_run"], axis=1),
        rtol=1e-9,
    )
    assert "pcrlb_x" not in bare  # the input is not modified
    assert report.with_axis_bounds(ds, scenario) is ds  # present: kept


def test_report_is_complete_and_self_contained(written, campaign_dir, scenario):
    assert written == campaign_dir / "report.html"
    page = written.read_text(encoding="utf-8")
    # The page points to the package's documentation, never to notes it does not ship.
    assert "DESIGN" not in page and "STYLE" not in page
    # Self-contained: every image is inline base64, nothing is fetched.
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in page and "https://" not in page
    # The embedded images are the PNGs written beside the page, byte for byte.
    pngs = sorted(campaign_dir.glob("fig_*.png"))
    keys = {p.stem.removeprefix("fig_") for p in pngs}
    # Two strategies and two filters: every per-campaign figure is there.
    assert keys == {"trajectories", "xy_error", "strategy_trajectories", "rmse_strategy",
                    "rmse_filter", "bound_ratio", "nees", "fisher_information"}
    embedded = {base64.b64decode(s.split(",", 1)[1]) for s in srcs}
    assert embedded == {p.read_bytes() for p in pngs}
    assert all(b.startswith(b"\x89PNG\r\n\x1a\n") for b in embedded)
    # Captions carry the paper's figure numbers (13, 14, 15, 12; no counterpart for the
    # trajectories of a custom scenario).
    for number in (12, 13, 14, 15):
        assert f"paper figure {number})" in page
    assert "no paper counterpart" in page
    # Parameters, reward unit system and terminal reward, the summary's every field.
    assert "observer.speed_km_s" in page and "reward.epsilon" in page
    assert html.escape((campaign_dir / "scenario.toml").read_text(encoding="utf-8")) in page
    assert "bearing and sigma in deg, range in km, time in s" in page
    assert "Terminal reward used: <b>closing" in page  # the default planner
    assert "The MDP planner: preset &#x27;default&#x27; (the measured best)" in page
    summary = json.loads((campaign_dir / "summary.json").read_text())
    for case in summary["cases"]:
        assert f"{case['final_rmse_km']:.4g}" in page
    for title in ("final RMSE", "final PCRLB", "min threat distance", "keep-out violations",
                  "mean NEES", "median planning time", "information term of the reward",
                  "Accumulated information (19) (deg⁻¹ km⁻²)"):
        assert title in page
    # Atomic writes leave no temporary files behind.
    assert not list(campaign_dir.glob(".*.tmp"))


def test_observations_state_the_numbers(campaign_dir, written):
    c = report.load_campaign(campaign_dir)
    facts = report.observations(c)
    s = {(x["strategy"], x["filter"]): x for x in c.summary["cases"]}
    ra, rf = s[("random", "ckf")]["final_rmse_km"], s[("fixed", "ckf")]["final_rmse_km"]
    (line,) = [f for f in facts if f.startswith("random beats fixed (ckf)")]
    assert line.startswith(f"random beats fixed (ckf): {'yes' if ra < rf else 'no'}:")
    assert f"random {ra:.3g} km vs fixed {rf:.3g} km" in line
    # One S-shape indicator per case, with the counts of weave_counts.
    for k in range(3):
        w = report.weave_counts(c.dataset, k)
        label = f"S-shape indicator, {bo.plots.case_label(c.dataset, k)}:"
        (line,) = [f for f in facts if f.startswith(label)]
        assert f"median {float(np.median(w.turn_reversals)):g}" in line
        assert f"mean path {w.bearing_rate_changes}." in line
    # The fixed strategy flies straight unless a keep-out radius forces it off (none
    # here: the line of sight clears the 1.5 km disc at (8, 12)), so it never reverses.
    assert report.weave_counts(c.dataset, 0).turn_reversals.tolist() == [0] * RUNS
    page = written.read_text(encoding="utf-8")
    assert "random beats fixed (ckf)" in page


@pytest.mark.slow
def test_index_links_every_scenario(tmp_path, written, campaign_dir, scenario):
    # ``written``: the campaign's report exists before it is copied (not left to
    # whichever test ran first).
    second = tmp_path / "runs" / "other"
    shutil.copytree(campaign_dir, second)
    index = report.write_index(tmp_path / "repro", [campaign_dir, second])
    page = index.read_text(encoding="utf-8")
    links = re.findall(r'<a href="([^"]+)"', page)
    assert len(links) == 2 * 3  # one row per case, 3 cases per campaign
    for link in set(links):
        assert (index.parent / link).resolve().is_file()
    # Figure 12 from every campaign; 13-15 from the one with several cases. This custom
    # scenario is in none of the groups of figures 3, 7 and 11.
    names = {p.name for p in index.parent.glob("fig_*.png")}
    assert names == {"fig_fisher_information.png", "fig_strategy_trajectories.png",
                     "fig_rmse_strategy.png", "fig_rmse_filter.png",
                     "fig_planning_limit.png"}  # every campaign computes the limit


# --------------------------------------------------------------------------- browser

_CHECK_SCRIPT = """
<script>
window.addEventListener("load", function () {
  var imgs = Array.from(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var el = document.createElement("div");
  el.id = "imgcheck";
  el.textContent = "IMAGES " + imgs.length + " BROKEN " + bad.length;
  document.body.appendChild(el);
});
</script>
"""


def _chromium() -> str:
    return headless.chromium()  # skips without a browser, fails under CI


def _run_chromium(browser: str, profile: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [browser, *headless.FLAGS, f"--user-data-dir={profile}", *args]
    # Start-up takes about a second here; 90 s leaves room for a loaded CI machine.
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)


def _browser_check(browser: str, page: Path, work: Path) -> tuple[int, int, float]:
    """(images, broken images, share of the most common screenshot colour)."""
    probe = work / f"probe_{page.stem}.html"
    probe.write_text(page.read_text(encoding="utf-8").replace("</body>", _CHECK_SCRIPT
                                                               + "</body>"), encoding="utf-8")
    dom = _run_chromium(browser, work / "profile", "--virtual-time-budget=10000",
                        "--dump-dom", probe.as_uri())
    m = re.search(r"IMAGES (\d+) BROKEN (\d+)", dom.stdout)
    assert m, f"the check script did not run: rc={dom.returncode} {dom.stderr[-500:]}"
    shot = work / f"shot_{page.stem}.png"
    run = _run_chromium(browser, work / "profile", f"--screenshot={shot}",
                        "--window-size=1200,2000", page.as_uri())
    assert shot.is_file(), f"no screenshot: rc={run.returncode} {run.stderr[-500:]}"
    import matplotlib.image

    rgb = np.round(matplotlib.image.imread(shot)[..., :3] * 255).astype(np.uint32)
    # One integer per colour, then a histogram (np.unique over rows takes ~10 s here).
    counts = np.bincount(((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]).ravel())
    return int(m.group(1)), int(m.group(2)), float(counts.max() / counts.sum())


@pytest.mark.slow
def test_report_renders_in_chromium(written, tmp_path):
    browser = _chromium()
    # The checker itself must be able to fail: a blank page and a broken image.
    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><body></body></html>", encoding="utf-8")
    broken = tmp_path / "broken.html"
    broken.write_text('<!DOCTYPE html><html><body><h1>x</h1>'
                      '<img src="data:image/png;base64,AAAA"></body></html>', encoding="utf-8")
    n, bad, share = _browser_check(browser, blank, tmp_path)
    assert (n, bad) == (0, 0) and share > 0.999
    n, bad, _ = _browser_check(browser, broken, tmp_path)
    assert (n, bad) == (1, 1)
    # The report: eight figures, none broken, and a page that is not one colour (the
    # white background of a text-and-figures page covers well under 99 %).
    n, bad, share = _browser_check(browser, written, tmp_path)
    assert n == 8 and bad == 0
    assert share < 0.99, f"page looks blank: {share:.1%} of the pixels are one colour"


@pytest.mark.slow
def test_report_of_one_case_static_target_without_threats(tmp_path):
    # Scenario 1's kind: static target, no threats, the MDP alone (short, small planner).
    sc = bo.parse_scenario({
        "name": "static1", "duration_s": 40.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [30.0, 40.0]},
        "observer": {"position_km": [0.0, 0.0]},
        "planner": {"horizon_s": 20.0, "replan_every_s": 20.0, "grid_points": 4,
                    "samples": 50},
    })
    run_campaign(sc, runs=1, seed=0, cases=[("mdp", "ckf")], workers=1, out=tmp_path)
    page = report.write_report(tmp_path).read_text(encoding="utf-8")
    names = {p.name for p in tmp_path.glob("fig_*.png")}
    # One strategy and one filter: no comparison figures (the filter's bound ratio and
    # NEES are in every report).
    assert names == {"fig_trajectories.png", "fig_xy_error.png", "fig_bound_ratio.png",
                     "fig_nees.png", "fig_fisher_information.png"}
    assert page.count('src="data:image/png;base64,') == 5
    assert "beats" not in page and "Keep-out violations" not in page
    assert "S-shape indicator, mdp × ckf:" in page


def test_comparison_campaign_skips_campaigns_of_several_targets():
    # Without scenario4, the comparison figures took the first campaign of several cases,
    # three_targets among them, and plot_rmse failed on its (target, step) curves.
    from types import SimpleNamespace

    import xarray as xr

    from bearingsonly.report import _comparison_campaign

    multi = SimpleNamespace(name="three_targets",
                            dataset=xr.Dataset(coords={"case": [0, 1], "target": [0, 1, 2]}))
    single = SimpleNamespace(name="scenario6", dataset=xr.Dataset(coords={"case": [0, 1]}))
    assert _comparison_campaign([multi, single]) is single
    assert _comparison_campaign([multi]) is None


def test_information_is_labelled_by_the_reward_that_computed_it():
    # With [reward] name = "logdet" the information variable holds log-det gains (nats),
    # and every label called it the Fisher information (19).
    import xarray as xr

    from bearingsonly import plots

    info = xr.Dataset(attrs={"reward_name": "information", "reward_angle_unit": "deg"})
    logdet = xr.Dataset(attrs={"reward_name": "logdet"})
    old = xr.Dataset(attrs={"reward_angle_unit": "rad"})  # written before reward_name
    assert plots.information_label({"a": info}) == "information (19) (deg⁻¹ km⁻²)"
    assert plots.information_label({"a": old}) == "information (19) (rad⁻¹ km⁻²)"
    assert plots.information_label({"a": logdet}) == "log-det information gain (nats)"
    assert plots.information_label({"a": info, "b": logdet}) == (
        "information term of each reward")


def test_summary_table_shows_each_target_on_its_own_line():
    # The multi-target "targets" column printed the list's Python repr, floats unrounded.
    from bearingsonly.report import _cell

    cell = _cell([{"name": "near", "final_rmse_km": 0.026391234},
                  {"name": "far<", "final_rmse_km": 0.0611}])
    assert cell == "name near, final_rmse_km 0.02639<br>name far&lt;, final_rmse_km 0.0611"
