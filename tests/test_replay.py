"""The report's replay: data encoding, ellipses, run selection, size, and a real browser.

The browser tests open generated reports in headless Chromium (Playwright on the
system's browser, see ``headless.py``), drive the controls as a user would and compare
the drawn state, exposed as ``data-*`` attributes of ``#bo-replay``, with ``results.nc``.
Positions are embedded to 0.1 m (``quanta = 10_000`` per km), so they must agree within
half of that, 5e-5 km, plus float rounding: the tolerance is 6e-5 km.
"""

from __future__ import annotations

import base64
import json
import math
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import bearingsonly as bo
import headless
from bearingsonly import replay, report
from bearingsonly.montecarlo import load_results, run_campaign, scenario_toml, summarize
from bearingsonly.scenarios import resolve_scenario
from test_plots import CASES, RUNS, SCENARIO

POS_TOL = 6e-5  # km: half the 1e-4 km quantum, plus rounding

STATIC = {
    # Scenario 1's kind, short: a static target, no threats, the MDP on a tiny planner.
    "name": "static1", "duration_s": 60.0, "dt_s": 10.0,
    "target": {"motion": "static", "position_km": [30.0, 40.0]},
    "observer": {"position_km": [0.0, 0.0]},
    "planner": {"horizon_s": 20.0, "replan_every_s": 20.0, "grid_points": 4, "samples": 50},
}


@pytest.fixture(scope="module")
def scenario() -> bo.Scenario:
    return bo.parse_scenario(SCENARIO)


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory, scenario) -> Path:
    """3 runs of 3 cases (fixed/random × ckf, random × ekf), 20 steps, two threats."""
    out = tmp_path_factory.mktemp("replay_campaign")
    run_campaign(scenario, runs=RUNS, seed=0, cases=CASES, workers=1, out=out)
    report.write_report(out)
    return out


@pytest.fixture(scope="module")
def ds(campaign_dir) -> xr.Dataset:
    with load_results(campaign_dir) as d:
        return d.load()


@pytest.fixture(scope="module")
def static_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay_static")
    sc = bo.parse_scenario(STATIC)
    run_campaign(sc, runs=2, seed=0, cases=[("mdp", "ckf")], workers=1, out=out)
    report.write_report(out)
    return out


def _payload(page: str) -> dict:
    start = page.index('<script type="application/json" id="bo-replay-data">')
    start = page.index(">", start) + 1
    return json.loads(page[start:page.index("</script>", start)])


# --------------------------------------------------------------------------- encoding


def test_channel_bytes_hand_case():
    # v = 1.0, 1.0002, 0.9999 km at 10^4 quanta: q = 10000, 10002, 9999; differences
    # 10000, 2, -3; zigzag (2d, or -2d-1 below 0) 20000, 4, 5. 20000 = 0x4E20, so the
    # byte planes are [0x20, 4, 5], [0x4E, 0, 0], [0, 0, 0], [0, 0, 0].
    ch = replay.encode_channel([[[1.0, 1.0002, 0.9999]]], 10_000)
    planes = zlib.decompress(base64.b64decode(ch["data"]))
    assert planes == bytes([0x20, 4, 5, 0x4E, 0, 0, 0, 0, 0, 0, 0, 0])
    assert ch["shape"] == [1, 1, 3] and ch["quanta"] == 10_000 and "missing" not in ch
    np.testing.assert_allclose(replay.decode_channel(ch), [[[1.0, 1.0002, 0.9999]]],
                               atol=1e-12)


