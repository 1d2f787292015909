"""Tests of bearingsonly.metrics on hand-computed cases.

Every expected value is worked out in the comment beside it; tolerances are 1e-12
relative (a few float64 roundings) unless the value is exact.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bearingsonly.metrics import (
    accumulated_information,
    axis_rmse,
    keepout_violations,
    leg_threat_distance,
    nees_band,
    nees_mean,
    plan_time_ms_median,
    position_rmse,
    rms_bound,
    squared_position_error,
)
from bearingsonly.threats import ThreatField

RTOL = 1e-12


def _two_runs() -> tuple[np.ndarray, np.ndarray]:
    """Truth at the origin; run 0 errs by (3, 4) km at step 1, run 1 by (0, 0) everywhere."""
    truth = np.zeros((2, 2, 4))  # (runs, K+1 = 2 steps, state)
    estimate = np.zeros((2, 2, 4))
    estimate[0, 1, :2] = [3.0, 4.0]
    estimate[:, :, 2:] = 99.0  # velocity errors must not enter the position RMSE
    return truth, estimate


def test_squared_position_error_uses_only_the_position():
    truth, estimate = _two_runs()
    # 3² + 4² = 25 at run 0, step 1; zero elsewhere despite the velocity offsets.
    np.testing.assert_array_equal(
        squared_position_error(truth, estimate), [[0.0, 25.0], [0.0, 0.0]]
    )


def test_position_rmse_is_eq_33():
    truth, estimate = _two_runs()
    # (33): sqrt((25 + 0) / 2) at step 1, 0 at step 0.
    np.testing.assert_allclose(position_rmse(truth, estimate), [0.0, np.sqrt(12.5)], rtol=RTOL)


def test_axis_rmse_per_axis():
    truth, estimate = _two_runs()
    # x: sqrt((9 + 0)/2) = sqrt(4.5); y: sqrt((16 + 0)/2) = sqrt(8), at step 1.
    out = axis_rmse(truth, estimate)
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out[1], [np.sqrt(4.5), np.sqrt(8.0)], rtol=RTOL)
    np.testing.assert_array_equal(out[0], [0.0, 0.0])
    # axis=-2 names the same run axis (counted without the state axis).
    np.testing.assert_array_equal(axis_rmse(truth, estimate, axis=-2), out)


def test_rmse_leading_case_axis_passes_through():
    truth, estimate = _two_runs()
    stacked_t = np.stack([truth, truth])  # (case, run, step, state)
    stacked_e = np.stack([estimate, truth])  # case 1 has no error
    out = position_rmse(stacked_t, stacked_e, axis=1)
    np.testing.assert_array_equal(out[0], position_rmse(truth, estimate))
    np.testing.assert_array_equal(out[1], [0.0, 0.0])


def test_rms_bound():
    # sqrt((3² + 4²) / 2) = sqrt(12.5): the bound on the RMSE of two runs with bounds 3, 4.
    np.testing.assert_allclose(rms_bound(np.array([[3.0], [4.0]])), [np.sqrt(12.5)], rtol=RTOL)


def test_nees_band_one_step_is_the_chi2_quantiles():
    # R = 100 runs of n = 4 states: 100 × mean NEES ~ χ²(400); its 2.5 % and 97.5 %
    # quantiles are 346.48 and 457.31 (scipy.stats.chi2.ppf), so the band is /100.
    lo, hi = nees_band(100, 4)
    assert lo == pytest.approx(3.4648, abs=1e-4)
    assert hi == pytest.approx(4.5731, abs=1e-4)


def test_nees_band_over_steps_holds_jointly():
    # K independent steps of a consistent filter: P(inside at all K) = (1 - 0.05/K)^K
    # exactly for the Bonferroni band (0.9512 for K = 61), against 0.95^61 = 0.044 for
    # the pointwise one. 4000 simulated windows: binomial standard error <= 0.0034.
    rng = np.random.default_rng(1)
    K, R, n, windows = 61, 100, 4, 4000
    nees = rng.chisquare(R * n, size=(windows, K)) / R
    for steps, expected in ((K, (1 - 0.05 / K) ** K), (1, 0.95**K)):
        lo, hi = nees_band(R, n, steps=steps)
        inside = ((nees > lo) & (nees < hi)).all(axis=1).mean()
        assert inside == pytest.approx(expected, abs=4 * 0.0034)
    wider = [nees_band(R, n, steps=k) for k in (1, 10, 61)]
    assert all(a[0] > b[0] and a[1] < b[1] for a, b in itertools.pairwise(wider))
    with pytest.raises(ValueError, match="steps must be >= 1"):
        nees_band(R, n, steps=0)


def test_nees_mean_ignores_nan():
    # (1 + 2 + 3) / 3 = 2 (NaN skipped); no finite value -> NaN.
    assert nees_mean([1.0, 2.0, np.nan, 3.0]) == 2.0
    assert np.isnan(nees_mean([np.nan]))
    assert np.isnan(nees_mean([]))


def test_accumulated_information_skips_the_nan_of_step_0():
    # nan (step 0, no leg) + 1 + 2 = 3 per run.
    info = np.array([[np.nan, 1.0, 2.0], [np.nan, 0.5, 0.25]])
    np.testing.assert_array_equal(accumulated_information(info), [3.0, 0.75])


def test_leg_threat_distance_uses_the_closest_point_of_the_leg():
    field = ThreatField(centres=[[0.0, 1.0]], d_lim=20.0, keepout=0.0)
    # Leg (-1, 0) -> (1, 0): end points are sqrt(2) from (0, 1), the midpoint only 1.
    legs = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    d = leg_threat_distance(legs, field)
    # Second leg (1, 0) -> (1, 3): closest point (1, 1), distance 1 as well.
    np.testing.assert_allclose(d, [1.0, 1.0], rtol=RTOL)
    # Keep-out radii do not change the distance to the centre.
    padded = ThreatField(centres=[[0.0, 1.0]], d_lim=20.0, keepout=0.5)
    np.testing.assert_allclose(leg_threat_distance(legs, padded), d, rtol=RTOL)


def test_leg_threat_distance_without_threats_is_inf():
    d = leg_threat_distance(np.zeros((3, 4, 2)), ThreatField.empty())
    assert d.shape == (3, 3)
    assert np.all(np.isinf(d))


@pytest.mark.parametrize(
    ("keepout", "expected"),
    [
        # Radius 1.2: both end points (sqrt(2) ≈ 1.414 away) are outside, the midpoint
        # (1 away) is inside, so the leg violates although no step position does.
        (1.2, [True, False]),
        # Radius exactly 1: the leg is tangent; the disc is open, so no violation.
        (1.0, [False, False]),
        # Radius 0 imposes nothing.
        (0.0, [False, False]),
    ],
)
def test_keepout_violations_look_at_whole_legs(keepout, expected):
    field = ThreatField(centres=[[0.0, 1.0]], d_lim=20.0, keepout=keepout)
    # Second leg (1, 0) -> (3, 0): closest point (1, 0), sqrt(2) away: outside all radii.
    legs = np.array([[-1.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    np.testing.assert_array_equal(keepout_violations(legs, field), expected)


def test_keepout_violations_batch_and_empty_field():
    field = ThreatField(centres=[[0.0, 1.0]], d_lim=20.0, keepout=1.2)
    legs = np.array([[-1.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    batch = np.stack([legs, legs + np.array([0.0, -5.0])])  # the second run stays 6 km away
    out = keepout_violations(batch, field)
    np.testing.assert_array_equal(out, [[True, False], [False, False]])
    assert not keepout_violations(batch, ThreatField.empty()).any()


def test_plan_time_median_in_ms():
    # median(1 ms, 3 ms) = 2 ms; NaN padding is not a planning call.
    assert plan_time_ms_median([[0.001, np.nan], [0.003, np.nan]]) == pytest.approx(2.0, rel=RTOL)
    assert np.isnan(plan_time_ms_median([np.nan, np.nan]))
