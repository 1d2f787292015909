"""Tests for the stage reward (19), (21)-(23) and the terminal reward (docs: design decisions).

Reference: for a straight relative path past a point (perpendicular distance d,
along-track coordinate s, θ(s) = atan(s/d), r² = d² + s²),

    ∫ |dθ| / r² = ∫ d / (d² + s²)² ds = F(s1) - F(s0),
    F(s) = atan(s/d) / (2 d²) + s / (2 d (d² + s²))

(substitute s = d tan φ: the integrand becomes cos²φ / d² dφ). Within a leg the relative
path is straight whenever the observer flies a straight leg and the target has constant
velocity, so this closed form is exact for every stage reward.
"""

from __future__ import annotations

import numpy as np
import pytest

from bearingsonly.reward import (
    RANGE_FLOOR_KM,
    RewardModel,
    accumulated_information,
    accumulated_threat_cost,
    closing_terminal_reward,
    information_rate_perpendicular,
    stage_reward,
    terminal_reward,
)
from bearingsonly.rewards import information as reward_module
from bearingsonly.rewards.information import leg_threat_cost, node_threat_cost
from bearingsonly.threats import ThreatField, potential
from bearingsonly.units import bearing

SIGMA = np.deg2rad(0.5)  # paper section 7
DEG_PER_RAD = 180.0 / np.pi


def closed_form(d: float, s0: float, s1: float) -> float:
    """∫_{s0}^{s1} d / (d² + s²)² ds (module docstring), rad km^-2."""

    def F(s: float) -> float:
        return np.arctan(s / d) / (2 * d * d) + s / (2 * d * (d * d + s * s))

    return F(s1) - F(s0)


def midpoint_error(d: float, s0: float, s1: float, S: int) -> float:
    """Leading (Euler-Maclaurin) relative error of the S-step midpoint rule for the
    integral of `closed_form`: -(h²/24) [g'(s1) - g'(s0)] / ∫g, g(s) = d / (d² + s²)²,
    g'(s) = -4 d s / (d² + s²)³, h = (s1 - s0) / S. The next term is O(h²/d²) relative
    to this one (and O(h²) when d ~ 1 km)."""

    def gp(s: float) -> float:
        return -4 * d * s / (d * d + s * s) ** 3

    h = (s1 - s0) / S
    return -(h * h / 24) * (gp(s1) - gp(s0)) / closed_form(d, s0, s1)


def east_leg(model: RewardModel, d: float, s0: float, length: float, speed: float = 0.1):
    """Observer at (s0, 0) flying east (course 0) for `length` km past a static target
    at (0, d)."""
    return stage_reward(model, [s0, 0.0], 0.0, speed, length / speed, [0.0, d], [0.0, 0.0])


# ------------------------------------------------------------------ information term


def test_perpendicular_flight_matches_closed_form():
    # Start abeam at range 10 km and fly 1 km perpendicular to the line of sight.
    # Leading quadrature error (midpoint rule for ∫ d/(d²+s²)² ds; Euler-Maclaurin with
    # g'(0) = 0, g'(L) ≈ -4L/d⁵ against ∫ ≈ L/d³):
    #   rel. error ≈ +(L / (S d))² / 6  = 4.1e-7 for L = 1, d = 10, S = 64
    # (O((L/d)²) corrections bring it to 3.98e-7, see `midpoint_error`): rtol 5e-7.
    m = RewardModel(sigma=SIGMA, angle_unit="rad", substeps=64)
    exact = closed_form(10.0, 0.0, 1.0) / SIGMA**2
    np.testing.assert_allclose(east_leg(m, 10.0, 0.0, 1.0).information, exact, rtol=5e-7)


