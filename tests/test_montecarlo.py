"""Tests of the campaign engine: seeds, executors, the run store, resume, results files.

The scenario is short (20 steps of 10 s) and its threats carry no keep-out radius, so
the fixed and random strategies need no safety lookahead and a run costs ~30 ms.
Bit-for-bit comparisons leave out the wall-clock planning times only
(``TIMING_VARIABLES`` / ``TIMING_SUMMARY_KEYS``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import netCDF4
import numpy as np
import psutil
import pytest
import xarray as xr

from bearingsonly import montecarlo
from bearingsonly.config import load_scenario, parse_scenario
from bearingsonly.metrics import position_rmse
from bearingsonly.montecarlo import (
    RUN_VARIABLES,
    TIMING_SUMMARY_KEYS,
    TIMING_VARIABLES,
    CampaignError,
    load_results,
    run_campaign,
    run_one,
    run_seed,
    scenario_hash,
    scenario_toml,
    summarize,
)
from bearingsonly.scenarios import resolve_scenario

CASES = [("fixed", "ckf"), ("random", "ekf")]

SHORT = {
    "name": "short",
    "description": 'short "test" scenario — 20 steps',
    "duration_s": 200.0,
    "dt_s": 10.0,
    "target": {
        "motion": "constant_velocity",
        "position_km": [30.0, 30.0],
        "velocity_km_s": [-0.01, 0.0],
    },
    "observer": {"position_km": [0.0, 0.0]},
    "threats": [{"position_km": [10.0, 8.0]}, {"position_km": [15.0, 22.0], "d_lim_km": 12.0}],
}


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(SHORT)


def _strip(summary: dict) -> dict:
    out = json.loads(json.dumps(summary))
    for case in out["cases"]:
        for key in TIMING_SUMMARY_KEYS:
            case.pop(key)
    return out


def _assert_same_results(a: Path, b: Path) -> None:
    """Every array of results.nc equal bit for bit (NaN = NaN), timings excepted."""
    with load_results(a) as da, load_results(b) as db:
        assert set(da.variables) == set(db.variables)
        for name in da.variables:
            if name in TIMING_VARIABLES:
                continue
            np.testing.assert_array_equal(da[name].values, db[name].values, err_msg=name)
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    assert _strip(sa) == _strip(sb)


@pytest.fixture(scope="module")
def serial(scenario, tmp_path_factory):
    """The reference: 6 runs in this process."""
    out = tmp_path_factory.mktemp("serial") / "c"
    return run_campaign(scenario, runs=6, seed=11, cases=CASES, workers=1, out=out)


# --------------------------------------------------------------------------- seeds


def test_run_seed_is_the_spawned_child():
    # SeedSequence(seed).spawn(R)[r] is the child with spawn_key (r,) for any R > r.
    for runs in (4, 10):
        child = np.random.SeedSequence(7).spawn(runs)[3]
        np.testing.assert_array_equal(child.generate_state(4), run_seed(7, 3).generate_state(4))


def test_cases_of_a_run_share_truth_and_initial_estimate(scenario):
    rec = run_one(scenario, CASES, seed=5, run=2)
    # Same world draws (simulation module notes): identical truth and initial estimate.
    np.testing.assert_array_equal(rec["truth"][0], rec["truth"][1])
    np.testing.assert_array_equal(rec["estimate"][0, 0], rec["estimate"][1, 0])
    # ... and the same standard-normal noise: on step 1 both observers fly their first
    # leg, so the bearing errors differ only through the observer positions.
    assert not np.array_equal(rec["observer"][0, -1], rec["observer"][1, -1])
    # Another run draws another world.
    other = run_one(scenario, CASES, seed=5, run=3)
    assert not np.array_equal(rec["truth"][0], other["truth"][0])
    # Layout: -1 / NaN at step 0, where no leg ends.
    assert np.all(rec["action"][:, 0] == -1)
    assert np.all(np.isnan(rec["information"][:, 0]))
    assert np.all(np.isnan(rec["bearings"][:, 0]))
    assert np.isfinite(rec["information"][:, 1:]).all()


# --------------------------------------------------------------------------- executors


def test_glibc_heap_stops_the_page_faults_of_distributeds_trim_threshold():
    # A process started as distributed starts its workers (MALLOC_TRIM_THRESHOLD_=65536):
    # each 1 MiB temporary is mapped afresh, 256 page faults each; after glibc_heap the
    # heap keeps it. Counted with getrusage (page faults, not time).
    code = """
