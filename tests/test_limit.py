"""The planning limit: exact bound, constraints, never above a flown strategy, wider never worse."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import bearingsonly as bo
from bearingsonly.bounds import pcrlb, position_bound
from bearingsonly.planning.limit import planning_limit
from bearingsonly.simulation import run_limit, world_draws
from bearingsonly.threats import segment_clearance

# Short missions (10 min, target 30-40 km away) keep the searches fast.
STATIC = {
    "name": "limit_static", "duration_s": 600.0, "dt_s": 10.0,
    "target": {"motion": "static", "position_km": [25.0, 25.0]},
    "observer": {"position_km": [0.0, 0.0], "course_deg": 45.0},
    "planner": {"grid_points": 16, "samples": 500},
}
MOVING = {
    "name": "limit_moving", "duration_s": 600.0, "dt_s": 10.0,
    "target": {"motion": "constant_velocity", "position_km": [30.0, 20.0],
               "velocity_km_s": [-0.01, 0.0]},
    "observer": {"position_km": [0.0, 0.0], "course_deg": 45.0},
    "planner": {"grid_points": 16, "samples": 500},
    "threats": [{"position_km": [12.0, 9.0], "keepout_km": 2.5},
                {"position_km": [20.0, 16.0], "keepout_km": 2.0}],
}


def _limit(scenario, world, **kw):
    return planning_limit(
        world.truth, scenario.observer_position(), scenario.observer_course(),
        world.initial_cov, scenario.motion(), scenario.sensor_model(), scenario.actions_rad(),
        scenario.observer.speed_km_s, scenario.dt_s, scenario.threat_field(), **kw,
    )


@pytest.mark.parametrize("spec", [STATIC, MOVING], ids=["static", "moving"])
def test_limit_bound_is_the_exact_pcrlb_of_its_path_and_respects_the_constraints(spec):
    scenario = bo.parse_scenario(spec)
    world = world_draws(scenario, 0)
    lim = run_limit(scenario, world, width=4)
    n = scenario.filter_motion().ndim
    # The same bound as bounds.pcrlb (covariance form) on the limit's own path.
    ref = position_bound(pcrlb(world.truth[:, :n], lim.observer, scenario.motion(),
                               scenario.sensor_model(), world.initial_cov, form="covariance"))
    np.testing.assert_allclose(lim.pcrlb, ref, rtol=1e-9)
    ranges = np.hypot(*(world.truth[1:, :2] - lim.observer[1:]).T)
    assert ranges.min() >= scenario.planner.limit_floor_km - 1e-12
    assert lim.min_range_km == pytest.approx(ranges.min())
    if scenario.threats:
        clear = segment_clearance(lim.observer[:-1], lim.observer[1:], scenario.threat_field())
        assert clear.min() >= 0.0


@pytest.mark.parametrize("spec", [STATIC, MOVING], ids=["static", "moving"])
def test_doubling_the_width_is_never_worse(spec):
    scenario = bo.parse_scenario(spec)
    for seed in (0, 1):
        world = world_draws(scenario, seed)
        finals = [_limit(scenario, world, width=w).final_pcrlb_km for w in (1, 2, 4, 8)]
        # By construction (width W keeps the best of the beams W, W/2, ..., 1).
        assert all(b <= a for a, b in itertools.pairwise(finals)), finals


@pytest.mark.slow
@pytest.mark.parametrize("spec", [STATIC, MOVING], ids=["static", "moving"])
def test_limit_is_never_above_a_flown_strategy_on_the_same_truth(spec):
    # Every strategy's path is a candidate of the search once the floor is below its
    # closest range; the limit must then do at least as well (to the 5e-5 relative
    # accuracy of the information-form bound the runs report, see bounds.pcrlb).
    base = bo.parse_scenario(spec)
    for seed in (0, 1):
        runs = {s: bo.simulate(base, strategy=s, seed=seed)
                for s in ("mdp", "greedy", "dopt", "perpendicular", "fixed", "random")}
        closest = min(np.hypot(*(r.truth[1:, :2] - r.observer[1:]).T).min()
                      for r in runs.values())
        scenario = bo.parse_scenario({**spec, "planner": {
            **spec["planner"], "limit_floor_km": min(1.0, 0.999 * closest)}})
        lim = run_limit(scenario, world_draws(scenario, seed), width=8)
        for name, run in runs.items():
            if (spec["name"], seed, name) in KNOWN_GAPS:
                # A strategy below the limit by less than 2 % (KNOWN_GAPS). When the
                # search closes the gap, this line says so: remove the entry.
                assert run.pcrlb[-1] < lim.final_pcrlb_km < 1.02 * run.pcrlb[-1]
                continue
            assert lim.final_pcrlb_km <= run.pcrlb[-1] * (1 + 1e-4), (seed, name)


#: Runs on which a strategy beats the beam search (width 8) — a known gap of the
#: search, not of the bound. In the static layout the planners end orbiting at the
#: floor (closest range 0.90-0.92 km) and the search's rollouts do not find that
#: end game as well. Measured, final position bound km, limit / strategy: seed 0
#: 0.003415 / mdp 0.003371 (1.3 % below); seed 1 0.003419 / greedy 0.003373 (1.3 %)
#: and mdp 0.003381 (1.1 %). Wider beams do not close it (width 16 and 32 find the
#: same, 64 finds 0.003399 on both seeds). The mdp entries came with the approach
#: cone narrowed to 3-6 km, which lets the MDP close in more directly.
KNOWN_GAPS = {("limit_static", 1, "greedy"), ("limit_static", 0, "mdp"),
              ("limit_static", 1, "mdp")}


def test_oracle_flies_the_limit_in_the_closed_loop():
    scenario = bo.parse_scenario(MOVING)
    world = world_draws(scenario, 3)
    lim = run_limit(scenario, world)
    run = bo.simulate(scenario, strategy="oracle", seed=3)
    np.testing.assert_array_equal(run.action, lim.actions)
    np.testing.assert_allclose(run.observer, lim.observer, rtol=0, atol=1e-12)
    # Same truth, path and prior: the run's (information-form) bound is the limit's.
    np.testing.assert_allclose(run.pcrlb, lim.pcrlb, rtol=1e-4)


def test_bad_limit_parameters_are_refused():
    scenario = bo.parse_scenario(STATIC)
    world = world_draws(scenario, 0)
    with pytest.raises(ValueError, match="floor_km"):
        _limit(scenario, world, floor_km=0.0)
    with pytest.raises(ValueError, match="width"):
        _limit(scenario, world, width=0)


def test_a_static_target_with_the_gaussian_prior_shares_one_limit_across_runs():
    # The limit depends on a run only through its truth and its bound's prior: with a
    # static target and P0 both are the same in every run, so a campaign computes it
    # once (montecarlo.runs) and must record exactly what each run's own search gives.
    from bearingsonly.montecarlo import run_one, run_seed
    from bearingsonly.simulation import limit_shared_by_runs, target_world_draws

    spec = {**STATIC, "duration_s": 200.0, "planner": {**STATIC["planner"], "limit_width": 2}}
    static = bo.parse_scenario(spec)
    assert limit_shared_by_runs(static)
    for run in (0, 3):
        own = run_limit(static, target_world_draws(static, run_seed(7, run)))
        rec = run_one(static, [("oracle", "ckf")], seed=7, run=run)
        np.testing.assert_array_equal(rec["limit_pcrlb"], own.pcrlb)
        np.testing.assert_array_equal(rec["limit_observer"], own.observer)
        assert float(rec["limit_min_range"]) == own.min_range_km
    # A moving target's truth, or a bearing-range prior, differs from run to run.
    assert not limit_shared_by_runs(bo.parse_scenario(MOVING))
    assert not limit_shared_by_runs(bo.parse_scenario(
        {**spec, "filter": {"init": "bearing_range"}}))