def test_error_at_four_substeps_and_second_order_convergence():
    # Error at the default S = 4, predicted by the leading term (L/(S d))²/6 of the test
    # above for a 1 km leg starting abeam:
    #   * at 10 km: 1.04e-4 (O((L/d)²) corrections make it 1.018e-4, -2.3 %),
    #   * at 141 km (paper geometry, 10 s at 0.1 km/s): 5.24e-7.
    def rel_err(d, s0, length, S):
        m = RewardModel(sigma=SIGMA, angle_unit="rad", substeps=S)
        exact = closed_form(d, s0, s0 + length) / SIGMA**2
        return (east_leg(m, d, s0, length).information - exact) / exact

    for d in (10.0, 141.0):
        predicted = (1.0 / (4 * d)) ** 2 / 6
        # Higher-order terms are O((L/d)²) relative to the leading one: 5 % margin.
        np.testing.assert_allclose(rel_err(d, 0.0, 1.0, 4), predicted, rtol=0.05)
        # The full first Euler-Maclaurin term leaves only O((h/d)²) = 6e-4 relative.
        np.testing.assert_allclose(rel_err(d, 0.0, 1.0, 4), midpoint_error(d, 0, 1, 4), rtol=1e-3)
    # A 4 km leg passing 1 km from the target (s = -2 .. 2) at S = 4, a worst case far
    # closer than the planner's legs come: midpoints s = ±0.5, ±1.5 with h = 1 (hand)
    # give 2 (1/1.25² + 1/3.25²) = 1.469349 against atan(2) + 0.4 = 1.507149, i.e.
    # -2.508 %. Same numbers, different arithmetic (expanded r²): rtol 1e-10.
    hand = 2 * (1 / 1.25**2 + 1 / 3.25**2) / (np.arctan(2.0) + 0.4) - 1
    np.testing.assert_allclose(rel_err(1.0, -2.0, 4.0, 4), hand, rtol=1e-10)
    # Second order: halving the sub-step divides the error by ~4 once asymptotic, i.e.
    # once h <= d/4 (at h = 0.5 km the ratio is still 3.47); the O(h²) remainder of the
    # ratio is 0.6 % at h = 0.25 km: rtol 1 %. The errors themselves follow
    # `midpoint_error` to the same O(h²) (0.74 % at S = 16).
    S = np.array([16, 32, 64, 128])
    errs = np.array([rel_err(1.0, -2.0, 4.0, k) for k in S])
    np.testing.assert_allclose(errs[:-1] / errs[1:], 4.0, rtol=0.01)
    predicted = np.array([midpoint_error(1.0, -2.0, 2.0, k) for k in S])
    np.testing.assert_allclose(errs, predicted, rtol=0.01)


def test_small_perpendicular_step_equals_rate_times_dt():
    # Series of the closed form from s = 0: (1/r²)[x - (2/3) x³ + O(x⁵)], x = L/r, so one
    # small step equals v dt / r³ (the perpendicular rate) times (1 - (2/3) x²); the
    # quadrature adds its leading error + x² / (6 S²) (see the tests above). What is
    # left is O(x⁴) = 1e-12 relative for x = 1e-3.
    m = RewardModel(sigma=SIGMA)  # degrees
    r, v, dt = 100.0, 0.1, 1.0
    got = stage_reward(m, [0.0, 0.0], 0.0, v, dt, [0.0, r], [0.0, 0.0]).information
    rate = information_rate_perpendicular(m, [0.0, 0.0], [0.0, r], v)
    x, S = v * dt / r, m.substeps
    expected = rate * dt * (1 - 2 / 3 * x * x + x * x / (6 * S * S))
    np.testing.assert_allclose(got, expected, rtol=1e-11)


def test_radial_flight_gives_no_information():
    m = RewardModel(sigma=SIGMA)
    # Flying straight at a target due east: the relative vector keeps its direction,
    # ρ₀ × Δρ = 50 * (-sin 0) - 0 * (-1) = 0 exactly, so the information is exactly 0.
    r = stage_reward(m, [0.0, 0.0], 0.0, 0.1, 10.0, [50.0, 0.0], [0.0, 0.0])
    assert r.information == 0.0
    # Away from it (sin(π) = 1.2e-16) or towards a target due north (cos(π/2) = 6e-17):
    # |ρ₀ × Δρ| ≈ 50 * 1e-16 km², times 229 / 50⁴ gives ~2e-19; the perpendicular value
    # for these legs is 229 * 1 / 50³ = 1.8e-3, so the bound 1e-16 is 13 orders below.
    for course, target in ((np.pi, [50.0, 0.0]), (np.pi / 2, [0.0, 50.0])):
        r = stage_reward(m, [0.0, 0.0], course, 0.1, 10.0, target, [0.0, 0.0])
        assert abs(r.information) < 1e-16


def test_angle_unit_relation():
    # (1/σ_u²) ∫ |θ̇_u| / r² with θ_u = s θ_rad, σ_u = s σ_rad gives 1/s times the radian
    # value: info_rad = info_deg * (π/180) / (π/180)² = info_deg * 180/π.
    # Both use identical arithmetic except one coefficient: rtol 1e-13.
    threats = ThreatField(centres=[[0.0, 5.0]], d_lim=20.0, keepout=0.0)
    deg = RewardModel(sigma=SIGMA, angle_unit="deg", threats=threats)
    rad = RewardModel(sigma=SIGMA, angle_unit="rad", threats=threats)
    args = ([1.0, 2.0], 0.3, 0.1, 10.0, [30.0, 40.0], [0.01, -0.005])
    a, b = stage_reward(deg, *args), stage_reward(rad, *args)
    np.testing.assert_allclose(b.information, a.information * DEG_PER_RAD, rtol=1e-13)
    # The threat term has no angle in it.
    assert a.threat == b.threat and a.threat > 0


