"""Scripted observer legs (``[observer] legs``, strategy ``scripted``) and the
literature's filter benchmarks built on them (``ristic2004``, ``ristic2004_far``)."""

from __future__ import annotations

import numpy as np
import pytest

import bearingsonly as bo
from bearingsonly import cli
from bearingsonly.planning.scripted import SCRIPTED_ACTION, scripted_course
from bearingsonly.scenarios import resolve_scenario
from bearingsonly.threats import segment_clearance

BASE = {
    "name": "legs",
    "duration_s": 600.0,
    "dt_s": 60.0,
    "target": {"motion": "constant_velocity", "position_km": [3.0, 4.0],
               "velocity_km_s": [-1e-3, -1e-3], "q_km2_s3": 9e-12},
    "observer": {"position_km": [0.0, 0.0], "speed_km_s": 2.5e-3, "course_deg": -50.0,
                 "legs": [{"course_deg": -50.0, "duration_s": 300.0},
                          {"course_deg": 70.0, "duration_s": 300.0}]},
    "sensor": {"sigma_deg": 1.5},
    "filter": {"init": "bearing_range", "position_std_km": 2.0, "velocity_std_km_s": 1e-3},
    # 1-min steps: the planner's (unused) horizon must be whole steps.
    "planner": {"horizon_s": 120.0, "replan_every_s": 60.0, "limit_width": 0},
}


def test_scripted_flies_the_legs_beyond_max_turn():
    # Courses held per leg; the 120° turn exceeds max_turn_deg = 60° and is flown in
    # one step anyway (action -1: outside the action set); a straight leg is the
    # zero-turn action.
    s = bo.parse_scenario(BASE)
    run = bo.simulate(s, strategy="scripted", filter="ckf", seed=0)
    deg = np.rad2deg(run.course)
    np.testing.assert_allclose(deg[1:6], -50.0, atol=1e-12)
    np.testing.assert_allclose(deg[6:], 70.0, atol=1e-12)
    assert run.action[5] == SCRIPTED_ACTION
    zero = int(np.argmin(np.abs(s.actions_rad())))
    assert np.all(run.action[:5] == zero) and np.all(run.action[6:] == zero)
    # The path: 5 steps at -50°, then 5 at 70°, 0.15 km a step.
    leg = 2.5e-3 * 60.0
    end = 5 * leg * np.array([np.cos(np.deg2rad(-50)) + np.cos(np.deg2rad(70)),
                              np.sin(np.deg2rad(-50)) + np.sin(np.deg2rad(70))])
    np.testing.assert_allclose(run.observer[-1], end, atol=1e-12)


def test_scripted_course_lookup_and_no_legs():
    legs = ((0.1, 2), (0.5, 3))
    assert [scripted_course(legs, k) for k in range(6)] == [0.1, 0.1, 0.5, 0.5, 0.5, None]
    # Without legs the strategy holds its course (the straight-flight baseline).
    s = bo.parse_scenario({**BASE, "observer": {"position_km": [0.0, 0.0],
                                                 "course_deg": 20.0}})
    run = bo.simulate(s, strategy="scripted", filter="ckf", seed=0)
    np.testing.assert_allclose(run.course, np.deg2rad(20.0), atol=1e-12)


def test_scripted_never_flies_into_a_keepout():
    # A keep-out circle across the second leg: the strategy leaves the script rather
    # than enter it (conformance of every strategy).
    threats = [{"position_km": [0.9, -0.1], "keepout_km": 0.3}]
    s = bo.parse_scenario({**BASE, "threats": threats})
    run = bo.simulate(s, strategy="scripted", filter="ckf", seed=0)
    clearance = segment_clearance(run.observer[:-1], run.observer[1:], s.threat_field())
    assert clearance.min() >= 0.0
    free = bo.simulate(bo.parse_scenario(BASE), strategy="scripted", filter="ckf", seed=0)
    assert segment_clearance(free.observer[:-1], free.observer[1:],
                             s.threat_field()).min() < 0.0  # the script alone would enter


