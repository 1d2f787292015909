"""CKF (9)–(18), plus the conformance suite every registered filter must pass.

The conformance tests (translation invariance, bearings straddling ±π, SPD
covariances over 10,000 noisy runs, batched == per-run, bad input) run over every
name in ``FILTERS`` (one interface per concept). Cross-checks against FilterPy and Stone Soup live
in ``test_crosscheck.py``.
"""

import numpy as np
import pytest
from scipy.stats import chi2

from bearingsonly.bounds import pcrlb, position_bound
from bearingsonly.filters import FILTERS, CubatureKalmanFilter, make_filter
from bearingsonly.filters.gaussian import LinearGaussianFilter, check_bearings
from bearingsonly.models import BearingSensor, ConstantVelocity, StaticTarget, observer_step
from bearingsonly.units import wrap_angle

DT = 10.0
SIGMA = np.deg2rad(0.5)
# The conformance below uses the Gaussian filters' own (mean, cov) API; the
# Gaussian-sum and particle filters have theirs (test_gsckf.py, test_pf.py, and
# test_filter_interface.py over all five).
NAMES = sorted(n for n, cls in FILTERS.items() if issubclass(cls, LinearGaussianFilter))


def two_leg_scene(K, x0, q, *, runs, rng, turn_deg=120.0, speed=0.1):
    """Truth ``(runs, K+1, 4)``, observer ``(K+1, 2)`` and bearings ``(runs, K+1)``.

    The observer starts at the origin, flies east for K/2 steps, then turns to
    ``turn_deg`` (course, counter-clockwise from east).
    """
    motion = ConstantVelocity(DT, q)
    sensor = BearingSensor(SIGMA)
    truth = np.empty((runs, K + 1, 4))
    truth[:, 0] = x0
    for k in range(K):
        truth[:, k + 1] = motion.propagate(truth[:, k], rng=rng)
    obs = np.zeros((K + 1, 2))
    for k in range(K):
        course = 0.0 if k < K // 2 else np.deg2rad(turn_deg)
        obs[k + 1] = observer_step(obs[k], course, speed, DT)
    z = sensor.measure(truth, obs, rng=rng)
    return motion, sensor, truth, obs, z


def run_filter(f, mean, cov, z, obs):
    """Predict + update over steps 1..K; returns means (..., K, n), covs (..., K, n, n)."""
    means, covs = [], []
    for k in range(1, z.shape[-1]):
        mean, cov = f.predict(mean, cov)
        mean, cov = f.update(mean, cov, z[..., k], obs[..., k, :])
        means.append(mean)
        covs.append(cov)
    return np.stack(means, axis=-2), np.stack(covs, axis=-3)


# --- CKF-specific -------------------------------------------------------------


def paper_ckf_update(mean, cov, z, obs, R):
    """Literal eqs. (10)–(18) for one belief, a Python loop over the 2n points.

    Written independently of the package: plain average (13) and the
    non-centred moments (14)–(15), valid away from ±π (no wrapping needed).
    """
    n = mean.size
    S = np.linalg.cholesky(cov)  # (10)
    xi = np.sqrt(n) * np.concatenate([np.eye(n), -np.eye(n)])
    X = [mean + S @ p for p in xi]  # (11)
    Z = [np.arctan2(x[0] - obs[0], x[1] - obs[1]) for x in X]  # (12), eq. (2)
    m = 2 * n
    zhat = sum(Z) / m  # (13)
    Pzz = sum(zi * zi for zi in Z) / m - zhat * zhat + R  # (14)
    Pxz = sum(x * zi for x, zi in zip(X, Z, strict=True)) / m - mean * zhat  # (15)
    W = Pxz / Pzz  # (16)
    return mean + W * (z - zhat), cov - Pzz * np.outer(W, W)  # (17), (18)