def test_degrees_give_the_paper_magnitudes():
    # Paper geometry: observer at the origin, target at (100, 100) km (r = 141.4 km),
    # σ = 0.5°, one 10 s step at 0.1 km/s across the line of sight. Hand computation in
    # degrees: (v dt / r) * (180/π) / (0.25 r²) = 1 * 57.2958 / (0.25 * 141.42³) = 8.1e-5;
    # the exact leg differs by -(2/3)(1/141)² = -3.3e-5, the quadrature by +5.2e-7.
    m = RewardModel(sigma=SIGMA)
    course = np.arctan2(1.0, -1.0)  # perpendicular to the line of sight (1, 1)
    r = stage_reward(m, [0.0, 0.0], course, 0.1, 10.0, [100.0, 100.0], [0.0, 0.0])
    hand = 1.0 / np.hypot(100, 100) * DEG_PER_RAD / (0.25 * np.hypot(100, 100) ** 2)
    np.testing.assert_allclose(r.information, hand, rtol=1e-4)  # (2/3)(1/141)² series term


def test_bearing_straddling_pi_equals_mirrored_case():
    # Target due south: the bearing (2) jumps from +π to -π during the leg; the mirrored
    # case due north has no wrap. Mirror symmetry y -> -y makes them equal; the
    # quadrature uses |ρ₀ × Δρ| and r² only, never a bearing, so they agree to rounding.
    m = RewardModel(sigma=SIGMA, angle_unit="rad")
    south = stage_reward(m, [-0.5, 0.0], 0.0, 0.1, 10.0, [0.0, -50.0], [0.0, 0.0])
    north = stage_reward(m, [-0.5, 0.0], 0.0, 0.1, 10.0, [0.0, 50.0], [0.0, 0.0])
    b0 = bearing([0.0, -50.0], [-0.5, 0.0])
    b1 = bearing([0.0, -50.0], [0.5, 0.0])
    assert b0 > 3.1 and b1 < -3.1  # the leg really straddles ±π
    np.testing.assert_allclose(south.information, north.information, rtol=1e-13)
    # And both equal the closed form: symmetric pass at 50 km, S = 4, leading error
    # (1/(4 * 50))² / 6 = 4.2e-6 (as for the abeam start: g' is odd about s = 0).
    exact = closed_form(50.0, -0.5, 0.5) / SIGMA**2
    np.testing.assert_allclose(south.information, exact, rtol=1e-5)
    # Flying west instead (course π) gives the same amount.
    west = stage_reward(m, [0.5, 0.0], np.pi, 0.1, 10.0, [0.0, -50.0], [0.0, 0.0])
    np.testing.assert_allclose(west.information, south.information, rtol=1e-12)


def test_only_relative_motion_matters():
    m = RewardModel(sigma=SIGMA)
    # Observer east at 0.1 km/s past a static target == static observer, target moving
    # west at 0.1 km/s: the relative displacement is the same (-1, 0) km in both, computed
    # with the same operations -> equal to rounding.
    a = stage_reward(m, [0.0, 0.0], 0.0, 0.1, 10.0, [3.0, 20.0], [0.0, 0.0])
    b = stage_reward(m, [0.0, 0.0], 0.0, 0.0, 10.0, [3.0, 20.0], [-0.1, 0.0])
    np.testing.assert_allclose(a.information, b.information, rtol=1e-14)
    # Target escorting the observer (same velocity): no relative motion, no information.
    c = stage_reward(m, [0.0, 0.0], 0.0, 0.1, 10.0, [3.0, 20.0], [0.1, 0.0])
    assert c.information == 0.0


def test_leg_over_the_target_is_finite():
    # The relative path passes 0.5 m from the target, closest at the first sub-step
    # midpoint (s = 0): r² = 2.5e-7 km² is floored at RANGE_FLOOR_KM² = 1e-6 (documented),
    # so the reward is large but finite. Hand value (rad): |ρ₀ × Δρ| = 5e-4 * 1 km²,
    # other midpoints at s = 0.25, 0.5, 0.75 (+ 2.5e-7 in r², 1e-6 relative of terms
    # that are 4e-10 of the total: below rounding):
    #   (5e-4 / 4) * (1/1e-6² + 1/0.25⁴ + 1/0.5⁴ + 1/0.75⁴) / σ².
    m = RewardModel(sigma=SIGMA, angle_unit="rad", substeps=4)
    r = stage_reward(m, [-0.125, 0.0], 0.0, 0.1, 10.0, [0.0, 5e-4], [0.0, 0.0])
    assert RANGE_FLOOR_KM == 1e-3
    hand = 5e-4 / 4 * (1e12 + 1 / 0.25**4 + 1 / 0.5**4 + 1 / 0.75**4) / SIGMA**2
    assert np.isfinite(r.information)
    np.testing.assert_allclose(r.information, hand, rtol=1e-12)
    # Exactly over the target the leg is radial: ρ₀ × Δρ = 0 and the information is 0
    # (decision, module notes: the instantaneous π jump of the bearing is not seen).
    r = stage_reward(m, [-0.125, 0.0], 0.0, 0.1, 10.0, [0.0, 0.0], [0.0, 0.0])
    assert r.information == 0.0