@pytest.mark.parametrize(
    ("legs", "key", "reason"),
    [
        ([{"course_deg": 0.0, "duration_s": 300.0}], "observer.legs",
         "durations add up to 300 s, not duration_s = 600 s"),
        ([{"course_deg": 0.0, "duration_s": 330.0}, {"course_deg": 0.0, "duration_s": 270.0}],
         "observer.legs[0].duration_s", "whole number of steps"),
        ([{"course_deg": 0.0}], "observer.legs[0].duration_s", "required key missing"),
        ([{"course_deg": 0.0, "duration_s": 600.0, "speed_km_s": 1.0}],
         "observer.legs[0].speed_km_s", "unknown key"),
    ],
)
def test_bad_legs_name_the_key(legs, key, reason):
    data = {**BASE, "observer": {**BASE["observer"], "legs": legs}}
    with pytest.raises(bo.ScenarioError) as err:
        bo.parse_scenario(data)
    assert err.value.key == key and reason in err.value.reason
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name", ["ristic2004", "ristic2004_far"])
def test_literature_scenarios(name):
    # The source's values (the files say which are ours and where these come from):
    # T = 1 min, 32 min, sigma 1.5°, q = 1.944e-6 km²/min³ = 9e-12 km²/s³, observer
    # 5 knots on nautical course 140° turning by 30° a minute at minutes 13–16 to 20°
    # (ours -50°, -20°, 10°, 40°, 70°), target at (4.92, 0.85) km (twice that for the
    # variant), a 40 % range prior along the first bearing.
    s = resolve_scenario(name)
    assert (s.dt_s, s.duration_s, s.sensor.sigma_deg) == (60.0, 1920.0, 1.5)
    assert s.target.q_km2_s3 == pytest.approx(1.944e-6 / 60.0**3, rel=1e-12)
    assert s.observer.speed_km_s == pytest.approx(5 * 1852 / 3600 / 1000, rel=1e-12)
    assert [(leg.course_deg, leg.duration_s) for leg in s.observer.legs] == [
        (-50.0, 780.0), (-20.0, 60.0), (10.0, 60.0), (40.0, 60.0), (70.0, 960.0)]
    scale = 1.0 if name == "ristic2004" else 2.0
    assert s.target.position_km == pytest.approx([4.92 * scale, 0.85 * scale], rel=1e-12)
    r0 = float(np.hypot(*s.target.position_km))
    assert r0 == pytest.approx(4.992884937588689 * scale, rel=1e-12)
    assert s.filter.position_std_km == 2.0 * scale  # the source's 2 km (40 % of 5 km)
    speed = float(np.hypot(*s.target.velocity_km_s))
    assert speed == pytest.approx(4 * 1852 / 3600 / 1000, rel=1e-9)
    assert (s.filter.init, s.filter.name) == ("bearing_range", "gsckf")
    assert "Ristic" in s.description
    for filt in ("ckf", "gsckf", "pf"):
        run = bo.simulate(s.with_overrides({"filter.particles": 500}), "scripted", filt, seed=2)
        assert np.all(np.isfinite(run.estimate)) and np.all(np.isfinite(run.nees))


def test_cli_runs_a_scripted_campaign_of_every_filter(capsys, tmp_path):
    out = tmp_path / "camp"
    code = cli.main(["run", "ristic2004", "--runs", "2", "--workers", "1",
                     "--strategies", "scripted", "--filters", "ckf,ekf,gsckf,pf",
                     "--out", str(out), "--no-report"])
    assert code == 0
    table = capsys.readouterr().out
    for filt in ("ckf", "ekf", "gsckf", "pf"):
        assert f"scripted  {filt}" in table
    # Without --filters: the scenario's [filter] name (gsckf here).
    code = cli.main(["run", "ristic2004", "--runs", "1", "--workers", "1",
                     "--strategies", "scripted", "--out", str(tmp_path / "b"), "--no-report"])
    assert code == 0 and "scripted  gsckf" in capsys.readouterr().out


def test_range_prior_redraws_ranges_at_or_below_the_minimum():
    # [filter] range_min_km: a bearing-range prior's range draw at or below it is drawn
    # again from the run's stream (ristic2004 uses the source's 0.6 km). Reference:
    # the draws themselves. With the minimum at 4.9 km (about the true 4.99 km) every
    # run starts beyond it, runs whose first draw was above it are unchanged, and a
    # minimum out of reach is an error that names the key.
    from bearingsonly.montecarlo import run_seed
    from bearingsonly.simulation import world_draws

    s = resolve_scenario("ristic2004")
    base = s.with_overrides({"filter.range_min_km": 0.0})
    high = s.with_overrides({"filter.range_min_km": 4.9})
    obs = s.observer_position()
    for k in range(40):
        a, b = world_draws(base, run_seed(0, k)), world_draws(high, run_seed(0, k))
        ra, rb = (float(np.hypot(*(w.initial_estimate[:2] - obs))) for w in (a, b))
        assert rb > 4.9
        if ra > 4.9:
            assert rb == ra
            np.testing.assert_array_equal(a.initial_cov, b.initial_cov)
        np.testing.assert_array_equal(a.truth, b.truth)  # the other draws come first
    with pytest.raises(ValueError, match="range_min_km"):
        world_draws(s.with_overrides({"filter.range_min_km": 100.0}), run_seed(0, 0))


def test_scripted_keeps_the_standoff_when_its_course_is_not_an_action():
    # Six actions (no zero turn): holding the course is a turn outside the action set,
    # which was tested against the keep-out radii and the goal only, so the observer flew
    # straight at the target, 0.30 km from it against a 3 km stand-off. Now it keeps the
    # stand-off discs of every strategy (estimate + 2σ; the truth's range stays > 3 km).
    s = bo.parse_scenario({
        "name": "so", "duration_s": 300.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [10.0, 0.3]},
        "observer": {"position_km": [0.0, 0.0], "course_deg": 0.0, "actions": 6},
        "filter": {"position_std_km": 0.05}, "mission": {"standoff_km": 3.0}})
    run = bo.simulate(s, "scripted", "ckf", 0)
    ranges = np.hypot(*(run.observer - run.truth[:, :2]).T)[1:]
    assert ranges.min() > 3.0
