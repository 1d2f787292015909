"""Gaussian-sum CKF: the range split, the mixture moments, the weights, pruning and
merging, batching, wrapping, and the one-component case (the CKF itself)."""

import numpy as np
import pytest
from scipy.stats import norm, truncnorm

from bearingsonly.filters import CubatureKalmanFilter, GaussianSumCKF, make_filter
from bearingsonly.filters.gsckf import (
    MAX_RANGE_RATIO,
    RANGE_SIGMAS,
    GaussianMixture,
    mixture_moments,
    range_split,
)
from bearingsonly.filters.sigma import cubature, sigma_point_terms
from bearingsonly.models import BearingSensor, ConstantVelocity, observer_step
from bearingsonly.units import wrap_angle

DT = 60.0
SIGMA = np.deg2rad(1.5)
MOTION = ConstantVelocity(DT, 9e-12)
SENSOR = BearingSensor(SIGMA)


def bearing_range_prior(r=5.0, theta=0.6981317007977318, sd_r=2.0, sd_v=1e-3):
    """A prior along the bearing ``theta`` (rad; default 40°) at range ``r``."""
    s, c = np.sin(theta), np.cos(theta)
    mean = np.array([r * s, r * c, -1e-3, -1.5e-3])
    J = np.array([[r * c, s], [-r * s, c]])
    cov = np.zeros((4, 4))
    cov[:2, :2] = J @ np.diag([SIGMA**2, sd_r**2]) @ J.T
    cov[2, 2] = cov[3, 3] = sd_v**2
    return mean, cov