def test_kernel_equals_direct_midpoint_sum():
    # Two ways to the same number: the kernel (expanded r², blocks, in-place updates)
    # against the formula of the module notes written out directly, ρ_j = ρ₀ + f_j Δρ,
    # on random legs including passes within 0.1 km and legs at 150 km. The expanded
    # r² = a + 2 f b + f² c cancels when r² is small against its terms: relative
    # rounding ~ eps * max(|ρ₀|², |Δρ|²) / min r_j² per leg (bound: 8x that + 1e-14;
    # up to 1.4e-12 in this draw, ~3.9x eps * scale at worst).
    rng = np.random.default_rng(5)
    n, S = 400, 3
    rho0 = rng.uniform(-3.0, 3.0, (n, 2)) * rng.choice([1.0, 50.0], (n, 1))
    drho = rng.normal(0.0, 1.0, (n, 2))
    drho[:50] = -rho0[:50] * rng.uniform(0.5, 1.5, (50, 1)) + rng.normal(0, 0.05, (50, 2))
    f = (np.arange(S) + 0.5) / S
    rho = rho0[:, None, :] + f[:, None] * drho[:, None, :]
    r2 = np.maximum((rho**2).sum(-1), RANGE_FLOOR_KM**2)
    cross = np.abs(rho0[:, 0] * drho[:, 1] - rho0[:, 1] * drho[:, 0])
    direct = 2.5 * cross * (1.0 / r2**2).mean(-1)
    got = reward_module._information_kernel(2.5, S, RANGE_FLOOR_KM**2, *rho0.T, *drho.T)
    assert np.min(np.sqrt(r2)) < 0.1  # the draw really contains close passes
    scale = np.maximum((rho0**2).sum(-1), (drho**2).sum(-1)) / r2.min(-1)
    bound = 8 * np.finfo(float).eps * scale + 1e-14
    assert np.all(np.abs(got - direct) <= bound * direct)


def test_blocks_equal_one_pass(monkeypatch):
    # The kernel works in blocks of leading-axis rows; with a tiny block (3 rows of
    # A * N = 12, and a last, partial block) the planner layout (P, 1, 1, 2) observers
    # against (1, 1, N, 2) targets must give the same numbers as one block. Identical
    # elementwise arithmetic: rtol 0.
    rng = np.random.default_rng(8)
    threats = ThreatField(centres=[[5.0, 5.0]], d_lim=20.0, keepout=0.0)
    m = RewardModel(sigma=SIGMA, substeps=2, threats=threats)
    P, A, N = 10, 3, 4
    obs = rng.uniform(-5, 5, (P, 1, 1, 2))
    course = rng.uniform(-np.pi, np.pi, (P, A, 1))
    tgt = rng.uniform(10, 20, (1, 1, N, 2))
    tv = rng.normal(0, 0.01, (1, 1, N, 2))
    one = stage_reward(m, obs, course, 0.1, 10.0, tgt, tv)
    monkeypatch.setattr(reward_module, "_BLOCK_ELEMENTS", 3 * A * N)
    blocks = stage_reward(m, obs, course, 0.1, 10.0, tgt, tv)
    assert blocks.information.shape == (P, A, N)
    np.testing.assert_allclose(blocks.information, one.information, rtol=0)
    # A block smaller than one row falls back to one row per block.
    monkeypatch.setattr(reward_module, "_BLOCK_ELEMENTS", 1)
    rows = stage_reward(m, obs, course, 0.1, 10.0, tgt, tv)
    np.testing.assert_allclose(rows.information, one.information, rtol=0)


# ------------------------------------------------------------------------ threat term


def test_threat_term_matches_closed_form():
    # Straight leg y = 0 from s = -2 to 2 km past a threat at (0, 3), inside d_lim:
    # ε ∫ V dτ = (ε / v) ∫ ds / sqrt(9 + s²) = (ε / v) [asinh(2/3) - asinh(-2/3)].
    threats = ThreatField(centres=[[0.0, 3.0]], d_lim=20.0, keepout=0.0)
    exact = 0.001 / 0.1 * 2 * np.arcsinh(2.0 / 3.0)

    def threat(S):
        m = RewardModel(sigma=SIGMA, substeps=S, threats=threats)
        return stage_reward(m, [-2.0, 0.0], 0.0, 0.1, 40.0, [0.0, 100.0], [0.0, 0.0]).threat

    # Midpoint rule: second order; measured +2.9e-3 at S = 4, 1.1e-5 at S = 64.
    np.testing.assert_allclose(threat(64), exact, rtol=2e-5)
    errs = np.array([threat(S) - exact for S in (8, 16, 32, 64)])
    np.testing.assert_allclose(errs[:-1] / errs[1:], 4.0, rtol=0.05)


