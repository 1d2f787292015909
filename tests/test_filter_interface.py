"""The one filter interface over every registered filter (one interface per concept), and the
registry's parameters from the scenario file."""

from __future__ import annotations

import numpy as np
import pytest

import bearingsonly as bo
from bearingsonly import cli
from bearingsonly.filters import FILTERS, BearingFilter, make_filter
from bearingsonly.models import BearingSensor, ConstantVelocity, StaticTarget, observer_step
from bearingsonly.simulation import simulate

DT = 10.0
SIGMA = np.deg2rad(0.5)
PARAMS = {"particles": 400, "components": 4}


def scene(K=20, runs=3, seed=0):
    rng = np.random.default_rng(seed)
    motion, sensor = ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA)
    x0 = np.array([12.0, 16.0, -0.005, -0.002])
    truth = np.empty((runs, K + 1, 4))
    truth[:, 0] = x0
    for k in range(K):
        truth[:, k + 1] = motion.propagate(truth[:, k], rng=rng)
    obs = np.zeros((K + 1, 2))
    for k in range(K):
        obs[k + 1] = observer_step(obs[k], 0.0 if k < K // 2 else 2.0, 0.1, DT)
    mean0 = x0 + rng.normal(size=(runs, 4)) * [1.0, 1.0, 0.002, 0.002]
    P0 = np.diag([1.0, 1.0, 0.002**2, 0.002**2])
    return motion, sensor, truth, obs, sensor.measure(truth, obs, rng=rng), mean0, P0


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_every_filter_implements_the_interface(name):
    # Shapes, finite SPD covariances, and an estimate that improves on the prior.
    motion, sensor, truth, obs, z, mean0, P0 = scene()
    f = make_filter(name, motion, sensor, PARAMS)
    assert isinstance(f, BearingFilter)
    rng = np.random.default_rng(1)
    state = f.initialise(mean0, P0, observer_xy=obs[0], rng=rng)
    for k in range(1, z.shape[1]):
        state = f.time_update(state, rng=rng)
        state = f.measurement_update(state, z[:, k], obs[k], rng=rng)
        mean, cov = f.moments(state)
        assert mean.shape == (3, 4) and cov.shape == (3, 4, 4)
        assert np.all(np.linalg.eigvalsh(cov) > 0)
    err0 = np.hypot(*(mean0[:, :2] - truth[:, 0, :2]).T)
    err = np.hypot(*(mean[:, :2] - truth[:, -1, :2]).T)
    assert np.mean(err**2) < np.mean(err0**2)


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_static_target_runs_through_every_filter(name):
    f = make_filter(name, StaticTarget(), BearingSensor(SIGMA), PARAMS)
    rng = np.random.default_rng(2)
    state = f.initialise(np.array([10.0, 20.0]), np.diag([4.0, 9.0]),
                         observer_xy=np.zeros(2), rng=rng)
    state = f.time_update(state, rng=rng)
    state = f.measurement_update(state, np.arctan2(11.0, 20.0), np.array([0.5, 0.0]), rng=rng)
    mean, cov = f.moments(state)
    assert mean.shape == (2,) and mean[0] > 10.0  # pulled east by the bearing
    assert np.trace(cov) < 13.0


@pytest.mark.parametrize("name", ["ckf", "ukf", "ekf", "gsckf"])
def test_translation_invariance_of_the_deterministic_filters(name):
    # Bearings depend on target − observer only: shifting everything by (100, 100) km
    # shifts the estimates by exactly that (round-off of 100 km positions amplified
    # over 20 steps: 1e-9 km; measured ~1e-12).
    motion, sensor, _, obs, z, mean0, P0 = scene()
    f = make_filter(name, motion, sensor, PARAMS)
    shift = np.array([100.0, 100.0, 0.0, 0.0])

    def final(m0, o):
        state = f.initialise(m0, P0, observer_xy=o[0])
        for k in range(1, z.shape[1]):
            state = f.measurement_update(f.time_update(state), z[:, k], o[k])
        return f.moments(state)[0]

    np.testing.assert_allclose(final(mean0 + shift, obs + shift[:2]) - shift, final(mean0, obs),
                               rtol=0, atol=1e-9)


def test_filter_keys_reach_the_filters():
    # [filter] keys pass through make_filter to each filter's own parameters.
    s = bo.parse_scenario({
        "name": "keys", "duration_s": 30.0, "dt_s": 10.0,
        "target": {"motion": "constant_velocity", "position_km": [20.0, 20.0]},
        "observer": {"position_km": [0.0, 0.0]},
        "filter": {"name": "ukf", "alpha": 0.5, "beta": 0.0, "kappa": 2.0, "components": 3,
                   "particles": 50, "resampling_threshold": 1.0, "regularisation": 0.5,
                   "prune_weight": 0.01, "merge_distance": 0.0},
    })
    made = {n: make_filter(n, s.filter_motion(), s.sensor_model(), s.filter_params())
            for n in FILTERS}
    assert (made["ukf"].alpha, made["ukf"].beta, made["ukf"].kappa) == (0.5, 0.0, 2.0)
    g = made["gsckf"]
    assert (g.components, g.prune_weight, g.merge_distance) == (3, 0.01, 0.0)
    p = made["pf"]
    assert (p.particles, p.resampling_threshold, p.regularisation) == (50, 1.0, 0.5)
    run = simulate(s, strategy="fixed", seed=0)  # [filter] name chooses the filter
    assert run.filter == "ukf"
    with pytest.raises(ValueError, match="unknown filter parameter 'alpfa'"):
        make_filter("ukf", s.filter_motion(), s.sensor_model(), {"alpfa": 1.0})


@pytest.mark.parametrize(
    ("section", "key", "reason"),
    [
        ({"name": "rpf"}, "filter.name", "unknown filter 'rpf'; choose from ckf, ukf, ekf"),
        ({"particles": 1}, "filter.particles", "must be >= 2 (got 1)"),
        ({"particles": 10.0}, "filter.particles", "must be an integer"),
        ({"resampling_threshold": 1.5}, "filter.resampling_threshold", "must be <= 1"),
        ({"regularisation": -1.0}, "filter.regularisation", "must be >= 0"),
        ({"components": 0}, "filter.components", "must be >= 1"),
        ({"prune_weight": 1.0}, "filter.prune_weight", "must be < 1"),
        ({"alpha": 0.0}, "filter.alpha", "must be >= 0.0001"),
        ({"kappa": -4.0}, "filter.kappa", "must be > -4"),
        ({"particle": 5}, "filter.particle", "unknown key (did you mean 'particles'?)"),
    ],
)
def test_bad_filter_keys_name_the_key(section, key, reason, tmp_path, capsys):
    data = {"name": "bad", "duration_s": 30.0, "dt_s": 10.0,
            "target": {"motion": "constant_velocity", "position_km": [20.0, 20.0]},
            "observer": {"position_km": [0.0, 0.0]}, "filter": section}
    with pytest.raises(bo.ScenarioError) as err:
        bo.parse_scenario(data)
    assert err.value.key == key and reason in err.value.reason
    # The CLI: exit 2, one line naming the key, nothing written.
    import tomli_w

    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--no-report"]) == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and key in line
    assert not (tmp_path / "o").exists()