def two_leg(K=30, runs=1, seed=0):
    """Truth, observer (course -50 deg then 70 deg at 5 kn) and bearings."""
    rng = np.random.default_rng(seed)
    x0 = np.array([3.21, 3.83, -1.3e-3, -1.6e-3])
    truth = np.empty((runs, K + 1, 4))
    truth[:, 0] = x0
    for k in range(K):
        truth[:, k + 1] = MOTION.propagate(truth[:, k], rng=rng)
    obs = np.zeros((K + 1, 2))
    for k in range(K):
        obs[k + 1] = observer_step(obs[k], np.deg2rad(-50 if k < K // 2 else 70), 2.57e-3, DT)
    z = SENSOR.measure(truth, obs, rng=rng)
    return truth, obs, z


def run(f, state, z, obs):
    out = []
    for k in range(1, z.shape[-1]):
        state = f.time_update(state)
        state = f.measurement_update(state, z[..., k], obs[k])
        out.append(f.moments(state))
    return state, out


def test_one_component_is_the_ckf():
    # components = 1 keeps the prior unsplit, so every step is the CKF's:
    # identical arithmetic on a (runs, 1, n) stack. Tolerance 1e-12 relative
    # (measured: bit-identical).
    _, obs, z = two_leg(runs=5)
    mean, cov = bearing_range_prior()
    mean = mean + np.random.default_rng(3).normal(size=(5, 4)) * [0.5, 0.5, 1e-4, 1e-4]
    cov = np.broadcast_to(cov, (5, 4, 4))
    gs = GaussianSumCKF(MOTION, SENSOR, components=1)
    ckf = CubatureKalmanFilter(MOTION, SENSOR)
    _, ours = run(gs, gs.initialise(mean, cov, observer_xy=obs[0]), z, obs)
    _, ref = run(ckf, ckf.initialise(mean, cov), z, obs)
    for (m1, c1), (m2, c2) in zip(ours, ref, strict=True):
        np.testing.assert_allclose(m1, m2, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(c1, c2, rtol=1e-12, atol=1e-18)


def test_mixture_moments_against_direct_sampling():
    # Reference: 400,000 draws from the mixture itself (component by weight, then
    # the Gaussian). Sampling error of a mean: sd / sqrt(400000) = 0.0016 sd;
    # asserted within 5 standard errors, and the covariance within 2 % (its
    # relative sampling sd is ~sqrt(2/400000) = 0.2 %, plus the between-component
    # term's).
    rng = np.random.default_rng(5)
    M, n, S = 4, 4, 400_000
    w = rng.dirichlet(np.ones(M))
    means = rng.normal(size=(M, n)) * [3.0, 3.0, 0.01, 0.01]
    A = rng.normal(size=(M, n, n)) * np.array([1.0, 1.0, 0.003, 0.003])[:, None]
    covs = A @ np.swapaxes(A, -1, -2) + np.diag([0.1, 0.1, 1e-6, 1e-6])
    mean, cov = mixture_moments(w, means, covs)
    which = rng.choice(M, size=S, p=w)
    draws = means[which] + np.einsum(
        "sij,sj->si", np.linalg.cholesky(covs)[which], rng.standard_normal((S, n))
    )
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(draws.mean(axis=0) - mean) < 5 * sd / np.sqrt(S))
    # Scaled by sd_i sd_j (units differ by 1e3 between positions and velocities).
    scale = np.outer(sd, sd)
    np.testing.assert_allclose(np.cov(draws.T) / scale, cov / scale, rtol=0, atol=0.02)


def test_range_split_matches_the_truncated_prior():
    # Analytic reference: scipy's truncated normal on [r_lo, r_hi] (module notes). The
    # mixture's range mean and variance along the line of sight equal it, each
    # component's range moments equal those of its interval, the weights are the
    # prior's masses, and the components are ordered by range.
    mean, cov = bearing_range_prior(r=8.0, sd_r=2.0)
    obs = np.zeros(2)
    M = 8
    mix = range_split(mean, cov, obs, M)
    u = mean[:2] / np.hypot(*mean[:2])
    rho = mix.means[:, :2] @ u
    var = np.einsum("i,mij,j->m", u, mix.covs[:, :2, :2], u)
    r_hat, sd = 8.0, np.sqrt(u @ cov[:2, :2] @ u)
    hi = r_hat + RANGE_SIGMAS * sd
    lo = max(r_hat - RANGE_SIGMAS * sd, hi / MAX_RANGE_RATIO)
    edges = lo * (hi / lo) ** (np.arange(M + 1) / M)
    a, b = (edges[:-1] - r_hat) / sd, (edges[1:] - r_hat) / sd
    np.testing.assert_allclose(mix.weights, (norm.cdf(b) - norm.cdf(a)) / (
        norm.cdf(b[-1]) - norm.cdf(a[0])), rtol=1e-12)
    np.testing.assert_allclose(rho, truncnorm.mean(a, b, loc=r_hat, scale=sd), rtol=1e-10)
    np.testing.assert_allclose(var, truncnorm.var(a, b, loc=r_hat, scale=sd), rtol=1e-8)
    assert np.all(np.diff(rho) > 0)
    whole = truncnorm(a[0], b[-1], loc=r_hat, scale=sd)
    m, c = mixture_moments(mix.weights, mix.means, mix.covs)
    assert m[:2] @ u == pytest.approx(whole.mean(), rel=1e-10)
    assert u @ c[:2, :2] @ u == pytest.approx(whole.var(), rel=1e-8)
    # Velocities (uncorrelated with the range in this prior) are untouched.
    np.testing.assert_array_equal(mix.means[:, 2:], np.broadcast_to(mean[2:], (M, 2)))
    assert np.all(np.linalg.eigvalsh(mix.covs) > 0)


def test_weights_follow_each_components_bearing_likelihood():
    # Hand reference: w_j ∝ w_j N(wrap(z − ẑ_j); 0, P_zz,j) with each component's
    # CKF terms (sigma_point_terms); no pruning or merging in play here.
    mean, cov = bearing_range_prior()
    f = GaussianSumCKF(MOTION, SENSOR, components=4, prune_weight=0.0, merge_distance=0.0)
    prior = f.time_update(f.initialise(mean, cov, observer_xy=np.zeros(2)))
    s = np.array([0.15, -0.12])
    z = np.deg2rad(41.0)
    post = f.measurement_update(prior, z, s)
    _, _, nu, Pzz = sigma_point_terms(cubature(4), SENSOR, prior.means, prior.covs, z, s)
    lik = prior.weights * np.exp(-0.5 * nu**2 / Pzz) / np.sqrt(2 * np.pi * Pzz)
    np.testing.assert_allclose(post.weights, lik / lik.sum(), rtol=1e-12)


def test_prune_and_merge():
    # A component far from the bearing loses all weight and is pruned; two identical
    # components merge into one slot carrying both weights (moment matching of
    # equal Gaussians gives the same Gaussian).
    _, cov = bearing_range_prior()
    s = np.zeros(2)
    m_true = np.array([3.2, 3.8, 0.0, 0.0])
    m_off = np.array([-3.2, 3.8, 0.0, 0.0])  # bearing -40 deg: 80 deg off
    cov1 = cov * 0.01
    state = GaussianMixture(
        np.array([0.3, 0.3, 0.4]), np.stack([m_true, m_true, m_off]),
        np.stack([cov1, cov1, cov1]),
    )
    f = GaussianSumCKF(MOTION, SENSOR, components=3)
    post = f.measurement_update(state, np.arctan2(3.2, 3.8), s)
    assert post.weights[2] == 0.0  # pruned
    assert post.live == 1  # and the twins merged
    assert post.weights[:2].max() == pytest.approx(1.0)
    keep = int(np.argmax(post.weights))
    ref = CubatureKalmanFilter(MOTION, SENSOR).update(m_true, cov1, np.arctan2(3.2, 3.8), s)
    np.testing.assert_allclose(post.means[keep], ref[0], rtol=1e-12)
    np.testing.assert_allclose(post.covs[keep], ref[1], rtol=1e-9, atol=1e-15)


def test_batched_equals_per_run():
    # Batched equals per-run: a batch of runs gives each run's own result (tolerance 1e-12: the
    # live components of all runs go through one CKF call, in another grouping).
    _, obs, z = two_leg(K=20, runs=4, seed=2)
    rng = np.random.default_rng(4)
    mean, cov = bearing_range_prior()
    means = mean + rng.normal(size=(4, 4)) * [1.0, 1.0, 2e-4, 2e-4]
    f = make_filter("gsckf", MOTION, SENSOR, {"components": 6})
    batched, _ = run(f, f.initialise(means, cov, observer_xy=obs[0]), z, obs)
    for r in range(4):
        single, _ = run(f, f.initialise(means[r], cov, observer_xy=obs[0]), z[r], obs)
        np.testing.assert_allclose(batched.weights[r], single.weights, rtol=1e-10, atol=1e-14)
        # Removed slots (weight 0) carry no belief; the live ones must agree.
        live = single.weights > 0
        assert 0 < live.sum() < 6  # pruning happened, so both code paths ran
        np.testing.assert_allclose(batched.means[r][live], single.means[live], rtol=1e-12,
                                   atol=1e-15)
        m_b, c_b = f.moments(batched)
        m_s, c_s = f.moments(single)
        np.testing.assert_allclose(m_b[r], m_s, rtol=1e-11)
        np.testing.assert_allclose(c_b[r], c_s, rtol=1e-9, atol=1e-16)


def test_bearings_straddling_pi():
    # Target due south: the components' points and the bearings straddle ±π.
    # Reference: the scene rotated by 180° (exact in floating point), where
    # nothing wraps; the two must agree to round-off (1e-9 km; weights 1e-9).
    rng = np.random.default_rng(8)
    K = 12
    mean, cov = bearing_range_prior(r=6.0, theta=np.pi - 1e-3)
    mean[2:] = 0.0
    obs = np.stack([np.linspace(-0.5, 0.5, K + 1), np.zeros(K + 1)], axis=-1)
    truth = np.array([0.05, -6.0])
    z = wrap_angle(np.arctan2(truth[0] - obs[:, 0], truth[1] - obs[:, 1])
                   + SIGMA * rng.standard_normal(K + 1))
    assert np.any(z[1:] < 0) and np.any(z[1:] > 0)
    f = GaussianSumCKF(MOTION, SENSOR, components=5)
    a, _ = run(f, f.initialise(mean, cov, observer_xy=obs[0]), z, obs)
    b, _ = run(f, f.initialise(-mean, cov, observer_xy=-obs[0]), wrap_angle(z + np.pi), -obs)
    np.testing.assert_allclose(a.weights, b.weights, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.means, -b.means, rtol=0, atol=1e-9)
    m, _ = f.moments(a)
    assert m[1] < -4.0  # the estimate stays south, not thrown north


def test_near_the_bound_on_the_two_leg_benchmark():
    # 200 runs of the two-leg scene with a 2 km range prior (ristic2004's shape):
    # after the maneuver the GS-CKF's RMSE is lower than the CKF's at every step
    # from 10 min after it (measured: 0.17 against 0.24 km at 30 min; the PCRLB is
    # 0.14 km), and no run diverges.
    from bearingsonly.bounds import pcrlb, position_bound

    runs, K = 200, 30
    truth, obs, z = two_leg(K=K, runs=runs, seed=0)
    rng = np.random.default_rng(1)
    th = z[:, 0]
    r = np.maximum(5.0 + 2.0 * rng.standard_normal(runs), 2e-3)
    mean = np.zeros((runs, 4))
    mean[:, 0], mean[:, 1] = r * np.sin(th), r * np.cos(th)
    mean[:, 2:] = truth[:, 0, 2:] + 1e-3 * rng.standard_normal((runs, 2))
    J = np.zeros((runs, 2, 2))
    J[:, 0, 0], J[:, 0, 1] = r * np.cos(th), np.sin(th)
    J[:, 1, 0], J[:, 1, 1] = -r * np.sin(th), np.cos(th)
    cov = np.zeros((runs, 4, 4))
    cov[:, :2, :2] = J @ np.diag([SIGMA**2, 4.0]) @ np.swapaxes(J, 1, 2)
    cov[:, 2, 2] = cov[:, 3, 3] = 1e-6
    errs = {}
    for name in ("ckf", "gsckf"):
        f = make_filter(name, MOTION, SENSOR)
        _, out = run(f, f.initialise(mean, cov, observer_xy=obs[0]), z, obs)
        errs[name] = np.array([np.hypot(*(m[:, :2] - truth[:, k + 1, :2]).T)
                               for k, (m, _) in enumerate(out)])
    rmse = {k: np.sqrt(np.mean(e**2, axis=1)) for k, e in errs.items()}
    bound = position_bound(pcrlb(truth, np.broadcast_to(obs, (runs, K + 1, 2)),
                                 MOTION, SENSOR, cov))
    assert np.all(rmse["gsckf"][24:] < rmse["ckf"][24:])
    assert np.all(errs["gsckf"][-1] < 10 * bound[:, -1])


def test_slices_of_the_flat_batch_change_nothing(monkeypatch):
    # The components of all runs form one flat CKF batch, run in slices of CHUNK
    # elements (module notes). Slices of 5 (cutting through runs, on both the
    # all-slots and the gathered path) must give the one-slice result: every element
    # is computed by the same arithmetic, so equal to round-off (1e-12 relative;
    # measured: bit-identical).
    import bearingsonly.filters.gsckf as gsckf_module

    _, obs, z = two_leg(K=20, runs=6, seed=3)
    rng = np.random.default_rng(6)
    mean, cov = bearing_range_prior()
    means = mean + rng.normal(size=(6, 4)) * [1.0, 1.0, 2e-4, 2e-4]
    f = make_filter("gsckf", MOTION, SENSOR, {"components": 8})
    whole, _ = run(f, f.initialise(means, cov, observer_xy=obs[0]), z, obs)
    monkeypatch.setattr(gsckf_module, "CHUNK", 5)
    sliced, _ = run(f, f.initialise(means, cov, observer_xy=obs[0]), z, obs)
    np.testing.assert_allclose(sliced.weights, whole.weights, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(sliced.means, whole.means, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sliced.covs, whole.covs, rtol=1e-12, atol=1e-18)
    assert 0 < whole.live.sum() < 6 * 8  # pruning happened: the gathered path ran too


def test_bad_inputs_raise_the_kernels_errors():
    # The kernel's input checks run as one compiled pass per slice (module notes,
    # "Batching"): a bad input must raise the kernel's own error, on the all-slots
    # path and on the gathered one (half the slots removed) alike.
    mean, cov = bearing_range_prior()
    f = GaussianSumCKF(MOTION, SENSOR, components=4)
    prior = f.time_update(f.initialise(np.stack([mean, mean]), cov, observer_xy=np.zeros(2)))
    z, s = np.full(2, np.deg2rad(40.0)), np.zeros(2)
    half = prior.weights.copy()
    half[:, 2:] = 0.0
    half /= half.sum(axis=-1, keepdims=True)
    for weights in (prior.weights, half):
        state = GaussianMixture(weights, prior.means, prior.covs)
        bad_z = z.copy()
        bad_z[1] = np.nan
        with pytest.raises(ValueError, match="bearing z contains NaN or inf"):
            f.measurement_update(state, bad_z, s)
        covs = prior.covs.copy()
        covs[0, 1, 2, 2] = np.inf
        with pytest.raises(ValueError, match="covariance contains NaN or inf"):
            f.measurement_update(GaussianMixture(weights, prior.means, covs), z, s)
        with pytest.raises(ValueError, match="observer is on top of the target estimate"):
            f.measurement_update(state, z, prior.means[1, 1, :2])


def test_compiled_weights_are_the_array_codes_bit_for_bit():
    # Reference: the array code the compiled passes replaced (module notes,
    # "Batching"), on random weights with removed slots and tiny weights, for M up to
    # past numpy's 128-term summation block: equal bit for bit.
    from bearingsonly.filters.gsckf import _LOG_2PI, _log_weights, _normalise_prune

    rng = np.random.default_rng(11)
    for M in (1, 3, 8, 130, 300):
        w = rng.dirichlet(np.ones(M), size=50) * 10.0 ** rng.uniform(-6, 0, (50, M))
        w[rng.random(w.shape) < 0.2] = 0.0
        w[np.arange(50), rng.integers(M, size=50)] += 0.5  # every run keeps one
        w /= w.sum(axis=-1, keepdims=True)
        nu = 0.02 * rng.standard_normal(w.size)
        Pzz = rng.uniform(1e-5, 1e-3, w.size)
        live = w > 0.0
        with np.errstate(divide="ignore"):
            loglik = -0.5 * (nu * nu / Pzz + np.log(Pzz) + _LOG_2PI)
            ref = np.where(live, np.log(np.where(live, w, 1.0)) + loglik.reshape(w.shape),
                           -np.inf)
        ref -= ref.max(axis=-1, keepdims=True)
        ref = np.exp(ref)
        ref /= ref.sum(axis=-1, keepdims=True)
        keep = (ref >= 1e-4) | (ref == ref.max(axis=-1, keepdims=True))
        ref = np.where(keep, ref, 0.0)
        ref = ref / ref.sum(axis=-1, keepdims=True)
        got = np.empty_like(w)
        np.log(w, out=got, where=live)
        _log_weights(w, nu, Pzz, np.log(Pzz), got)
        np.exp(got, out=got)
        _normalise_prune(got, 1e-4)
        np.testing.assert_array_equal(got, ref)


def test_merge_pretest_keeps_exactly_the_exact_tests_candidates():
    # Reference: the exact candidate test alone, |Δp|² <= d² tr(P_i + P_j) with the
    # trace summed term by term, on every live pair (the array code's); the compiled
    # pre-test in front of it must leave the same candidates, including slots pruned
    # at this step (live before it).
    from bearingsonly.filters.gsckf import _merge_candidates, _pretest_data

    rng = np.random.default_rng(12)
    B, M, n, d2 = 400, 6, 4, 1.0
    m = rng.standard_normal((B, M, n)) * rng.uniform(0.5, 40.0, (B, 1, 1))
    A = rng.standard_normal((B, M, n, n))
    c = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(n)
    w = rng.random((B, M))
    w[rng.random((B, M)) < 0.2] = 0.0
    w_old = np.where((w == 0.0) & (rng.random((B, M)) < 0.5), 0.3, w)
    pre = np.empty((3, M, B))
    _pretest_data(m.reshape(-1, n), c.reshape(-1, n, n), w_old, 0, d2, pre)
    cand = np.zeros((B, M * (M - 1) // 2), dtype=np.bool_)
    found = _merge_candidates(pre, w, m, c, d2, cand)
    iu, ju = np.triu_indices(M, k=1)
    tr = np.zeros((B, iu.size))
    for d in range(n):
        tr += c[:, iu, d, d] + c[:, ju, d, d]
    dp = m[:, iu, :2] - m[:, ju, :2]
    ref = (w[:, iu] > 0.0) & (w[:, ju] > 0.0) & (dp[..., 0] ** 2 + dp[..., 1] ** 2 <= d2 * tr)
    assert 0 < ref.any(axis=-1).sum() < B / 2  # rows with and without a candidate
    np.testing.assert_array_equal(cand, ref)
    assert found == ref.any()