def test_channel_round_trip():
    rng = np.random.default_rng(3)
    # Random walks of positions (km) over 2 cases, 4 runs, 50 steps, with a wide start.
    v = np.cumsum(rng.normal(0.0, 2.0, (2, 4, 50)), axis=-1) + rng.uniform(-300, 300,
                                                                             (2, 4, 1))
    v[0, 1, 0] = np.nan
    v[1, 3, 7] = np.inf
    ch = replay.encode_channel(v, 10_000)
    back = replay.decode_channel(ch)
    bad = ~np.isfinite(v)
    np.testing.assert_array_equal(np.isnan(back), bad)  # missing exactly where it was
    assert np.max(np.abs(back[~bad] - v[~bad])) <= 0.5e-4 + 1e-12  # half a quantum
    # Log channels: a relative resolution (half of 1e-4 in log, i.e. 5e-5 relative).
    bound = np.exp(rng.uniform(-6, 3, (2, 4, 50)))  # 2.5 m .. 20 km
    back = replay.decode_channel(replay.encode_channel(bound, 10_000, log=True))
    assert np.max(np.abs(back / bound - 1.0)) <= 5.001e-5
    # A value that does not fit int32 at the resolution (2e5 km at 0.1 m: a diverged
    # estimate) is missing, not wrapped, and does not stop the report (it raised).
    back = replay.decode_channel(replay.encode_channel([[[1.0, 2.0e5, -3.0]]], 10_000))
    np.testing.assert_array_equal(back, [[[1.0, np.nan, -3.0]]])


def test_error_ellipse_hand_cases():
    # diag(4, 1): σ = 2 and 1, so the 2σ axes are 4 and 2 along x.
    a, b, phi = replay.error_ellipse(4.0, 1.0, 0.0)
    assert (float(a), float(b), float(phi)) == (4.0, 2.0, 0.0)
    # [[2.5, 1.5], [1.5, 2.5]] has eigenvalues 4 (along (1, 1)) and 1: axes 4 and 2 at 45°.
    a, b, phi = replay.error_ellipse(2.5, 2.5, 1.5)
    np.testing.assert_allclose([a, b, phi], [4.0, 2.0, math.pi / 4], rtol=1e-12)
    # diag(1, 9): the major axis is y (90°), axes 6 and 2.
    a, b, phi = replay.error_ellipse(1.0, 9.0, 0.0)
    np.testing.assert_allclose([a, b, phi], [6.0, 2.0, math.pi / 2], rtol=1e-12)
    # Any SPD matrix: the ends of both axes lie on the contour p' P^-1 p = 2² = 4.
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = rng.normal(size=(2, 2))
        P = m @ m.T + 1e-3 * np.eye(2)
        a, b, phi = replay.error_ellipse(P[0, 0], P[1, 1], P[0, 1])
        u = np.array([math.cos(phi), math.sin(phi)])
        w = np.array([-u[1], u[0]])
        for p in (a * u, b * w):
            assert p @ np.linalg.solve(P, p) == pytest.approx(4.0, rel=1e-9)


# --------------------------------------------------------------------------- payload


