"""Tests of CLVQ (7), the quantized chain (5)-(6), (8) and its two methods (docs: Quantization)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from bearingsonly.models import ConstantVelocity, StaticTarget
from bearingsonly.quantization import (
    QUANTIZERS,
    _nearest,
    clvq,
    gaussian_moments,
    quantize_process,
    sample_process,
    standard_normal_grid,
)

# The paper's settings (§7): horizon T/Δt = 12, N = 32 grid points, M = 2000 samples.
H, N, M = 12, 32, 2000
CV = ConstantVelocity(dt=10.0, q=1e-11)  # the default q (docs/design.rst, "The value of q")
MEAN_CV = np.array([100.0, 100.0, -0.01, 0.0])  # scenario 4's geometry (km, km/s)
COV_CV = np.diag([100.0, 100.0, 1e-4, 1e-4])  # the default P0: 10 km, 0.01 km/s std


def _squared_distances(x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Brute force: squared Euclidean distance of each sample to its nearest point."""
    return np.min(np.sum((x[:, None, :] - grid[None, :, :]) ** 2, axis=-1), axis=1)


def _lloyd_max_1d(n_points: int) -> tuple[np.ndarray, float]:
    """Optimal scalar quantizer of N(0, 1) from the exact density (Lloyd-Max, scipy).

    Centroid of N(0,1) on [a, b] is (φ(a) - φ(b)) / (Φ(b) - Φ(a)); at the fixed point
    the distortion is 1 - Σ p_i c_i² (centroid condition).
    """
    c = np.linspace(-1.5, 1.5, n_points)
    for _ in range(2000):
        edges = np.concatenate([[-np.inf], 0.5 * (c[1:] + c[:-1]), [np.inf]])
        p = np.diff(stats.norm.cdf(edges))
        c = -np.diff(stats.norm.pdf(edges)) / p
    return c, 1.0 - float(np.sum(p * c**2))


# --------------------------------------------------------------------------- CLVQ (7)


@pytest.mark.parametrize("lloyd_iterations", [0, 10])
def test_clvq_two_points_of_standard_normal(lloyd_iterations: int) -> None:
    # Analytic: the optimal 2-point quantizer of N(0, 1) is the pair of half-normal
    # centroids ±E|X| = ±sqrt(2/π) = ±0.7979, distortion Var|X| = 1 - 2/π = 0.3634.
    # lloyd_iterations=0 checks eq. (7) alone.
    m = 20_000
    x = np.random.default_rng(11).standard_normal((m, 1))
    grid, distortion = clvq(x, 2, rng=np.random.default_rng(12), passes=1,
                            lloyd_iterations=lloyd_iterations)
    lo, hi = np.sort(grid[:, 0])
    c = np.sqrt(2 / np.pi)
    # Half-gap: each cell mean has SE sqrt(1 - 2/π)/sqrt(M/2) = 0.0060, the half-gap
    # 0.0043; tolerance 0.02 ≈ 4.7 SE.
    assert (hi - lo) / 2 == pytest.approx(c, abs=0.02)
    # A common shift of both points is weakly determined: the Lloyd map contracts it
    # only by 2/π per step, so sampling noise 1/sqrt(M) = 0.007 is amplified by
    # 1/(1 - 2/π) = 2.75 to SE ≈ 0.02; tolerance 0.08 = 4 SE.
    assert lo == pytest.approx(-c, abs=0.08)
    assert hi == pytest.approx(c, abs=0.08)
    # SE of the distortion: sd((|X| - c)²) / sqrt(M), with
    # Var = (3 - 2c² - 3c⁴) - (1 - c²)² = 0.3789 (half-normal moments), SE = 0.0044;
    # tolerance 0.018 ≈ 4 SE.
    assert distortion == pytest.approx(1 - 2 / np.pi, abs=0.018)
    assert distortion == pytest.approx(np.mean(_squared_distances(x, grid)), rel=1e-12)


@pytest.mark.slow
def test_clvq_four_points_match_lloyd_max() -> None:
    # Independent reference: Lloyd-Max on the exact N(0,1) density (scipy.stats);
    # Max (1960) tabulates ±0.4528, ±1.510, distortion 0.1175.
    reference, d_ref = _lloyd_max_1d(4)
    assert d_ref == pytest.approx(0.1175, abs=5e-5)  # Max (1960), 4 digits
    np.testing.assert_allclose(reference, [-1.510, -0.4528, 0.4528, 1.510], atol=5e-4)
    m = 20_000
    x = np.random.default_rng(21).standard_normal((m, 1))
    grid, distortion = clvq(x, 4, rng=np.random.default_rng(22), passes=1)
    se = np.std(_squared_distances(x, grid)) / np.sqrt(m)  # sampling SE of the distortion
    assert abs(distortion - d_ref) < 4 * se
    # Grid points: cell means with ~M/4 samples have SE ≤ 0.6/sqrt(5000) ≈ 0.01 (inner)
    # and larger in the tails; common-mode drift as in the 2-point case: 0.08.
    np.testing.assert_allclose(np.sort(grid[:, 0]), reference, atol=0.08)


