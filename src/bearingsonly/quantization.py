r"""Quantization of the target process into a finite Markov chain (paper §3).

Design decisions: docs/design.rst, "Quantization".

At the start of a planning period the CKF posterior ``N(x̂, P)`` is turned into a
chain on grids ``Γ_0 … Γ_H`` of ``N`` points each:

1. draw ``M`` samples ``x_0 ~ N(x̂, P)`` and propagate them ``H`` steps through the
   target model *with* process noise (:func:`sample_process`);
2. learn one grid per step by competitive learning vector quantization (7),
   optionally refined by Lloyd iterations, in whitened coordinates;
3. count: weights ``p_k(i)`` are the fractions of samples in the Voronoi cells
   (5)–(6), transitions ``P^k_ij`` (8) are joint counts over marginal counts.

.. math::
    \hat P^k_{ij} = \frac{\#\{m : x^m_k \in C_i(\Gamma_k),\ x^m_{k+1} \in C_j(\Gamma_{k+1})\}}
                         {\#\{m : x^m_k \in C_i(\Gamma_k)\}}

Whitening (positions are km, velocities km/s, so raw Euclidean
distance would ignore velocity). With the analytic moments of the linear-Gaussian
target process, ``m_k = F m_{k-1}``, ``S_k = F S_{k-1} Fᵀ + Q``, and the Cholesky
factor ``S_k = L_k L_kᵀ``, the whitening matrix is ``W_k = L_k⁻¹`` and

    whitened coordinates ``z = (x - m_k) @ W_kᵀ``,

so that ``z ~ N(0, I_n)``. Every distance in this module (nearest neighbour,
CLVQ, Lloyd, distortion, :meth:`Quantization.project`) is Euclidean in ``z``,
i.e. the Mahalanobis distance of ``S_k``. Decision: both methods whiten with the
analytic moments (not the sample moments), so that their distortions are measured
in the same metric and are comparable.

Two methods give the grids (``QUANTIZERS``):

``"affine"`` (default)
    Each marginal of the target process is exactly Gaussian, ``x_k ~ N(m_k, S_k)``
    (Gaussian initial law, linear dynamics, Gaussian noise). The affine map
    ``c ↦ W_k (c - m_k)`` is an isometry from ``(ℝⁿ, Mahalanobis metric of S_k)``
    onto ``(ℝⁿ, Euclidean)`` that carries ``N(m_k, S_k)`` onto ``N(0, I_n)`` and
    Voronoi cells onto Voronoi cells. The whitened distortion of a grid ``Γ`` for
    ``x_k`` is therefore *identical* to the Euclidean distortion of
    ``W_k(Γ - m_k)`` for the standard normal, and the optimal grid of step ``k``
    is exactly ``m_k + L_k G*``, ``G*`` the optimal quantizer of ``N(0, I_n)``.
    This is not an approximation: the only error is how well ``G`` approximates
    ``G*``, which is the error of any CLVQ; here ``G`` is learnt once per
    ``(n, N)`` by CLVQ + Lloyd on a larger standard-normal sample than ``M``
    (:func:`standard_normal_grid`, cached). Any square root of ``S_k`` would do
    (``N(0, I)`` is rotation invariant); the Cholesky factor is used.
    The ``M`` propagated samples still give the weights, the transitions and the
    reported distortion, exactly as with ``"clvq"``.
``"clvq"``
    The paper literally: CLVQ (7) on each step's whitened samples, all ``H + 1``
    grids learnt in one vectorised loop over the samples (one Python iteration
    per sample updates every step's grid), then a few vectorised Lloyd
    iterations. About ten times slower than ``"affine"``; kept as the reference.

Empty cells (a grid point that no sample reaches at step ``k``; decision, the
paper is silent): its weight is 0 and its transition row puts probability 1 on
the cell of ``Γ_{k+1}`` nearest to the grid point propagated noise-free,
``F Γ_k(i)``. Such rows carry zero weight, so ``p_{k+1} = p_k P^k`` holds exactly
whatever the fallback.

Static target (``F = I``, ``Q = 0``): every step has the same law and the same
samples, hence the same grid, and the transitions are the identity.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from bearingsonly.models.target import MotionModel

__all__ = [
    "QUANTIZERS",
    "Quantization",
    "clvq",
    "gaussian_moments",
    "quantize_process",
    "sample_process",
    "standard_normal_grid",
]

QUANTIZERS: tuple[str, ...] = ("affine", "clvq")

# CLVQ settings of method="clvq" in quantize_process: one pass over the M samples,
# then Lloyd iterations (the method allows the refinement).
_PROCESS_CLVQ_PASSES = 1
_PROCESS_LLOYD_ITERATIONS = 5

# Reference quantizer of N(0, I_n): fixed seed (deterministic across processes),
# a sample larger than the planner's M so that G is closer to the optimum G*.
_REFERENCE_SEED = 20_240_617
_REFERENCE_MIN_SAMPLES = 20_000
_REFERENCE_SAMPLES_PER_POINT = 400
_REFERENCE_CLVQ_SAMPLES = 5_000
_REFERENCE_LLOYD_ITERATIONS = 40

# Cholesky jitter, relative to the largest variance, tried in increasing order.
_JITTERS = (0.0, 1e-12, 1e-10, 1e-8, 1e-6)


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class Quantization:
    """Markov-chain approximation of the target process on grids ``Γ_0 … Γ_H``.

    Attributes
    ----------
    grids : ndarray, shape (H+1, N, n)
        Grid points ``Γ_k(i)`` in physical units (km, km/s).
    weights : ndarray, shape (H+1, N)
        ``p_k(i)``, fraction of the samples in Voronoi cell ``i`` of ``Γ_k``,
        eqs. (5)–(6). Each row sums to 1; empty cells have weight 0.
    transitions : ndarray, shape (H, N, N)
        ``P^k_ij`` of eq. (8), from cell ``i`` of ``Γ_k`` to cell ``j`` of
        ``Γ_{k+1}``. Every row sums to 1 (empty cells: see module docstring).
    distortion : ndarray, shape (H+1,)
        Mean squared whitened distance of the samples to their nearest grid point
        (dimensionless; ``n`` for a one-point grid at the mean).
    whitening : ndarray, shape (H+1, n, n)
        ``W_k = L_k⁻¹`` with ``S_k = L_k L_kᵀ``; whitened coordinates are
        ``(x - centres[k]) @ whitening[k].T``.
    centres : ndarray, shape (H+1, n)
        Analytic means ``m_k`` of the target process (km, km/s).
    """

    grids: NDArray[np.float64]
    weights: NDArray[np.float64]
    transitions: NDArray[np.float64]
    distortion: NDArray[np.float64]
    whitening: NDArray[np.float64]
    centres: NDArray[np.float64]

    @property
    def horizon(self) -> int:
        """Number of transitions H."""
        return self.transitions.shape[0]

    @property
    def n_points(self) -> int:
        """Grid size N."""
        return self.grids.shape[1]

    def whiten(self, k: int, x: ArrayLike) -> NDArray[np.float64]:
        """Whitened coordinates ``(x - m_k) @ W_kᵀ`` of states ``x (..., n)`` at step ``k``."""
        return (np.asarray(x, dtype=float) - self.centres[k]) @ self.whitening[k].T

    def project(self, k: int, x: ArrayLike) -> NDArray[np.intp]:
        """Nearest-neighbour projection ``Proj_{Γ_k}`` (5) in the whitened metric.

        Parameters
        ----------
        k : int
            Step, ``0 <= k <= H``.
        x : array_like, shape (..., n)
            States in physical units (km, km/s).

        Returns
        -------
        ndarray of int, shape (...)
            Index of the Voronoi cell (6) of ``Γ_k`` containing each state
            (lowest index on an exact tie).
        """
        z = self.whiten(k, x)
        gw = self.whiten(k, self.grids[k])
        labels, _ = _nearest(z.reshape(1, -1, z.shape[-1]), gw[None])
        return labels.reshape(z.shape[:-1])


# --------------------------------------------------------------------------- kernels


def _nearest(
    z: NDArray[np.float64], grids: NDArray[np.float64]
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Nearest grid point of every sample, batched over a leading axis.

    ``z (B, M, d)`` and ``grids (B, N, d)``, or one grid ``(N, d)`` shared by the
    batch, -> labels ``(B, M)`` and squared distances ``(B, M)``. The nearest point
    maximises ``z·g - |g|²/2`` (lowest index on a tie); the returned distance is
    recomputed from the difference to avoid cancellation.
    """
    z = np.ascontiguousarray(z, dtype=np.float64)
    grids = np.asarray(grids, dtype=np.float64)
    if grids.ndim == 2:
        grids = grids[None]
    B, M, _ = z.shape
    labels = np.empty((B, M), dtype=np.intp)
    d2 = np.empty((B, M))
    _nearest_kernel(z, np.ascontiguousarray(grids), labels, d2)
    return labels, d2