def test_payload_matches_results(ds, scenario):
    p = replay.replay_payload(ds, scenario)
    assert p["format"] == replay.REPLAY_FORMAT
    assert [c["label"] for c in p["cases"]] == ["fixed × ckf", "random × ckf", "random × ekf"]
    assert p["runs"] == [0, 1, 2] and p["runs_total"] == 3  # all three runs fit
    assert p["steps"] == 20 and p["time_s"] == [10.0 * k for k in range(21)]
    assert p["correlation"] is True and p["plans"] is False
    ch = {name: replay.decode_channel(c) for name, c in p["channels"].items()}
    obs, truth, est = ds["observer"].values, ds["truth"].values, ds["estimate"].values
    # The truth is the same in every case of a run (shared draws): embedded once.
    assert p["channels"]["truth_x"]["shape"] == [1, 3, 21]
    assert p["channels"]["observer_x"]["shape"] == [3, 3, 21]
    for name, ref in (("observer_x", obs[..., 0]), ("observer_y", obs[..., 1]),
                      ("estimate_x", est[..., 0]), ("estimate_y", est[..., 1]),
                      ("truth_x", truth[:1, ..., 0]), ("truth_y", truth[:1, ..., 1])):
        np.testing.assert_allclose(ch[name], ref, rtol=0, atol=POS_TOL, err_msg=name)
    # Ellipses from the stored covariance; the bearing is missing at step 0 only.
    std, cov = ds["estimate_std"].values, ds["estimate_cov_xy"].values
    a, b, _ = replay.error_ellipse(std[..., 0] ** 2, std[..., 1] ** 2, cov)
    np.testing.assert_allclose(ch["ellipse_a"], a, rtol=6e-5)
    np.testing.assert_allclose(ch["ellipse_b"], b, rtol=6e-5)
    assert np.all(np.isnan(ch["bearing"][..., 0])) and np.isfinite(ch["bearing"][..., 1:]).all()
    np.testing.assert_allclose(ch["bearing"][..., 1:], ds["bearings"].values[..., 1:],
                               atol=6e-6)
    np.testing.assert_allclose(ch["pcrlb"], ds["pcrlb_run"].values, rtol=6e-5)
    # Threats as in the scenario; the initial view holds every path and keep-out disc.
    assert p["threats"] == [{"x": 8.0, "y": 12.0, "keepout": 1.5, "d_lim": 20.0},
                            {"x": 20.0, "y": 15.0, "keepout": 0.0, "d_lim": 20.0}]
    x0, x1, y0, y1 = p["extent"]
    for xy in (obs, truth[..., :2]):
        assert x0 < xy[..., 0].min() and xy[..., 0].max() < x1
        assert y0 < xy[..., 1].min() and xy[..., 1].max() < y1
    assert x0 < 8.0 - 1.5 and y0 < 12.0 - 1.5
    # The potential raster: 256 x 256 levels, darkest (255) near the threats.
    pot = p["potential"]
    level = np.frombuffer(zlib.decompress(base64.b64decode(pot["data"])), np.uint8)
    assert level.size == 256 * 256 and level.max() == 255 and level.min() == 0
    assert pot["extent"] == [8.0 - 20.0, 20.0 + 20.0, 12.0 - 20.0, 15.0 + 20.0]


def test_results_without_covariance_cross_term(ds, scenario):
    # Results written before estimate_cov_xy: axis-aligned ellipses, and the page says so.
    old = ds.drop_vars("estimate_cov_xy")
    p = replay.replay_payload(old, scenario)
    assert p["correlation"] is False
    std = old["estimate_std"].values
    a = replay.decode_channel(p["channels"]["ellipse_a"])
    np.testing.assert_allclose(a, 2 * np.maximum(std[..., 0], std[..., 1]), rtol=6e-5)
    assert "axis-aligned" in replay.replay_section(old, scenario)
    assert "axis-aligned" not in replay.replay_section(ds, scenario)


def test_run_limits(ds, scenario):
    p = replay.replay_payload(ds, scenario, max_runs=2)
    assert p["runs"] == [0, 1] and p["runs_total"] == 3
    assert p["channels"]["observer_x"]["shape"] == [3, 2, 21]
    # A byte budget below one run's data still embeds run 0.
    assert replay.replay_payload(ds, scenario, max_bytes=1000)["runs"] == [0]
    # The largest number of runs within the budget: two runs' size fits two, not three.
    two = len(replay._json(replay.replay_payload(ds, scenario, max_runs=2)))
    assert replay.replay_payload(ds, scenario, max_bytes=two)["runs"] == [0, 1]
    assert replay.replay_payload(ds, scenario, max_bytes=two - 1)["runs"] == [0]
    assert replay.runs_text([0, 1, 2], 3) == "runs 0–2 of 3 (all)"
    assert replay.runs_text([0, 1], 3) == "runs 0–1 of 3"
    assert replay.runs_text([0], 1) == "run 0 of 1 (all)"
    assert "Embedded: runs 0–1 of 3, 3 cases, 20 steps" in replay.replay_section(
        ds, scenario, max_runs=2)


