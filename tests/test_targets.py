"""Several targets (issue 10): the ``[[targets]]`` schema, one filter and bound per
target, the ``target`` dimension of the results, the summary, the report, and the
sum/worst planners.

Runs here are short (10-20 steps) and few; the expected numbers come from the
definitions (bit-for-bit equalities, hand-computed coefficients) or, where noted, from
``benchmarks/results/targets.md``.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from bearingsonly import cli, plots
from bearingsonly.assembly import planning_problem
from bearingsonly.config import ScenarioError, parse_scenario
from bearingsonly.models.observer import observer_step
from bearingsonly.montecarlo import load_results, run_campaign, scenario_toml, summarize
from bearingsonly.montecarlo.records import TIMING_SUMMARY_KEYS
from bearingsonly.montecarlo.summary import Accumulator
from bearingsonly.planning.limit import planning_limit, planning_limit_targets
from bearingsonly.planning.mdp import (
    _leg_information,
    belief_problem,
    plan,
    plan_targets,
    target_coefficients,
)
from bearingsonly.planning.mission import standoff_radius
from bearingsonly.planning.strategies import (
    DecisionContext,
    allowed_actions,
    focus_target,
    make_strategy,
    with_targets,
)
from bearingsonly.quantization import quantize_process
from bearingsonly.replay import replay_payload
from bearingsonly.report import load_campaign
from bearingsonly.scenarios import resolve_scenario
from bearingsonly.simulation import run_limit, simulate, target_world_draws, world_draws
from bearingsonly.units import wrap_angle

NEAR = {"name": "near", "motion": "static", "position_km": [12.0, 6.0]}
FAR = {"name": "far", "motion": "constant_velocity", "position_km": [30.0, 25.0],
       "velocity_km_s": [-0.005, 0.0]}
NORTH = {"name": "north", "motion": "static", "position_km": [3.0, 28.0], "weight": 2.0}

BASE = {
    "name": "multi",
    "duration_s": 150.0,
    "dt_s": 10.0,
    "observer": {"position_km": [0.0, 0.0], "course_deg": 45.0},
    "threats": [{"position_km": [8.0, 12.0], "keepout_km": 1.0}],
    "planner": {"grid_points": 8, "samples": 200, "limit_width": 2},
}


def _scenario(**changes) -> object:
    return parse_scenario({**BASE, **changes})


def _single(target: dict, **changes):
    t = {k: v for k, v in target.items() if k not in ("name", "weight")}
    return _scenario(target=t, **changes)


def _arrays(run) -> list[np.ndarray]:
    return [run.truth, run.estimate, run.covariance, run.observer, run.bearings, run.course,
            run.action, run.information, run.threat_cost, run.pcrlb, run.nees, run.pcrlb_axis]


# --------------------------------------------------------------------------- schema


def test_targets_table_parses_with_names_and_weights():
    s = _scenario(targets=[NEAR, FAR, NORTH])
    assert s.target is None and s.n_targets == 3
    assert s.target_names() == ("near", "far", "north")
    assert s.target_weights().tolist() == [1.0, 1.0, 2.0]
    assert s.target_scenario(1).target.position_km == (30.0, 25.0)
    assert s.target_scenario(1).motion().ndim == 4 and s.target_scenario(0).motion().ndim == 2
    unnamed = _scenario(targets=[{"motion": "static", "position_km": [5.0, 5.0]}] * 2)
    assert unnamed.target_names() == ("target0", "target1")
    assert _single(NEAR).target_names() == ("target",)
    assert _single(NEAR).reward.targets == "sum"  # the default criterion


def test_targets_round_trip_through_toml():
    s = _scenario(targets=[NEAR, FAR, NORTH], reward={"targets": "worst"})
    again = parse_scenario(tomllib.loads(scenario_toml(s)))
    assert again == s and again.target is None


@pytest.mark.parametrize(
    ("changes", "key", "reason"),
    [
        ({"target": {"motion": "static", "position_km": [5.0, 5.0]}, "targets": [NEAR]},
         "targets", "give either [target] or [[targets]], not both"),
        ({}, "target", "required key missing (or give [[targets]])"),
        ({"targets": [NEAR, {**FAR, "name": "near"}]}, "targets[1].name",
         "duplicate target name 'near'"),
        ({"targets": [NEAR, {**FAR, "position_km": [0.0, 0.0]}]}, "targets[1].position_km",
         "target starts on the observer"),
        ({"targets": [{**NEAR, "weight": 0.0}]}, "targets[0].weight", "must be > 0 (got 0.0)"),
        ({"targets": [{**NEAR, "velocity_km_s": [0.0, 0.1]}]}, "targets[0].velocity_km_s",
         'not allowed when target.motion = "static"'),
        ({"targets": [NEAR], "reward": {"targets": "max"}}, "reward.targets",
         "must be one of 'sum' or 'worst' (got 'max')"),
        ({"targets": [NEAR], "filter": {"velocity_std_km_s": 0.02}}, "filter.velocity_std_km_s",
         'not allowed when every targets[i].motion = "static"'),
    ],
)
def test_bad_targets_are_one_line_naming_the_key(changes, key, reason):
    with pytest.raises(ScenarioError) as info:
        parse_scenario({**BASE, **changes})
    assert info.value.key == key
    assert reason in info.value.reason
    assert "\n" not in str(info.value)


def test_a_moving_target_allows_the_velocity_prior():
    s = _scenario(targets=[NEAR, FAR], filter={"velocity_std_km_s": 0.02})
    assert s.target_scenario(1).prior_cov()[2, 2] == pytest.approx(0.02**2)
    assert s.target_scenario(0).prior_cov().shape == (2, 2)


def test_cli_bad_targets_exit_2_with_one_line_and_write_nothing(tmp_path, capsys):
    good = scenario_toml(_scenario(targets=[NEAR, FAR]))
    path = tmp_path / "bad.toml"
    path.write_text(good + '\n[target]\nmotion = "static"\nposition_km = [5.0, 5.0]\n')
    out = tmp_path / "out"
    code = cli.main(["run", str(path), "--runs", "1", "--strategies", "fixed",
                     "--workers", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert "bad.toml: targets: give either [target] or [[targets]], not both" in err
    assert not out.exists()


# --------------------------------------------------------------------------- simulation


@pytest.mark.parametrize("strategy", ["fixed", "mdp", "oracle"])
def test_one_target_as_targets_equals_target_bit_for_bit(strategy):
    single = _single(FAR)
    as_list = _scenario(targets=[{k: v for k, v in FAR.items() if k != "name"}])
    a = simulate(single, strategy, "ckf", seed=4)
    b = simulate(as_list, strategy, "ckf", seed=4)
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        assert np.array_equal(x, y, equal_nan=True)
    assert len(b.targets) == 1 and np.array_equal(b.targets[0].estimate, a.estimate)


def test_one_target_as_targets_campaign_files_equal(tmp_path):
    single = _single(FAR)
    as_list = _scenario(targets=[{k: v for k, v in FAR.items() if k != "name"}])
    cases = [("fixed", "ckf"), ("random", "ckf")]
    ra = run_campaign(single, runs=2, seed=3, cases=cases, workers=1, out=tmp_path / "a")
    rb = run_campaign(as_list, runs=2, seed=3, cases=cases, workers=1, out=tmp_path / "b")
    with load_results(tmp_path / "a") as da, load_results(tmp_path / "b") as db:
        assert "target" not in db.dims  # one target: the single-target layout
        assert set(da.data_vars) == set(db.data_vars)
        for name in da.data_vars:
            if name != "plan_time_s":
                assert np.array_equal(da[name].values, db[name].values, equal_nan=True), name
    strip = [{k: v for k, v in c.items() if k not in TIMING_SUMMARY_KEYS}
             for c in (*ra.summary["cases"], *rb.summary["cases"])]
    # Only the default names differ: "target" for [target], "target0" for [[targets]].
    assert [c["targets"][0].pop("name") for c in strip] == ["target"] * 2 + ["target0"] * 2
    assert strip[:2] == strip[2:]


@pytest.mark.parametrize("filter", ["ckf", "pf"])
def test_a_second_target_does_not_change_the_first(filter):
    # The same observer path (scripted legs): target 0 of the two-target run is the
    # single-target run of that target, bit for bit (its own world and filter streams).
    legs = {"legs": [{"course_deg": 30.0, "duration_s": 80.0},
                     {"course_deg": 120.0, "duration_s": 70.0}]}
    obs = {**BASE["observer"], **legs}
    params = {"particles": 300} if filter == "pf" else {}
    single = _single(FAR, observer=obs, filter=params)
    pair = _scenario(targets=[FAR, NEAR], observer=obs, filter=params)
    a = simulate(single, "scripted", filter, seed=9)
    b = simulate(pair, "scripted", filter, seed=9)
    assert np.array_equal(a.observer, b.observer)
    first = b.targets[0]
    for x, y in ((a.truth, first.truth), (a.estimate, first.estimate),
                 (a.covariance, first.covariance), (a.bearings, first.bearings),
                 (a.pcrlb, first.pcrlb), (a.nees, first.nees)):
        assert np.array_equal(x, y, equal_nan=True)
    # The second target has its own noise and its own (2-state) filter.
    w = target_world_draws(pair, 9)
    assert not np.allclose(w[0].measurement_noise, w[1].measurement_noise)
    assert np.array_equal(w[0].measurement_noise, world_draws(single, 9).measurement_noise)
    assert np.all(b.targets[1].estimate[:, 2:] == 0.0)
    assert b.targets[1].pcrlb[-1] < b.targets[1].pcrlb[0]


# --------------------------------------------------------------------------- results


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    s = _scenario(targets=[NEAR, FAR, NORTH], reward={"targets": "worst"})
    out = tmp_path_factory.mktemp("multi") / "c"
    res = run_campaign(s, runs=3, seed=1, cases=[("fixed", "ckf"), ("dopt", "ckf")],
                       workers=1, out=out)
    return s, out, res.summary


def test_results_nc_has_a_target_dimension(campaign):
    _, out, _ = campaign
    with load_results(out) as ds:
        assert ds["truth"].dims == ("case", "run", "target", "step", "state")
        assert ds["observer"].dims == ("case", "run", "step", "xy")  # shared
        assert ds["rmse"].dims == ("case", "target", "step")
        assert ds["limit_pcrlb"].dims == ("run", "target", "step")
        assert [str(n) for n in ds["target"].values] == ["near", "far", "north"]
        assert ds["target_weight"].values.tolist() == [1.0, 1.0, 2.0]
        assert ds.attrs["targets"] == 3 and ds.attrs["reward_targets"] == "worst"
        # RMSE (33) per target, by hand from the stored runs.
        d = ds["estimate"].values[..., :2] - ds["truth"].values[..., :2]
        rmse = np.sqrt(np.mean((d**2).sum(axis=-1), axis=1))  # (case, target, step)
        assert np.allclose(ds["rmse"].values, rmse, rtol=1e-12)


def test_summary_lists_every_target_and_headlines_the_worst(campaign):
    s, out, summary = campaign
    for case in summary["cases"]:
        names = [t["name"] for t in case["targets"]]
        assert names == ["near", "far", "north"]
        finals = [t["final_rmse_km"] for t in case["targets"]]
        assert case["final_rmse_km"] == max(finals)
        assert case["worst_target"] == names[int(np.argmax(finals))]
        assert all(t["final_pcrlb_km"] > 0 and t["mean_rmse_km"] > 0 for t in case["targets"])
    with load_results(out) as ds:
        again = summarize(ds, s)  # the reader's summary is the campaign's
    written = json.loads((out / "summary.json").read_text())
    assert again == written == summary


@pytest.mark.slow
def test_report_and_replay_draw_every_target(campaign, capsys):
    _, out, _ = campaign
    assert cli.main(["report", str(out)]) == 0
    capsys.readouterr()
    for name in ("near", "far", "north"):
        assert (out / f"fig_rmse_strategy_{name}.png").is_file()
        assert (out / f"fig_nees_{name}.png").is_file()
    assert (out / "fig_trajectories.png").is_file()
    c = load_campaign(out)
    payload = replay_payload(c.dataset, c.scenario, max_runs=1)
    assert payload["targets"] == ["near", "far", "north"]
    assert {"truth1_x", "estimate2_y"} <= set(payload["channels"])
    html = (out / "report.html").read_text()
    assert "target far of multi" in html


def test_single_target_summary_has_a_one_entry_target_list(tmp_path):
    res = run_campaign(_single(NEAR), runs=2, seed=0, cases=[("fixed", "ckf")], workers=1,
                       out=tmp_path / "one")
    case = res.summary["cases"][0]
    assert [t["name"] for t in case["targets"]] == ["target"]
    assert case["targets"][0]["final_rmse_km"] == case["final_rmse_km"]
    assert "worst_target" not in case


# --------------------------------------------------------------------------- planning


def test_target_coefficients_by_hand():
    covs = [np.diag([3.0, 1.0]), np.diag([0.5, 0.5, 1e-4, 1e-4]), np.diag([1.0, 1.0])]
    w = np.array([1.0, 1.0, 2.0])
    # u = w tr P_pos = 4, 1, 4: the primary is the first of the ties.
    p, c, s = target_coefficients(covs, w, "worst")
    assert p == 0 and c.tolist() == [1.0, 0.25, 1.0] and s == 1.0
    p, c, s = target_coefficients(covs, w, "sum")
    assert p == 0 and c.tolist() == [1.0, 1.0, 2.0] and s == 1.0
    p, c, s = target_coefficients([covs[1], covs[2]], np.array([1.0, 2.0]), "sum")
    assert p == 1 and c.tolist() == [0.5, 1.0] and s == 0.5
    assert focus_target(list(zip([None] * 3, covs, strict=True)), w) == 0
    with pytest.raises(ValueError, match="criterion"):
        target_coefficients(covs, w, "max")


def test_plan_targets_of_one_target_is_plan():
    s = _single(FAR)
    problem = planning_problem(s)
    w = world_draws(s, 0)
    args = (np.zeros(2), 0.7)
    a = plan(w.initial_estimate, w.initial_cov, *args, problem, remaining_s=500.0,
             rng=np.random.default_rng(5))
    b = plan_targets([(w.initial_estimate, w.initial_cov)], np.ones(1), "worst", *args,
                     problem, remaining_s=500.0, rng=np.random.default_rng(5))
    assert np.array_equal(a.root_values, b.root_values)


def test_plan_targets_adds_the_others_expected_information():
    s = _scenario(targets=[FAR, NEAR, NORTH])
    problem = planning_problem(s)
    worlds = target_world_draws(s, 0)
    # Make the far target the least known: it is the primary, the others are terms.
    targets = [(w.initial_estimate, w.initial_cov * (4.0 if t == 0 else 1.0))
               for t, w in enumerate(worlds)]
    xy, course = np.zeros(2), 0.7
    p = plan_targets(targets, s.target_weights(), "worst", xy, course, problem,
                     remaining_s=500.0, horizon=2, rng=np.random.default_rng(1))
    assert p.primary == 0 and len(p.extra) == 2
    # Redo the node-level term of level 0 by hand: the same rng stream order (primary
    # first, then the others), each other target's information over its marginal.
    rng = np.random.default_rng(1)
    prim = belief_problem(problem.for_target(0), targets[0][1])
    quantize_process(*targets[0], prim.motion, 2, prim.grid_points, prim.samples, rng=rng,
                     method=prim.quantization)
    _, coef, _ = target_coefficients([c for _, c in targets], s.target_weights(), "worst")
    expected = np.zeros_like(p.extra[0])
    for o in (1, 2):
        po = belief_problem(problem.for_target(o), targets[o][1])
        qo = quantize_process(*targets[o], po.motion, 2, po.grid_points, po.samples, rng=rng,
                              method=po.quantization)
        info = _leg_information(p.levels[0], qo.grids[0], po)
        expected += coef[o] * (info @ qo.weights[0])
    assert np.allclose(p.extra[0], expected, rtol=1e-12, atol=0.0)
    assert np.all(p.extra[0] > 0)
    assert np.isfinite(p.root_values).any()


def test_sum_lets_the_nearest_target_dominate():
    # benchmarks/results/targets.md: at the first decision of three_targets the nearest
    # target (32 km) holds ~80 % of the summed expected information, as (19) ~ r⁻².
    s = resolve_scenario("three_targets")
    problem = planning_problem(s)
    worlds = target_world_draws(s, 0)
    xy, course = s.observer_position(), s.observer_course()
    info = []
    for t, w in enumerate(worlds):
        p = belief_problem(problem.for_target(t), w.initial_cov)
        q = quantize_process(w.initial_estimate, w.initial_cov, p.motion, 1, p.grid_points,
                             p.samples, rng=np.random.default_rng(0), method=p.quantization)
        g = q.grids[0]
        vel = g[:, 2:4] if g.shape[1] >= 4 else np.zeros((g.shape[0], 2))
        r = p.reward.stage(xy, course, p.speed, p.dt, g[:, :2], vel)
        info.append(float(np.asarray(r.information) @ q.weights[0]))
    share = np.array(info) / sum(info)
    assert s.target_names()[int(np.argmax(share))] == "near"
    assert share[0] > 0.7


@pytest.mark.parametrize("criterion", ["sum", "worst"])
@pytest.mark.parametrize("strategy", ["mdp", "greedy", "dopt", "perpendicular", "random",
                                      "fixed", "oracle"])
def test_every_strategy_flies_several_targets(strategy, criterion):
    s = _scenario(targets=[NEAR, FAR, NORTH], reward={"targets": criterion},
                  duration_s=100.0)
    run = simulate(s, strategy, "ckf", seed=2)
    assert len(run.targets) == 3
    assert run.action.shape == (10,) and np.all((run.action >= 0) & (run.action < 7))
    for track in run.targets:
        assert np.isfinite(track.position_error).all()
        assert track.pcrlb[-1] < track.pcrlb[0]
    if strategy in ("mdp", "greedy"):
        assert run.plan_time_s.size == 10


def test_criteria_differ_where_the_uncertainties_differ():
    # With equal weights and priors "worst" starts as "sum"; once the near target is
    # known better, "worst" weighs it by its share: the flown paths part.
    s = _scenario(targets=[NEAR, FAR, NORTH], duration_s=150.0)
    a = simulate(s.with_overrides({"reward.targets": "sum"}), "mdp", "ckf", seed=2)
    b = simulate(s.with_overrides({"reward.targets": "worst"}), "mdp", "ckf", seed=2)
    assert not np.array_equal(a.action, b.action)


def test_with_targets_puts_the_least_known_target_in_front():
    covs = [np.eye(2), np.eye(2) * 5.0, np.eye(2) * 2.0]
    targets = [(np.full(2, float(t)), c) for t, c in enumerate(covs)]
    ctx = DecisionContext(0, np.zeros(2), 0.0, targets[0][0], covs[0], 5)
    out = with_targets(ctx, targets, np.ones(3), "worst")
    assert out.focus == 1 and np.array_equal(out.mean, targets[1][0])
    assert out.criterion == "worst" and len(out.targets) == 3


def test_limit_of_one_target_is_the_single_limit():
    s = _single(FAR)
    w = world_draws(s, 0)
    args = (s.observer_position(), s.observer_course())
    rest = (s.sensor_model(), s.actions_rad(), s.observer.speed_km_s, s.dt_s, s.threat_field())
    a = planning_limit(w.truth, *args, w.initial_cov, s.motion(), *rest, width=2)
    b = planning_limit_targets([w.truth], *args, [w.initial_cov], [s.motion()], *rest, width=2)
    assert np.array_equal(a.actions, b.actions)
    assert np.allclose(a.pcrlb, b.target_pcrlb[0], rtol=1e-12)


def test_limit_of_several_targets_bounds_each_on_its_path():
    s = _scenario(targets=[NEAR, FAR, NORTH], reward={"targets": "worst"})
    worlds = target_world_draws(s, 0)
    lim = run_limit(s, worlds)
    assert lim.target_pcrlb.shape == (3, s.steps + 1)
    assert np.array_equal(lim.pcrlb, lim.target_pcrlb.max(axis=0))
    assert lim.min_range_km >= s.planner.limit_floor_km - 1e-9
    # Flying the limit's actions gives each target the bound the limit reports (the
    # information form of bounds.pcrlb against the limit's Kalman form: rtol 1e-4, as
    # tests/test_limit.py).
    run = simulate(s, "oracle", "ckf", seed=0, limit=lim)
    for t, track in enumerate(run.targets):
        np.testing.assert_allclose(track.pcrlb, lim.target_pcrlb[t], rtol=1e-4)


@pytest.mark.slow
def test_several_targets_same_numbers_with_any_worker_count(tmp_path):
    s = _scenario(targets=[NEAR, FAR], duration_s=60.0, planner={"limit_width": 1})
    cases = [("greedy", "ckf"), ("random", "ckf")]
    a = run_campaign(s, runs=3, seed=5, cases=cases, workers=1, out=tmp_path / "one")
    b = run_campaign(s, runs=3, seed=5, cases=cases, workers=2, out=tmp_path / "two")
    with load_results(tmp_path / "one") as da, load_results(tmp_path / "two") as db:
        for name in da.data_vars:
            if name != "plan_time_s":
                assert np.array_equal(da[name].values, db[name].values, equal_nan=True), name
    strip = [[{k: v for k, v in c.items() if k not in TIMING_SUMMARY_KEYS} for c in r.summary[
        "cases"]] for r in (a, b)]
    assert strip[0] == strip[1]


# --------------------------------------------------------------------------- with a mission

def _standoff_context(s):
    """Observer 1.5 km west of NEAR heading straight at it; FAR, the least known, is the
    focus, so a stand-off kept only from the focus would let every leg through."""
    near = (np.array([12.0, 6.0]), np.eye(2) * 1e-4)
    far = (np.array([30.0, 25.0, -0.005, 0.0]), np.diag([4.0, 4.0, 1e-5, 1e-5]))
    north = (np.array([3.0, 28.0]), np.eye(2) * 1e-2)
    ctx = DecisionContext(3, np.array([10.5, 6.0]), 0.0, *near, s.steps - 3, False)
    ctx = with_targets(ctx, [near, far, north], s.target_weights(), s.reward.targets)
    assert ctx.focus == 1
    return ctx, near


@pytest.mark.parametrize("strategy", ["mdp", "greedy", "dopt", "perpendicular", "random",
                                      "fixed"])
def test_standoff_is_kept_from_every_target(strategy):
    s = _scenario(targets=[NEAR, FAR, NORTH], mission={"standoff_km": 1.0})
    p = planning_problem(s)
    ctx, near = _standoff_context(s)
    # The planners' stand-off from NEAR's estimate: 1 km + 2σ (σ = 0.01 km), static.
    rho = standoff_radius(p.mission, near[1], np.zeros(2), p.dt)
    assert rho == pytest.approx(1.02)
    ends = observer_step(ctx.observer_xy, wrap_angle(ctx.course + p.actions), p.speed, p.dt)
    r = np.hypot(*(ends - near[0]).T)
    assert r.min() < rho  # the straight leg would end 0.5 km from NEAR
    mask = allowed_actions(ctx, p)
    assert mask.any() and np.all(r[mask] >= rho)
    strat = make_strategy(strategy, p, 1) if strategy == "mdp" else make_strategy(strategy, p)
    a = strat.decide(ctx, rng=np.random.default_rng(0)).action
    assert r[a] >= rho
    if strategy == "mdp":
        # The tree itself drops every leg that ends within the stand-off of NEAR
        # (static: its predicted estimate stays put), not only the root's.
        for level in strat._plan.levels[1:]:
            assert np.all(np.hypot(*(level.position - near[0]).T)[
                _reached_nodes(strat._plan.levels, level)] >= rho)


def _reached_nodes(levels, level):
    """Mask of the nodes of ``level`` that some unpruned leg of the tree leads to."""
    t = next(i for i, lv in enumerate(levels) if lv is level)
    live = np.zeros(level.size, dtype=bool)
    prev = levels[t - 1].children
    live[prev[prev >= 0]] = True
    return live


def test_limit_of_several_targets_keeps_the_goal():
    goal = [-4.0, 7.0]
    mission = {"goal_km": goal, "arrive_by_s": 150.0, "goal_radius_km": 1.0}
    s = _scenario(targets=[NEAR, FAR], mission=mission)
    free = _scenario(targets=[NEAR, FAR])
    worlds = target_world_draws(s, 0)
    arrived = [np.any(np.hypot(*(lim.observer - goal).T) <= 1.0)
               for lim in (run_limit(free, worlds), run_limit(s, worlds))]
    # Without the goal the limit flies east, toward the targets; with it, it arrives.
    assert arrived == [False, True]


def test_standoff_violations_count_run_steps_not_targets():
    # One run, one step with a bearing, two targets both 0.5 km from the observer,
    # stand-off 1 km: one run-step inside the stand-off (it counted 2, once per target).
    C, T, K = 1, 2, 1
    acc = Accumulator(C, K, _scenario(targets=[NEAR, FAR]).threat_field(), n_targets=T,
                      standoff_km=1.0)
    zeros = np.zeros
    acc.add({"truth": np.tile([0.5, 0.0, 0.0, 0.0], (C, T, K + 1, 1)),
             "estimate": zeros((C, T, K + 1, 4)), "pcrlb_run": np.ones((C, T, K + 1)),
             "pcrlb_axis_run": np.ones((C, T, K + 1, 2)), "information": zeros((C, T, K + 1)),
             "threat_cost": zeros((C, K + 1)), "observer": zeros((C, K + 1, 2)),
             "nees": zeros((C, T, K + 1)), "plan_time_s": np.full((C, K), np.nan)})
    case = acc.summary("t", 0, [("fixed", "ckf")])["cases"][0]
    assert case["standoff_violations"] == 1


def test_planning_efficiency_compares_the_largest_target_bound_with_the_limits():
    # One run, two targets. Target 0 has the larger error (the case's headline keys are
    # its), target 1 the larger bound. The limit's value is its largest final target
    # bound (1.0); the case's comparable bound is its largest too (2.0), not target 0's
    # 0.5 (which divided by 1.0 drew the case below the limit while every one of its
    # target bounds, 0.5 and 2.0 against 0.4 and 1.0, is above the limit's).
    C, T, K = 1, 2, 1
    acc = Accumulator(C, K, _scenario(targets=[NEAR, FAR]).threat_field(), n_targets=T)
    zeros = np.zeros
    estimate = zeros((C, T, K + 1, 4))
    estimate[0, 0, -1, 0], estimate[0, 1, -1, 0] = 3.0, 0.1
    bound = np.ones((C, T, K + 1))
    bound[0, 0, -1], bound[0, 1, -1] = 0.5, 2.0
    limit = np.ones((T, K + 1))
    limit[0, -1], limit[1, -1] = 0.4, 1.0
    acc.add({"truth": zeros((C, T, K + 1, 4)), "estimate": estimate, "pcrlb_run": bound,
             "pcrlb_axis_run": np.ones((C, T, K + 1, 2)), "information": zeros((C, T, K + 1)),
             "threat_cost": zeros((C, K + 1)), "observer": zeros((C, K + 1, 2)),
             "nees": zeros((C, T, K + 1)), "plan_time_s": np.full((C, K), np.nan),
             "limit_pcrlb": limit, "limit_observer": zeros((K + 1, 2)),
             "limit_min_range": np.float64(1.0)})
    summary = acc.summary("t", 0, [("fixed", "ckf")])
    case = summary["cases"][0]
    assert summary["limit_final_pcrlb_km"] == 1.0
    assert (case["final_rmse_km"], case["final_pcrlb_km"]) == (3.0, 0.5)  # target 0's
    assert case["planning_efficiency"] == 2.0
    # The figure draws the same comparable bound beside the limit's bar.
    assert plots._limit_bar(summary, case, "fixed") == 2.0


def test_campaign_planning_efficiency_is_the_rms_of_the_largest_target_bound(campaign):
    _, out, summary = campaign
    with load_results(out) as ds:
        final = ds["pcrlb_run"].values[..., -1]  # (case, run, target)
    for c, case in enumerate(summary["cases"]):
        comparable = np.sqrt(np.mean(np.max(final[c], axis=-1) ** 2))
        np.testing.assert_allclose(case["planning_efficiency"] * summary["limit_final_pcrlb_km"],
                                   comparable, rtol=1e-12)