@njit(cache=True, nogil=True)
def _nearest_kernel(
    z: NDArray[np.float64],
    grids: NDArray[np.float64],
    labels: NDArray[np.intp],
    d2: NDArray[np.float64],
) -> None:
    """Loop of :func:`_nearest`; ``grids (1 or B, N, d)`` (one grid shared when 1).

    Compiled because the score matrix ``(B M, N)`` a matrix product would write is
    the largest array of a plan's quantization, read once by ``argmax``; here each
    sample's N scores live in registers (a third of the affine quantization's time
    at M = 2000, N = 32).
    """
    B, M, d = z.shape
    G, N = grids.shape[0], grids.shape[1]
    # Grid transposed to (d, N) and the score vector over j: the loops over the N
    # points are then contiguous and compile to SIMD.
    gt = np.empty((G, d, N))
    half = np.zeros((G, N))
    for b in range(G):
        for j in range(N):
            for e in range(d):
                gt[b, e, j] = grids[b, j, e]
                half[b, j] += 0.5 * grids[b, j, e] * grids[b, j, e]
    score = np.empty(N)
    for b in range(B):
        g = 0 if G == 1 else b
        gg, hh = gt[g], half[g]
        for m in range(M):
            # The same sums in the same order as the general loop below (so the same
            # bits), written out for the process's 4 and 2 dimensions: one pass over
            # the scores instead of d + 1 (0.6x the time at d = 4).
            if d == 4:
                z0, z1, z2, z3 = z[b, m, 0], z[b, m, 1], z[b, m, 2], z[b, m, 3]
                for j in range(N):
                    score[j] = (((-hh[j] + z0 * gg[0, j]) + z1 * gg[1, j])
                                + z2 * gg[2, j]) + z3 * gg[3, j]
            elif d == 2:
                z0, z1 = z[b, m, 0], z[b, m, 1]
                for j in range(N):
                    score[j] = (-hh[j] + z0 * gg[0, j]) + z1 * gg[1, j]
            else:
                for j in range(N):
                    score[j] = -hh[j]
                for e in range(d):
                    ze = z[b, m, e]
                    for j in range(N):
                        score[j] += ze * gg[e, j]
            arg = 0
            best = score[0]
            for j in range(1, N):
                if score[j] > best:
                    best = score[j]
                    arg = j
            labels[b, m] = arg
            acc = 0.0
            for e in range(d):
                diff = z[b, m, e] - grids[g, arg, e]
                acc += diff * diff
            d2[b, m] = acc