def test_report_embeds_the_replay_once(campaign_dir):
    page = (campaign_dir / "report.html").read_text(encoding="utf-8")
    assert page.count('<section id="bo-replay"') == 1
    assert page.count('<script type="application/json" id="bo-replay-data">') == 1
    assert "Embedded: runs 0–2 of 3 (all), 3 cases, 20 steps" in page
    assert "hold no planned paths" in page
    # Self-contained: no address to fetch, the script and style inline.
    assert "http://" not in page and "https://" not in page and "<script src" not in page
    assert _payload(page)["runs"] == [0, 1, 2]


def test_legend_lists_only_what_is_drawn(campaign_dir, static_dir):
    multi = (campaign_dir / "report.html").read_text(encoding="utf-8")
    static = (static_dir / "report.html").read_text(encoding="utf-8")
    # (Quoted: the class attribute, not the inlined CSS rule.)
    assert "bo-key-others\"" in multi and "bo-key-threat\"" in multi
    # One case and no threats: neither other cases nor threat discs to explain.
    assert "bo-key-others\"" not in static and "bo-key-threat\"" not in static
    assert "bo-key-truth\"" in static
    assert "Embedded: run" in static and "kB of data" in static  # a few kB, not "0.00 MB"
    # The goal is explained where there is one, and only there.
    assert "bo-key-goal\"" not in multi
    with load_results(campaign_dir) as d:
        sc = bo.parse_scenario({**SCENARIO, "mission": {"goal_km": [5.0, 5.0],
                                                        "arrive_by_s": 200.0}})
        assert "bo-key-goal\"" in replay.replay_section(d.load(), sc)


