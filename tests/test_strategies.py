"""Conformance over every registered strategy (one interface per concept): feasible actions only,
never inside a keep-out radius, deterministic per seed."""

from __future__ import annotations

import numpy as np
import pytest

import bearingsonly as bo
from bearingsonly.planning.strategies import (
    REFERENCE_STRATEGIES,
    STRATEGIES,
    DecisionContext,
    escape_action,
    feasible_actions,
    make_strategy,
    viable_actions,
)
from bearingsonly.simulation import planning_problem
from bearingsonly.threats import segment_clearance

BASE = {
    "name": "conformance",
    "duration_s": 150.0,
    "dt_s": 10.0,
    "target": {"motion": "constant_velocity", "position_km": [60.0, 60.0],
               "velocity_km_s": [-0.01, 0.0]},
    "observer": {"position_km": [0.0, 0.0], "course_deg": 45.0},
    # A small planner keeps hundreds of closed-loop runs fast.
    "planner": {"horizon_s": 30.0, "replan_every_s": 10.0, "grid_points": 8, "samples": 200},
}


def random_layouts(count: int, seed: int):
    """Threat layouts scattered over the observer's first 15 km, some overlapping."""
    rng = np.random.default_rng(seed)
    made = 0
    while made < count:
        k = rng.integers(1, 6)
        threats = [
            {"position_km": [float(x), float(y)], "keepout_km": float(r)}
            for x, y, r in zip(rng.uniform(-3, 14, k), rng.uniform(-3, 14, k),
                               rng.uniform(0.3, 3.0, k), strict=True)
        ]
        try:
            scenario = bo.parse_scenario({**BASE, "threats": threats})
        except bo.ScenarioError:
            continue  # the observer would start inside a radius: not a valid layout
        problem = planning_problem(scenario)
        if not viable_actions(scenario.observer_position(), scenario.observer_course(),
                              problem).any():
            continue  # starts in a dead end: every path enters a radius, whatever it does
        made += 1
        yield scenario


@pytest.mark.parametrize("name", sorted(STRATEGIES))
@pytest.mark.slow
def test_never_inside_a_keepout_radius(name):
    # 100 random layouts per strategy (400 closed-loop runs in all).
    for i, scenario in enumerate(random_layouts(100, seed=11)):
        run = bo.simulate(scenario, strategy=name, seed=i)
        clearance = segment_clearance(run.observer[:-1], run.observer[1:], scenario.threat_field())
        assert clearance.min() >= -1e-9, f"layout {i}: leg enters a keep-out radius"


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_actions_are_feasible_and_deterministic(name):
    scenario = next(iter(random_layouts(1, seed=5)))
    a = bo.simulate(scenario, strategy=name, seed=3)
    b = bo.simulate(scenario, strategy=name, seed=3)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    problem = planning_problem(scenario)
    for k in range(len(a.action)):
        ok = feasible_actions(a.observer[k], a.course[k], problem)
        assert ok[a.action[k]] or not ok.any()


@pytest.mark.parametrize("name", sorted(set(STRATEGIES) - REFERENCE_STRATEGIES))
def test_with_a_mission_every_action_is_allowed_and_the_goal_reached(name):
    # A goal 8.2 km away (82 s straight, 112 s with the test's margins) in a 150 s
    # mission over a random threat layout: every decision is one of the actions
    # allowed_actions() gives at that state, and the goal is reached in time.
    from bearingsonly.planning.strategies import allowed_actions

    mission = {"goal_km": [8.0, -2.0], "goal_radius_km": 0.5}
    for layout in random_layouts(8, seed=21):
        try:
            scenario = layout.with_overrides({"mission": mission})
        except bo.ScenarioError:
            continue  # the layout blocks the goal or covers it
        break
    run = bo.simulate(scenario, strategy=name, seed=2)
    problem = planning_problem(scenario)
    goal = scenario.goal()
    reached = False
    for k in range(len(run.action)):
        reached = reached or bool(np.hypot(*(run.observer[k] - goal)) <= 0.5)
        if run.action[k] < 0:
            continue  # a scripted course outside the action set
        ctx = DecisionContext(k, run.observer[k], float(run.course[k]), run.estimate[k],
                              run.covariance[k], len(run.action) - k, reached)
        assert allowed_actions(ctx, problem)[run.action[k]], (name, k)
    assert np.hypot(*(run.observer - goal).T).min() <= 0.5