def _clvq_passes(
    z: NDArray[np.float64],
    grids: NDArray[np.float64],
    order: NDArray[np.intp],
    gamma0: float,
) -> NDArray[np.float64]:
    """CLVQ (7) over ``z[:, order]``, every batch member updated at once.

    ``z (B, M, d)``, initial ``grids (B, N, d)`` (copied), ``order (S,)``.
    Step ``s`` moves the nearest point of each batch member toward its sample by
    ``γ_s = γ0 a / (a + s)`` with ``a = N``. The squared half-norms of the points
    are kept up to date so that each step costs one small matmul.
    """
    B, _, d = z.shape
    N = grids.shape[1]
    offsets = np.arange(B) * N
    flat = np.array(grids, dtype=float, copy=True).reshape(B * N, d)
    g3 = flat.reshape(B, N, d)
    half_sq = 0.5 * np.einsum("bnd,bnd->bn", g3, g3)
    half_sq_flat = half_sq.reshape(-1)
    stream = np.ascontiguousarray(np.swapaxes(z[:, order], 0, 1))  # (S, B, d)
    columns = list(stream[..., None])  # (B, d, 1) per step, for matmul
    rows = list(stream)
    gammas = (gamma0 * N / (N + np.arange(order.size))).tolist()
    matmul, einsum = np.matmul, np.einsum
    for x, xc, gamma in zip(rows, columns, gammas, strict=True):
        j = (half_sq - matmul(g3, xc)[..., 0]).argmin(axis=1)
        j += offsets
        moved = flat.take(j, axis=0)
        moved -= gamma * (moved - x)
        flat[j] = moved
        half_sq_flat[j] = 0.5 * einsum("bd,bd->b", moved, moved)
    return g3


