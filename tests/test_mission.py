"""The final waypoint and the stand-off (:mod:`bearingsonly.planning.mission`).

The reachability test against hand-worked geometry (a goal just reachable and just
not, in open space and around a keep-out disc), the homing and stand-off masks of
:func:`~bearingsonly.planning.strategies.allowed_actions`, the MDP tree's pruning,
and every strategy inside the goal radius by the deadline with no keep-out
violation on a short mission.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import bearingsonly as bo
from bearingsonly.assembly import planning_problem
from bearingsonly.config import parse_scenario
from bearingsonly.planning.geodesic import detour_map
from bearingsonly.planning.lattice import build_tree
from bearingsonly.planning.mdp import mission_prune
from bearingsonly.planning.mission import (
    DETOUR_MARGIN_KM,
    goal_direction,
    make_mission,
    reachable,
    required_time_s,
    segment_clear_of_disc,
    standoff_disc_radius,
    standoff_radius,
    state_velocity,
    turn_margin_km,
)
from bearingsonly.planning.strategies import DecisionContext, allowed_actions, standoff_discs
from bearingsonly.threats import ThreatField, segment_clearance

SIXTY = math.radians(60.0)

# Observer speed 0.1 km/s and 10 s steps: one leg L = 1 km throughout.
SPEED, DT = 0.1, 10.0


def _field(centres=(), keepout=()) -> ThreatField:
    c = np.array(centres, dtype=float).reshape(-1, 2)
    return ThreatField(centres=c, d_lim=np.full(len(c), 20.0), keepout=np.array(keepout, float))


# --------------------------------------------------------------------------- margins


def test_turn_margin_by_hand():
    # Δ ≤ θ: the next leg heads down the path, nothing extra.
    assert turn_margin_km(np.deg2rad([0.0, 30.0, 60.0]), SIXTY, 1.0).tolist() == [0, 0, 0]
    # Δ = 90°: one leg at φ = 30° off the path: (1 − cos 30°) + sin 30° = 0.6340 km.
    assert float(turn_margin_km(np.pi / 2, SIXTY, 1.0)) == pytest.approx(
        1 - math.cos(math.radians(30)) + 0.5, abs=1e-12)
    # Δ = 180°: legs at 120° and 60°: (1.5 + 0.5) + (sin 120° + sin 60°) = 2 + √3.
    assert float(turn_margin_km(np.pi, SIXTY, 1.0)) == pytest.approx(2 + math.sqrt(3), abs=1e-12)
    # Scales with the leg; a single straight action reaches nothing off its course.
    assert float(turn_margin_km(np.pi, SIXTY, 2.0)) == pytest.approx(2 * (2 + math.sqrt(3)))
    assert turn_margin_km(np.array([0.0, 0.1]), 0.0, 1.0).tolist() == [0.0, math.inf]


# --------------------------------------------------------------------------- reachability


def test_open_space_goal_just_reachable_and_just_not():
    # Goal 10 km east, radius 1 km, the observer at the origin heading east: the test
    # asks (10 − 1) km + 0 (no turn) + (1 landing + 2 slack) legs = 12 km = 120 s.
    m = make_mission(_field(), goal_km=[10.0, 0.0], arrive_by_s=200.0, radius_km=1.0)
    need = required_time_s(m, [0.0, 0.0], 0.0, SPEED, DT, SIXTY)
    assert float(need) == pytest.approx(120.0, abs=1e-9)
    assert reachable(m, [0.0, 0.0], 0.0, 80.0, SPEED, DT, SIXTY)
    assert not reachable(m, [0.0, 0.0], 0.0, 80.01, SPEED, DT, SIXTY)
    # Heading west (Δ = 180°) costs 2 + √3 km more: 157.32 s.
    need = required_time_s(m, [0.0, 0.0], np.pi, SPEED, DT, SIXTY)
    assert float(need) == pytest.approx(120.0 + 10 * (2 + math.sqrt(3)), abs=1e-6)
    # Inside the goal radius nothing more is required, up to the deadline itself.
    assert float(required_time_s(m, [9.5, 0.0], np.pi, SPEED, DT, SIXTY)) == 0.0
    assert reachable(m, [9.5, 0.0], np.pi, 200.0, SPEED, DT, SIXTY)
    assert not reachable(m, [9.5, 0.0], np.pi, 210.0, SPEED, DT, SIXTY)


def test_goal_behind_a_keepout_disc_goes_around_it():
    # Goal 20 km east behind a 3 km disc centred 10 km east. Nothing flyable is shorter
    # than around the disc itself: two tangents √(10² − 3²) and the arc
    # 3 (π − 2 acos(0.3)): 20.907 km. The graph goes through the vertices of 16-gons
    # circumscribed about R' = 3 + margin, on the circle R'/cos(π/16) = 3.3137 km:
    # around that circle 21.108 km, the most it can be.
    m = make_mission(_field([[10.0, 0.0]], [3.0]), goal_km=[20.0, 0.0], arrive_by_s=1e3,
                     radius_km=1.0)

    def around(R: float) -> float:
        return 2 * math.sqrt(100 - R * R) + R * (math.pi - 2 * math.acos(R / 10))

    low, high = around(3.0), around((3.0 + DETOUR_MARGIN_KM) / math.cos(math.pi / 16))
    assert (round(low, 3), round(high, 3)) == (20.907, 21.108)
    D = float(m.detour.distance([0.0, 0.0]))
    assert low <= D <= high
    # From (0, 1) km, off the ridge where both ways are equal, the path leaves toward a
    # vertex over the top: between the tangents to the disc and to the vertex circle,
    # atan2(−1, 10) + asin(R / √101) for R = 3 and 3.3137 km: 11.66° to 13.54°.
    heading = math.degrees(float(goal_direction(m.detour, [0.0, 1.0])))
    base = math.degrees(math.atan2(-1.0, 10.0))
    lo = base + math.degrees(math.asin(3.0 / math.sqrt(101)))
    hi = base + math.degrees(math.asin(3.3137 / math.sqrt(101)))
    assert (round(lo, 2), round(hi, 2)) == (11.66, 13.54)
    assert lo - 0.01 <= heading <= hi + 0.01
    # Heading east the turn is within one step: the straight line (20 − 1 + 3 = 22 km,
    # 220 s) would allow 225 s; the way around needs (D − 1 + 3) km: 229.1 to 231.1 s.
    for deadline, ok in ((225.0, False), (229.0, False), (231.2, True)):
        mm = dataclasses.replace(m, arrive_by_s=deadline)
        assert bool(reachable(mm, [0.0, 0.0], 0.0, 0.0, SPEED, DT, SIXTY)) is ok


# --------------------------------------------------------------------------- masks


def _problem(**mission):
    scenario = parse_scenario({
        "name": "open", "duration_s": 400.0, "dt_s": DT,
        "target": {"motion": "static", "position_km": [0.0, 30.0]},
        "observer": {"position_km": [0.0, 0.0], "course_deg": 0.0},
    })
    return dataclasses.replace(planning_problem(scenario),
                               mission=make_mission(_field(), **mission))


def _ctx(step=0, mean=(0.0, 30.0), cov=1e-4, reached=False):
    return DecisionContext(step, np.zeros(2), 0.0, np.array(mean), np.eye(2) * cov, 10,
                           reached)


def test_only_the_action_that_keeps_the_goal_is_allowed_then_homing():
    # Goal 10 km east (radius 1 km). After the first leg (t = 10 s) the straight action
    # ends at (1, 0): (9 − 1 + 3) km = 110 s; ±20° ends at (0.940, ±0.342), 9.066 km
    # away: 110.66 s. A deadline of 120.3 s leaves only the straight action.
    straight = [False, False, False, True, False, False, False]
    p = _problem(goal_km=[10.0, 0.0], arrive_by_s=120.3, radius_km=1.0)
    assert allowed_actions(_ctx(), p).tolist() == straight
    # 119 s: nothing is reachable, the strategy homes on the least required time.
    p = _problem(goal_km=[10.0, 0.0], arrive_by_s=119.0, radius_km=1.0)
    assert allowed_actions(_ctx(), p).tolist() == straight
    # Once the goal has been reached every action is free again.
    assert allowed_actions(_ctx(reached=True), p).all()


def test_standoff_is_kept_from_the_estimate_with_its_margin():
    # Estimate 2 km ahead, σ = 0.01 km, static: radius 1.05 + 2 × 0.01 = 1.07 km. The
    # straight leg ends 1 km from it (blocked); ±20° ends 1.113 km away (allowed).
    p = _problem(standoff_km=1.05)
    assert standoff_radius(p.mission, np.eye(2) * 1e-4, [0.0, 0.0], DT) == pytest.approx(1.07)
    mask = allowed_actions(_ctx(mean=(2.0, 0.0)), p)
    assert mask.tolist() == [True, True, True, False, True, True, True]
    # A wide belief (σ = 1 km): the disc of 3.05 km covers the observer and no leg keeps
    # it; the strategy leaves it, by the action ending farthest from the estimate: ±60°
    # end at (0.5, ±0.866), √3 km away (the first on the tie, −60°).
    mask = allowed_actions(_ctx(mean=(2.0, 0.0), cov=1.0), p)
    assert mask.tolist() == [True, False, False, False, False, False, False]


def test_segment_clear_of_disc_by_hand():
    a, b = np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]])
    # The segment passes 0.5 km from (1, 0.5): clear of radius 0.5, not of 0.51.
    assert segment_clear_of_disc(a, b, [1.0, 0.5], 0.5).tolist() == [True]
    assert segment_clear_of_disc(a, b, [1.0, 0.5], 0.51).tolist() == [False]


def test_mdp_tree_prunes_the_legs_that_lose_the_goal():
    p = _problem(goal_km=[10.0, 0.0], arrive_by_s=120.3, radius_km=1.0)
    levels = build_tree(np.zeros(2), 0.0, p.actions, SPEED, DT, 2, p.reward.threats)
    pruned = mission_prune(levels, np.zeros((3, 2)), p, start_s=0.0)
    # Root: only the straight leg keeps the goal (the mask above).
    assert (pruned[0].children[0] >= 0).tolist() == [False, False, False, True, False,
                                                      False, False]
    # Every pruned child is unreachable at its time; every kept one reachable.
    for t in range(2):
        kids = levels[t].children.ravel()
        ok = reachable(p.mission, levels[t + 1].position[kids], levels[t + 1].course[kids],
                       (t + 1) * DT, SPEED, DT, p.max_turn)
        assert ((pruned[t].children.ravel() >= 0) == ok).all()
    # Reached already: nothing pruned.
    same = mission_prune(levels, np.zeros((3, 2)), p, start_s=0.0, goal_reached=True)
    assert all((a.children == b.children).all() for a, b in zip(same, levels, strict=True))


def test_mdp_tree_keeps_the_masks_standoff_disc_along_the_whole_leg():
    # A 0.5 km disc round (0.5, 0.3): the straight leg (0, 0) -> (1, 0) passes 0.3 km
    # from its centre though both its ends lie 0.583 km away (the tree's end-point
    # test kept it). Each leg is kept exactly when 2,001 points along it clear the disc.
    p = _problem(standoff_km=0.5)
    levels = build_tree(np.zeros(2), 0.0, p.actions, SPEED, DT, 1, p.reward.threats)
    centre = np.array([0.5, 0.3])
    pruned = mission_prune(levels, np.array([centre, centre]), p, start_s=0.0,
                           goal_reached=True, standoff_km=0.5)
    kept = pruned[0].children[0] >= 0
    ends = levels[1].position[levels[0].children[0]]
    f = np.linspace(0.0, 1.0, 2001)[:, None]
    gaps = [float(np.hypot(*(f * e - centre).T).min()) for e in ends]
    assert kept.tolist() == [g >= 0.5 for g in gaps]
    assert not kept[3] and float(np.hypot(*(ends[3] - centre))) == pytest.approx(0.583, 1e-3)
    # The disc is the mask's: the stand-off radius (1.05 + 2 σ + |v̂| Δt, σ = 0.01 km,
    # |v̂| = 0.01 km/s) widened by the target's motion over SAFETY_LOOKAHEAD = 3 legs.
    p = _problem(standoff_km=1.05)
    mean, cov = np.array([2.0, 0.0, -0.01, 0.0]), np.eye(4) * 1e-4
    v = state_velocity(mean)
    r = standoff_disc_radius(standoff_radius(p.mission, cov, v, DT), v, DT)
    assert r == pytest.approx(1.05 + 0.02 + 0.1 + 0.3)
    ctx = DecisionContext(0, np.zeros(2), 0.0, mean, cov, 10, True)
    assert standoff_discs(ctx, p)[0][0][1] == r


def test_mdp_keeps_the_goal_at_the_root_not_in_the_tree():
    # The goal test of test_mdp_tree_prunes_the_legs_that_lose_the_goal (only the
    # straight leg keeps it): plan() leaves the tree as without a goal (decision in
    # docs/design.rst, "Final waypoint"), the alternative goal_in_tree prunes it; the
    # root's actions are masked by allowed_actions either way.
    from bearingsonly.planning.mdp import plan

    p = dataclasses.replace(_problem(goal_km=[10.0, 0.0], arrive_by_s=120.3, radius_km=1.0),
                            horizon=2)
    mean, cov = np.array([0.0, 30.0]), np.eye(2) * 1e-2

    def tree(problem):
        return plan(mean, cov, np.zeros(2), 0.0, problem, remaining_s=0.0,
                    rng=np.random.default_rng(0)).levels

    free = tree(dataclasses.replace(p, mission=None))
    kept = tree(p)
    assert all((a.children == b.children).all() for a, b in zip(kept, free, strict=True))
    pruned = tree(dataclasses.replace(p, goal_in_tree=True))
    assert (pruned[0].children[0] >= 0).sum() == 1
    assert allowed_actions(_ctx(), p).sum() == 1


# --------------------------------------------------------------------------- strategies

#: 30 steps; a 1.5 km keep-out disc on the line to a static target 15 km away; the
#: goal 14.1 km from the start and 11.2 km from the target: to the target (150 s) and
#: on to the goal (112 s) fits in 300 s with 38 s to spare.
MISSION_SHORT = {
    "name": "mission_short",
    "duration_s": 300.0,
    "dt_s": DT,
    "target": {"motion": "static", "position_km": [12.0, 9.0]},
    "observer": {"position_km": [0.0, 0.0]},
    "threats": [{"position_km": [6.0, 5.0], "keepout_km": 1.5}],
    "mission": {"goal_km": [2.0, 14.0], "arrive_by_s": 300.0, "goal_radius_km": 0.5,
                "standoff_km": 1.0},
}


@pytest.mark.parametrize(
    "strategy", ["mdp", "greedy", "dopt", "perpendicular", "random", "fixed", "scripted",
                 "oracle"])
def test_every_strategy_arrives_in_time_and_clear(strategy):
    scenario = parse_scenario(MISSION_SHORT)
    seeds = (0,) if strategy in ("mdp", "greedy") else (0, 1)
    for seed in seeds:
        run = bo.simulate(scenario, strategy=strategy, seed=seed)
        miss = np.hypot(*(run.observer - scenario.goal()).T)  # steps 0..30 = by 300 s
        assert miss.min() <= 0.5, (strategy, seed, miss.min())
        clearance = segment_clearance(run.observer[:-1], run.observer[1:],
                                      scenario.threat_field())
        assert clearance.min() >= 0.0
        # And the stand-off on the truth (1 km), at every step with a bearing.
        true_range = np.hypot(*(run.truth[1:, :2] - run.observer[1:]).T)
        assert true_range.min() >= 1.0, (strategy, seed, true_range.min())


def test_standoff_allowance_in_the_reachability_test():
    # Around a disc of radius ρ instead of across it: at most πρ − 2ρ more.
    from bearingsonly.planning.mission import standoff_detour_km

    assert standoff_detour_km(1.0) == pytest.approx(math.pi - 2)
    m = make_mission(_field(), goal_km=[10.0, 0.0], arrive_by_s=200.0, radius_km=1.0)
    extra = standoff_detour_km(1.0)  # 1.1416 km = 11.416 s at 0.1 km/s
    need = required_time_s(m, [0.0, 0.0], 0.0, SPEED, DT, SIXTY, extra)
    assert float(need) == pytest.approx(120.0 + 10 * (math.pi - 2), abs=1e-9)
    assert reachable(m, [0.0, 0.0], 0.0, 68.5, SPEED, DT, SIXTY, extra)
    assert not reachable(m, [0.0, 0.0], 0.0, 68.6, SPEED, DT, SIXTY, extra)


def test_the_limit_keeps_the_standoff_on_the_truth_and_arrives():
    from bearingsonly.simulation import run_limit, world_draws

    scenario = parse_scenario(MISSION_SHORT)
    assert scenario.limit_floor_km() == 1.0  # the stand-off, not planner.limit_floor_km
    limit = run_limit(scenario, world_draws(scenario, 0))
    assert limit.min_range_km >= 1.0
    assert np.hypot(*(limit.observer - scenario.goal()).T).min() <= 0.5


@pytest.fixture(scope="module")
def mission_campaign(tmp_path_factory):
    """A 2-run campaign of ``fixed`` on the short mission: (directory, summary case)."""
    from bearingsonly.montecarlo import run_campaign

    out = tmp_path_factory.mktemp("mission") / "c"
    res = run_campaign(parse_scenario(MISSION_SHORT), runs=2, seed=0, cases=[("fixed", "ckf")],
                       workers=1, out=out)
    return out, res.summary["cases"][0]


def _paths(out):
    ds = bo.montecarlo.load_results(out)
    obs = np.asarray(ds["observer"].values)[0]  # (R, K+1, 2)
    truth = np.asarray(ds["truth"].values)[0][..., :2]
    goal = parse_scenario(MISSION_SHORT).goal()
    miss = np.hypot(*(obs - goal).transpose(2, 0, 1)).min(axis=1)
    rng = np.hypot(*(truth - obs).transpose(2, 0, 1))[:, 1:]
    return ds, obs, miss, rng


def test_summary_counts_arrivals_and_standoff_violations_on_the_truth(mission_campaign):
    out, case = mission_campaign
    _, _, miss, rng = _paths(out)
    assert case["goal_reached_runs"] == int(np.sum(miss <= 0.5)) == 2
    assert case["goal_miss_max_km"] == pytest.approx(float(miss.max()))
    assert case["standoff_violations"] == int(np.sum(rng < 1.0))


def test_report_and_replay_show_the_goal_and_the_arrival(mission_campaign):
    from bearingsonly import plots
    from bearingsonly.replay import replay_payload
    from bearingsonly.report import load_campaign, observations

    out, _ = mission_campaign
    scenario = parse_scenario(MISSION_SHORT)
    ds, obs, miss, rng = _paths(out)
    assert replay_payload(ds, scenario)["goal"] == {"x": 2.0, "y": 14.0, "radius": 0.5,
                                                   "arrive_by_s": 300.0}
    facts = observations(load_campaign(out))
    assert ("Final waypoint (2, 14) km, radius 0.5 km, by 300 s: fixed × ckf 2/2 runs (max "
            f"miss {miss.max():.3g} km).") in facts
    assert ("Stand-off violations on the truth (range < 1 km, run-steps): fixed × ckf: "
            f"{int(np.sum(rng < 1.0))}.") in facts
    # The trajectory figure: the goal in the legend, the arrival marked at the first
    # step inside the radius.
    fig = plots.plot_trajectories(ds, scenario, case=0)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "goal (radius 0.5 km, by 300 s)" in labels
    assert "arrival (first step inside the goal radius)" in labels
    first = int(np.argmax(np.hypot(*(obs[0] - scenario.goal()).T) <= 0.5))
    marks = [ln.get_xydata()[0].tolist() for ln in fig.axes[0].lines
             if ln.get_marker() == "o" and len(ln.get_xydata()) == 1]
    assert obs[0, first].tolist() in marks


def test_geodesic_is_infinite_where_the_discs_cut_the_goal_off():
    # A ring of 12 overlapping discs (radius 1.6 km on a 5 km circle) around the goal:
    # no flyable path from outside reaches it. The distance fell back to the straight
    # range (10 km), so the goal looked reachable; a point inside a disc still gets it.
    ang = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    ring = ThreatField(5.0 * np.stack([np.cos(ang), np.sin(ang)], axis=-1), 20.0, 1.6)
    d = detour_map([0.0, 0.0], ring, margin_km=0.25)
    assert np.isinf(d.distance([10.0, 0.0]))
    assert float(d.distance([5.0, 0.1])) == pytest.approx(np.hypot(5.0, 0.1))  # in a disc
    assert float(d.distance([2.0, 0.0])) == pytest.approx(2.0)  # inside the ring, clear


def test_a_goal_enclosed_by_keepout_discs_is_one_line_naming_the_goal():
    # Eight overlapping 0.8 km discs on a 1.2 km circle round the goal: no path reaches
    # it. The check printed RuntimeWarnings (inf - inf) and then "shorter than the inf s
    # the planners need"; it now says what is wrong, in one line, with no warning.
    import warnings

    angles = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    threats = [{"position_km": [4.0 + 1.2 * np.cos(a), 1.2 * np.sin(a)], "keepout_km": 0.8}
               for a in angles]
    spec = {"name": "enc", "duration_s": 600.0, "dt_s": 10.0,
            "target": {"motion": "static", "position_km": [10.0, 10.0]},
            "observer": {"position_km": [-5.0, 0.0]}, "threats": threats,
            "mission": {"goal_km": [4.0, 0.0], "arrive_by_s": 600.0}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(bo.ScenarioError, match=r"mission\.goal_km: the keep-out radii "
                                                   r"enclose the goal"):
            bo.parse_scenario(spec)