def test_allowed_actions_without_a_mission_are_the_feasible_ones():
    from bearingsonly.planning.strategies import allowed_actions

    scenario = next(iter(random_layouts(1, seed=5)))
    problem = planning_problem(scenario)
    assert problem.mission is None
    rng = np.random.default_rng(0)
    for _ in range(20):
        xy, course = rng.uniform(-2, 12, 2), float(rng.uniform(-np.pi, np.pi))
        ctx = DecisionContext(0, xy, course, np.array([60.0, 60.0, -0.01, 0.0]), np.eye(4),
                              10)
        assert (allowed_actions(ctx, problem) == feasible_actions(xy, course, problem)).all()


def test_unknown_strategy_lists_the_valid_ones():
    scenario = next(iter(random_layouts(1, seed=5)))
    with pytest.raises(ValueError, match=r"unknown strategy .best.; choose one of"):
        make_strategy("best", planning_problem(scenario))


def test_fixed_flies_straight_toward_the_initial_estimate_without_threats():
    scenario = bo.parse_scenario({**BASE, "observer": {"position_km": [0.0, 0.0],
                                                        "course_deg": 45.0}})
    run = bo.simulate(scenario, strategy="fixed", seed=0)
    # Course toward the estimate at step 0, reached within one ±60° turn (45° to go
    # at most 60° away here) and then held: every later course is the same.
    goal = np.arctan2(run.estimate[0, 1], run.estimate[0, 0])
    assert abs(run.course[1] - goal) < np.deg2rad(10.0) + 1e-12  # nearest of the 20° actions
    assert np.all(run.course[2:] == run.course[1])


def test_fixed_turns_at_the_largest_rate_then_holds_the_course():
    # Heading south, with the estimate near 45°: 135° to turn, more than two ±60° turns.
    # Two turns of +60° (-90° -> -30° -> 30°), then the nearest of the 20° actions to the
    # estimate's bearing, then that course held. An "always straight" strategy stays at
    # -90° (the test above catches it by 0.6° only).
    scenario = bo.parse_scenario({**BASE, "observer": {"position_km": [0.0, 0.0],
                                                        "course_deg": -90.0}})
    run = bo.simulate(scenario, strategy="fixed", seed=0)
    goal = np.arctan2(run.estimate[0, 1], run.estimate[0, 0])
    assert abs(np.rad2deg(goal) - 45.0) < 30.0  # the premise: more than 120° to turn
    np.testing.assert_allclose(run.course[:3], np.deg2rad([-90.0, -30.0, 30.0]), atol=1e-12)
    assert abs(run.course[3] - goal) < np.deg2rad(10.0) + 1e-12
    assert np.all(run.course[4:] == run.course[3])


def test_escape_takes_the_action_away_from_the_nearest_threat():
    scenario = bo.parse_scenario({**BASE, "threats": [{"position_km": [1.5, 0.0],
                                                       "keepout_km": 0.5}]})
    problem = planning_problem(scenario)
    # Heading east straight at the disc: turning +60° or -60° gains the most distance.
    a = escape_action(np.zeros(2), 0.0, problem)
    assert abs(abs(problem.actions[a]) - np.deg2rad(60.0)) < 1e-12


def test_escape_ignores_a_threat_without_keep_out_radius():
    # Boxed in by a 3 km disc 0.2 km ahead (every 1 km leg enters it), with a
    # potential-only threat (no keep-out radius) behind, nearer to the observer than
    # the disc's centre. Steering away from that one (the nearest centre) took -20°,
    # ending 0.714 km inside the disc; the disc is what boxes the observer in, and
    # ±60° end only 0.165 km inside it (3 - |(cos 60°, ±sin 60°) - (3.2, 0)|).
    scenario = bo.parse_scenario({**BASE, "threats": [
        {"position_km": [3.2, 0.0], "keepout_km": 3.0},
        {"position_km": [-1.0, 0.5]},
    ]})
    problem = planning_problem(scenario)
    assert not feasible_actions(np.zeros(2), 0.0, problem).any()
    a = escape_action(np.zeros(2), 0.0, problem)
    assert abs(abs(problem.actions[a]) - np.deg2rad(60.0)) < 1e-12
    end = np.array([np.cos(problem.actions[a]), np.sin(problem.actions[a])])
    assert np.isclose(3.0 - np.hypot(*(end - [3.2, 0.0])), 0.165, atol=5e-4)


