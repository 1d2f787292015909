"""The compiled planner kernels agree with the numpy references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bearingsonly.models import ConstantVelocity
from bearingsonly.planning.geodesic import detour_map
from bearingsonly.planning.kernels import (
    closing_terminal,
    cost_to_go_terminal,
    expected_values,
    information_rewards,
)
from bearingsonly.planning.lattice import build_tree
from bearingsonly.planning.mdp import (
    DEAD_END,
    PlanningProblem,
    backward_induction,
    plan,
    solve,
    stage_rewards,
    terminal_values,
)
from bearingsonly.quantization import quantize_process
from bearingsonly.reward import RewardModel, closing_terminal_reward, stage_reward, terminal_reward
from bearingsonly.threats import ThreatField

THREATS = ThreatField(
    centres=np.array([[3.0, 4.0], [-4.0, 2.0], [6.0, -1.0]]),
    d_lim=np.array([20.0, 5.0, 20.0]), keepout=np.array([1.5, 0.0, 1.0]),
)
PROBLEM = PlanningProblem(
    motion=ConstantVelocity(10.0, 1e-9),
    reward=RewardModel(sigma=np.deg2rad(0.5), epsilon=0.001, substeps=3, threats=THREATS),
    actions=np.deg2rad(np.linspace(-60, 60, 7)),
    speed=0.1, dt=10.0, horizon=6, grid_points=16, samples=500, lattice_km=0.5,
)
MEAN = np.array([20.0, 25.0, -0.01, 0.0])
COV = np.diag([16.0, 16.0, 1e-5, 1e-5])


@pytest.mark.parametrize("substeps", [2, 3])  # the unrolled default rule, the general one
def test_solve_equals_numpy_stage_rewards_and_backward_induction(substeps):
    problem = dataclasses.replace(
        PROBLEM, reward=dataclasses.replace(PROBLEM.reward, substeps=substeps))
    quant = quantize_process(MEAN, COV, PROBLEM.motion, PROBLEM.horizon, 16, 500,
                             rng=np.random.default_rng(0))
    levels = build_tree(np.zeros(2), 0.7, PROBLEM.actions, 0.1, 10.0, PROBLEM.horizon, THREATS,
                        lattice_km=0.5)
    assert any((lv.children < 0).any() for lv in levels[:-1])  # keep-out prunes some legs
    term = terminal_values(levels[-1], quant.grids[-1], problem, 900.0)
    ref = backward_induction(
        levels, stage_rewards(levels, quant.grids, problem.actions, problem.reward, 0.1, 10.0),
        quant.transitions, term,
    )
    got, _ = solve(levels, quant.grids, quant.transitions, term, problem)
    np.testing.assert_array_equal(got[-1], term)
    for t, (q, v) in enumerate(zip(ref, got[:-1], strict=True)):
        # V_t = max over feasible actions of Q_t; dead ends get DEAD_END in both.
        expected = np.where(np.isfinite(q.max(axis=1)), q.max(axis=1), DEAD_END)
        # Same formula, other operation order: round-off only (values ~1e-2..1e0).
        np.testing.assert_allclose(v, expected, rtol=1e-11, atol=1e-14, err_msg=f"level {t}")


def test_q_row_equals_numpy_q_values():
    p = plan(MEAN, COV, np.zeros(2), 0.7, PROBLEM, remaining_s=900.0,
             rng=np.random.default_rng(0))
    quant = p.quantization
    # plan() measures the closing terminal's detours to the mean, around every threat.
    term = terminal_values(p.levels[-1], quant.grids[-1], p.problem, 900.0,
                           detour_map(MEAN[:2], THREATS))
    rewards = stage_rewards(p.levels, quant.grids, PROBLEM.actions, p.problem.reward, 0.1, 10.0)
    ref = backward_induction(p.levels, rewards, quant.transitions, term)
    for t, node in [(0, 0), (2, 5), (5, 17)]:
        got = p.q_row(t, node)
        np.testing.assert_array_equal(np.isinf(got), np.isinf(ref[t][node]))
        f = np.isfinite(got)
        np.testing.assert_allclose(got[f], ref[t][node][f], rtol=1e-11, atol=1e-14)


def test_plan_is_translation_invariant():
    # Shifting observer, target and threats by 100 km changes nothing but round-off
    # (the lattice is anchored at the root; only relative geometry enters the reward).
    shift = np.array([100.0, -100.0])
    moved = dataclasses.replace(
        PROBLEM,
        reward=dataclasses.replace(PROBLEM.reward, threats=ThreatField(
            THREATS.centres + shift, THREATS.d_lim, THREATS.keepout)),
    )
    a = plan(MEAN, COV, np.zeros(2), 0.7, PROBLEM, remaining_s=500.0,
             rng=np.random.default_rng(4))
    mean_b = MEAN.copy()
    mean_b[:2] += shift
    b = plan(mean_b, COV, shift, 0.7, moved, remaining_s=500.0, rng=np.random.default_rng(4))
    np.testing.assert_allclose(b.root_values, a.root_values, rtol=1e-9)


def test_closing_terminal_kernel_equals_numpy_reference():
    rng = np.random.default_rng(3)
    nodes = rng.uniform(-5, 5, (40, 2))
    cells = rng.uniform(-30, 30, (16, 2))
    excess = rng.uniform(0, 3, 40)
    for remaining in (0.0, 30.0, 400.0, 5000.0):  # nothing, part of the approach, orbit
        got = np.empty((40, 16))
        closing_terminal(nodes, excess, cells, PROBLEM.reward.information_coefficient, 0.1,
                         remaining, 1.0, np.deg2rad(45.0), got)
        d = np.hypot(*(cells[None] - nodes[:, None]).transpose(2, 0, 1)) + excess[:, None]
        ref = closing_terminal_reward(PROBLEM.reward, d, 0.1, remaining, 1.0, 45.0)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("substeps", [1, 2, 5])
def test_information_rewards_kernel_equals_numpy_stage_reward(substeps):
    # Legs from 30 nodes in every direction against 16 cells, two of them within the
    # 1 km range floor of a leg (the floor's branch).
    rng = np.random.default_rng(5)
    reward = dataclasses.replace(PROBLEM.reward, substeps=substeps, range_floor_km=1.0)
    nodes, course = rng.uniform(-5, 5, (30, 2)), rng.uniform(-np.pi, np.pi, 30)
    cells = np.vstack([rng.uniform(-20, 20, (14, 2)), nodes[:2] + 0.3])
    vel = rng.normal(0.0, 0.01, (16, 2))
    got = np.empty((30, 7, 16))
    information_rewards(nodes, course, PROBLEM.actions, cells, vel, 1.0, 10.0,
                        reward.information_coefficient, substeps, 1.0, got)
    heading = course[:, None] + PROBLEM.actions[None, :]
    ref = stage_reward(
        reward, nodes[:, None, None, :], heading[:, :, None], 0.1, 10.0, cells[None, None],
        vel[None, None],
    ).information
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0.0)


def test_cost_to_go_kernel_equals_numpy_reference():
    rng = np.random.default_rng(6)
    nodes = rng.uniform(-5, 5, (40, 2))
    cells = np.vstack([rng.uniform(-30, 30, (15, 2)), nodes[:1]])  # one cell on a node
    got = np.empty((40, 16))
    scale = PROBLEM.reward.information_coefficient * 0.1 * 600.0
    cost_to_go_terminal(nodes, cells, scale, 1e-6, got)
    ref = terminal_reward(PROBLEM.reward, nodes[:, None], cells[None], 0.1, 600.0)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0.0)


def test_expected_values_kernel_equals_the_dense_product():
    # The sparse sum over a quantized chain's nonzeros against V @ Pᵀ, on a chain of
    # scenario-4 dimensions (rows with one to three nonzeros) and on a dense
    # random row-stochastic matrix; a level of no nodes gives no rows.
    rng = np.random.default_rng(5)
    motion = ConstantVelocity(dt=10.0, q=1e-11)
    quant = quantize_process(np.array([100.0, 100.0, -0.01, 0.0]),
                             np.diag([100.0, 100.0, 1e-4, 1e-4]), motion, 4, 32, 2000, rng=rng)
    dense = rng.random((32, 32))
    dense /= dense.sum(axis=1, keepdims=True)
    for transition in (*quant.transitions, dense):
        for nodes in (0, 1, 343):
            V = rng.normal(size=(nodes, 32))
            out = np.empty((nodes, 32))
            expected_values(V, transition, out)
            np.testing.assert_allclose(out, V @ transition.T, rtol=1e-13, atol=1e-13)
    assert (quant.transitions[0] > 0).mean() < 0.2  # the chain really is sparse