import resource, numpy as np
from bearingsonly.montecarlo.executors import glibc_heap
def faults():
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(200):
        np.ones(2**17).sum()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
before = faults()
assert glibc_heap()
faults()
print(before, faults())
"""
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    before, after = int(out[0]), int(out[1])
    assert before > 200 * 256 // 2, before  # the premise: a fresh mapping per array
    assert after < before // 20, (before, after)


@pytest.mark.parametrize("address", [
    "tcp://127.0.0.1:8786", "127.0.0.1:8786", "localhost:8786", "tls://10.0.0.1:8786",
    "ws://host:8786", "wss://host:8786", "tcp://[::1]:8786", "[::1]:8786",
    "inproc://192.168.1.1/1234/1", "ucx://host:13337",
])
def test_every_address_form_dask_accepts_passes_the_check(address):
    montecarlo.executors.check_address(address)  # no CampaignError


@pytest.mark.parametrize("address", ["garbage", "tcp://host", "tcp://host:", "tcp://[::1]",
                                     "tcp://host:abc", "foo://host:1"])
def test_a_malformed_address_is_refused_naming_the_scheduler(address):
    with pytest.raises(montecarlo.CampaignError) as err:
        montecarlo.executors.check_address(address)
    assert err.value.key == "scheduler"
    assert err.value.reason.startswith(f"malformed address {address!r}: ")


def test_two_local_workers_give_identical_results(scenario, serial, tmp_path):
    pool = run_campaign(scenario, runs=6, seed=11, cases=CASES, workers=2, out=tmp_path / "p")
    assert pool.computed == 6 and pool.reused == 0
    _assert_same_results(serial.out, pool.out)


def _temporary_page_faults() -> int:
    """Minor page faults of 200 temporaries of 1 MiB in this process."""
    import resource

    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(200):
        np.ones(2**17).sum()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_results(scenario, serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        res = run_campaign(
            scenario, runs=6, seed=11, cases=CASES, scheduler=cluster.scheduler_address,
            out=tmp_path / "d",
        )
        assert res.computed == 6
        _assert_same_results(serial.out, res.out)

        # A Dask worker killed mid-campaign: the scheduler re-runs its unfinished runs.
        with distributed.Client(cluster) as client:
            pid = next(iter(client.run(os.getpid).values()))
        killed: list[int] = []

        def kill_a_worker(done: int, total: int) -> None:
            if done >= 1 and not killed:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                # Hold the campaign's submissions until the nanny's replacement has
                # joined, so that it surely flies some of the remaining runs.
                with distributed.Client(cluster) as client:
                    deadline = time.monotonic() + 60
                    while time.monotonic() < deadline:
                        with contextlib.suppress(Exception):
                            pids = set(client.run(os.getpid).values())
                            if len(pids) == 2 and pid not in pids:
                                break
                        time.sleep(0.2)

        runs = 20
        res = run_campaign(
            scenario, runs=runs, seed=11, cases=CASES, scheduler=cluster.scheduler_address,
            out=tmp_path / "k", progress=kill_a_worker,
        )
        assert killed == [pid]
        with distributed.Client(cluster) as client:
            assert pid not in client.run(os.getpid).values()  # that worker is gone
            # Its replacement joined during the campaign and ran some of its runs: its
            # heap is set too (once per campaign, it kept distributed's threshold and
            # mapped every 1 MiB temporary afresh, 256 page faults each).
            faults = client.run(_temporary_page_faults)
        assert len(faults) == 2 and all(f < 200 * 256 // 20 for f in faults.values()), faults
    ref = run_campaign(scenario, runs=runs, seed=11, cases=CASES, workers=1, out=tmp_path / "r")
    assert res.computed == runs
    _assert_same_results(ref.out, res.out)


def test_dead_local_worker_costs_only_its_runs(scenario, serial, tmp_path, monkeypatch):
    pools: list[int] = []

    class CountingPool(montecarlo.executors.ProcessPoolExecutor):
        def __init__(self, *args, **kwargs):
            pools.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(montecarlo.executors, "ProcessPoolExecutor", CountingPool)
    killed: list[int] = []
    lock = threading.Lock()

    def kill_a_worker(done: int, total: int) -> None:
        # After the first finished run, SIGKILL one pool worker (a child of the
        # forkserver, itself a child of this process) once.
        with lock:
            if done < 1 or killed:
                return
            for proc in psutil.Process().children(recursive=True):
                parent = proc.parent()
                if parent is not None and "forkserver" in " ".join(parent.cmdline()):
                    os.kill(proc.pid, signal.SIGKILL)
                    killed.append(proc.pid)
                    return

    res = run_campaign(
        scenario, runs=6, seed=11, cases=CASES, workers=2, out=tmp_path / "k",
        progress=kill_a_worker,
    )
    assert killed, "no pool worker was found to kill"
    assert len(pools) == 2  # the broken pool was replaced once
    assert res.computed == 6
    _assert_same_results(serial.out, res.out)


# --------------------------------------------------------------------------- store, resume


def test_resume_computes_only_missing_runs_and_may_extend(scenario, serial, tmp_path):
    out = tmp_path / "r"
    first = run_campaign(scenario, runs=4, seed=11, cases=CASES, workers=1, out=out)
    assert (first.computed, first.reused) == (4, 0)
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "runs").iterdir()}
    # Run files of a campaign do not depend on the number of runs: extending a 4-run
    # campaign to 6 equals a fresh 6-run one.
    second = run_campaign(
        scenario, runs=6, seed=11, cases=CASES, workers=1, out=out, resume=True
    )
    assert (second.computed, second.reused) == (2, 4)
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "runs").iterdir()}
    assert {k: after[k] for k in before} == before  # finished runs were not rewritten
    _assert_same_results(serial.out, out)


def test_existing_campaign_needs_resume_and_a_matching_manifest(scenario, serial, tmp_path):
    out = serial.out
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    with pytest.raises(CampaignError) as err:
        run_campaign(scenario, runs=6, seed=11, cases=CASES, workers=1, out=out)
    assert err.value.key == "out" and "--resume" in str(err.value)
    with pytest.raises(CampaignError, match="another seed") as err:
        run_campaign(scenario, runs=6, seed=12, cases=CASES, workers=1, out=out, resume=True)
    assert err.value.key == "resume"
    with pytest.raises(CampaignError, match="another cases"):
        run_campaign(scenario, runs=6, seed=11, cases=CASES[:1], out=out, resume=True)
    changed = scenario.with_overrides({"observer.speed_km_s": 0.2})
    with pytest.raises(CampaignError, match="another scenario"):
        run_campaign(changed, runs=6, seed=11, cases=CASES, out=out, resume=True)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == stamp  # nothing touched


def test_bad_arguments_raise_before_writing(scenario, tmp_path):
    out = tmp_path / "never"
    bad = [
        ({"runs": 0}, "runs"),
        ({"runs": 2, "seed": -1}, "seed"),
        ({"runs": 2, "workers": 0}, "workers"),
        ({"runs": 2, "cases": [("zigzag", "ckf")]}, "strategies"),
        ({"runs": 2, "cases": [("fixed", "rpf")]}, "filters"),
        ({"runs": 2, "cases": [("fixed", "ckf"), ("fixed", "ckf")]}, "cases"),
        ({"runs": 2, "cases": []}, "cases"),
        ({"runs": 2, "workers": 2, "scheduler": "tcp://127.0.0.1:1"}, "workers"),
    ]
    for kwargs, key in bad:
        with pytest.raises(CampaignError) as err:
            run_campaign(scenario, out=out, **kwargs)
        assert err.value.key == key, kwargs
        assert "\n" not in str(err.value)
    assert not out.exists()


def test_a_second_concurrent_campaign_is_refused(scenario, tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    with (out / ".lock").open("a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)  # as a running campaign holds it
        with pytest.raises(CampaignError, match="another campaign is running"):
            run_campaign(scenario, runs=1, cases=CASES[:1], workers=1, out=out)
    assert not (out / "runs").exists()


# --------------------------------------------------------------------------- results files


def test_results_layout(scenario, serial):
    with load_results(serial.out) as ds:
        assert dict(ds.sizes) == {
            "case": 2, "run": 6, "step": 21, "state": 4, "xy": 2, "decision": 20, "threat": 2
        }
        assert list(ds["case"].values) == ["fixed/ckf", "random/ekf"]
        assert list(ds["strategy"].values) == ["fixed", "random"]
        assert list(ds["filter"].values) == ["ckf", "ekf"]
        assert list(ds["state"].values) == ["x", "y", "vx", "vy"]
        assert list(ds["xy"].values) == ["x", "y"]
        assert {"strategy", "filter", "time_s"} <= set(ds.coords)
        np.testing.assert_array_equal(ds["time_s"].values, np.arange(21) * 10.0)
        for name, var in RUN_VARIABLES.items():
            assert ds[name].dims == ("case", "run", *var.dims), name
        # The planning limit, once per run: it starts where the observer does, and
        # every bearing of its trajectory is at least the 1 km floor from the target.
        assert ds["limit_pcrlb"].dims == ("run", "step")
        assert ds["limit_observer"].dims == ("run", "step", "xy")
        np.testing.assert_array_equal(ds["limit_observer"].values[:, 0], 0.0)
        assert float(ds["limit_min_range"].min()) >= 1.0
        for name in ("rmse", "rmse_x", "rmse_y", "pcrlb", "pcrlb_x", "pcrlb_y"):
            assert ds[name].dims == ("case", "step")
        np.testing.assert_array_equal(ds["threat_centre"].values, [[10.0, 8.0], [15.0, 22.0]])
        np.testing.assert_array_equal(ds["threat_d_lim"].values, [20.0, 12.0])
        np.testing.assert_array_equal(ds["threat_keepout"].values, [0.0, 0.0])
        assert ds.attrs["scenario"] == "short"
        assert ds.attrs["seed"] == 11
        assert ds.attrs["scenario_sha256"] == scenario_hash(scenario)
        assert "deg" in ds.attrs["reward_unit_system"]
        assert ds.attrs["reward_name"] == "information"  # what `information` holds
        assert ds.attrs["planner_terminal"] == "closing"
        # The cases fly the same truth in every run (shared draws).
        np.testing.assert_array_equal(ds["truth"][0].values, ds["truth"][1].values)


def test_summary_matches_results_nc(scenario, serial):
    summary = json.loads(serial.summary_path.read_text())
    assert summary == serial.summary
    assert set(summary) == {"scenario", "runs", "seed", "limit_final_pcrlb_km",
                            "limit_min_range_km", "cases"}
    assert (summary["scenario"], summary["runs"], summary["seed"]) == ("short", 6, 11)
    with load_results(serial.out) as ds:
        truth, estimate = ds["truth"].values, ds["estimate"].values
        # Recomputed independently with numpy's own summation order: equal to a few ulps.
        rmse = position_rmse(truth, estimate, axis=1)  # (case, step)
        manual = np.sqrt(np.mean(np.sum((estimate - truth)[..., :2] ** 2, axis=-1), axis=1))
        np.testing.assert_allclose(rmse, manual, rtol=1e-12)
        np.testing.assert_allclose(ds["rmse"].values, rmse, rtol=1e-12)
        # tr [J⁻¹]_pos = [J⁻¹]_xx + [J⁻¹]_yy run by run, so pcrlb² = pcrlb_x² + pcrlb_y²
        # (pcrlb from simulate, the per-axis values from a second PCRLB computation).
        np.testing.assert_allclose(
            ds["pcrlb"].values ** 2, ds["pcrlb_x"].values ** 2 + ds["pcrlb_y"].values ** 2,
            rtol=1e-12,
        )
        fisher = np.nanmean(np.nansum(ds["information"].values, axis=-1), axis=1)
        threat = np.mean(np.nansum(ds["threat_cost"].values, axis=-1), axis=1)
        nees = np.mean(ds["nees"].values[:, :, 1:], axis=(1, 2))
        obs = ds["observer"].values
        centres = ds["threat_centre"].values
        for c, entry in enumerate(summary["cases"]):
            assert (entry["strategy"], entry["filter"]) == CASES[c]
            assert entry["final_rmse_km"] == pytest.approx(rmse[c, -1], rel=1e-12)
            assert entry["mean_rmse_km"] == pytest.approx(rmse[c].mean(), rel=1e-12)
            assert entry["final_rmse_x_km"] == pytest.approx(
                np.sqrt(np.mean((estimate - truth)[c, :, -1, 0] ** 2)), rel=1e-12
            )
            assert entry["final_pcrlb_km"] == pytest.approx(
                np.sqrt(np.mean(ds["pcrlb_run"].values[c, :, -1] ** 2)), rel=1e-12
            )
            assert entry["fisher_information"] == pytest.approx(fisher[c], rel=1e-12)
            assert entry["threat_cost"] == pytest.approx(threat[c], rel=1e-12)
            assert entry["nees_mean"] == pytest.approx(nees[c], rel=1e-12)
            assert entry["keepout_violations"] == 0  # no keep-out radius in this scenario
            # The legs come at least as close as the step positions do.
            points = np.min(np.hypot(*(obs[c][..., None, :] - centres).transpose(3, 0, 1, 2)))
            assert entry["min_threat_distance_km"] <= points + 1e-12
            assert entry["min_threat_distance_km"] > 0
            assert entry["plan_time_ms_median"] > 0
        # The public summarize() is the campaign's own reduction: the same bits.
        assert summarize(ds, scenario) == summary


def test_results_nc_read_by_netcdf4_directly(serial):
    # The netCDF4 library without xarray's decoding: raw layout check.
    with netCDF4.Dataset(serial.results_path) as f:
        assert f.file_format == "NETCDF4"
        assert f["truth"].shape == (2, 6, 21, 4)
        assert f["truth"].dtype == np.dtype("f8")
        assert f["action"].dtype == np.dtype("i4")
        assert f["case"].dtype is str
        assert f.dimensions["threat"].isunlimited()
        assert f.getncattr("seed").dtype == np.dtype("i4")
        f.set_auto_mask(False)
        truth = f["truth"][:]
        cases = list(f["case"][:])
    with load_results(serial.out) as ds:
        np.testing.assert_array_equal(truth, ds["truth"].values)
        assert cases == list(ds["case"].values)


def test_no_threats_gives_an_empty_threat_dimension(tmp_path):
    bare = parse_scenario({**SHORT, "threats": [], "duration_s": 50.0})
    res = run_campaign(bare, runs=2, cases=CASES[:1], workers=1, out=tmp_path / "n")
    with load_results(res.out) as ds:
        assert ds.sizes["threat"] == 0
        assert ds["threat_centre"].shape == (0, 2)
    entry = res.summary["cases"][0]
    assert entry["min_threat_distance_km"] is None  # inf: no threat at all
    assert entry["keepout_violations"] == 0
    assert entry["threat_cost"] == 0.0


def test_keepout_scenario_counts_no_violation(tmp_path):
    # The strategies never enter a keep-out radius (docs/design.rst); the count checks legs.
    guarded = parse_scenario(
        {**SHORT, "duration_s": 60.0,
         "threats": [{"position_km": [3.0, 3.0], "keepout_km": 1.0}]}
    )
    res = run_campaign(guarded, runs=2, cases=CASES, workers=1, out=tmp_path / "g")
    for entry in res.summary["cases"]:
        assert entry["keepout_violations"] == 0
        assert entry["min_threat_distance_km"] >= 1.0
    with load_results(res.out) as ds:
        np.testing.assert_array_equal(ds["threat_keepout"].values, [1.0])


def test_scenario_toml_round_trips(serial, scenario, tmp_path):
    back = load_scenario(serial.scenario_path)
    assert back.model_dump() == scenario.model_dump()
    for name in ("scenario4",):
        builtin = resolve_scenario(name)
        path = tmp_path / f"{name}.toml"
        path.write_text(scenario_toml(builtin))
        assert load_scenario(path).model_dump() == builtin.model_dump()
    static = parse_scenario(
        {"name": "s", "duration_s": 20.0, "dt_s": 10.0,
         "target": {"motion": "static", "position_km": [5.0, 5.0]},
         "observer": {"position_km": [0.0, 0.0]}, "description": "tab\there\\ \u00e9 \x7f"}
    )
    path = tmp_path / "static.toml"
    path.write_text(scenario_toml(static))
    assert load_scenario(path).model_dump() == static.model_dump()


def test_mdp_with_a_tiny_planner(scenario, tmp_path):
    tiny = scenario.with_overrides(
        {"planner.horizon_s": 10.0, "planner.replan_every_s": 10.0,
         "planner.grid_points": 4, "planner.samples": 50}
    )
    res = run_campaign(tiny, runs=1, cases=[("mdp", "ckf")], workers=1, out=tmp_path / "m")
    with load_results(res.out) as ds:
        times = ds["plan_time_s"].values[0, 0]
    # Re-planning every step: 20 planning calls in 20 steps.
    assert np.isfinite(times).sum() == 20
    assert res.summary["cases"][0]["plan_time_ms_median"] == pytest.approx(
        np.median(times) * 1e3, rel=1e-12
    )
    # The summary's final RMSE is the root mean square of the run's final error.
    with load_results(res.out) as ds:
        d = ds["estimate"].values[0, 0, -1, :2] - ds["truth"].values[0, 0, -1, :2]
    assert res.summary["cases"][0]["final_rmse_km"] == pytest.approx(np.hypot(*d), rel=1e-12)


def test_dataset_is_an_xarray_dataset(serial):
    ds = serial.dataset()
    try:
        assert isinstance(ds, xr.Dataset)
    finally:
        ds.close()


def test_position_covariance_is_stored(scenario, serial):
    # estimate_cov_xy is the cross term P[0, 1] of simulate()'s covariance, and with
    # estimate_std it is a valid 2x2 covariance: |P_xy| <= σx σy (Cauchy-Schwarz).
    from bearingsonly.simulation import simulate

    res = simulate(scenario, "random", "ekf", run_seed(11, 4))
    with load_results(serial.out) as ds:
        stored = ds["estimate_cov_xy"].isel(case=1, run=4).values
        std = ds["estimate_std"].isel(case=1, run=4).values
    np.testing.assert_array_equal(stored, res.covariance[:, 0, 1])
    assert np.all(np.abs(stored) <= std[:, 0] * std[:, 1] * (1 + 1e-12))
    assert np.any(np.abs(stored) > 0.1 * std[:, 0] * std[:, 1])  # bearings correlate x and y


def test_axis_and_total_bounds_share_the_runs_prior(tmp_path):
    # With [filter] init = "bearing_range" the prior covariance of a run is drawn along
    # its first bearing, not P0. The per-axis bounds and the total bound must come from
    # that same prior: [J⁻¹]_xx + [J⁻¹]_yy = pcrlb_run² at every step, step 0 included
    # (where the bound is the prior itself, the run's initial covariance).
    s = parse_scenario({**SHORT, "filter": {"init": "bearing_range"}})
    rec = run_one(s, [("fixed", "ckf")], seed=5, run=0)
    axis = rec["pcrlb_axis_run"][0]
    np.testing.assert_allclose(np.hypot(axis[:, 0], axis[:, 1]), rec["pcrlb_run"][0],
                               rtol=1e-12)
    # Along the bearing the prior is far tighter than P0's 10 km std in x and y: the
    # range std is 10 km, the cross-range std r·σ (~42 km × 0.5° = 0.37 km).
    assert rec["pcrlb_run"][0, 0] < 0.8 * np.hypot(10.0, 10.0)
    res = run_campaign(s, runs=2, seed=5, cases=[("fixed", "ckf")], workers=1,
                       out=tmp_path / "br")
    with load_results(res.out) as ds:
        np.testing.assert_allclose(np.hypot(ds["pcrlb_x"], ds["pcrlb_y"]), ds["pcrlb"],
                                   rtol=1e-12)


def test_pool_workers_run_one_blas_thread():
    # The documented decision (one BLAS/OpenMP thread per worker, two workers on two
    # cores) holds in the workers themselves: the forkserver is started inside the
    # one-thread environment, not at the pool's first submit after it (which gave
    # every worker two OpenBLAS threads). os.getenv is the probe: a builtin, picklable.
    from bearingsonly.montecarlo.executors import new_pool

    before = os.environ.get("OMP_NUM_THREADS")
    pool = new_pool(2)
    try:
        seen = [pool.submit(os.getenv, "OMP_NUM_THREADS").result() for _ in range(4)]
    finally:
        pool.shutdown()
    assert seen == [before or "1"] * 4  # a value the user set is kept
    assert os.environ.get("OMP_NUM_THREADS") == before  # this process's is left alone


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_run_file_is_computed_again_on_resume(scenario, serial, tmp_path, damage):
    # A run file cut short (not a zip any more: BadZipFile) or with bytes flipped inside
    # an array (a CRC error only when the array is read) crashed --resume, and every
    # later resume the same way. Both now count as unfinished and are computed again.
    out = tmp_path / "d"
    shutil.copytree(serial.out, out)
    path = out / "runs" / "run_000002.npz"
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[:300]
    else:
        mid = len(data) // 2
        data[mid : mid + 200] = bytes(b ^ 0xFF for b in data[mid : mid + 200])
    path.write_bytes(bytes(data))
    (out / "results.nc").unlink()
    res = run_campaign(scenario, runs=6, seed=11, cases=CASES, workers=1, out=out, resume=True)
    assert res.computed == 1
    _assert_same_results(serial.out, out)