def _enumerated_viability(xy, course, problem, lookahead):
    """Every sequence of ``lookahead + 1`` actions flown out with the numpy leg test
    (a blocked prefix rules out its extensions)."""
    from bearingsonly.models.observer import observer_step
    from bearingsonly.threats import leg_feasible
    from bearingsonly.units import wrap_angle

    field = problem.reward.threats.keepouts()

    def clear_legs(pos, crs, a):
        crs = float(wrap_angle(crs + problem.actions[a]))
        end = observer_step(pos, crs, problem.speed, problem.dt)
        return bool(leg_feasible(pos, end, field)), end, crs

    def continues(pos, crs, depth):
        if depth == 0:
            return True
        for a in range(problem.actions.shape[0]):
            ok, end, c = clear_legs(pos, crs, a)
            if ok and continues(end, c, depth - 1):
                return True
        return False

    A = problem.actions.shape[0]
    viable, leg_ok = np.zeros(A, bool), np.zeros(A, bool)
    for a in range(A):
        ok, end, c = clear_legs(np.asarray(xy, float), course, a)
        leg_ok[a] = ok
        viable[a] = ok and continues(end, c, lookahead)
    return viable, leg_ok


def test_viability_search_equals_enumeration():
    # The compiled depth-first search against every continuation flown out with the
    # numpy leg test, in pockets of three large radii (ahead and both sides) deep
    # enough that the lookahead's depth decides which first actions are viable.
    from bearingsonly.planning.strategies import _viability

    rng = np.random.default_rng(3)
    deeper = tested = 0
    while tested < 10:
        R, half_width, ahead = 5.0, rng.uniform(0.8, 2.0), rng.uniform(0.6, 3.0)
        threats = [
            {"position_km": [ahead + R, float(rng.uniform(-0.5, 0.5))], "keepout_km": R},
            {"position_km": [float(rng.uniform(-1, 2)), half_width + R], "keepout_km": R},
            {"position_km": [float(rng.uniform(-1, 2)), -half_width - R], "keepout_km": R},
        ]
        try:
            scenario = bo.parse_scenario({**BASE, "threats": threats})
        except bo.ScenarioError:
            continue  # the observer would start inside a radius
        problem = planning_problem(scenario)
        course = float(rng.uniform(-0.5, 0.5))
        want = _enumerated_viability(np.zeros(2), course, problem, 3)
        got = _viability(np.zeros(2), course, problem, 3)
        assert (got[0] == want[0]).all() and (got[1] == want[1]).all()
        deeper += int((_viability(np.zeros(2), course, problem, 2)[0] != want[0]).any())
        tested += 1
    assert deeper > 0  # some pocket is a dead end only three legs on


def test_boxed_in_observer_has_no_feasible_action():
    # Three touching radii ahead and on both sides of an observer heading east at
    # their edge: every leg within ±60° enters one of them.
    scenario = bo.parse_scenario({
        **BASE,
        "observer": {"position_km": [0.0, 0.0], "course_deg": 0.0},
        "threats": [{"position_km": [1.2, 0.0], "keepout_km": 1.0},
                    {"position_km": [0.4, 1.3], "keepout_km": 1.0},
                    {"position_km": [0.4, -1.3], "keepout_km": 1.0}],
    })
    problem = planning_problem(scenario)
    assert not feasible_actions(np.zeros(2), 0.0, problem).any()
    ctx = DecisionContext(0, np.zeros(2), 0.0, np.array([60.0, 60, 0, 0]),
                          np.eye(4), remaining_steps=10)
    for name in sorted(set(STRATEGIES) - REFERENCE_STRATEGIES):  # oracle needs the truth
        decision = make_strategy(name, problem).decide(ctx, rng=np.random.default_rng(0))
        assert decision.action == escape_action(np.zeros(2), 0.0, problem)