def test_ckf_update_equals_the_papers_equations():
    # Provenance: the paper's (10)–(18) transcribed literally (above). The
    # non-centred (14)–(15) lose ~log10(z²/Pzz) ≈ 3 digits to cancellation, so
    # rtol 1e-10 rather than round-off.
    rng = np.random.default_rng(11)
    f = CubatureKalmanFilter(ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA))
    for _ in range(20):
        mean = np.array([30.0, 40.0, -0.01, 0.005]) + rng.normal(size=4) * [3, 3, 0.003, 0.003]
        A = rng.normal(size=(4, 4)) * [[2.0], [2.0], [0.002], [0.002]]
        cov = A @ A.T + np.diag([0.1, 0.1, 1e-7, 1e-7])
        obs = rng.uniform(-5, 5, 2)
        z = np.arctan2(*(mean[:2] - obs)) + rng.normal() * 0.02
        m_ours, c_ours = f.update(mean, cov, z, obs)
        m_ref, c_ref = paper_ckf_update(mean, cov, z, obs, SIGMA**2)
        np.testing.assert_allclose(m_ours, m_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(c_ours, c_ref, rtol=1e-10, atol=1e-10 * np.abs(cov).max())


def test_ckf_predict_is_the_linear_time_update():
    # Eq. (9) with the documented matrices, hand-built: F x, F P Fᵀ + Q.
    # rtol 1e-14: a few roundings in different order.
    motion = ConstantVelocity(DT, 1e-6)
    f = CubatureKalmanFilter(motion, BearingSensor(SIGMA))
    rng = np.random.default_rng(12)
    mean = rng.normal(size=(3, 4))
    A = rng.normal(size=(3, 4, 4))
    cov = A @ np.swapaxes(A, -1, -2)
    F = np.eye(4) + DT * np.eye(4, k=2)
    m_p, c_p = f.predict(mean, cov)
    np.testing.assert_allclose(m_p, mean @ F.T, rtol=1e-14)
    np.testing.assert_allclose(c_p, F @ cov @ F.T + motion.Q, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("name", ["ckf", "ukf"])
def test_monte_carlo_consistency_and_efficiency(name):
    # 200 batched runs on a well-observed two-leg scenario: target 18 km away,
    # observer 0.1 km/s east for 5 min then course 120° for 5 min, matched
    # model q = 1e-9 km²/s³, initial estimate x̂₀ ~ N(x₀, P₀) per run.
    # * NEES: for a consistent filter the run-averaged NEES at one step is
    #   χ²(200·4)/200; its 95 % band is chi2.ppf([.025, .975], 800)/200 =
    #   [3.62, 4.40]. The time average is tested against the same band (it
    #   is no more spread than one step). Measured here: 4.00 (CKF, seed 0);
    #   seeds 1 and 2 give 3.90 and 3.73.
    # * Efficiency: final position RMSE within 1.3x the PCRLB (measured 0.99;
    #   the sampling spread of an RMSE over 200 runs is ~4–7 %).
    runs, K = 200, 60
    rng = np.random.default_rng(0)
    x0 = np.array([10.0, 15.0, -0.005, -0.002])
    P0 = np.diag([1.0, 1.0, 0.002**2, 0.002**2])
    motion, sensor, truth, obs, z = two_leg_scene(K, x0, 1e-9, runs=runs, rng=rng)
    mean0 = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    f = make_filter(name, motion, sensor)
    means, covs = run_filter(f, mean0, np.broadcast_to(P0, (runs, 4, 4)), z, obs)
    err = means - truth[:, 1:]
    nees = np.einsum("rki,rki->rk", err, np.linalg.solve(covs, err[..., None])[..., 0])
    lo, hi = chi2.ppf([0.025, 0.975], runs * 4) / runs
    anees = nees.mean(axis=0).mean()
    assert lo < anees < hi, f"time-averaged NEES {anees:.3f} outside [{lo:.3f}, {hi:.3f}]"

    bound = pcrlb(truth, np.broadcast_to(obs, (runs, K + 1, 2)), motion, sensor, P0)
    pos_bound = position_bound(bound.mean(axis=0))  # E over the truths (q > 0)
    rmse = np.sqrt(np.mean(np.sum(err[..., :2] ** 2, axis=-1), axis=0))
    assert rmse[-1] <= 1.3 * pos_bound[-1], (rmse[-1], pos_bound[-1])


# --- conformance over every registered filter -----------------------------------


def test_registry_names_and_unknown_name():
    assert set(FILTERS) == {"ckf", "ukf", "ekf", "gsckf", "pf"}
    assert NAMES == ["ckf", "ekf", "ukf"]
    with pytest.raises(ValueError, match="ckf, ukf, ekf, gsckf, pf"):
        make_filter("rpf", ConstantVelocity(DT, 1e-11), BearingSensor(SIGMA))


@pytest.mark.parametrize("name", NAMES)
def test_translation_invariance(name):
    # Property: bearings depend only on target − observer, so shifting target,
    # estimate and observer by (100, 100) km shifts every posterior mean by
    # exactly that and leaves velocities and covariances unchanged. Tolerance
    # 1e-9 km: round-off of positions ~100 km (spacing 1.4e-14) amplified by
    # the gains over 40 steps; measured 3e-13 km (covariances 1e-11 relative).
    rng = np.random.default_rng(21)
    K, runs = 40, 8
    x0 = np.array([30.0, 50.0, -0.01, 0.003])
    P0 = np.diag([25.0, 25.0, 1e-4, 1e-4])
    motion, sensor, _, obs, z = two_leg_scene(K, x0, 1e-9, runs=runs, rng=rng)
    mean0 = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    f = make_filter(name, motion, sensor)
    shift = np.array([100.0, 100.0])
    m_a, c_a = run_filter(f, mean0, P0, z, obs)
    m_b, c_b = run_filter(f, mean0 + np.r_[shift, 0, 0], P0, z, obs + shift)
    np.testing.assert_allclose(m_b[..., :2] - shift, m_a[..., :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(m_b[..., 2:], m_a[..., 2:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(c_b, c_a, rtol=1e-8, atol=1e-14)


@pytest.mark.parametrize("name", NAMES)
def test_bearings_straddling_pi_average_correctly(name):
    # Target due south (bearing ±π) with a 5 km position spread at 40 km: the
    # cubature points' bearings straddle ±π (±0.25 rad around π) and the
    # measurements fall on both sides. Reference: the same scene rotated by
    # 180° about the origin (positions and velocities negated, bearings
    # + π), where every bearing is near 0 and nothing wraps. Rotation by 180°
    # is exact in floating point, so the two must agree to round-off of the
    # wrapping (1e-9 km over 20 steps; measured 2e-13 km, covariances 6e-11
    # relative).
    rng = np.random.default_rng(22)
    K, runs = 20, 6
    x0 = np.array([0.3, -40.0, 0.002, 0.001])
    P0 = np.diag([25.0, 25.0, 1e-6, 1e-6])
    motion, sensor = ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA)
    truth = np.broadcast_to(x0[:2], (K + 1, 2)) + np.arange(K + 1)[:, None] * DT * x0[2:]
    obs = np.stack([np.linspace(-1.0, 1.0, K + 1), np.zeros(K + 1)], axis=-1)
    z = wrap_angle(
        np.arctan2(truth[:, 0] - obs[:, 0], truth[:, 1] - obs[:, 1])
        + SIGMA * rng.standard_normal((runs, K + 1))
    )
    assert np.any(z[:, 1:] < 0) and np.any(z[:, 1:] > 0)  # both sides of ±π
    mean0 = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    f = make_filter(name, motion, sensor)
    m_s, c_s = run_filter(f, mean0, P0, z, obs)
    m_n, c_n = run_filter(f, -mean0, P0, wrap_angle(z + np.pi), -obs)
    np.testing.assert_allclose(m_s, -m_n, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c_s, c_n, rtol=1e-8, atol=1e-15)
    # And the estimate really is due south, not thrown to the far side.
    assert np.all(np.abs(m_s[:, -1, 0]) < 5.0)
    assert np.all(m_s[:, -1, 1] < -20.0)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.slow
def test_covariances_stay_spd_over_10000_noisy_runs(name):
    # Property: 10,000 batched runs of a poorly observed, badly initialised
    # scene (10 km initial position std at ~100 km, the default q = 1e-11 and
    # σ = 0.5°, one observer turn): at every step every covariance is finite,
    # exactly symmetric (symmetrised) and positive definite (Cholesky
    # succeeds), and no mean is NaN.
    rng = np.random.default_rng(23)
    K, runs = 30, 10_000
    x0 = np.array([60.0, 80.0, -0.01, 0.0])
    P0 = np.diag([100.0, 100.0, 1e-4, 1e-4])
    motion, sensor, _, obs, z = two_leg_scene(K, x0, 1e-11, runs=runs, rng=rng, turn_deg=90)
    mean = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    cov = np.broadcast_to(P0, (runs, 4, 4))
    f = make_filter(name, motion, sensor)
    for k in range(1, K + 1):
        mean, cov = f.predict(mean, cov)
        mean, cov = f.update(mean, cov, z[:, k], obs[k])
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
        np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
        np.linalg.cholesky(cov)  # raises LinAlgError if any is not PD


@pytest.mark.parametrize("name", NAMES)
def test_batched_equals_per_run(name):
    # Batched equals per-run: update(batch)[b] == update(batch[b]) and the same for predict,
    # with per-run and shared observers. rtol 1e-13: the batched products may
    # take a different (blocked) summation order; measured ≤ 3e-16 relative.
    rng = np.random.default_rng(24)
    B = 7
    f = make_filter(name, ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA))
    mean = np.array([20.0, 30.0, 0.01, -0.01]) + rng.normal(size=(B, 4)) * [2, 2, 0.01, 0.01]
    A = rng.normal(size=(B, 4, 4)) * [[1.0], [1.0], [0.01], [0.01]]
    cov = A @ np.swapaxes(A, -1, -2) + np.diag([0.1, 0.1, 1e-6, 1e-6])
    obs = rng.uniform(-3, 3, (B, 2))
    z = rng.uniform(0.2, 0.8, B)
    mp, cp = f.predict(mean, cov)
    mu, cu = f.update(mean, cov, z, obs)
    mu_shared, cu_shared = f.update(mean, cov, z, obs[0])
    for b in range(B):
        mpb, cpb = f.predict(mean[b], cov[b])
        np.testing.assert_allclose(mp[b], mpb, rtol=1e-13, atol=0)
        np.testing.assert_allclose(cp[b], cpb, rtol=1e-13, atol=1e-18)
        mub, cub = f.update(mean[b], cov[b], z[b], obs[b])
        np.testing.assert_allclose(mu[b], mub, rtol=1e-13, atol=0)
        np.testing.assert_allclose(cu[b], cub, rtol=1e-13, atol=1e-18)
        mub, cub = f.update(mean[b], cov[b], z[b], obs[0])
        np.testing.assert_allclose(mu_shared[b], mub, rtol=1e-13, atol=0)
        np.testing.assert_allclose(cu_shared[b], cub, rtol=1e-13, atol=1e-18)
    # Two leading axes behave like one.
    m2, c2 = f.update(mean.reshape(1, B, 4), cov.reshape(1, B, 4, 4), z[None], obs[None])
    np.testing.assert_allclose(m2[0], mu, rtol=1e-13, atol=0)
    np.testing.assert_allclose(c2[0], cu, rtol=1e-13, atol=1e-18)


@pytest.mark.parametrize("name", NAMES)
def test_static_target_two_state_model(name):
    # The 2-state static model (F = I, Q = 0) runs through every filter; with
    # Q = 0 the predicted belief is the posterior itself (exactly).
    f = make_filter(name, StaticTarget(), BearingSensor(SIGMA))
    mean, cov = np.array([10.0, 20.0]), np.diag([4.0, 9.0])
    m_p, c_p = f.predict(mean, cov)
    np.testing.assert_array_equal(m_p, mean)
    np.testing.assert_array_equal(c_p, cov)
    m_u, c_u = f.update(m_p, c_p, np.arctan2(11.0, 20.0), np.zeros(2))
    assert m_u[0] > mean[0]  # the bearing pulls the estimate east
    assert np.all(np.linalg.eigvalsh(c_u) > 0)
    assert np.trace(c_u) < np.trace(cov)


@pytest.mark.parametrize("name", NAMES)
def test_bad_input_raises_naming_the_problem(name):
    f = make_filter(name, ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA))
    mean = np.array([[30.0, 40.0, 0.0, 0.0], [10.0, 10.0, 0.0, 0.0]])
    cov = np.broadcast_to(np.diag([1.0, 1.0, 1e-4, 1e-4]), (2, 4, 4)).copy()
    obs = np.zeros(2)
    z = np.array([0.6, 0.7])
    with pytest.raises(ValueError, match="bearing z contains NaN"):
        f.update(mean, cov, np.array([0.6, np.nan]), obs)
    # Indefinite covariance: a negative variance along y for the run at
    # (10, 10), where H = [0.05, -0.05, 0, 0] gives H P Hᵀ = 0, so the
    # innovation variance S = H P Hᵀ + R alone would not reveal it.
    bad = cov.copy()
    bad[1, 1, 1] = -1.0
    with pytest.raises(ValueError, match="not positive definite"):
        f.update(mean, bad, z, obs)
    nan_cov = cov.copy()
    nan_cov[0, 2, 2] = np.nan
    with pytest.raises(ValueError, match="covariance contains NaN"):
        f.update(mean, nan_cov, z, obs)
    with pytest.raises(ValueError, match="observer is on top of the target estimate"):
        f.update(mean, cov, z, np.array([[1.0, 1.0], [10.0, 10.0]]))
    nan_mean = mean.copy()
    nan_mean[0, 0] = np.nan
    with pytest.raises(ValueError, match="state mean contains NaN"):
        f.update(nan_mean, cov, z, obs)


@pytest.mark.parametrize("name", NAMES)
def test_bad_input_of_one_run_raises_as_in_a_batch(name):
    # One run's update (1-D mean, scalar bearing) takes a scalar path of the same
    # checks: the same errors, and the same 1 mm threshold as the batch's (a range
    # of 0.9 mm is refused, 1.1 mm is not, in both forms).
    f = make_filter(name, ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA))
    mean, cov = np.array([30.0, 40.0, 0.0, 0.0]), np.diag([1.0, 1.0, 1e-4, 1e-4])
    obs, z = np.zeros(2), 0.9
    for bad_z in (np.nan, np.inf, np.float64(-np.inf)):
        with pytest.raises(ValueError, match="bearing z contains NaN or inf"):
            f.update(mean, cov, bad_z, obs)
    nan_mean = mean.copy()
    nan_mean[3] = np.nan
    with pytest.raises(ValueError, match="state mean contains NaN"):
        f.update(nan_mean, cov, z, obs)
    for forms in ((mean, cov, z), (mean[None], cov[None], np.array([z]))):
        m, c, zz = forms
        with pytest.raises(ValueError, match="observer is on top of the target estimate"):
            f.update(m, c, zz, np.array([30.0, 40.0 + 0.9e-6]))
        out_mean, _ = f.update(m, c, zz, np.array([30.0, 40.0 + 1.1e-6]))
        assert np.all(np.isfinite(out_mean))


def test_one_run_bearing_checks_keep_the_arithmetic_of_other_dtypes():
    # The scalar path is for float64 alone: a float32 range of 1 mm squares to
    # 1.0000001e-12 in float32 (accepted by the array path), 9.99999997e-13 in doubles
    # (found by review: refused); int64 d² overflows in the array path (refused).
    mean32 = np.array([1e-6, 0.0, 0.0, 0.0], dtype=np.float32)
    check_bearings(mean32, 0.5, np.zeros(2, dtype=np.float32))
    check_bearings(mean32[None], np.array([0.5]), np.zeros((1, 2), dtype=np.float32))
    big = np.array([2**32, 0, 0, 0], dtype=np.int64)
    for m, z in ((big, 0.5), (big[None], np.array([0.5]))):
        with pytest.raises(ValueError, match="observer is on top"):
            check_bearings(m, z, np.zeros((*m.shape[:-1], 2), dtype=np.int64))