def _synthetic_campaign(out: Path, runs: int = 100) -> Path:
    """A scenario-4-shaped campaign directory (181 steps, 4 threats), 5 cases.

    No flight: the arrays imitate one (observer random turns at 1 km a step, a target
    driving west, an estimate converging from 10 km to 50 m). The estimate error is drawn
    independently at every step, which compresses worse than a filter's correlated
    errors: the measured size is an upper estimate of a real campaign's.
    """
    sc = resolve_scenario("scenario4")
    cases = [("mdp", "ckf"), ("greedy", "ckf"), ("random", "ckf"), ("fixed", "ckf"),
             ("mdp", "ekf")]
    C, R, K1 = len(cases), runs, sc.steps + 1
    rng = np.random.default_rng(12)
    course = np.cumsum(rng.choice(np.radians([-20, 0, 0, 20]), (C, R, K1)), axis=-1)
    obs = np.cumsum(np.stack([np.cos(course), np.sin(course)], -1), axis=2)  # 1 km/step
    t = np.arange(K1) * sc.dt_s
    truth = np.zeros((C, R, K1, 4))
    truth[..., 0] = 100.0 - 0.01 * t + rng.normal(0, 0.05, (1, R, 1))
    truth[..., 1] = 100.0 + rng.normal(0, 0.05, (1, R, 1))
    truth[..., 2] = -0.01
    sigma = 10.0 * (0.005 ** (t / t[-1]))  # 10 km -> 50 m
    std = np.zeros((C, R, K1, 4))
    std[..., 0] = sigma * rng.uniform(0.5, 1.0, (C, R, K1))
    std[..., 1] = sigma * rng.uniform(0.5, 1.0, (C, R, K1))
    std[..., 2:] = 0.01
    est = truth + std * rng.normal(size=(C, R, K1, 4))
    rel = np.hypot(*(truth[..., :2] - obs).transpose(3, 0, 1, 2))
    theta = np.arctan2(truth[..., 0] - obs[..., 0], truth[..., 1] - obs[..., 1])
    bearings = theta + rng.normal(0, math.radians(0.5), theta.shape)
    bearings[..., 0] = np.nan
    pcrlb_run = sigma * 0.8 + 0.001 * rel

    def rc(*extra: str) -> tuple[str, ...]:
        return ("case", "run", *extra)

    data = xr.Dataset(
        {
            "truth": (rc("step", "state"), truth),
            "estimate": (rc("step", "state"), est),
            "estimate_std": (rc("step", "state"), std),
            "estimate_cov_xy": (rc("step"), 0.9 * std[..., 0] * std[..., 1]
                                * rng.uniform(-1, 1, (C, R, K1))),
            "observer": (rc("step", "xy"), obs),
            "bearings": (rc("step"), bearings),
            "course": (rc("step"), course),
            "action": (rc("step"), np.zeros((C, R, K1), np.int32)),
            "information": (rc("step"), rng.uniform(0, 1, (C, R, K1))),
            "threat_cost": (rc("step"), rng.uniform(0, 1e-3, (C, R, K1))),
            "nees": (rc("step"), rng.chisquare(4, (C, R, K1))),
            "pcrlb_run": (rc("step"), pcrlb_run),
            "pcrlb_axis_run": (rc("step", "xy"), np.stack([pcrlb_run] * 2, -1) / 1.4142),
            "plan_time_s": (rc("decision"), np.full((C, R, K1 - 1), 0.05)),
            "rmse": (("case", "step"), np.sqrt(np.mean((est - truth)[..., 0] ** 2 * 2, 1))),
            "pcrlb": (("case", "step"), np.sqrt(np.mean(pcrlb_run ** 2, 1))),
            "pcrlb_x": (("case", "step"), np.sqrt(np.mean(pcrlb_run ** 2, 1)) / 1.4142),
            "pcrlb_y": (("case", "step"), np.sqrt(np.mean(pcrlb_run ** 2, 1)) / 1.4142),
        },
        coords={
            "case": [f"{s}/{f}" for s, f in cases],
            "strategy": ("case", [s for s, _ in cases]),
            "filter": ("case", [f for _, f in cases]),
            "run": np.arange(R), "step": np.arange(K1), "time_s": ("step", t),
        },
        attrs={"scenario": sc.name, "seed": 0, "runs": R},
    )
    out.mkdir(parents=True, exist_ok=True)
    data.to_netcdf(out / "results.nc", engine="netcdf4")
    (out / "scenario.toml").write_text(scenario_toml(sc), encoding="utf-8")
    summary = summarize(data, sc)
    (out / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return out


@pytest.mark.slow
def test_size_budget_100_runs_5_cases(tmp_path):
    out = _synthetic_campaign(tmp_path / "big")
    page = report.write_report(out).read_text(encoding="utf-8")
    size = len(page.encode("utf-8"))
    p = _payload(page)
    data = len(replay._json(p))
    # Every run of every case is embedded, and the whole page (figures included) fits.
    assert p["runs"] == list(range(100)) and len(p["cases"]) == 5
    assert "Embedded: runs 0–99 of 100 (all), 5 cases, 180 steps" in page
    assert size < 5_000_000, f"report.html is {size / 1e6:.2f} MB (replay data {data / 1e6:.2f})"
    assert data < replay.MAX_BYTES


# --------------------------------------------------------------------------- browser


class _Replay:
    """One report opened in Chromium, with every console error and page error kept."""

    def __init__(self, context, path: Path) -> None:
        self.page = context.new_page()
        self.errors: list[str] = []
        self.page.on("console",
                     lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        self.page.goto(path.as_uri())

    def ready(self) -> None:
        self.page.wait_for_selector("#bo-replay[data-ready='1']", timeout=30_000)

    def state(self) -> dict[str, str]:
        return self.page.eval_on_selector("#bo-replay", "el => Object.assign({}, el.dataset)")

    def slide(self, step: int) -> None:
        # As a drag of the slider does: set the value, fire "input".
        self.page.eval_on_selector(
            "#bo-replay [data-role=step]",
            "(el, k) => { el.value = String(k); el.dispatchEvent(new Event('input')); }", step,
        )

    def pixel(self, x: float, y: float) -> list[int]:
        """RGB of the map canvas at CSS pixel (x, y)."""
        return self.page.eval_on_selector(
            "#bo-replay canvas[data-role=map]",
            """(cv, p) => { const d = window.devicePixelRatio || 1;
                 return Array.from(cv.getContext('2d').getImageData(
                   Math.round(p[0] * d), Math.round(p[1] * d), 1, 1).data).slice(0, 3); }""",
            [x, y],
        )


@pytest.fixture(scope="module")
def context(tmp_path_factory):
    with headless.browser_context(tmp_path_factory.mktemp("chromium-profile"),
                                  viewport={"width": 1100, "height": 1000}) as ctx:
        yield ctx


def _rgb(hex_colour: str) -> list[int]:
    v = int(hex_colour[1:], 16)
    return [v >> 16 & 255, v >> 8 & 255, v & 255]


def _assert_state(st: dict, ds: xr.Dataset, case: int, run: int, step: int) -> None:
    """The drawn positions and readouts are those of results.nc at (case, run, step)."""
    assert (int(st["case"]), int(st["run"]), int(st["step"])) == (case, run, step)
    assert float(st["timeS"]) == float(ds["time_s"].values[step])
    sel = ds.isel(case=case, run=run, step=step)
    obs, truth, est = (np.asarray(sel[n].values, float)[:2]
                       for n in ("observer", "truth", "estimate"))
    got = {k: float(st[k]) for k in ("observerX", "observerY", "truthX", "truthY",
                                     "estimateX", "estimateY")}
    np.testing.assert_allclose([got["observerX"], got["observerY"]], obs, atol=POS_TOL)
    np.testing.assert_allclose([got["truthX"], got["truthY"]], truth, atol=POS_TOL)
    np.testing.assert_allclose([got["estimateX"], got["estimateY"]], est, atol=POS_TOL)
    # Readouts: distances of positions each off by <= 5e-5 km per axis.
    assert float(st["rangeKm"]) == pytest.approx(np.hypot(*(truth - obs)), abs=2 * POS_TOL)
    assert float(st["errorKm"]) == pytest.approx(np.hypot(*(est - truth)), abs=2 * POS_TOL)
    assert float(st["pcrlbKm"]) == pytest.approx(float(sel["pcrlb_run"]), rel=6e-5)


def _swatch(r: _Replay, key: str) -> list[int]:
    """RGB of a legend swatch's computed background."""
    css = r.page.eval_on_selector(f"#bo-replay .bo-key-{key}",
                                  "el => getComputedStyle(el).backgroundColor")
    return [int(v) for v in css[css.index("(") + 1 : css.index(")")].split(",")[:3]]


@pytest.mark.slow
def test_replay_in_chromium_labels_a_short_mission_of_half_second_steps(context, tmp_path):
    # 20 s in steps of 0.5 s: the time readout keeps the half second (it rounded 19.5 s
    # to "20 s (0:20)", and 59.5 s to "0:60"), and the chart's time ticks every 0.05 min
    # are labelled apart (one decimal printed 0.0, 0.1, 0.1, 0.2, ...).
    sc = bo.parse_scenario({**STATIC, "name": "short", "duration_s": 20.0, "dt_s": 0.5,
                            "planner": {"horizon_s": 1.0, "replan_every_s": 1.0}})
    out = tmp_path / "short"
    run_campaign(sc, runs=1, seed=0, cases=[("fixed", "ckf")], workers=1, out=out)
    report.write_report(out)
    r = _Replay(context, out / "report.html")
    r.ready()
    r.slide(39)
    assert r.page.inner_text("#bo-replay [data-readout=time]") == "19.5 s (0:19.5), step 39 of 40"
    ticks = r.state()["chartTicks"].split("|")
    assert ticks[:3] == ["0.00 min", "0.05 min", "0.10 min"]
    assert len(set(ticks)) == len(ticks)
    assert r.errors == []
    r.page.close()


def test_console_errors_are_caught(context, tmp_path):
    # The error check itself must be able to fail.
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><script>console.error('boom');"
                   "undefined_function();</script></body></html>", encoding="utf-8")
    r = _Replay(context, bad)
    r.page.wait_for_timeout(300)
    assert any("boom" in e for e in r.errors)
    assert any(e.startswith("page error:") and "undefined_function" in e for e in r.errors)
    r.page.close()


def test_replay_in_chromium_multi_case(context, campaign_dir, ds):
    r = _Replay(context, campaign_dir / "report.html")
    r.ready()
    st = r.state()
    assert (st["case"], st["run"], st["step"], st["playing"]) == ("0", "0", "0", "0")
    # Slider to step 7: the drawn observer, truth and estimate are results.nc's.
    r.slide(7)
    st = r.state()
    _assert_state(st, ds, 0, 0, 7)
    # The marks are on the canvas where the state says: the observer glyph in the case's
    # colour (fixed: purple), the estimate's cross in black.
    colour = _rgb(bo.plots.STRATEGY_COLOURS["fixed"])
    assert r.pixel(float(st["observerPx"]), float(st["observerPy"])) == colour
    # The legend's observer swatch is the drawn case's colour (it was mdp's green).
    assert _swatch(r, "observer") == colour
    assert r.page.inner_text("#bo-replay [data-readout=time]") == "70 s (1:10), step 7 of 20"
    assert r.pixel(float(st["estimatePx"]), float(st["estimatePy"])) == [0, 0, 0]
    # The keyboard moves the slider one step.
    r.page.focus("#bo-replay [data-role=step]")
    r.page.keyboard.press("ArrowRight")
    _assert_state(r.state(), ds, 0, 0, 8)
    # Another run, then another case, at the same step.
    r.page.select_option("#bo-replay [data-role=run]", "2")
    _assert_state(r.state(), ds, 0, 2, 8)
    r.page.select_option("#bo-replay [data-role=case]", "2")
    st = r.state()
    _assert_state(st, ds, 2, 2, 8)
    assert st["caseLabel"] == "random × ekf"
    assert _swatch(r, "observer") == _rgb(bo.plots.STRATEGY_COLOURS["random"])
    assert float(st["threatKm"]) == pytest.approx(
        float(bo.threats.min_threat_distance(ds["observer"].values[2, 2, 8],
                                             bo.parse_scenario(SCENARIO).threat_field())),
        abs=2 * POS_TOL)
    # Zoom with the wheel over the map: the world position stays, its pixel moves.
    box = r.page.locator("#bo-replay canvas[data-role=map]").bounding_box()
    r.page.mouse.move(box["x"] + 100, box["y"] + 100)
    r.page.mouse.wheel(0, -400)
    zoomed = r.state()
    assert zoomed["observerX"] == st["observerX"]
    assert zoomed["observerPx"] != st["observerPx"]
    # Drag pans by the drag: 50 px right moves every mark 50 px right.
    px = float(zoomed["observerPx"])
    r.page.mouse.down()
    r.page.mouse.move(box["x"] + 150, box["y"] + 100, steps=5)
    r.page.mouse.up()
    assert float(r.state()["observerPx"]) == pytest.approx(px + 50, abs=0.5)
    r.page.click("#bo-replay [data-role=fit]")
    assert r.state()["observerPx"] == st["observerPx"]
    # Play from step 0 for a moment: time advances, and pause stops it.
    r.slide(0)
    r.page.select_option("#bo-replay [data-role=speed]", "5")
    r.page.click("#bo-replay [data-role=play]")
    assert r.state()["playing"] == "1"
    deadline = time.monotonic() + 10.0
    while int(r.state()["step"]) < 2 and time.monotonic() < deadline:
        r.page.wait_for_timeout(100)
    st = r.state()
    assert 2 <= int(st["step"]) < 20 and float(st["timeS"]) >= 20.0
    r.page.click("#bo-replay [data-role=play]")
    paused = r.state()
    assert paused["playing"] == "0"
    r.page.wait_for_timeout(600)  # 3 steps at 5 steps/s, were it still playing
    assert r.state()["step"] == paused["step"]
    _assert_state(r.state(), ds, 2, 2, int(paused["step"]))
    # Played to the end, it stops at the last step.
    r.page.select_option("#bo-replay [data-role=speed]", "50")
    r.page.click("#bo-replay [data-role=play]")
    r.page.wait_for_selector("#bo-replay[data-step='20'][data-playing='0']", timeout=10_000)
    assert r.errors == []
    r.page.close()


def test_replay_in_chromium_static_target_without_threats(context, static_dir):
    with load_results(static_dir) as d:
        ds = d.load()
    r = _Replay(context, static_dir / "report.html")
    r.ready()
    K = ds.sizes["step"] - 1
    for run in (0, 1):
        r.page.select_option("#bo-replay [data-role=run]", str(run))
        for step in (0, K):
            r.slide(step)
            st = r.state()
            _assert_state(st, ds, 0, run, step)
            assert st["threatKm"] == ""
    threat = r.page.text_content("#bo-replay [data-readout=threat]")
    assert threat == "no threats"
    bearing = r.page.text_content("#bo-replay [data-readout=bearing]")
    assert bearing.endswith("clockwise from north")  # step K has a bearing
    r.slide(0)
    assert r.page.text_content("#bo-replay [data-readout=bearing]") == "none at step 0"
    # One case: nothing to compare with.
    assert r.page.is_disabled("#bo-replay [data-role=compare]")
    assert r.errors == []
    r.page.close()


# --------------------------------------------------------------------------- several targets


@pytest.fixture(scope="module")
def multi_target_campaign(tmp_path_factory):
    s = bo.parse_scenario({
        "name": "multi", "duration_s": 100.0, "dt_s": 10.0,
        "targets": [{"name": "near", "motion": "static", "position_km": [12.0, 6.0]},
                    {"name": "far", "motion": "constant_velocity", "position_km": [30.0, 25.0],
                     "velocity_km_s": [-0.005, 0.0]},
                    {"name": "north", "motion": "static", "position_km": [3.0, 28.0]}],
        "observer": {"position_km": [0.0, 0.0]},
        "planner": {"limit_width": 0},
    })
    out = tmp_path_factory.mktemp("multi") / "c"
    run_campaign(s, runs=2, seed=0, cases=[("fixed", "ckf")], workers=1, out=out)
    return out


@pytest.fixture(scope="module")
def multi_target_dir(multi_target_campaign):
    report.write_report(multi_target_campaign)  # 17 figures: about a minute under load
    return multi_target_campaign


def test_replay_payload_of_several_targets(multi_target_campaign):
    with load_results(multi_target_campaign) as ds:
        p = replay.replay_payload(ds, bo.load_scenario(multi_target_campaign / "scenario.toml"))
        truth = ds["truth"].isel(case=0).values  # (run, target, step, state)
    assert p["targets"] == ["near", "far", "north"]
    # The first target's channels are the ordinary ones; the others' positions decode to
    # results.nc's within the 0.1 m quantum.
    for t, name in ((0, "truth"), (1, "truth1"), (2, "truth2")):
        x = replay.decode_channel(p["channels"][f"{name}_x"])
        np.testing.assert_allclose(x[0], truth[:, t, :, 0], atol=POS_TOL)


@pytest.mark.slow
def test_replay_in_chromium_draws_every_target(context, multi_target_dir):
    r = _Replay(context, multi_target_dir / "report.html")
    r.ready()
    r.slide(5)
    st = r.state()
    others = json.loads(st["otherTargets"])
    with load_results(multi_target_dir) as ds:
        truth = ds["truth"].isel(case=0, run=0, step=5).values  # (target, state)
    assert [o["name"] for o in others] == ["far", "north"]
    for o, t in zip(others, truth[1:], strict=True):
        np.testing.assert_allclose([o["x"], o["y"]], t[:2], atol=POS_TOL)
        # The red truth mark (4 px disc) is drawn there; 1.5 px up and left of the centre
        # (at most 2.9 px away after rounding) avoids the estimate's cross should the
        # estimate sit on the truth.
        assert r.pixel(o["px"] - 1.5, o["py"] - 1.5) == _rgb("#d62728")
    assert r.errors == []
    r.page.close()