@pytest.mark.slow
def test_mdp_beats_fixed_on_a_static_target_over_50_seeds():
    # A static target 85 km away, 10 min (60 km of flight): flying straight at it
    # leaves the range unobserved (the bearing barely changes), so a planner that
    # maneuvers must do better. Same 50 seeds (same noise and initial estimates) for
    # both. Measured when written: RMSE 0.78 km (mdp) against 7.4 km (fixed).
    scenario = bo.parse_scenario({
        "name": "static50", "duration_s": 600.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [60.0, 60.0]},
        "observer": {"position_km": [0.0, 0.0], "course_deg": 45.0},
        "planner": {"horizon_s": 60.0, "replan_every_s": 60.0, "grid_points": 16,
                    "samples": 500},
    })
    err = {s: np.array([bo.simulate(scenario, strategy=s, seed=i).position_error[-1]
                        for i in range(50)]) for s in ("mdp", "fixed")}
    rmse = {s: np.sqrt(np.mean(e**2)) for s, e in err.items()}
    assert rmse["mdp"] < 0.5 * rmse["fixed"], rmse


def _open_problem():
    """7 actions of 20° over ±60°, 1 km legs, no threats."""
    return planning_problem(bo.parse_scenario(BASE))


def test_perpendicular_hand_worked():
    problem = _open_problem()
    perp = make_strategy("perpendicular", problem)
    rng = np.random.default_rng(0)
    target_north = np.array([0.0, 10.0, 0.0, 0.0])
    # Heading east with the estimate due north: the line of sight is at 90°, the
    # perpendicular courses 0° and 180°; 0° needs no turn, so the action is "straight".
    ctx = DecisionContext(0, np.zeros(2), 0.0, target_north, np.eye(4), 10)
    assert problem.actions[perp.decide(ctx, rng=rng).action] == 0.0
    # Heading 80° (nearly at the target): 0° is 80° away, 180° is 100° away; the
    # strategy turns toward 0° by the largest action, -60°, to a course of 20°.
    ctx = DecisionContext(0, np.zeros(2), np.deg2rad(80.0), target_north, np.eye(4), 10)
    a = perp.decide(ctx, rng=rng).action
    assert problem.actions[a] == pytest.approx(np.deg2rad(-60.0))
    # Heading 100°: the mirror case turns +60° toward 180°.
    ctx = DecisionContext(0, np.zeros(2), np.deg2rad(100.0), target_north, np.eye(4), 10)
    assert problem.actions[perp.decide(ctx, rng=rng).action] == pytest.approx(np.deg2rad(60.0))


def test_dopt_maximises_the_predicted_information_determinant():
    problem = _open_problem()
    dopt = make_strategy("dopt", problem)
    rng = np.random.default_rng(0)
    # An isotropic position covariance: h'Ph = s²/r², so the best leg is the one that
    # ends nearest the target: straight at it (the target due east, heading east).
    ctx = DecisionContext(0, np.zeros(2), 0.0, np.array([5.0, 0.0, 0.0, 0.0]),
                          np.diag([4.0, 4.0, 1e-6, 1e-6]), 10)
    assert problem.actions[dopt.decide(ctx, rng=rng).action] == 0.0
    # An elongated covariance, checked against det J+ formed directly for every action.
    cov = np.array([[9.0, 2.5, 0, 0], [2.5, 1.0, 0, 0], [0, 0, 1e-6, 0], [0, 0, 0, 1e-6]])
    mean = np.array([6.0, 3.0, -0.01, 0.0])
    ctx = DecisionContext(0, np.array([0.5, -0.5]), 0.3, mean, cov, 10)
    F, Q = problem.motion.F, problem.motion.Q
    P_pred = F @ cov @ F.T + Q
    sigma2 = bo.parse_scenario(BASE).sensor_model().R
    dets = []
    for a in problem.actions:
        c = 0.3 + a
        end = ctx.observer_xy + 1.0 * np.array([np.cos(c), np.sin(c)])
        d = (F @ mean)[:2] - end
        h = np.array([d[1], -d[0], 0.0, 0.0]) / (d @ d)
        dets.append(np.linalg.det(np.linalg.inv(P_pred) + np.outer(h, h) / sigma2))
    assert dopt.decide(ctx, rng=rng).action == int(np.argmax(dets))


