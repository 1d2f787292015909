"""One closed-loop run: shapes, padding, seeding and shared draws."""

from __future__ import annotations

import numpy as np
import pytest

import bearingsonly as bo

MOVING = {
    "name": "sim",
    "duration_s": 200.0,
    "dt_s": 10.0,
    "target": {"motion": "constant_velocity", "position_km": [30.0, 40.0],
               "velocity_km_s": [-0.01, 0.0]},
    "observer": {"position_km": [0.0, 0.0]},
    "planner": {"horizon_s": 30.0, "replan_every_s": 30.0, "grid_points": 8, "samples": 200},
    "threats": [{"position_km": [5.0, 8.0], "keepout_km": 1.0}],
}
STATIC = {**MOVING, "target": {"motion": "static", "position_km": [30.0, 40.0]}}


@pytest.mark.parametrize("data", [MOVING, STATIC], ids=["moving", "static"])
def test_shapes_and_padding(data):
    scenario = bo.parse_scenario(data)
    run = bo.simulate(scenario, strategy="mdp", filter="ckf", seed=0)
    K = scenario.steps
    assert run.truth.shape == run.estimate.shape == (K + 1, 4)
    assert run.covariance.shape == (K + 1, 4, 4)
    assert run.observer.shape == (K + 1, 2)
    assert run.bearings.shape == run.course.shape == run.pcrlb.shape == (K + 1,)
    assert np.isnan(run.bearings[0]) and np.all(np.isfinite(run.bearings[1:]))
    assert run.information.shape == run.threat_cost.shape == run.action.shape == (K,)
    assert len(run.plan_time_s) == int(np.ceil(K / scenario.replan_steps))
    np.testing.assert_allclose(run.time_s, np.arange(K + 1) * 10.0)
    # The observer flies (27) at constant speed.
    np.testing.assert_allclose(np.hypot(*np.diff(run.observer, axis=0).T), 1.0, rtol=1e-12)
    if scenario.is_static:
        assert np.all(run.truth[:, 2:] == 0) and np.all(run.estimate[:, 2:] == 0)
        assert np.all(run.covariance[:, 2:, :] == 0)
        assert np.all(run.truth == run.truth[0])


