"""Backward induction (30)–(32) against a naive expectimax, merging, greedy = MDP(1).

The reference recursion below shares nothing with ``planning.lattice`` or
``planning.mdp`` except the reward, feasibility and quantization primitives: it
walks every action sequence and every cell sequence of the chain explicitly.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from bearingsonly.models import ConstantVelocity, observer_step
from bearingsonly.planning.lattice import build_tree
from bearingsonly.planning.mdp import PlanningProblem, backward_induction, plan
from bearingsonly.planning.strategies import DecisionContext, GreedyStrategy
from bearingsonly.reward import RewardModel, stage_reward, terminal_reward
from bearingsonly.threats import ThreatField, leg_feasible

MEAN = np.array([30.0, 40.0, -0.01, 0.002])
COV = np.diag([25.0, 25.0, 1e-5, 1e-5])
THREATS = ThreatField(
    centres=np.array([[1.5, 2.5], [-2.0, 1.0]]), d_lim=np.array([20.0, 20.0]),
    keepout=np.array([1.0, 0.5]),
)


def problem(horizon: int, actions: int = 3, lattice_km: float = 0.0, n: int = 4):
    return PlanningProblem(
        motion=ConstantVelocity(10.0, 1e-9),
        reward=RewardModel(sigma=np.deg2rad(0.5), epsilon=0.01, substeps=2, threats=THREATS),
        actions=np.deg2rad(np.linspace(-60, 60, actions)),
        speed=0.1, dt=10.0, horizon=horizon, grid_points=n, samples=400,
        lattice_km=lattice_km, terminal="cost_to_go",  # the form naive_root_values implements
    )


def naive_root_values(p: PlanningProblem, quant, xy, course, remaining_s):
    """Expectimax over every action and cell sequence, no tree, no memo."""
    H = quant.transitions.shape[0]

    def stage(pos, crs, t, i):
        g = quant.grids[t, i]
        r = stage_reward(p.reward, pos, crs, p.speed, p.dt, g[:2], g[2:4])
        return float(r.information - r.threat)

    def value(pos, crs, t, i):
        if t == H:
            g = quant.grids[H, i, :2]
            return float(terminal_reward(p.reward, pos, g, p.speed, remaining_s))
        best = -np.inf
        for a in p.actions:
            new = crs + a
            nxt = observer_step(pos, new, p.speed, p.dt)
            if not leg_feasible(pos, nxt, p.reward.threats):
                continue
            q = stage(pos, new, t, i) + sum(
                quant.transitions[t, i, j] * value(nxt, new, t + 1, j)
                for j in range(quant.grids.shape[1]) if quant.transitions[t, i, j] > 0
            )
            best = max(best, q)
        return best if np.isfinite(best) else -1e9

    out = []
    for a in p.actions:
        new = course + a
        nxt = observer_step(xy, new, p.speed, p.dt)
        if not leg_feasible(xy, nxt, p.reward.threats):
            out.append(-np.inf)
            continue
        total = 0.0
        for i, w in enumerate(quant.weights[0]):
            if w == 0:
                continue
            q = stage(xy, new, 0, i) + sum(
                quant.transitions[0, i, j] * value(nxt, new, 1, j)
                for j in range(quant.grids.shape[1]) if quant.transitions[0, i, j] > 0
            )
            total += w * q
        out.append(total)
    return np.array(out)


@pytest.mark.parametrize("horizon", [3, 4])
def test_backward_induction_equals_naive_expectimax(horizon):
    # Observer next to a keep-out circle so some branches are infeasible.
    p = problem(horizon)
    xy, course = np.array([0.0, 0.5]), np.deg2rad(60.0)
    got = plan(MEAN, COV, xy, course, p, remaining_s=600.0, rng=np.random.default_rng(3))
    ref = naive_root_values(p, got.quantization, xy, course, 600.0)
    # The layout makes some legs of the tree infeasible (the comparison covers pruning).
    assert any((lv.children < 0).any() for lv in got.levels[:-1])
    finite = np.isfinite(ref)
    np.testing.assert_array_equal(np.isfinite(got.root_values), finite)
    # Same sums in another order: agreement to round-off (values are ~1e-1).
    np.testing.assert_allclose(got.root_values[finite], ref[finite], rtol=1e-10, atol=1e-12)


def test_merging_identical_states_only_is_lossless():
    # A lattice far finer than any distance between distinct nodes merges only states
    # that are the same (course sequences that are permutations of each other end at
    # the same position and course: e.g. courses (a, b, c) and (b, a, c)). Their
    # subtrees are identical, so the values must equal the full tree's.
    p = problem(4, actions=5)
    xy, course = np.array([0.0, -3.0]), 0.3
    full = plan(MEAN, COV, xy, course, p, remaining_s=100.0, rng=np.random.default_rng(1))
    fine = dataclasses.replace(p, lattice_km=1e-9, lattice_deg=1e-6)
    merged = plan(MEAN, COV, xy, course, fine, remaining_s=100.0, rng=np.random.default_rng(1))
    assert full.levels[-1].size == 5**4
    assert merged.levels[-1].size < full.levels[-1].size  # duplicates did merge
    np.testing.assert_allclose(merged.root_values, full.root_values, rtol=1e-9)


@pytest.mark.parametrize(
    ("xy", "course_deg"), [((5.0, -5.0), 45.0), ((0.0, 0.0), 45.0), ((1.5, 0.0), 90.0)]
)
def test_merging_shrinks_the_tree_and_loses_little_value(xy, course_deg):
    # 5-step horizon, 7 actions, 32 cells: exact tree (7^5 leaves) vs a 1 km lattice.
    # Measured when written: the merged plan's action lost 0, 0 and 0.0016 against
    # the exact optimum (9 % of the spread of the seven root values in the first,
    # threat-heavy start; 0 in the others); the bound below is that with margin.
    p = problem(5, actions=7, n=32)
    xy, course = np.array(xy), np.deg2rad(course_deg)
    exact = plan(MEAN, COV, xy, course, p, remaining_s=1200.0, rng=np.random.default_rng(2))
    merged = plan(
        MEAN, COV, xy, course, dataclasses.replace(p, lattice_km=1.0),
        remaining_s=1200.0, rng=np.random.default_rng(2),
    )
    assert merged.levels[-1].size < exact.levels[-1].size / 10
    choice = int(np.argmax(merged.root_values))
    loss = exact.root_values.max() - exact.root_values[choice]
    finite = exact.root_values[np.isfinite(exact.root_values)]
    # loss >= 0 by construction (the exact optimum is the maximum): only the upper
    # bound is a test.
    assert loss <= 0.15 * (finite.max() - finite.min())


def test_greedy_equals_one_step_mdp():
    p = problem(1, actions=7, n=16)
    xy, course = np.array([0.0, 0.5]), np.deg2rad(60.0)
    ctx = DecisionContext(0, xy, course, MEAN, COV, remaining_steps=50)
    greedy = GreedyStrategy(p).action_values(ctx, rng=np.random.default_rng(5))
    mdp = plan(MEAN, COV, xy, course, p, remaining_s=49 * p.dt, horizon=1,
               rng=np.random.default_rng(5)).root_values
    np.testing.assert_array_equal(np.isfinite(greedy), np.isfinite(mdp))
    f = np.isfinite(mdp)
    np.testing.assert_allclose(greedy[f], mdp[f], rtol=1e-12)


def test_backward_induction_dead_end_is_penalised():
    # A node whose every action is infeasible must not be chosen when another exists.
    levels = build_tree(
        np.array([0.0, 0.0]), 0.0, np.array([0.0]), 0.1, 10.0, 2, ThreatField.empty()
    )
    blocked = dataclasses.replace(levels[1], children=np.array([[-1]]))
    levels = [levels[0], blocked, levels[2]]
    rewards = [np.ones((1, 1, 2)), np.ones((1, 1, 2))]
    T = np.tile(np.eye(2), (2, 1, 1))
    q = backward_induction(levels, rewards, T, np.zeros((1, 2)))
    assert np.all(q[1] == -np.inf)
    assert np.all(q[0] < -1e8)


def test_plan_is_deterministic_per_seed():
    p = problem(3, actions=5, n=8)
    a = plan(MEAN, COV, np.zeros(2), 0.0, p, remaining_s=0.0, rng=np.random.default_rng(9))
    b = plan(MEAN, COV, np.zeros(2), 0.0, p, remaining_s=0.0, rng=np.random.default_rng(9))
    np.testing.assert_array_equal(a.root_values, b.root_values)


def test_merged_tree_never_reaches_a_node_inside_a_keep_out_radius():
    # A merged node flies on from its representative, up to a cell diagonal from the
    # leg that reached it; with two discs near the path, 331 nodes inside a disc were
    # reached by feasible legs and 252 of them were dead ends (every leg out of them
    # infeasible). Now no feasible leg leads to a node inside a disc.
    acts = np.deg2rad(np.linspace(-60.0, 60.0, 7))
    field = ThreatField(np.array([[4.0, 1.0], [6.0, -3.0]]), 20.0, np.array([1.5, 1.2]))
    for lattice, horizon in ((0.0, 4), (0.75, 12)):
        levels = build_tree(np.zeros(2), 0.0, acts, 0.1, 10.0, horizon, field,
                            lattice_km=lattice)
        for parent, level in itertools.pairwise(levels):
            reached = np.unique(parent.children[parent.children >= 0])
            gap = np.hypot(*(level.position[reached, None, :] - field.centres).transpose(
                2, 0, 1)) - field.keepout
            assert np.all(gap >= -1e-12)


def test_cost_to_go_floors_the_range_as_the_stage_information():
    # The cost-to-go value v / (σ² r³) had the 1 m constant floor, not the reward's:
    # with a 2 km floor a node 0.1 km from a cell was valued 8000 times one 2 km away.
    model = RewardModel(sigma=np.deg2rad(0.5), range_floor_km=2.0)
    near, far = (terminal_reward(model, [[d, 0.0]], [[0.0, 0.0]], 0.1, 100.0)[0]
                 for d in (0.1, 2.0))
    assert near == far