@pytest.mark.slow
def test_clvq_distortion_decreases_with_grid_size_2d() -> None:
    # Property: more points never hurt an optimal quantizer; learnt grids must show it.
    x = np.random.default_rng(31).standard_normal((5000, 2))
    test = np.random.default_rng(32).standard_normal((20_000, 2))
    train, held_out = [], []
    for n_points in (4, 8, 16, 32):
        grid, d = clvq(x, n_points, rng=np.random.default_rng(33))
        train.append(d)
        held_out.append(np.mean(_squared_distances(test, grid)))
    assert np.all(np.diff(train) < 0)
    assert np.all(np.diff(held_out) < 0)
    # Property: the optimal 16-point quantizer of N(0, I_2) beats the product of two
    # optimal 4-point scalar quantizers, distortion 2 × 0.1175 = 0.2350 (Lloyd-Max
    # above). The held-out SE is ≈ 0.002; measured ≈ 0.22.
    assert held_out[2] < 2 * _lloyd_max_1d(4)[1]


def test_clvq_batch_equals_single() -> None:
    # Leading-axis contract: clvq(batch)[b] == clvq(batch[b]) for the same seed
    # (shared order and initial indices). Round-off only: atol 1e-12.
    batch = np.random.default_rng(41).standard_normal((3, 600, 2)) * [[[1.0, 2.0]]]
    grids, distortions = clvq(batch, 8, rng=np.random.default_rng(42))
    for b in range(3):
        grid, distortion = clvq(batch[b], 8, rng=np.random.default_rng(42))
        np.testing.assert_allclose(grids[b], grid, atol=1e-12)
        assert distortions[b] == pytest.approx(distortion, rel=1e-12)


@pytest.mark.slow
def test_standard_normal_grid_beats_product_quantizer() -> None:
    # Property: on N(0, I_4) the learnt 16-point grid must beat the product of four
    # 2-point quantizers (4 × 0.3634 = 1.4535) and the 32-point grid the product
    # 2×2×2×4 (3 × 0.3634 + 0.1175 = 1.2077). Held-out sample, SE ≈ 0.005.
    test = np.random.default_rng(51).standard_normal((20_000, 4))
    d2, d4 = 1 - 2 / np.pi, _lloyd_max_1d(4)[1]
    assert np.mean(_squared_distances(test, standard_normal_grid(4, 16))) < 4 * d2
    assert np.mean(_squared_distances(test, standard_normal_grid(4, 32))) < 3 * d2 + d4
    # Cached, shared and read-only.
    assert standard_normal_grid(4, 32) is standard_normal_grid(4, 32)
    assert not standard_normal_grid(4, 32).flags.writeable


# --------------------------------------------------------------------------- chain (8)


def test_gaussian_moments_match_recursion() -> None:
    # Hand recursion m_k = F^k m_0, S_k = F S_{k-1} Fᵀ + Q, two steps.
    F, Q = CV.F, CV.Q
    means, covs = gaussian_moments(MEAN_CV, COV_CV, F, Q, 2)
    np.testing.assert_allclose(means[2], F @ F @ MEAN_CV, rtol=1e-14)
    np.testing.assert_allclose(covs[2], F @ (F @ COV_CV @ F.T + Q) @ F.T + Q, rtol=1e-12)