def test_threat_term_far_from_threat_is_eps_v_dt():
    # A 0.1 km leg 15 km from the threat: V varies by < 1 % along it, so ε ∫ V dτ equals
    # ε V(mid) dt to O((0.1/15)²) relative (midpoint rule, V'' ~ V / d²).
    threats = ThreatField(centres=[[0.0, 15.0]], d_lim=20.0, keepout=0.0)
    m = RewardModel(sigma=SIGMA, epsilon=0.001, threats=threats)
    r = stage_reward(m, [-0.05, 0.0], 0.0, 0.1, 1.0, [50.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(r.threat, 0.001 * (1 / 15.0) * 1.0, rtol=1e-4)
    # The stage reward (23) is the information minus the threat: the leg is radial to
    # the target (no bearing change, no information), so it is -ε V dt.
    assert r.information == 0.0
    np.testing.assert_allclose(r.total, -0.001 / 15.0, rtol=1e-4)
    # Beyond d_lim the threat costs nothing.
    r = stage_reward(m, [0.0, -10.0], 0.0, 0.1, 10.0, [50.0, 0.0], [0.0, 0.0])
    assert r.threat == 0.0
    np.testing.assert_allclose(r.total, r.information, rtol=0)


def test_threat_term_equals_midpoint_sum_of_potential():
    # Two ways to the same number: the reward's threat kernel (compiled, leg by
    # leg) against ε Σ_j V(p_j) dt / S with the public potential (20)-(22) of
    # bearingsonly.threats. Three threats with different cut-offs (some midpoints
    # inside, some beyond) and one midpoint exactly on a centre (the floor). Same
    # formula, different summation order: rtol 1e-13.
    centres = np.array([[0.0, 0.0], [3.0, 1.0], [-2.0, 4.0]])
    d_lim = np.array([8.0, 2.0, 3.5])
    threats = ThreatField(centres=centres, d_lim=d_lim, keepout=0.0)
    m = RewardModel(sigma=SIGMA, epsilon=0.002, substeps=3, threats=threats)
    rng = np.random.default_rng(3)
    start = np.concatenate([[[-1.0 / 6.0, 0.0]], rng.uniform(-9, 9, (40, 2))])
    course = np.concatenate([[0.0], rng.uniform(-np.pi, np.pi, 40)])
    v, dt = 0.1, 10.0  # 1 km legs; the first has its first midpoint (f = 1/6) at (0, 0)
    got = stage_reward(m, start, course, v, dt, [50.0, 0.0], [0.0, 0.0]).threat
    f = (np.arange(3) + 0.5) / 3
    heading = np.stack([np.cos(course), np.sin(course)], axis=-1)
    mids = start[:, None, :] + f[:, None] * (v * dt) * heading[:, None, :]
    V = potential(mids, threats)
    assert V[0, 0] >= 1e3  # the floor is hit
    d = np.linalg.norm(mids[..., None, :] - centres, axis=-1)  # (41, 3, L)
    assert np.all(np.any(d <= d_lim, axis=(0, 1)) & np.any(d > d_lim, axis=(0, 1)))
    np.testing.assert_allclose(got, 0.002 * V.sum(-1) * dt / 3, rtol=1e-13)


def _five_random_threats(rng: np.random.Generator) -> tuple[ThreatField, RewardModel]:
    """5 threats in ±10 km with cut-offs of 1–12 km, and a reward (ε = 0.003, S = 3) of them."""
    threats = ThreatField(centres=rng.uniform(-10, 10, (5, 2)), d_lim=rng.uniform(1, 12, 5),
                          keepout=0.0)
    return threats, RewardModel(sigma=SIGMA, epsilon=0.003, substeps=3, threats=threats)


def test_threat_kernel_has_the_bits_of_the_array_form():
    # The compiled threat term against the same midpoint sum written with numpy
    # arrays (sub-steps outer, threats inner, one operation at a time), the form it
    # replaced: equal bit for bit, since numba fuses no multiply-add without fastmath.
    # Random legs around 5 threats, some midpoints inside a cut-off and some beyond.
    rng = np.random.default_rng(7)
    threats, m = _five_random_threats(rng)
    start = rng.uniform(-15, 15, (300, 2))
    course = rng.uniform(-np.pi, np.pi, 300)
    got = leg_threat_cost(m, start, course, 0.1, 10.0)
    dp = np.stack([1.0 * np.cos(course), 1.0 * np.sin(course)], axis=-1)
    total = np.zeros(300)
    for j in range(3):
        f = (j + 0.5) / 3
        mx, my = start[:, 0] + f * dp[:, 0], start[:, 1] + f * dp[:, 1]
        for (cx, cy), lim in zip(threats.centres, threats.d_lim, strict=True):
            d2 = (mx - cx) * (mx - cx) + (my - cy) * (my - cy)
            v = 1.0 / np.sqrt(np.maximum(d2, 1e-6))
            total = np.where(d2 <= lim * lim, total + v, total)
    expected = total * (0.003 * 10.0 / 3)
    assert 0 < np.count_nonzero(expected) < 300
    np.testing.assert_array_equal(got, expected)


def test_node_threat_cost_has_the_bits_of_leg_threat_cost():
    # The planner's per-node form (one start, A legs, far threats skipped) against
    # leg_threat_cost on the broadcast starts: equal bit for bit. Nodes near, across
    # and beyond the cut-offs of 5 threats (some nodes feel none, some all).
    rng = np.random.default_rng(8)
    threats, m = _five_random_threats(rng)
    start = rng.uniform(-30, 30, (400, 2))
    course = rng.uniform(-np.pi, np.pi, (400, 1)) + np.linspace(-1.0, 1.0, 7)
    got = node_threat_cost(m, start, course, 0.1, 10.0)
    expected = leg_threat_cost(m, start[:, None, :], course, 0.1, 10.0)
    assert got.shape == (400, 7)
    assert 0 < np.count_nonzero(expected.any(axis=1)) < 400
    np.testing.assert_array_equal(got, expected)
    # ε = 0, or no threat at all: exactly zero.
    off = RewardModel(sigma=SIGMA, epsilon=0.0, threats=threats)
    np.testing.assert_array_equal(node_threat_cost(off, start, course, 0.1, 10.0), 0.0)
    empty = ThreatField(centres=np.zeros((0, 2)), d_lim=np.zeros(0), keepout=np.zeros(0))
    none = RewardModel(sigma=SIGMA, epsilon=0.003, threats=empty)
    np.testing.assert_array_equal(node_threat_cost(none, start, course, 0.1, 10.0), 0.0)


@pytest.mark.parametrize("substeps", [1, 3])
def test_node_threat_cost_skips_no_threat_that_counts(substeps):
    # The skipped threats are those out of reach of every sub-step of every leg. Nodes
    # on the ring where the last sub-step point (at (1 - 1/(2S)) of the leg) lands just
    # inside or just outside the cut-off, flying straight at the threat: a reach
    # shorter than d_lim + (1 - 1/(2S)) step would skip the ones inside.
    c, d_lim, step = np.array([3.0, -2.0]), 5.0, 1.0
    threats = ThreatField(centres=[c], d_lim=[d_lim], keepout=0.0)
    m = RewardModel(sigma=SIGMA, epsilon=0.003, substeps=substeps, threats=threats)
    last = 1.0 - 0.5 / substeps
    angle = np.linspace(0.0, 2 * np.pi, 40, endpoint=False)
    u = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    gaps = np.array([-1e-9, -1e-12, 0.0, 1e-12, 1e-9])
    start = (c + (d_lim + last * step + gaps[:, None, None]) * u).reshape(-1, 2)
    course = np.arctan2(c[1] - start[:, 1], c[0] - start[:, 0])[:, None]
    got = node_threat_cost(m, start, course, 0.1, step / 0.1)
    expected = leg_threat_cost(m, start[:, None, :], course, 0.1, step / 0.1)
    assert 0 < np.count_nonzero(expected) < expected.size
    np.testing.assert_array_equal(got, expected)


def test_node_threat_cost_at_tiny_steps_far_from_the_origin():
    # Round-off of the sub-step points scales with the coordinates: a leg of 2e-14 km
    # at 6000 km from the origin, its node one ulp beyond a threat's cut-off, whose
    # point rounds onto the cut-off (found by review: a margin relative to the step
    # skipped this threat).
    threats = ThreatField(centres=[[-6000.0, 0.0], [0.0, 5.0]], d_lim=[6000.0, 20.0],
                          keepout=0.0)
    m = RewardModel(sigma=SIGMA, epsilon=0.003, substeps=1, threats=threats)
    start = np.array([[np.spacing(6000.0) / 2 + 5e-15, 0.0]])
    course = np.array([[np.pi]])
    expected = leg_threat_cost(m, start[:, None, :], course, 0.1, 2e-13)
    assert expected[0, 0] > 0
    np.testing.assert_array_equal(node_threat_cost(m, start, course, 0.1, 2e-13), expected)
    # An infinite scale (ε dt / S overflows): NaN where no threat is felt, as before.
    huge = RewardModel(sigma=SIGMA, epsilon=1e300, threats=threats)
    far = np.array([[5000.0, 5000.0]])
    np.testing.assert_array_equal(node_threat_cost(huge, far, course, 1e-12, 1e10),
                                  leg_threat_cost(huge, far[:, None, :], course, 1e-12, 1e10))


# --------------------------------------------------------------------- broadcasting


def test_broadcasting_equals_per_element_loop():
    rng = np.random.default_rng(11)
    threats = ThreatField(centres=[[5.0, 5.0], [20.0, -3.0]], d_lim=[20.0, 10.0], keepout=0.0)
    m = RewardModel(sigma=SIGMA, threats=threats)
    B, N = 5, 6
    obs = rng.uniform(-5, 15, (B, 1, 2))
    course = rng.uniform(-np.pi, np.pi, (B, 1))
    tgt = rng.uniform(30, 60, (1, N, 2))
    tv = rng.normal(0, 0.01, (1, N, 2))
    r = stage_reward(m, obs, course, 0.1, 10.0, tgt, tv)
    assert r.information.shape == (B, N)
    assert r.threat.shape == (B, 1)
    assert r.total.shape == (B, N)
    for b in range(B):
        for n in range(N):
            e = stage_reward(m, obs[b, 0], course[b, 0], 0.1, 10.0, tgt[0, n], tv[0, n])
            assert np.shape(e.information) == ()
            # Same elementwise operations: equal to rounding.
            np.testing.assert_allclose(r.information[b, n], e.information, rtol=1e-13)
            np.testing.assert_allclose(r.threat[b, 0], e.threat, rtol=1e-13)
    assert np.all(r.threat > 0)  # the draw really exercises the threat term


# ------------------------------------------------------------------- terminal reward


def test_information_rate_perpendicular_formula():
    # Hand formula in degrees: (v / r) * (180/π) / (σ_deg² r²), σ_deg = 0.5.
    m = RewardModel(sigma=SIGMA)
    r, v = 40.0, 0.1
    rate = information_rate_perpendicular(m, [1.0, 2.0], [1.0 + 24.0, 2.0 + 32.0], v)
    np.testing.assert_allclose(rate, v / r * DEG_PER_RAD / (0.25 * r * r), rtol=1e-13)


def test_terminal_reward_scaling():
    m = RewardModel(sigma=SIGMA)
    obs = np.zeros(2)
    # Range r and 2r along the same line: J_N ratio 2³ = 8 (v / (σ² r³) T).
    j1 = terminal_reward(m, obs, [30.0, 40.0], 0.1, 600.0)
    j2 = terminal_reward(m, obs, [60.0, 80.0], 0.1, 600.0)
    np.testing.assert_allclose(j1 / j2, 8.0, rtol=1e-13)
    # Linear in the remaining time, zero with none left; broadcasts over times.
    jt = terminal_reward(m, obs, [30.0, 40.0], 0.1, np.array([0.0, 600.0, 1200.0]))
    np.testing.assert_allclose(jt, [0.0, j1, 2 * j1], rtol=1e-13)
    # Equals the perpendicular rate times the remaining time (its definition).
    rate = information_rate_perpendicular(m, obs, [30.0, 40.0], 0.1)
    np.testing.assert_allclose(j1, rate * 600.0, rtol=1e-15)


# ------------------------------------------------------------- along trajectories


def test_accumulated_information_matches_stage_rewards():
    # Two ways to the same number: a straight observer path and a constant-velocity
    # target sampled at the step times, integrated per step, equals the stage reward of
    # each step (same relative path, same quadrature) to rounding.
    threats = ThreatField(centres=[[2.0, 3.0]], d_lim=20.0, keepout=0.0)
    m = RewardModel(sigma=SIGMA, threats=threats)
    K, dt, v, a = 12, 10.0, 0.1, 0.4
    k = np.arange(K + 1)[:, None]
    obs_path = np.array([0.0, 0.0]) + k * v * dt * np.array([np.cos(a), np.sin(a)])
    tv = np.array([-0.01, 0.002])
    tgt_path = np.array([40.0, 30.0]) + k * dt * tv
    info = accumulated_information(m, obs_path, tgt_path)
    cost = accumulated_threat_cost(m, obs_path, dt)
    assert info.shape == cost.shape == (K,)
    ref = stage_reward(m, obs_path[:-1], a, v, dt, tgt_path[:-1], tv)
    np.testing.assert_allclose(info, ref.information, rtol=1e-12)
    np.testing.assert_allclose(cost, ref.threat, rtol=1e-12)
    # Leading batch axes broadcast: (2, K+1, 2) observer paths against one target path.
    both = accumulated_information(m, np.stack([obs_path, obs_path[::-1]]), tgt_path)
    assert both.shape == (2, K)
    np.testing.assert_allclose(both[0], info, rtol=0)


def test_accumulated_information_static_target_closed_form():
    # Observer flying east past a static target at (0, 20): the 12 steps of 4 sub-steps
    # are one composite midpoint rule with h = 0.25 km over s = -6 .. 6, so the sum over
    # steps exceeds the closed form by `midpoint_error` = +2.129e-5 (Euler-Maclaurin;
    # the next term is O((h/d)²) = 1.6e-4 of it): rtol 1e-3 on the error.
    m = RewardModel(sigma=SIGMA, angle_unit="rad")
    s = np.linspace(-6.0, 6.0, 13)
    obs_path = np.stack([s, np.zeros_like(s)], axis=-1)
    info = accumulated_information(m, obs_path, np.array([[0.0, 20.0]]))
    exact = closed_form(20.0, -6.0, 6.0) / SIGMA**2
    np.testing.assert_allclose(info.sum() / exact - 1, midpoint_error(20.0, -6, 6, 48), rtol=1e-3)


# ---------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": SIGMA, "epsilon": -1.0}, "epsilon"),
        ({"sigma": SIGMA, "angle_unit": "grad"}, "angle_unit"),
        ({"sigma": SIGMA, "substeps": 0}, "substeps"),
        ({"sigma": SIGMA, "substeps": 2.5}, "substeps"),
    ],
)
def test_reward_model_rejects_bad_config(kwargs, field):
    with pytest.raises(ValueError, match=field):
        RewardModel(**kwargs)