def _lloyd(
    z: NDArray[np.float64], grids: NDArray[np.float64], iterations: int
) -> NDArray[np.float64]:
    """At most ``iterations`` Lloyd steps, batched: each point moves to its cell's centroid.

    ``z (B, M, d)``, ``grids (B, N, d)``. A point whose cell is empty stays put.
    Stops early at a fixed point (no sample changes cell).
    """
    B, _, d = z.shape
    N = grids.shape[1]
    g = np.array(grids, dtype=float, copy=True)
    offsets = (np.arange(B) * N)[:, None]
    previous = None
    for _ in range(iterations):
        labels, _ = _nearest(z, g)
        if previous is not None and np.array_equal(labels, previous):
            break
        previous = labels
        flat = (labels + offsets).ravel()
        counts = np.bincount(flat, minlength=B * N).reshape(B, N)
        sums = np.stack(
            [np.bincount(flat, weights=z[..., c].ravel(), minlength=B * N) for c in range(d)],
            axis=-1,
        ).reshape(B, N, d)
        occupied = counts > 0
        g = np.where(occupied[..., None], sums / np.maximum(counts, 1)[..., None], g)
    return g


def clvq(
    samples: ArrayLike,
    n_points: int,
    *,
    rng: np.random.Generator,
    passes: int = 2,
    gamma0: float = 1.0,
    lloyd_iterations: int = 10,
    init: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], float | NDArray[np.float64]]:
    r"""Competitive learning vector quantization (7), then Lloyd refinement.

    For each sample ``x_s`` in turn the nearest grid point moves toward it,

    .. math:: x_{\mathrm{Neig}} \leftarrow x_{\mathrm{Neig}} - \gamma_s (x_{\mathrm{Neig}} - x_s),
              \qquad \gamma_s = \gamma_0 \frac{a}{a + s},\ a = N,

    a Robbins–Monro schedule (``Σγ = ∞``, ``Σγ² < ∞``). Decision: ``a = N``, so
    that late in the stream ``γ ≈ γ0 / (visits of the cell)``; with ``γ0 = 1`` a
    point is then close to the running mean of its samples (MacQueen's online
    k-means). ``s`` runs on across passes; each pass visits the samples in a
    fresh random order. ``lloyd_iterations`` Lloyd steps follow (a
    refinement the method allows); a point whose Lloyd cell is empty stays put.

    Distances are Euclidean in the coordinates given: the caller whitens.

    Parameters
    ----------
    samples : array_like, shape (M, d) or (B, M, d)
        Training samples. With a leading batch axis ``B`` independent grids are
        learnt at once; the random order and initial indices are shared by the
        batch, so ``clvq(batch)[0][b]`` equals ``clvq(batch[b])[0]`` for the same
        seed.
    n_points : int
        Grid size ``N`` (``N <= M`` when ``init`` is None).
    rng : numpy.random.Generator
        Draws the initial points (``N`` distinct samples) and the pass orders.
    passes : int
        Passes of CLVQ over the samples (0: Lloyd only).
    gamma0 : float
        Initial learning rate ``γ0`` in (0, 1].
    lloyd_iterations : int
        Lloyd iterations after CLVQ.
    init : array_like, shape (N, d) or (B, N, d), optional
        Initial grid; default ``N`` distinct samples chosen at random.

    Returns
    -------
    grid : ndarray, shape (N, d) or (B, N, d)
        The learnt grid.
    distortion : float or ndarray, shape (B,)
        Mean squared distance of the samples to their nearest grid point.
    """
    z = np.asarray(samples, dtype=float)
    batched = z.ndim == 3
    if not batched:
        z = z[None]
    if z.ndim != 3:
        raise ValueError(f"samples must have shape (M, d) or (B, M, d), got {z.shape}")
    B, M, d = z.shape
    if init is None:
        if n_points > M:
            raise ValueError(f"n_points ({n_points}) exceeds the number of samples ({M})")
        g = z[:, rng.choice(M, size=n_points, replace=False)]
    else:
        g = np.broadcast_to(np.asarray(init, dtype=float), (B, n_points, d))
    if passes > 0:
        order = np.concatenate([rng.permutation(M) for _ in range(passes)])
        g = _clvq_passes(z, g, order, gamma0)
    g = _lloyd(z, g, lloyd_iterations)
    _, d2 = _nearest(z, g)
    distortion = d2.mean(axis=1)
    if batched:
        return g, distortion
    return g[0], float(distortion[0])


