"""The reward interface: registry, the generic planner path, and the log-det reward.

Reference values: the generic (non-compiled) MDP path must give the compiled fused
kernel's values for the built-in reward to round-off (they share nothing but the
reward's arithmetic); the log-det gain against the determinant lemma worked by hand;
its closed-form closing value against a fine sum of per-bearing gains.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bearingsonly.config import ScenarioError, parse_scenario
from bearingsonly.models import ConstantVelocity
from bearingsonly.planning.mdp import PlanningProblem, plan
from bearingsonly.rewards import REWARDS, LogDetReward, Reward, RewardModel, make_reward
from bearingsonly.threats import ThreatField

THREATS = ThreatField(
    centres=np.array([[1.5, 2.5], [-2.0, 1.0]]), d_lim=np.array([20.0, 20.0]),
    keepout=np.array([1.0, 0.5]),
)
MEAN = np.array([12.0, 9.0, -0.01, 0.002])
COV = np.diag([4.0, 9.0, 1e-5, 1e-5])


class PlainInformation(RewardModel):
    """The built-in reward under another type: the planner takes the generic path."""


def _problem(reward: Reward, terminal: str = "closing") -> PlanningProblem:
    return PlanningProblem(
        motion=ConstantVelocity(10.0, 1e-9), reward=reward,
        actions=np.deg2rad(np.linspace(-60, 60, 5)), speed=0.1, dt=10.0, horizon=3,
        grid_points=6, samples=400, lattice_km=0.0, terminal=terminal,  # type: ignore[arg-type]
        cone_deg=0.0,
    )


def test_every_registered_reward_implements_the_interface():
    for name in REWARDS:
        assert isinstance(make_reward(name, sigma=0.01), Reward), name


def test_make_reward_keeps_only_the_fields_a_reward_takes():
    r = make_reward("information", sigma=0.02, epsilon=0.5, cov_xy=(1.0, 0.0, 1.0))
    assert (type(r), r.sigma, r.epsilon) == (RewardModel, 0.02, 0.5)
    with pytest.raises(ValueError, match="unknown reward 'nope'; choose one of information"):
        make_reward("nope", sigma=0.01)


@pytest.mark.parametrize("terminal", ["closing", "cost_to_go", "none"])
def test_generic_planner_path_equals_the_fused_kernel(terminal):
    fused = RewardModel(sigma=np.deg2rad(0.5), epsilon=0.01, substeps=2, threats=THREATS)
    plain = PlainInformation(sigma=np.deg2rad(0.5), epsilon=0.01, substeps=2, threats=THREATS)
    args = (MEAN, COV, np.zeros(2), 0.3)
    a = plan(*args, _problem(fused, terminal), remaining_s=600.0, rng=np.random.default_rng(3))
    b = plan(*args, _problem(plain, terminal), remaining_s=600.0, rng=np.random.default_rng(3))
    for va, vb in zip(a.values, b.values, strict=True):
        np.testing.assert_allclose(vb, va, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(b.root_values, a.root_values, rtol=1e-10)


def test_logdet_gain_is_the_determinant_lemma():
    # Target 10 km along +x, P = diag(1, 4) km²: the bearing gradient is along y with
    # |h| = 1/r, so hᵀPh = 4/100 and the gain is log(1 + 0.04/σ²) per bearing.
    sigma = 0.01
    r = LogDetReward(sigma=sigma, cov_xy=(1.0, 0.0, 4.0), bearing_interval_s=10.0)
    got = r.stage(np.zeros(2), 0.0, 0.0, 20.0, np.array([10.0, 0.0]), np.zeros(2))
    assert float(got.information) == pytest.approx(2.0 * np.log(1.0 + 0.04 / sigma**2))
    # The determinant itself: log det(J + hhᵀ/σ²) - log det(J).
    J = np.linalg.inv(np.diag([1.0, 4.0]))
    h = np.array([0.0, 1.0 / 10.0])
    direct = np.linalg.slogdet(J + np.outer(h, h) / sigma**2)[1] - np.linalg.slogdet(J)[1]
    assert float(got.information) == pytest.approx(2.0 * direct)


def test_logdet_closing_value_is_the_sum_of_its_bearings():
    r = LogDetReward(sigma=0.02, cov_xy=(2.0, 0.3, 1.0), bearing_interval_s=1.0)
    d, v, t, orbit, alpha = 30.0, 0.1, 500.0, 1.5, 45.0
    got = float(r.terminal(d, v, t, orbit, alpha))
    # Approach: range falls at v cos α per second from d (never below the orbit); a
    # bearing every second, at the middle of each second.
    c = 0.5 * 3.0 / 0.02**2
    tau = np.arange(t) + 0.5
    rng_km = np.maximum(orbit, d - v * np.cos(np.deg2rad(alpha)) * tau)
    expected = np.log1p(c / rng_km**2).sum()
    assert got == pytest.approx(expected, rel=2e-3)


def test_logdet_for_belief_takes_the_position_covariance():
    r = LogDetReward(sigma=0.01).for_belief(np.array([[3.0, 0.5], [0.5, 2.0]]), 0.2)
    assert (r.cov_xy, r.range_floor_km) == ((3.0, 0.5, 2.0), 0.2)
    with pytest.raises(ValueError, match="cov_xy must be positive definite"):
        LogDetReward(sigma=0.01, cov_xy=(1.0, 2.0, 1.0))


def test_the_mdp_plans_on_the_logdet_reward():
    # Observer abeam of a belief elongated along the line of sight (x): bearings
    # across it gain the most, so the plan must not head straight at the estimate.
    reward = LogDetReward(sigma=np.deg2rad(1.0), cov_xy=(25.0, 0.0, 1.0),
                          bearing_interval_s=10.0)
    p = dataclasses.replace(_problem(reward), reward=reward)
    mean = np.array([20.0, 0.0, 0.0, 0.0])
    cov = np.diag([25.0, 1.0, 1e-6, 1e-6])
    result = plan(mean, cov, np.zeros(2), 0.0, p, remaining_s=0.0,
                  rng=np.random.default_rng(0))
    values = result.root_values
    best = int(np.argmax(values))
    straight = int(np.flatnonzero(p.actions == 0.0)[0])
    # Every bearing gains log(1 + hᵀPh/σ²) > 0 nats, three legs of them (measured 7.40-
    # 7.44 nats); the best turn off the line of sight gains more than flying straight at
    # the estimate (by 0.025 nats on this seed, 0.019-0.027 on others): a reward that
    # returned nothing, with every value equal, passed the old test (argmax picked -60°).
    assert np.all(np.isfinite(values)) and np.all(values > 3.0)
    assert abs(p.actions[best]) > 0.0
    assert values[best] - values[straight] > 0.01


def test_scenario_reward_name_is_validated():
    data = {
        "name": "tiny", "duration_s": 100.0, "dt_s": 10.0,
        "target": {"motion": "static", "position_km": [10.0, 5.0]},
        "observer": {"position_km": [0.0, 0.0], "speed_km_s": 0.2},
        "reward": {"name": "nope"},
    }
    with pytest.raises(ScenarioError, match=r"reward\.name: unknown reward 'nope'"):
        parse_scenario(data)
    data["reward"] = {"name": "logdet"}
    assert parse_scenario(data).reward.name == "logdet"