def test_same_seed_same_numbers_and_shared_draws(seed):
    # Any seed (the suite's, --seed N): the statements below hold for every one.
    scenario = bo.parse_scenario(MOVING)
    a = bo.simulate(scenario, strategy="random", seed=seed)
    b = bo.simulate(scenario, strategy="random", seed=seed)
    for field in ("truth", "estimate", "covariance", "observer", "bearings", "action"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # Another strategy with the same seed sees the same truth and initial estimate.
    c = bo.simulate(scenario, strategy="fixed", seed=seed)
    np.testing.assert_array_equal(a.truth, c.truth)
    np.testing.assert_array_equal(a.estimate[0], c.estimate[0])
    # A SeedSequence seed can be reused: simulate() does not spawn from it.
    ss = np.random.SeedSequence(seed)
    d1 = bo.simulate(scenario, strategy="random", seed=ss)
    d2 = bo.simulate(scenario, strategy="random", seed=ss)
    np.testing.assert_array_equal(d1.estimate, d2.estimate)
    other = bo.simulate(scenario, strategy="random", seed=seed + 1)
    assert not np.array_equal(other.truth, a.truth)


def test_measurement_noise_is_shared_across_observer_paths():
    # z_k - h(x_k, s_k) is the same σ e_k whatever path the observer flew.
    scenario = bo.parse_scenario(MOVING)
    a = bo.simulate(scenario, strategy="random", seed=3)
    b = bo.simulate(scenario, strategy="fixed", seed=3)

    def residual(run):
        d = run.truth[1:, :2] - run.observer[1:]
        h = np.arctan2(d[:, 0], d[:, 1])
        return np.angle(np.exp(1j * (run.bearings[1:] - h)))

    np.testing.assert_allclose(residual(a), residual(b), atol=1e-12)


@pytest.mark.parametrize("filt", ["ckf", "ukf", "ekf"])
def test_every_filter_runs_and_stays_consistent(filt):
    run = bo.simulate(bo.parse_scenario(MOVING), strategy="fixed", filter=filt, seed=1)
    assert np.all(np.isfinite(run.estimate)) and np.all(np.isfinite(run.nees))
    assert np.all(run.pcrlb > 0) and run.pcrlb[-1] < run.pcrlb[0]


def test_unknown_filter_is_rejected():
    with pytest.raises(ValueError, match="unknown filter 'rpf'"):
        bo.simulate(bo.parse_scenario(MOVING), filter="rpf")


def test_bearing_range_initialisation():
    # [filter] init = "bearing_range": the prior lies along the first bearing (its
    # mean is on the ray from the observer at the measured bearing), with a thin
    # cross-range spread σ_θ r against σ_r along range (docs/design.rst).
    scenario = bo.parse_scenario({**MOVING, "filter": {"init": "bearing_range"}})
    run = bo.simulate(scenario, strategy="fixed", seed=2)
    rel = run.estimate[0, :2] - run.observer[0]
    bearing0 = np.arctan2(rel[0], rel[1])
    truth0 = np.arctan2(*(run.truth[0, :2] - run.observer[0]))
    assert abs(bearing0 - truth0) < 5 * np.deg2rad(0.5)  # within 5σ of the true bearing
    P = run.covariance[0, :2, :2]
    radial = rel / np.hypot(*rel)
    along = radial @ P @ radial
    across = np.array([radial[1], -radial[0]]) @ P @ np.array([radial[1], -radial[0]])
    np.testing.assert_allclose(along, 10.0**2, rtol=1e-9)  # σ_r² = position_std_km²
    np.testing.assert_allclose(across, (np.deg2rad(0.5) * np.hypot(*rel)) ** 2, rtol=1e-9)
    assert np.all(np.isfinite(run.estimate)) and run.pcrlb[0] < 10.0 * np.sqrt(2)
    # The Gaussian initialisation of the same seed draws the same truth.
    np.testing.assert_array_equal(
        run.truth, bo.simulate(bo.parse_scenario(MOVING), strategy="fixed", seed=2).truth)


def test_a_run_whose_observer_lands_on_the_target_completes():
    # Two actions (±60°) in front of a keep-out disc: dopt's path lands on the static
    # target at step 50, to 7e-15 km. The run's PCRLB then failed ("Singular matrix");
    # that bearing now adds no information (bounds.ON_TARGET_KM) and the run completes
    # with a finite bound.
    s = bo.parse_scenario({
        "name": "onto", "duration_s": 520.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [21.0, 0.0]},
        "observer": {"position_km": [0.0, 0.0], "course_deg": 0.0, "actions": 2},
        "threats": [{"position_km": [12.0, 0.0], "keepout_km": 2.0}]})
    run = bo.simulate(s, "dopt", "ckf", 0)
    ranges = np.hypot(*(run.observer - run.truth[:, :2]).T)
    assert ranges[1:].min() < bo.bounds.ON_TARGET_KM  # it does land on the target
    assert np.all(np.isfinite(run.pcrlb))


def test_a_collapsed_particle_cloud_records_nan_nees_instead_of_failing():
    # 100 particles, never resampled (threshold 0, allowed): the weights collapse onto
    # one particle, the cloud's covariance is singular and the NEES solve failed the run
    # ("Singular matrix"). The NEES is undefined there: NaN, and the run completes.
    from bearingsonly.montecarlo import run_seed

    s = bo.parse_scenario({
        "name": "pf", "duration_s": 60.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [10.0, 10.0]},
        "observer": {"position_km": [0.0, 0.0]},
        "filter": {"name": "pf", "particles": 100, "resampling_threshold": 0.0}})
    run = bo.simulate(s, "fixed", "pf", run_seed(0, 0))
    assert np.isnan(run.nees).any()
    assert np.all(np.isfinite(run.estimate))