@functools.cache  # lru_cache(maxsize=None): one grid per (n, N) per process
def standard_normal_grid(n_dim: int, n_points: int) -> NDArray[np.float64]:
    """Quantizer ``G`` of ``N(0, I_n)`` with ``N`` points, learnt once and cached.

    CLVQ (one pass over ``5 000`` samples, see :func:`clvq`) then at most 40 Lloyd
    iterations on ``max(20 000, 400 N)`` standard-normal samples drawn with a
    fixed internal seed: deterministic, and independent of the caller's ``rng``.
    The returned array is read-only (it is shared by every caller).

    Returns
    -------
    ndarray, shape (N, n)
        Grid in whitened (standard-normal) coordinates.
    """
    rng = np.random.default_rng(_REFERENCE_SEED)
    m = max(_REFERENCE_MIN_SAMPLES, _REFERENCE_SAMPLES_PER_POINT * n_points)
    z = rng.standard_normal((m, n_dim))
    g, _ = clvq(
        z[: max(_REFERENCE_CLVQ_SAMPLES, n_points)], n_points, rng=rng, passes=1,
        lloyd_iterations=0,
    )
    g, _ = clvq(z, n_points, rng=rng, passes=0, lloyd_iterations=_REFERENCE_LLOYD_ITERATIONS,
                init=g)
    g.setflags(write=False)
    return g


# --------------------------------------------------------------------------- process