# Two short approaches for the paired comparison: 10 minutes toward a target 32 km
# away, in the open and behind three keep-out threats (default planner, no limit).
PAIRED = {
    "name": "paired_open", "duration_s": 600.0, "dt_s": 10.0,
    "target": {"motion": "constant_velocity", "position_km": [30.0, 10.0],
               "velocity_km_s": [-0.01, 0.0], "q_km2_s3": 1e-11},
    "observer": {"position_km": [0.0, 0.0], "speed_km_s": 0.1, "course_deg": 45.0,
                 "max_turn_deg": 60.0, "actions": 7},
    "filter": {"position_std_km": 5.0, "velocity_std_km_s": 0.01},
    "sensor": {"sigma_deg": 0.5},
    "planner": {"limit_width": 0},
}
PAIRED_THREATS = [{"position_km": [10.0, 6.0], "keepout_km": 2.0},
                  {"position_km": [18.0, 12.0], "keepout_km": 2.5},
                  {"position_km": [22.0, 4.0], "keepout_km": 2.0}]


@pytest.mark.slow
@pytest.mark.parametrize("threats", [False, True], ids=["open", "threats"])
def test_mdp_is_not_worse_than_greedy(threats, tmp_path):
    # 30 paired runs (same draws for both), default planner (15° cone within 3-6 km).
    # Measured (seeds 0-29): objective median mdp 5.75e3 / greedy 5.23e3 (open),
    # 5.82e3 / 5.26e3 (threats); final RMSE mdp 0.0073 / greedy 0.0077 km (open),
    # 0.0075 km / greedy 29.4 km (threats: one greedy run pursued a wrong range and
    # ended 161 km off). "Not worse": the objective median at least greedy's, the RMSE
    # within 5 % (the paired standard error of the RMSE ratio over 30 runs is ~5 %).
    # The largest final error, 0.014 / 0.016 km, stays below 0.03 km: without the
    # cone one run behind the threats ended 0.051 km off (the pursuit failure,
    # docs/design.rst, "approach cone").
    from bearingsonly.montecarlo import run_campaign

    data = {**PAIRED, "name": "paired_threats", "threats": PAIRED_THREATS} if threats else PAIRED
    result = run_campaign(bo.parse_scenario(data), runs=30, seed=0, workers=2,
                          cases=[("mdp", "ckf"), ("greedy", "ckf")], out=tmp_path / "c")
    cases = {c["strategy"]: c for c in result.summary["cases"]}
    mdp, greedy = cases["mdp"], cases["greedy"]
    assert mdp["objective_median"] >= greedy["objective_median"]
    assert mdp["final_rmse_km"] <= 1.05 * greedy["final_rmse_km"]
    assert mdp["diverged_runs"] == 0
    assert mdp["final_error_max_km"] <= 0.03


@pytest.mark.parametrize("strategy", ["fixed", "random", "greedy"])
def test_a_low_turn_rate_keeps_out_of_a_disc_dead_ahead(strategy):
    # max_turn 5°: turning round takes 36 legs, and the 3-leg lookahead let fixed,
    # random and greedy fly at a 5 km disc until no turn could clear it (1.2, 2.4 and
    # 3.6 km inside). The hard-turn test keeps a clear way round open.
    s = bo.parse_scenario({
        "name": "lowturn", "duration_s": 600.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [30.0, 0.0]},
        "observer": {"position_km": [0.0, 0.0], "course_deg": 0.0, "max_turn_deg": 5.0},
        "threats": [{"position_km": [15.0, 0.0], "keepout_km": 5.0}]})
    run = bo.simulate(s, strategy, "ckf", 0)
    clearance = segment_clearance(run.observer[:-1], run.observer[1:], s.threat_field())
    assert clearance.min() >= 0.0  # km outside the keep-out circle