def test_reward_model_defaults():
    m = RewardModel(sigma=SIGMA)
    assert m.angle_unit == "deg" and m.epsilon == 0.001 and m.substeps == 4
    assert m.threats == ThreatField.empty()
    assert "deg" in m.unit_system and "km" in m.unit_system
    # ∫|dθ| in rad becomes degrees times 180/π, then divides by σ_deg² = 0.25 deg²:
    # coefficient (180/π) / 0.25 = 229.18 per rad km^-2 (hand).
    np.testing.assert_allclose(m.information_coefficient, DEG_PER_RAD / 0.25, rtol=1e-13)


def _flown_closing_information(d: float, T: float, v: float, rf: float, alpha: float,
                               dt: float = 1e-3) -> float:
    """∫|dθ|/r² of the flight the closing value describes, flown in the plane.

    A static target at the origin, the observer ``d`` km east of it, heading ``alpha``
    off the line of sight toward the target (the heading recomputed at every step's
    midpoint, positions in Cartesian coordinates) until the range falls to ``rf``
    (the crossing interpolated), then on the orbit of radius ``rf``, where the bearing
    turns at ``v / rf`` for the time left. The bearing change of each step comes from
    the positions (``atan2``), not from a formula for its rate.
    """
    import math

    x, y, t, total = max(d, rf), 0.0, 0.0, 0.0
    while t < T:
        r = math.hypot(x, y)
        if r <= rf:
            break
        h = min(dt, T - t)

        def heading(px: float, py: float) -> float:
            return math.atan2(-py, -px) + alpha  # toward the target, alpha off

        hm = heading(x + 0.5 * h * v * math.cos(heading(x, y)),
                     y + 0.5 * h * v * math.sin(heading(x, y)))
        nx, ny = x + h * v * math.cos(hm), y + h * v * math.sin(hm)
        rn = math.hypot(nx, ny)
        dtheta = abs(math.remainder(math.atan2(ny, nx) - math.atan2(y, x), 2 * math.pi))
        if rn < rf:  # arrive inside this step: keep the part down to rf
            share = (r - rf) / (r - rn)
            total += share * dtheta / (0.5 * (r + rf)) ** 2
            t += share * h
            break
        total += dtheta / (0.5 * (r + rn)) ** 2
        x, y, t = nx, ny, t + h
    return total + max(T - t, 0.0) * v / rf**3


@pytest.mark.parametrize(("d", "T"), [(10.0, 30.0), (10.0, 5000.0), (0.5, 100.0)])
def test_closing_terminal_value_is_the_information_of_the_flight_it_describes(d, T):
    # The default planner's terminal value J_N (closing_terminal_reward) against the
    # flight itself, integrated in the plane: approach only (30 s), approach then orbit
    # (5000 s: the orbit term dominates) and a start inside the orbit (d < r_f counts
    # as r_f: the orbit alone, v T / r_f³). It had been compared only with its compiled
    # twin, which shares its formula. Midpoint steps of 1 ms: the error is ~1e-8.
    model = RewardModel(sigma=np.deg2rad(0.5), angle_unit="rad")
    v, rf, alpha = 0.1, 1.0, np.deg2rad(45.0)
    expected = model.information_coefficient * _flown_closing_information(d, T, v, rf, alpha)
    got = float(closing_terminal_reward(model, d, v, T, rf, 45.0))
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    if d < rf:
        np.testing.assert_allclose(got, model.information_coefficient * v * T / rf**3,
                                   rtol=1e-12)
