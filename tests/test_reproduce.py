"""``reproduce``: every scenario's campaign, report, the index and the stage timings."""

from __future__ import annotations

import json
import re
import time

import pytest

import bearingsonly as bo
import bearingsonly.scenarios
from bearingsonly import reproduce as rp

# A short, cheap stand-in for the built-ins (3 steps, small planner): the test checks the
# pipeline, not the paper's numbers (benchmarks/bench_reproduce.py runs the real thing).
SHORT = {
    "duration_s": 30.0,
    "dt_s": 10.0,
    "target": {"motion": "constant_velocity", "position_km": [30.0, 40.0],
               "velocity_km_s": [-0.01, 0.0]},
    "observer": {"position_km": [0.0, 0.0]},
    "planner": {"horizon_s": 30.0, "replan_every_s": 30.0, "grid_points": 8, "samples": 200},
    "threats": [{"position_km": [8.0, 12.0], "keepout_km": 1.5}],
}


def test_cases():
    # Every scenario compares every real strategy and the limit flown (× ckf);
    # scenario 4 adds mdp × ukf, ekf (figure 15).
    strategies = {"mdp", "greedy", "dopt", "perpendicular", "random", "fixed", "oracle"}
    assert set(rp.cases_for("scenario4")) == {(s, "ckf") for s in strategies} | {
        ("mdp", "ukf"), ("mdp", "ekf")}
    assert len(rp.SCENARIO4_CASES) == 9
    for name in rp.SCENARIOS:
        if name != "scenario4":
            assert set(rp.cases_for(name)) == {(s, "ckf") for s in strategies}
    assert rp.SCENARIOS == ("scenario1", "scenario2", "scenario3", "scenario4", "scenario4b",
                            "scenario5", "scenario6", "three_targets",
                            "scenario4_goal")
    assert rp.TARGETS_SUM_CASES == (("mdp", "ckf"), ("greedy", "ckf"), ("dopt", "ckf"))


@pytest.fixture
def short_scenarios(monkeypatch):
    def resolve(name):
        return bo.parse_scenario({**SHORT, "name": name})

    monkeypatch.setattr(bearingsonly.scenarios, "resolve_scenario", resolve)


@pytest.mark.slow
def test_reproduce_pipeline(tmp_path, short_scenarios):
    out = tmp_path / "repro"
    started = time.perf_counter()
    index = rp.reproduce(runs=2, out=out, workers=1, seed=3,
                         scenarios=["scenario1", "scenario4"], verbose=False, sweep_runs=1)
    elapsed = time.perf_counter() - started
    assert index == out / "report.html"
    page = index.read_text(encoding="utf-8")
    for name in ("scenario1", "scenario4"):
        assert (out / name / "report.html").is_file()
        assert f'href="{name}/report.html"' in page
    s4 = json.loads((out / "scenario4" / "summary.json").read_text())
    assert {(c["strategy"], c["filter"]) for c in s4["cases"]} == set(rp.SCENARIO4_CASES)
    assert s4["runs"] == 2 and s4["seed"] == 3
    s1 = json.loads((out / "scenario1" / "summary.json").read_text())
    assert [(c["strategy"], c["filter"]) for c in s1["cases"]] == list(rp.STRATEGY_CASES)
    assert s1["limit_final_pcrlb_km"] > 0
    # Cross-scenario figures: 3 (scenario1), 7 (scenario4), 12, scenario 4's 13-15,
    # the planning limit of both and the ε trade-off.
    figs = {p.name for p in out.glob("fig_*.png")}
    assert figs == {"fig_xy_error_3.png", "fig_xy_error_7.png", "fig_fisher_information.png",
                    "fig_strategy_trajectories.png", "fig_rmse_strategy.png",
                    "fig_rmse_filter.png", "fig_planning_limit.png", "fig_tradeoff.png"}
    for n in (3, 7, 12, 13, 14, 15):
        assert f"paper figure {n})" in page
    assert len(re.findall(r'src="data:image/png;base64,', page)) == 8
    assert "runs per ε: 1," in page  # the trade-off caption states the sweep's runs
    # The sweep: one campaign per ε with mdp and greedy.
    for eps in rp.SWEEP_EPSILONS:
        sw = json.loads((out / "sweep" / f"eps_{eps:g}" / "summary.json").read_text())
        assert [c["strategy"] for c in sw["cases"]] == ["mdp", "greedy"]
    # Timings: campaign, figures and report of each scenario, the sweep, then the index.
    t = json.loads((out / "timings.json").read_text())
    stages = [(s["stage"], s["scenario"]) for s in t["stages"]]
    assert stages == [(k, n) for n in ("scenario1", "scenario4")
                      for k in ("campaign", "figures", "report")] + [
        ("campaign", "epsilon_sweep"), ("figures", "index"), ("report", "index")]
    # Each campaign flies 2 runs (>= 10 ms each); the total is within the call's wall
    # time (1 ms rounding).
    assert all(s["wall_s"] > 0.01 for s in t["stages"] if s["stage"] == "campaign")
    assert t["total_s"] <= elapsed + 0.001
    # Stages are timed one after another inside the total (3 ms rounding per stage).
    assert t["total_s"] >= sum(s["wall_s"] for s in t["stages"]) - 0.003 * len(stages)
    campaigns = [s for s in t["stages"] if s["stage"] == "campaign" and "computed_runs" in s]
    assert all((s["computed_runs"], s["reused_runs"]) == (2, 0) for s in campaigns)

    # Rerun into the same directory: the campaigns resume, reuse every run and give the
    # same summary (docs/design.rst: a run's numbers do not depend on how it was computed).
    rp.reproduce(runs=2, out=out, workers=1, seed=3, scenarios=["scenario1"], verbose=False,
                 sweep_runs=0)
    again = json.loads((out / "scenario1" / "summary.json").read_text())
    for a, b in zip(again["cases"], s1["cases"], strict=True):
        timing = {"plan_time_ms_median", "planning_s_per_run"}
        assert {k: v for k, v in a.items() if k not in timing} == \
            {k: v for k, v in b.items() if k not in timing}
    t = json.loads((out / "timings.json").read_text())
    assert (t["stages"][0]["computed_runs"], t["stages"][0]["reused_runs"]) == (0, 2)


def test_unknown_scenario_fails_before_any_campaign(tmp_path):
    with pytest.raises(bo.ScenarioError, match="unknown scenario 'scenario9'"):
        rp.reproduce(runs=1, out=tmp_path / "r", scenarios=["scenario4", "scenario9"],
                     verbose=False)
    assert not (tmp_path / "r" / "scenario4").exists()