@pytest.mark.parametrize("method", QUANTIZERS)
def test_chain_is_stochastic_and_consistent(method: str) -> None:
    q = quantize_process(MEAN_CV, COV_CV, CV, H, N, M, rng=np.random.default_rng(61),
                         method=method)
    assert q.grids.shape == (H + 1, N, 4)
    assert q.transitions.shape == (H, N, N)
    # Invariants (counted frequencies): rows and weights sum to 1 to round-off.
    np.testing.assert_allclose(q.transitions.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(q.weights.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(q.transitions >= 0)
    # Identity of counts: Σ_i c_k(i) C_k(i,j)/c_k(i) = c_{k+1}(j). Empty rows carry
    # weight 0, so the fallback rows cannot enter; checked on occupied rows too.
    for k in range(H):
        occupied = q.weights[k] > 0
        np.testing.assert_allclose(q.weights[k] @ q.transitions[k], q.weights[k + 1],
                                   atol=1e-12)
        np.testing.assert_allclose(q.weights[k][occupied] @ q.transitions[k][occupied],
                                   q.weights[k + 1], atol=1e-12)
    # The whitening convention: W_k S_k W_kᵀ = I (no jitter needed here).
    _, covs = gaussian_moments(MEAN_CV, COV_CV, CV.F, CV.Q, H)
    white = q.whitening @ covs @ np.swapaxes(q.whitening, 1, 2)
    np.testing.assert_allclose(white, np.broadcast_to(np.eye(4), white.shape), atol=1e-8)


@pytest.mark.parametrize("method", QUANTIZERS)
def test_weights_and_means_agree_with_the_samples(method: str) -> None:
    # quantize_process draws its trajectories first with sample_process: same seed,
    # same samples (documented contract).
    q = quantize_process(MEAN_CV, COV_CV, CV, H, N, M, rng=np.random.default_rng(71),
                         method=method)
    xs = sample_process(MEAN_CV, COV_CV, CV, H, M, rng=np.random.default_rng(71))
    for k in range(H + 1):
        labels = q.project(k, xs[k])
        # Weights (5)-(6) are the cell counts of the projected samples: exact.
        np.testing.assert_array_equal(np.bincount(labels, minlength=N) / M, q.weights[k])
        # The distortion is the mean squared whitened distance to the nearest point.
        z = q.whiten(k, xs[k])
        assert q.distortion[k] == pytest.approx(
            np.mean(_squared_distances(z, q.whiten(k, q.grids[k]))), rel=1e-9)
        # Quantized mean Σ p_k(i) Γ_k(i) vs sample mean: their difference is
        # Σ p_i (Γ_k(i) - centroid_i), the centroid errors of a (near-)stationary grid,
        # of whitened size ≈ sqrt(D_k / M) (within-cell spread over M samples);
        # tolerance 5 sqrt(D_k / M) ≈ 0.11.
        error = q.whiten(k, q.weights[k] @ q.grids[k]) - q.whiten(k, xs[k].mean(axis=0))
        assert np.linalg.norm(error) < 5 * np.sqrt(q.distortion[k] / M)


def test_project_matches_brute_force_mahalanobis() -> None:
    # Independent route: nearest grid point under (x - g)ᵀ S_k⁻¹ (x - g), with S_k
    # from gaussian_moments and np.linalg.inv (no use of the stored W_k).
    q = quantize_process(MEAN_CV, COV_CV, CV, H, N, M, rng=np.random.default_rng(81))
    _, covs = gaussian_moments(MEAN_CV, COV_CV, CV.F, CV.Q, H)
    rng = np.random.default_rng(82)
    for k in (0, 5, H):
        # Points near and far (3× the spread) from the centre, in a (5, 40) batch.
        x = q.centres[k] + 3 * rng.standard_normal((5, 40, 4)) @ np.linalg.cholesky(covs[k]).T
        diff = x[..., None, :] - q.grids[k]
        d2 = np.einsum("...i,ij,...j->...", diff, np.linalg.inv(covs[k]), diff)
        np.testing.assert_array_equal(q.project(k, x), np.argmin(d2, axis=-1))
        assert q.project(k, x[0, 0]).shape == ()


@pytest.mark.parametrize("d", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("shared", [True, False])
def test_nearest_has_the_bits_of_the_array_form(d: int, shared: bool) -> None:
    # The compiled nearest-point search (written out for d = 4 and 2) against its
    # definition in numpy: the score -|g|²/2 + z·g summed coordinate by coordinate,
    # first index of the maximum, squared distance from the difference. Labels and
    # distances equal bit for bit, on one grid shared by the batch and on one each.
    rng = np.random.default_rng(90 + d)
    grids = rng.standard_normal((1 if shared else 3, 32, d))
    # Half the samples at random, half on the bisector of a point and its nearest
    # neighbour (to round-off): there the two scores tie, and the label depends on
    # the order the score's terms are summed in, which this pins.
    z = 2.0 * rng.standard_normal((3, 500, d))
    g = np.broadcast_to(grids, (3, 32, d))
    j = rng.integers(0, 32, (3, 250))
    gj = np.take_along_axis(g, j[..., None], 1)
    gap = ((g[:, None, :, :] - gj[:, :, None, :]) ** 2).sum(-1)
    gap[gap == 0] = np.inf
    gk = np.take_along_axis(g, gap.argmin(-1)[..., None], 1)
    z[:, 250:] = 0.5 * (gj + gk)
    labels, d2 = _nearest(z, grids[0] if shared else grids)
    half = np.zeros(grids.shape[:2])
    for e in range(d):
        half += 0.5 * grids[..., e] * grids[..., e]
    score = -half[:, None, :] + 0.0 * z[..., :1]
    for e in range(d):
        score = score + z[..., e, None] * grids[:, None, :, e]
    expected = np.argmax(score, axis=-1)
    np.testing.assert_array_equal(labels, expected)
    nearest = np.take_along_axis(np.broadcast_to(grids, (3, 32, d)), expected[..., None], 1)
    diff = z - nearest
    acc = np.zeros(z.shape[:2])
    for e in range(d):
        acc += diff[..., e] * diff[..., e]
    np.testing.assert_array_equal(d2, acc)


@pytest.mark.parametrize("method", QUANTIZERS)
def test_static_target_transitions_are_identity(method: str) -> None:
    # Analytic: F = I, Q = 0, every step has the same samples and the same law, hence
    # the same grid; every occupied cell maps to itself with probability 1.
    mean, cov = np.array([100.0, 100.0]), np.diag([100.0, 25.0])
    q = quantize_process(mean, cov, StaticTarget(), H, N, M, rng=np.random.default_rng(91),
                         method=method)
    for k in range(H):
        occupied = q.weights[k] > 0
        np.testing.assert_array_equal(q.transitions[k][occupied], np.eye(N)[occupied])
        np.testing.assert_array_equal(q.grids[k + 1], q.grids[k])


def test_methods_give_comparable_distortion() -> None:
    # Both methods quantize the same samples in the same (analytic) whitened metric.
    # CLVQ is fitted in-sample, the affine grid out of sample; measured ≈ 0.99 vs
    # ≈ 1.02. Tolerance: within 10% of each other.
    rng_seed = 101
    a = quantize_process(MEAN_CV, COV_CV, CV, H, N, M, rng=np.random.default_rng(rng_seed))
    c = quantize_process(MEAN_CV, COV_CV, CV, H, N, M, rng=np.random.default_rng(rng_seed),
                         method="clvq")
    np.testing.assert_allclose(a.distortion, c.distortion, rtol=0.10)
    # Whitened N(0, I_4): one point at the mean gives n = 4; 32 points are far better.
    assert np.all(a.distortion < 0.5 * 4)


@pytest.mark.parametrize("method", QUANTIZERS)
def test_determinism(method: str) -> None:
    # Same seed, same chain (bit for bit); another seed, other samples.
    def run(seed: int):
        return quantize_process(MEAN_CV, COV_CV, CV, 4, 16, 500,
                                rng=np.random.default_rng(seed), method=method)

    first, second, other = run(7), run(7), run(8)
    for name in ("grids", "weights", "transitions", "distortion", "whitening", "centres"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    assert not np.array_equal(first.weights, other.weights)


def test_empty_cell_fallback() -> None:
    # 40 samples on 32 affine cells (the grid is not fitted to these samples): many
    # cells are empty at some step. (CLVQ grids start on samples and Lloyd keeps
    # them populated, so the clvq method rarely has empty cells.)
    q = quantize_process(MEAN_CV, COV_CV, CV, 6, N, 40, rng=np.random.default_rng(111))
    empty = q.weights[:-1] == 0
    assert empty.any()
    np.testing.assert_allclose(q.transitions.sum(axis=2), 1.0, atol=1e-12)
    for k, i in zip(*np.nonzero(empty), strict=True):
        # Fallback (documented): the point propagated noise-free through F, projected.
        j = q.project(k + 1, CV.F @ q.grids[k, i])
        expected = np.zeros(N)
        expected[j] = 1.0
        np.testing.assert_array_equal(q.transitions[k, i], expected)
    for k in range(6):
        np.testing.assert_allclose(q.weights[k] @ q.transitions[k], q.weights[k + 1],
                                   atol=1e-12)


@pytest.mark.parametrize("method", QUANTIZERS)
def test_singular_covariance_is_guarded(method: str) -> None:
    # Zero velocity variance and q = 0: every S_k is singular (rank 2); the jittered
    # Cholesky must still give a valid chain.
    motion = ConstantVelocity(dt=10.0, q=0.0)
    cov = np.diag([100.0, 100.0, 0.0, 0.0])
    q = quantize_process(MEAN_CV, cov, motion, 4, 16, 500, rng=np.random.default_rng(121),
                         method=method)
    assert np.all(np.isfinite(q.grids)) and np.all(np.isfinite(q.distortion))
    np.testing.assert_allclose(q.transitions.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(q.weights.sum(axis=1), 1.0, atol=1e-12)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match="affine, clvq"):
        quantize_process(MEAN_CV, COV_CV, CV, H, N, M, rng=np.random.default_rng(0),
                         method="kmeans")
    with pytest.raises(ValueError, match="shape"):
        quantize_process(MEAN_CV[:2], COV_CV, CV, H, N, M, rng=np.random.default_rng(0))
