"""Guard rails: a campaign that would not fit in memory or on disk is refused up front."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from bearingsonly import cli
from bearingsonly.config import parse_scenario
from bearingsonly.montecarlo import CampaignError, campaign, run_campaign, run_one
from bearingsonly.montecarlo.resources import (
    BASE_PROCESS_BYTES,
    PLANNER_BYTES,
    RUN_BYTES_PER_STEP,
    check_resources,
    check_run_fits,
    estimate_footprint,
    record_bytes,
    solver_bytes,
)

GiB = 2**30


def scenario_of(duration_s: float, motion: str = "constant_velocity"):
    target = {"motion": motion, "position_km": [30.0, 30.0]}
    if motion == "constant_velocity":
        target["velocity_km_s"] = [-0.001, 0.0]
    return parse_scenario(
        {"name": "r", "duration_s": duration_s, "dt_s": 10.0, "target": target,
         "observer": {"position_km": [0.0, 0.0]}}
    )


def test_record_bytes_is_the_size_of_a_real_record():
    s = scenario_of(200.0)
    rec = run_one(s, [("fixed", "ckf"), ("random", "ekf")], seed=0, run=0)
    assert record_bytes(s, 2) == sum(a.nbytes for a in rec.values())
    # 21 states: 13 per-step variables of 188 B in all (truth, estimate, estimate_std 32
    # each, observer and pcrlb_axis_run 16 each, estimate_cov_xy, bearings, course,
    # information, threat_cost, nees, pcrlb_run 8 each, action 4); 20 decisions of a float;
    # once per run the planning limit's bound and path (24 B per state) and closest range.
    assert record_bytes(s, 1) == 21 * 188 + 20 * 8 + 21 * 24 + 8


@pytest.mark.slow  # tracemalloc slows every allocation down ~20 times
def test_run_memory_estimate_covers_a_measured_run():
    # tracemalloc sees numpy's allocations: the peak of one 1000-step run must stay
    # under the per-step part of the estimate (774 B/step measured over 20,000 steps
    # when the limit was set, against 1024 + 188 assumed).
    s = scenario_of(10000.0)
    run_one(s, [("fixed", "ckf")], seed=0, run=0)  # first call: imports and caches
    tracemalloc.start()
    try:
        run_one(s, [("fixed", "ckf")], seed=0, run=0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    per_step_part = estimate_footprint(s, 1, 1).run_memory - BASE_PROCESS_BYTES - PLANNER_BYTES
    assert per_step_part == 1001 * RUN_BYTES_PER_STEP + record_bytes(s)
    assert 0.3 * per_step_part < peak < per_step_part


def test_estimate_grows_with_runs_cases_and_workers():
    s = scenario_of(1800.0)
    one = estimate_footprint(s, 10, 1, 1)
    # Disk: a run file and a results.nc slab per run, plus the per-step summary arrays;
    # the cases' part of a record grows with the cases, the limit's (181 * 24 + 8) not.
    case_part, limit_part = 181 * 188 + 180 * 8, 181 * 24 + 8
    assert one.disk == 2 * 10 * (case_part + limit_part) + 181 * 6 * 8
    assert estimate_footprint(s, 10, 3, 1).disk == (
        2 * 10 * (3 * case_part + limit_part) + 3 * 181 * 6 * 8)
    assert estimate_footprint(s, 10, 1, 2).memory - one.memory > one.run_memory * 0.99
    # Resumed runs take no new disk for their run files.
    assert estimate_footprint(s, 10, 1, existing_runs=10).disk == 10 * record_bytes(s) + 181 * 48
    # On Dask the runs are the cluster's: only the parent is counted.
    assert estimate_footprint(s, 10, 1, 2, local=False).memory < one.memory


def test_a_run_that_cannot_fit_names_duration_s():
    huge = scenario_of(1e12, "static")  # 1e11 steps: ~113 TiB for one run
    with pytest.raises(CampaignError) as err:
        check_run_fits(huge, memory=24 * GiB)
    assert err.value.key == "duration_s"
    # 1024 B of working arrays + 188 + 24 B of record per step + 8 B per decision.
    assert "one run of 100,000,000,000 steps needs about 113.1 TiB" in str(err.value)
    # The advertised largest duration does fit, one step more of margin aside.
    most = int(str(err.value).split("at most about ")[1].split(" steps")[0].replace(",", ""))
    check_run_fits(scenario_of(10.0 * most, "static"), memory=24 * GiB)


def test_a_run_of_absurdly_many_steps_is_one_short_line():
    # 1800 s at 1e-300 s steps: the message printed all 303 digits of the step count
    # and a 291-digit PiB figure.
    tiny = parse_scenario(
        {"name": "r", "duration_s": 1800.0, "dt_s": 1e-300,
         "target": {"motion": "static", "position_km": [30.0, 30.0]},
         "observer": {"position_km": [0.0, 0.0]}}
    )
    with pytest.raises(CampaignError) as err:
        check_run_fits(tiny, memory=24 * GiB)
    assert err.value.key == "duration_s"
    assert "one run of 1.8e+303 steps needs about 1.99e+291 PiB of memory" in str(err.value)
    assert len(str(err.value)) < 200


def test_campaign_too_big_for_memory_or_disk(tmp_path):
    s = scenario_of(1800.0)
    fits = check_resources(s, 100, 3, 2, tmp_path / "c", memory=24 * GiB, disk=100 * GiB)
    assert fits == estimate_footprint(s, 100, 3, 2)
    with pytest.raises(CampaignError) as err:
        check_resources(s, 100, 3, 2, tmp_path / "c", memory=fits.memory - 1, disk=100 * GiB)
    assert err.value.key == "runs" and "(or fewer --workers)" in err.value.reason
    with pytest.raises(CampaignError) as err:
        check_resources(s, 100, 3, 2, tmp_path / "c", memory=24 * GiB, disk=fits.disk - 1)
    assert err.value.key == "out" and str(tmp_path / "c") in err.value.reason
    assert not (tmp_path / "c").exists()


def test_run_campaign_refuses_before_writing(tmp_path):
    with pytest.raises(CampaignError, match=r"^runs: the campaign \(10,000,000,000 runs"):
        run_campaign(scenario_of(200.0), runs=10**10, cases=[("fixed", "ckf")],
                     workers=1, out=tmp_path / "c")
    assert not (tmp_path / "c").exists()


def test_cli_validate_and_run_report_the_same_problem(capsys, tmp_path):
    toml = tmp_path / "huge.toml"
    toml.write_text(
        'name = "huge"\nduration_s = 1e12\ndt_s = 10.0\n'
        '[target]\nmotion = "static"\nposition_km = [10.0, 10.0]\n'
        "[observer]\nposition_km = [0.0, 0.0]\n"
    )
    assert cli.main(["validate", str(toml)]) == 2
    _, validate_err = capsys.readouterr()
    out = tmp_path / "out"
    assert cli.main(["run", str(toml), "--runs", "2", "--out", str(out)]) == 2
    _, run_err = capsys.readouterr()
    for text in (validate_err, run_err):
        assert text.count("\n") == 1 and "Traceback" not in text
        assert f"{toml}: duration_s: one run of 100,000,000,000 steps needs about" in text
    assert run_err.startswith("bearingsonly: error: ")
    assert not out.exists()
    # Many runs of a short scenario: the campaign, not the run, is too big.
    assert cli.main(["run", "scenario4", "--runs", str(10**10), "--out", str(out)]) == 2
    _, err = capsys.readouterr()
    assert err.startswith("bearingsonly: error: --runs: the campaign (10,000,000,000 runs")
    assert not out.exists()


def test_estimate_is_exact_arithmetic():
    # A hand count for scenario of 20 steps, 1 case, 4 runs, serial:
    s = scenario_of(200.0)
    rec = 21 * 188 + 20 * 8 + 21 * 24 + 8  # one case and the run's planning limit
    run = BASE_PROCESS_BYTES + PLANNER_BYTES + 21 * RUN_BYTES_PER_STEP + rec
    parent = BASE_PROCESS_BYTES + 2 * rec + 2 * 4 * rec + 21 * 48 + 4 * 20 * 8
    f = estimate_footprint(s, 4, 1, 1)
    # Serial: the run flies in the parent: one interpreter, counted once.
    serial = parent + run - BASE_PROCESS_BYTES
    assert (f.run_memory, f.memory, f.disk) == (run, serial, 8 * rec + 21 * 48)
    assert np.isclose(f.memory / 2**20, 256 + 64, rtol=0.01)  # ~320 MiB: base and planner
    # Two workers: the parent and two processes of their own.
    two = estimate_footprint(s, 4, 1, 2)
    assert two.memory == parent + 2 * rec + 2 * run  # 2 more records in flight


def test_a_tree_or_cloud_that_cannot_fit_names_its_key():
    # The estimate counted a fixed 64 MiB for the planner and the filter, whatever their
    # size: a 12-step exact tree (7^12 leaves, ~1.6e10 nodes of 32 cells) or 10^9
    # particles passed the check and the first run ran out of memory.
    s = scenario_of(1800.0)
    assert solver_bytes(s)[0] < PLANNER_BYTES  # the default planner: the allowance holds
    tree = s.with_overrides({"planner.horizon_s": 120.0, "planner.replan_every_s": 120.0})
    nodes = sum(7**t for t in range(13))
    assert solver_bytes(tree) == (nodes * (2 * 32 * 8 + 7 * 8 + 24) + 3 * 2000 * 13 * 4 * 8
                                  + 2 * 12 * 32 * 32 * 8, "planner.horizon_s")
    with pytest.raises(CampaignError) as err:
        check_run_fits(tree, memory=24 * GiB)
    assert err.value.key == "planner.horizon_s" and "planner's tree" in err.value.reason
    cloud = s.with_overrides({"filter.particles": 10**9})
    assert solver_bytes(cloud) == (6 * 10**9 * 4 * 8, "filter.particles")
    with pytest.raises(CampaignError) as err:
        check_run_fits(cloud, memory=24 * GiB)
    assert err.value.key == "filter.particles"
    # The paper's merged 12-step tree (35,158 nodes measured) stays within the allowance.
    assert solver_bytes(s.with_overrides({"planner.preset": "paper"}))[0] < PLANNER_BYTES


def test_a_huge_horizon_or_sample_count_is_refused_by_its_own_key():
    # A 1000-step exact tree (the longest horizon allowed): counting 7**t for every
    # level made integers of hundreds of digits (a 10⁵-step one did not finish in a
    # minute); the count now stops far beyond any memory.
    s = scenario_of(1800.0)
    huge = s.with_overrides({"planner.horizon_s": 10_000.0})
    with pytest.raises(CampaignError) as err:
        check_run_fits(huge, memory=24 * GiB)
    assert err.value.key == "planner.horizon_s" and "planner's tree" in err.value.reason
    # The same horizon on the paper's merging lattice: at most ~π (t / 0.75)² cells × 18
    # courses per level, never past the cap; counted level by level, still refused.
    merged = s.with_overrides({"planner.preset": "paper", "planner.horizon_s": 10_000.0})
    with pytest.raises(CampaignError) as err:
        check_run_fits(merged, memory=24 * GiB)
    assert err.value.key == "planner.horizon_s"
    # A 1e-300 km cell: the cell count overflows to inf (an OverflowError traceback);
    # the exact tree's count, which it cannot exceed, holds. A course bin of 0 (none)
    # divided by zero.
    tiny = s.with_overrides({"planner.lattice_km": 1e-300, "planner.lattice_deg": 0.0})
    assert solver_bytes(tiny) == solver_bytes(s)
    # 10⁹ samples of the default 4-step tree: 3 × 10⁹ × 5 × 4 × 8 B = 480 GB of samples
    # against a 2,801-node tree (1.6 MB) and a 4-step chain (64 KiB); the samples are
    # what does not fit.
    many = s.with_overrides({"planner.samples": 10**9})
    nodes = sum(7**t for t in range(5))
    assert solver_bytes(many) == (nodes * (2 * 32 * 8 + 7 * 8 + 24) + 3 * 10**9 * 5 * 4 * 8
                                  + 2 * 4 * 32 * 32 * 8, "planner.samples")
    with pytest.raises(CampaignError) as err:
        check_run_fits(many, memory=24 * GiB)
    assert err.value.key == "planner.samples" and "planner's samples" in err.value.reason


def test_the_quantization_chain_is_counted():
    # 1024 grid points (the most allowed) on a 1000-step tree merged on a 30,000 km
    # lattice: the (H, N, N) transitions and joint counts are 2 × 1000 × 1024² × 8 B =
    # 16.8 GB, the tree (at most 4 cells × 18 courses a level, 71,913 nodes of
    # 16.5 KB) 1.2 GB, the samples 0.2 GB. Without the chain it was counted at 1.4 GB
    # and passed a 16 GiB machine.
    s = scenario_of(1800.0).with_overrides({
        "dt_s": 1.0, "duration_s": 1500.0, "observer.speed_km_s": 0.01,
        "planner.grid_points": 1024, "planner.lattice_km": 30000.0,
        "planner.horizon_s": 1000.0, "planner.replan_every_s": 1000.0})
    need, key = solver_bytes(s)
    assert key == "planner.grid_points"
    assert need > 2 * 1000 * 1024**2 * 8
    with pytest.raises(CampaignError) as err:
        check_run_fits(s, memory=16 * GiB)
    assert err.value.key == "planner.grid_points" and "chain" in err.value.reason


def test_a_resume_counts_only_the_workers_it_will_start(tmp_path, monkeypatch):
    s = scenario_of(30.0)
    run_campaign(s, runs=2, cases=[("fixed", "ckf")], workers=1, out=tmp_path / "c")
    seen = []

    def spy(scenario, runs, n_cases, workers, out, **kw):
        seen.append((runs, workers, kw["existing_runs"]))
        return check_resources(scenario, runs, n_cases, workers, out, **kw)

    monkeypatch.setattr(campaign, "check_resources", spy)
    # 2 of 3 runs are done: one run is left, flown serially; 32 workers were charged.
    run_campaign(s, runs=3, cases=[("fixed", "ckf")], workers=32, out=tmp_path / "c",
                 resume=True)
    assert seen == [(3, 1, 2)]