def gaussian_moments(
    mean: ArrayLike, cov: ArrayLike, F: ArrayLike, Q: ArrayLike, horizon: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Analytic moments of the linear-Gaussian target process.

    ``m_0 = mean``, ``S_0 = cov``; ``m_k = F m_{k-1}``, ``S_k = F S_{k-1} Fᵀ + Q``
    (symmetrised).

    Returns
    -------
    means : ndarray, shape (H+1, n)
    covs : ndarray, shape (H+1, n, n)
    """
    F = np.asarray(F, dtype=float)
    Q = np.asarray(Q, dtype=float)
    means = [np.asarray(mean, dtype=float)]
    covs = [np.asarray(cov, dtype=float)]
    for _ in range(horizon):
        means.append(F @ means[-1])
        S = F @ covs[-1] @ F.T + Q
        covs.append(0.5 * (S + S.T))
    return np.stack(means), np.stack(covs)


def _cholesky_jittered(covs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cholesky factors of ``covs (K, n, n)``, with a jitter fallback.

    Decision: a singular ``S_k`` (e.g. a component with zero variance) gets
    ``ε · max(diag S_k) · I`` added, ``ε`` the first of 1e-12, 1e-10, …, 1e-6 that
    makes the factorisation succeed (``max(diag) = 0`` is replaced by 1). The
    whitened coordinates of such a step are then very large across the
    degenerate direction, where the samples do not spread at all; the counts stay
    well defined, but an affine grid spends resolution along that direction.
    """
    try:
        return np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        pass
    n = covs.shape[-1]
    factors = np.empty_like(covs)
    for k, S in enumerate(covs):
        scale = float(np.max(np.diag(S)))
        scale = scale if scale > 0 else 1.0
        for eps in _JITTERS:
            try:
                factors[k] = np.linalg.cholesky(S + eps * scale * np.eye(n))
                break
            except np.linalg.LinAlgError:
                continue
        else:
            raise np.linalg.LinAlgError(f"covariance of step {k} is not positive semi-definite")
    return factors


def sample_process(
    mean: ArrayLike,
    cov: ArrayLike,
    motion: MotionModel,
    horizon: int,
    n_samples: int,
    *,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Monte Carlo trajectories of the target process (step 1 of the quantization).

    ``x_0 ~ N(mean, cov)`` (``rng.multivariate_normal``, which accepts a singular
    covariance), then ``x_{k+1} = motion.propagate(x_k, rng=rng)`` with process
    noise. :func:`quantize_process` calls this first with its own ``rng``.

    Returns
    -------
    ndarray, shape (H+1, M, n)
        Trajectories in physical units (km, km/s).
    """
    # check_valid="ignore": the same draws without numpy's test that the SVD rebuilds
    # the covariance (a filter's covariance is symmetric PSD by construction; the
    # test was a tenth of a plan's quantization).
    x = rng.multivariate_normal(np.asarray(mean, dtype=float), np.asarray(cov, dtype=float),
                                size=n_samples, check_valid="ignore")
    out = [x]
    for _ in range(horizon):
        out.append(motion.propagate(out[-1], rng=rng))
    return np.stack(out)


def quantize_process(
    mean: ArrayLike,
    cov: ArrayLike,
    motion: MotionModel,
    horizon: int,
    n_points: int,
    n_samples: int,
    *,
    rng: np.random.Generator,
    method: str = "affine",
) -> Quantization:
    """Quantize the target process started from ``N(mean, cov)`` (paper §3).

    Parameters
    ----------
    mean : array_like, shape (n,)
        Initial mean (the CKF estimate x̂; km, km/s).
    cov : array_like, shape (n, n)
        Initial covariance P.
    motion : MotionModel
        Target model; ``F`` and ``Q`` give the whitening moments and the
        empty-cell fallback, ``propagate`` the samples.
    horizon : int
        Number of steps H (grids ``Γ_0 … Γ_H``).
    n_points : int
        Grid size N.
    n_samples : int
        Number of Monte Carlo trajectories M.
    rng : numpy.random.Generator
        Draws the trajectories (first, via :func:`sample_process`), then, for
        ``method="clvq"``, the CLVQ initialisation and order.
    method : {"affine", "clvq"}
        How the grids are learnt (module docstring).

    Returns
    -------
    Quantization
    """
    if method not in QUANTIZERS:
        raise ValueError(f"unknown quantization method {method!r}; valid: {', '.join(QUANTIZERS)}")
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    n = motion.ndim
    if mean.shape != (n,) or cov.shape != (n, n):
        raise ValueError(
            f"mean must have shape ({n},) and cov ({n}, {n}) for this motion model, "
            f"got {mean.shape} and {cov.shape}"
        )
    if horizon < 0 or n_points < 1 or n_samples < 1:
        raise ValueError("horizon must be >= 0, n_points and n_samples >= 1")
    if method == "clvq" and n_samples < n_points:
        raise ValueError("method='clvq' needs n_samples >= n_points")

    F = np.asarray(motion.F, dtype=float)
    centres, covs = gaussian_moments(mean, cov, F, motion.Q, horizon)
    factors = _cholesky_jittered(covs)
    whitening = np.linalg.inv(factors)
    samples = sample_process(mean, cov, motion, horizon, n_samples, rng=rng)
    z = np.matmul(samples - centres[:, None, :], np.swapaxes(whitening, 1, 2))
    K = horizon + 1

    if method == "affine":
        G = standard_normal_grid(n, n_points)
        labels, d2 = _nearest(z, G)
        gw = np.broadcast_to(G, (K, n_points, n))
        next_grids = G
    else:
        gw, _ = clvq(z, n_points, rng=rng, passes=_PROCESS_CLVQ_PASSES,
                     lloyd_iterations=_PROCESS_LLOYD_ITERATIONS)
        labels, d2 = _nearest(z, gw)
        next_grids = gw[1:]
    grids = centres[:, None, :] + np.matmul(gw, np.swapaxes(factors, 1, 2))

    N = n_points
    counts = np.bincount((labels + (np.arange(K) * N)[:, None]).ravel(), minlength=K * N)
    counts = counts.reshape(K, N)
    weights = counts / n_samples

    pair = (np.arange(horizon) * N * N)[:, None] + labels[:-1] * N + labels[1:]
    joint = np.bincount(pair.ravel(), minlength=horizon * N * N).reshape(horizon, N, N)
    row = counts[:-1, :, None]
    transitions = np.divide(joint, row, out=np.zeros(joint.shape), where=row > 0)

    empty = counts[:-1] == 0
    if empty.any():
        # Fallback row: the empty cell's point, propagated noise-free, decides.
        moved = np.matmul(grids[:-1], F.T)
        zmoved = np.matmul(moved - centres[1:, None, :], np.swapaxes(whitening[1:], 1, 2))
        target, _ = _nearest(zmoved, next_grids)
        k_idx, i_idx = np.nonzero(empty)
        transitions[k_idx, i_idx, target[k_idx, i_idx]] = 1.0

    return Quantization(
        grids=grids,
        weights=weights,
        transitions=transitions,
        distortion=d2.mean(axis=1),
        whitening=whitening,
        centres=centres,
    )
