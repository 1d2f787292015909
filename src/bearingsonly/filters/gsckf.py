"""Gaussian-sum cubature Kalman filter with range-parameterised components.

In the spirit of Leong, Arulampalam, Lamahewa and Abhayapala, "Gaussian-sum
cubature Kalman filter with improved robustness for bearings-only tracking",
IEEE Signal Processing Letters 21(5), 2014, with the range parameterisation of
Peach, "Bearings-only tracking using a set of range-parameterised extended
Kalman filters", IEE Proc. Control Theory Appl. 142(1), 1995: the prior is split
along the line of sight into ``M`` components, each a CKF (9)–(18), weighted by
the likelihood of every bearing; components whose weight falls below a floor are
pruned and near-duplicates merged. The reported mean and covariance are the
mixture's first two moments.

Decisions (not fixed by the sources)
------------------------------------
* Splitting. The filter is handed a Gaussian prior ``N(x̂₀, P₀)`` (the same one
  the PCRLB uses). Along the line of sight from the observer, ``u = (p̂ − s)/r̂``,
  its range coordinate ``ρ = uᵀ(p − s)`` has mean ``r̂`` and variance
  ``σ_ρ² = uᵀ P_pp u``. The interval ``[max(r̂ − 3σ_ρ, r_hi / 10), r_hi = r̂ + 3σ_ρ]``
  (the lower end kept positive and within a factor 10 of the upper) is cut into
  ``M`` sub-intervals of *equal range ratio*, as in Peach's range
  parameterisation (each component then has about the same coefficient of
  variation ``σ_j / r_j``, which is what keeps its CKF well linearised). Component
  ``j`` is the prior conditioned on ``ρ`` lying in interval ``j``, moment-matched:
  weight = the prior's probability of the interval, range mean and variance =
  those of the truncated normal on it, and the rest of the state conditioned
  linearly on ``ρ`` (``x̂ + g (μ_j − r̂)``, ``P + (s_j² − σ_ρ²) g gᵀ`` with
  ``g = P h / σ_ρ²``). The mixture's moments are then those of the prior
  truncated to that interval: ``r̂ ± 3σ_ρ`` (99.7 % of its mass) when the lower
  end is ``r̂ − 3σ_ρ``; when ``r_hi / 10`` is the lower end (a wide prior, e.g.
  ``r̂ = 5``, ``σ_ρ = 2`` km: [1.1, 11] km, 97.3 %), the mixture's range mean
  and spread are those of the truncated prior (5.11 and 1.86 km there), not the
  prior's own. Peach weights the components
  equally (a log-uniform range prior); here the weights follow the Gaussian
  range prior the scenario states, so that the filter and the bound share it (up to
  that truncation).
  ``components = 1`` keeps the prior unsplit: the filter is then the CKF exactly.
* Weights. ``w_j ∝ w_j N(wrap(z − ẑ_j); 0, P_zz,j)`` with each component's CKF
  predicted bearing and innovation variance, in log form (no underflow).
* Pruning: a component whose weight drops below ``prune_weight`` is removed
  (weight 0, the others renormalised); the heaviest one is never removed.
  Merging: after each update, per run, the closest pair of components by the
  Mahalanobis distance ``d² = Δmᵀ (P_i + P_j)⁻¹ Δm`` is merged (moment-matched)
  when ``d < merge_distance`` (at most one merge per run and step).
* Batching. Slots are fixed (``M`` per run); removed slots keep weight 0. Every
  component of every run is one element of a single flat CKF batch (leading axis
  ``runs · M``): the time update and the measurement update are the CKF's kernels
  (:func:`~bearingsonly.filters.gaussian.linear_predict`,
  :func:`~bearingsonly.filters.sigma.sigma_point_terms`) called on that flat batch,
  in slices of ``CHUNK`` elements. The slices matter: the kernels make a few dozen
  temporaries of the batch's size, and at ``8 × 1000`` elements those (MBs each)
  fall out of the cache, which measured ~3x slower per element than slices of a
  thousand or two, the size the CKF itself runs at (2,048 was the fastest of 512 to
  8,000 on the 2-core benchmark machine, 4,096 already twice as slow: a slice's
  covariances, 256 KB, fit its 512 KB cache per core). The kernels write each
  slice into the outputs (``out=``), the same numbers as a plain call. While most
  slots are live all slots run (a removed slot holds a copy of its run's heaviest
  component, at zero weight, a valid belief); once fewer than 3/4 are, only the live
  ones are gathered and run. Around the kernels, what numpy did in a few dozen
  passes over ``(runs, M)`` temporaries is compiled (numba), with numpy's arithmetic
  in numpy's order (its pairwise sums, its NaN-propagating ``max``, the same
  divisions), so every weight, mean and covariance is bit for bit what the array
  code gave (checked on every step of eight scenes of 1 to 1000 runs, merging, the
  gathered path and per-run observers included): the kernel's input checks, one pass
  per slice (the kernel is then called with ``check=False``; numpy's checks run only
  to raise their error); the log-likelihoods, normalisation and pruning; the merge
  test's pre-test (bounds taken from each slice while it is in cache, then pair by
  pair over all runs); the copies into removed slots. The logarithms and the
  exponential stay numpy's (libm's, which compiled code would call, can differ from
  numpy's SIMD ones in the last bit on AVX-512 CPUs). Measured on the 2-core AMD
  EPYC, the filter benchmark's 1000 runs of 8 components interleaved with the CKF's
  in one process, at load averages of 0.8 to 3.5 from other work: the GS-CKF costs
  7.4x to 8.1x the CKF per run-step, against 8.2x to 9.0x for the array code (0.90
  to 0.92 of its time; the benchmark itself reported 7.0x and 7.3x). Of that, the
  kernels are ~7x; the logarithms and the exponential ~0.2, the compiled passes
  ~0.35, the Python around the calls ~0.3, the range split and the final moments
  0.06. Per slice, numpy's input checks alone had cost 0.26 CKF step-times a step
  (more than half of it the strided ``mean[..., :2] − s`` with length-2 inner
  loops).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.special import ndtr

from bearingsonly.filters.gaussian import (
    check_bearings,
    linear_predict,
    safe_cholesky,
    symmetrize,
)
from bearingsonly.filters.sigma import PointRule, cubature, sigma_point_terms
from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = ["CHUNK", "GaussianMixture", "GaussianSumCKF", "mixture_moments", "range_split"]

#: Elements (components) per call of the CKF kernels (module notes, "Batching").
CHUNK = 2048

# Range interval covered by the components: r̂ ± RANGE_SIGMAS σ_ρ, with the lower end
# at least the upper end / MAX_RANGE_RATIO (positive, and not wasting components on
# ranges next to zero that the prior gives almost no mass).
RANGE_SIGMAS = 3.0
MAX_RANGE_RATIO = 10.0

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class GaussianMixture:
    """A Gaussian-sum belief with fixed slots (weight 0 = empty slot).

    Attributes
    ----------
    weights : ndarray, shape (..., M)
        Component weights, summing to 1 over the last axis.
    means : ndarray, shape (..., M, n)
    covs : ndarray, shape (..., M, n, n)
    """

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]

    @property
    def live(self) -> NDArray[np.int64]:
        """Number of components with a positive weight, shape (...)."""
        return np.count_nonzero(self.weights > 0.0, axis=-1)


def mixture_moments(
    weights: NDArray[np.float64], means: NDArray[np.float64], covs: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Mean and covariance of a Gaussian mixture.

    .. math::
        \bar x = \sum_j w_j m_j,\qquad
        \bar P = \sum_j w_j \left(P_j + (m_j - \bar x)(m_j - \bar x)^T\right)

    Parameters
    ----------
    weights : ndarray, shape (..., M)
        Summing to 1.
    means : ndarray, shape (..., M, n)
    covs : ndarray, shape (..., M, n, n)

    Returns
    -------
    mean, cov : ndarray, shapes (..., n) and (..., n, n)
    """
    mean = np.einsum("...j,...ji->...i", weights, means)
    d = means - mean[..., None, :]
    cov = np.einsum("...j,...jik->...ik", weights, covs + d[..., :, None] * d[..., None, :])
    return mean, symmetrize(cov)


def range_split(
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
    components: int,
) -> GaussianMixture:
    """Split a Gaussian prior along the line of sight into ``components`` (module notes).

    Parameters
    ----------
    mean : ndarray, shape (..., n)
        Prior mean (km, km/s).
    cov : ndarray, shape (..., n, n)
    observer_xy : ndarray, shape (..., 2)
        Observer position at the prior's time (km).
    components : int
        ``M >= 1``.

    Returns
    -------
    GaussianMixture
        ``weights (..., M)``, ``means (..., M, n)``, ``covs (..., M, n, n)``,
        components in increasing range.
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    batch = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2], np.shape(observer_xy)[:-1])
    n = mean.shape[-1]
    mean = np.broadcast_to(mean, (*batch, n))
    cov = np.broadcast_to(cov, (*batch, n, n))
    if components == 1:
        return GaussianMixture(np.ones((*batch, 1)), mean[..., None, :].copy(),
                               cov[..., None, :, :].copy())
    d = mean[..., :2] - observer_xy
    r_hat = np.hypot(d[..., 0], d[..., 1])
    h = np.zeros((*batch, n))
    h[..., :2] = d / r_hat[..., None]  # ρ = hᵀ x − uᵀ s: range along the line of sight
    Ph = np.einsum("...ij,...j->...i", cov, h)
    var_rho = np.einsum("...i,...i->...", h, Ph)
    sd_rho = np.sqrt(var_rho)
    g = Ph / var_rho[..., None]
    r_hi = r_hat + RANGE_SIGMAS * sd_rho
    r_lo = np.maximum(r_hat - RANGE_SIGMAS * sd_rho, r_hi / MAX_RANGE_RATIO)
    # Edges of equal ratio (r_hi / r_lo)^(1/M), shape (..., M+1).
    frac = np.arange(components + 1) / components
    edges = r_lo[..., None] * (r_hi / r_lo)[..., None] ** frac
    a = (edges[..., :-1] - r_hat[..., None]) / sd_rho[..., None]
    b = (edges[..., 1:] - r_hat[..., None]) / sd_rho[..., None]
    mass = ndtr(b) - ndtr(a)
    pa, pb = _phi(a), _phi(b)
    # Truncated-normal moments of ρ on each interval (standardised): the intervals
    # lie within ±3σ, so the mass is never small enough for cancellation to matter.
    shift = (pa - pb) / mass
    var_std = 1.0 + (a * pa - b * pb) / mass - shift * shift
    mu = r_hat[..., None] + sd_rho[..., None] * shift
    s2 = var_rho[..., None] * var_std
    means = mean[..., None, :] + g[..., None, :] * (mu - r_hat[..., None])[..., None]
    gg = g[..., :, None] * g[..., None, :]
    covs = cov[..., None, :, :] + (s2 - var_rho[..., None])[..., None, None] * gg[..., None, :, :]
    weights = mass / mass.sum(axis=-1, keepdims=True)
    return GaussianMixture(weights, means, symmetrize(covs))


def _phi(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Standard normal density."""
    return np.exp(-0.5 * x * x) / np.sqrt(2.0 * np.pi)


@dataclass(frozen=True)
class GaussianSumCKF:
    r"""Gaussian-sum CKF (Leong et al., IEEE SPL 2014) with range-parameterised components.

    Implements :class:`~bearingsonly.filters.interface.BearingFilter` on a
    :class:`GaussianMixture`; see the module notes for the splitting, weighting,
    pruning and merging. Weight update of component ``j`` with the bearing ``z``:

    .. math::
        w_j \leftarrow \frac{w_j\,\mathcal N(\mathrm{wrap}(z - \hat z_j); 0, P_{zz,j})}
                            {\sum_i w_i\,\mathcal N(\mathrm{wrap}(z - \hat z_i); 0, P_{zz,i})}

    Parameters
    ----------
    motion : MotionModel
    sensor : BearingSensor
    components : int
        Number of range components ``M`` (``[filter] components``); 1 is the CKF.
    prune_weight : float
        Components lighter than this are removed (``[filter] prune_weight``).
    merge_distance : float
        Mahalanobis distance below which two components merge
        (``[filter] merge_distance``; 0 disables merging).
    """

    motion: MotionModel
    sensor: BearingSensor
    components: int = 8
    prune_weight: float = 1e-4
    merge_distance: float = 0.5

    @cached_property
    def rule(self) -> PointRule:
        """The CKF's cubature rule, shared by every component."""
        return cubature(self.motion.ndim)

    def initialise(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        *,
        observer_xy: NDArray[np.float64] | None = None,
        rng: np.random.Generator | None = None,
    ) -> GaussianMixture:
        """Split the prior along the line of sight from ``observer_xy`` (:func:`range_split`).

        Raises
        ------
        ValueError
            Without ``observer_xy`` when ``components > 1``.
        """
        if observer_xy is None:
            if self.components > 1:
                raise ValueError("gsckf needs the observer position to split the prior in range")
            observer_xy = np.zeros(2)
        return range_split(mean, cov, np.asarray(observer_xy, dtype=float), self.components)

    def time_update(
        self, state: GaussianMixture, *, rng: np.random.Generator | None = None
    ) -> GaussianMixture:
        """The linear time update (9) of every live component; weights unchanged."""
        w = state.weights
        n = state.means.shape[-1]
        F, Q = self.motion.F, self.motion.Q
        means = np.ascontiguousarray(state.means).reshape(-1, n)
        covs = np.ascontiguousarray(state.covs).reshape(-1, n, n)
        rows = _rows_to_run(w)
        out_m, out_c = _flat_outputs(means, covs, rows)
        for sl in _chunks(means.shape[0] if rows is None else rows.size):
            if rows is None:  # written in place (slices of the outputs are views)
                linear_predict(means[sl], covs[sl], F, Q, out=(out_m[sl], out_c[sl]))
            else:
                idx = rows[sl]
                out_m[idx], out_c[idx] = linear_predict(means[idx], covs[idx], F, Q)
        return GaussianMixture(w, out_m.reshape(state.means.shape),
                               out_c.reshape(state.covs.shape))

    def measurement_update(
        self,
        state: GaussianMixture,
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
        *,
        rng: np.random.Generator | None = None,
    ) -> GaussianMixture:
        """Every live component's CKF update (10)–(18), its weight by its bearing
        likelihood, then pruning and merging (module notes)."""
        w = state.weights
        batch, M = w.shape[:-1], w.shape[-1]
        n = state.means.shape[-1]
        # One flat CKF batch over (runs · M) components; each component sees its
        # run's bearing and observer. One observer for every run (the usual case)
        # broadcasts in the kernel as it is: the same numbers, without a copy per
        # component. (A broadcast assignment copies the bearings in about half the
        # time of np.repeat, which copies element by element.)
        zf = np.empty((*batch, M))
        zf[...] = np.asarray(z, dtype=float)[..., None]
        zf = zf.reshape(-1)
        s = np.asarray(observer_xy, dtype=float)
        shared = s.ndim == 1
        sf = s if shared else np.repeat(
            np.broadcast_to(s, (*batch, 2)).reshape(-1, 2), M, axis=0)
        means = np.ascontiguousarray(state.means).reshape(-1, n)
        covs = np.ascontiguousarray(state.covs).reshape(-1, n, n)
        rows = _rows_to_run(w)
        out_m, out_c = _flat_outputs(means, covs, rows)
        # Innovations and their variances, the likelihood's terms. Slots not run (only
        # on the gathered path) are removed ones, never read; P_zz = 1 keeps their log
        # finite.
        nu = np.empty(w.size)
        Pzz = np.empty(w.size) if rows is None else np.ones(w.size)
        wf = np.ascontiguousarray(w, dtype=float).reshape(-1, M)
        # What the merge pre-test reads (_pretest_data), taken from each slice while
        # it is in cache: read afterwards, the outputs would all come from memory.
        merging = self.merge_distance > 0.0 and M > 1
        d2_cut = self.merge_distance * self.merge_distance
        pre = np.empty((3, M, wf.shape[0])) if merging else None
        for sl in _chunks(means.shape[0] if rows is None else rows.size):
            idx = sl if rows is None else rows[sl]  # gathered: copies of the live ones
            m_in, c_in, z_in = means[idx], covs[idx], zf[idx]
            s_in = sf if shared else sf[idx]
            if not _inputs_ok(m_in, c_in, z_in, s_in.reshape(-1, 2)):
                # The kernel's own checks, compiled into one pass (module notes,
                # "Batching"); on a failure, numpy's raise their errors.
                check_bearings(m_in, z_in, s_in)
                safe_cholesky(c_in)
            if rows is None:  # written in place (slices of the outputs are views)
                _, _, nu[sl], Pzz[sl] = sigma_point_terms(
                    self.rule, self.sensor, m_in, c_in, z_in, s_in,
                    out=(out_m[sl], out_c[sl]), check=False)
                if merging:
                    _pretest_data(out_m[sl], out_c[sl], wf, sl.start, d2_cut, pre)
            else:
                m, c, nu[idx], Pzz[idx] = sigma_point_terms(
                    self.rule, self.sensor, m_in, c_in, z_in, s_in, check=False)
                out_m[idx], out_c[idx] = m, c
        if merging and rows is not None:  # the rare gathered path: all at once
            _pretest_data(out_m, out_c, wf, 0, d2_cut, pre)
        mf = out_m.reshape(-1, M, n)
        cf = out_c.reshape(-1, M, n, n)
        # The logarithms and the exponential stay numpy's, the compiled passes around
        # them do the rest: compiled code would call libm's, from which numpy's own
        # SIMD exp and log (AVX-512 CPUs) can differ in the last bit.
        w_new = np.empty_like(wf)
        np.log(wf, out=w_new, where=wf > 0.0)  # removed slots: set by _log_weights
        _log_weights(wf, nu, Pzz, np.log(Pzz), w_new)
        np.exp(w_new, out=w_new)
        _normalise_prune(w_new, self.prune_weight)
        if merging:
            cand = np.zeros((wf.shape[0], M * (M - 1) // 2), dtype=np.bool_)
            if _merge_candidates(pre, w_new, mf, cf, d2_cut, cand):
                w_new, mf, cf = _merge_pairs(w_new, mf, cf, cand, d2_cut)
        _copy_heaviest(wf, w_new, mf, cf)
        return GaussianMixture(w_new.reshape(w.shape), mf.reshape(state.means.shape),
                               cf.reshape(state.covs.shape))

    def moments(self, state: GaussianMixture) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The mixture's mean and covariance (:func:`mixture_moments`)."""
        return mixture_moments(state.weights, state.means, state.covs)


def _rows_to_run(w: NDArray[np.float64]) -> NDArray[np.int64] | None:
    """Flat indices of the components to run, or None for all of them.

    A removed slot holds a copy of its run's heaviest component (a valid belief) and
    goes on updating it at zero weight, so running it is harmless; while most slots
    are live (over 3/4) that is cheaper than gathering and scattering the live ones.
    """
    flat = w.reshape(-1)
    if 4 * _count_positive(flat) > 3 * flat.size:  # (w > 0).mean() > 0.75, in integers
        return None
    return np.flatnonzero(flat > 0.0)


@njit(cache=True, nogil=True)
def _count_positive(a: NDArray[np.float64]) -> int:
    """``np.count_nonzero(a > 0)`` in one pass, without the mask (called twice a step)."""
    count = 0
    for v in a:
        count += v > 0.0
    return count


def _flat_outputs(
    means: NDArray[np.float64], covs: NDArray[np.float64], rows: NDArray[np.int64] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Output arrays for a flat update: fresh when every row is rewritten, else copies
    (the rows not run keep their values)."""
    if rows is None:
        return np.empty_like(means), np.empty_like(covs)
    return means.copy(), covs.copy()


@njit(cache=True, nogil=True, inline="always")
def _count_nonfinite(bits: NDArray[np.uint64]) -> int:
    """How many of the doubles whose bits are ``bits`` are NaN or ±inf (all-ones
    exponent): an integer test without branches, which compiles to SIMD."""
    exponent = np.uint64(0x7FF0000000000000)
    count = 0
    for k in range(bits.size):
        count += (bits[k] & exponent) == exponent
    return count


@njit(cache=True, nogil=True)
def _inputs_ok(
    means: NDArray[np.float64], covs: NDArray[np.float64], z: NDArray[np.float64],
    s: NDArray[np.float64],
) -> bool:
    """Whether ``means (K, n)``, ``covs (K, n, n)``, bearings ``z (K,)`` (all
    C-contiguous) and observers ``s (K, 2)`` or ``(1, 2)`` (one for all) pass the CKF
    kernel's input checks (:func:`check_bearings`, a finite covariance for
    :func:`safe_cholesky`).

    The same tests on the same numbers (finite values; ``Δx² + Δy² < 10⁻¹²`` for the
    observer on the estimate, ``Δ = x̂ − s``), so it fails exactly where they would
    raise, in one compiled pass over the slice (numpy's, per slice, cost 0.26 CKF
    step-times a step; module notes, "Batching").
    """
    bad = _count_nonfinite(z.view(np.uint64))
    bad += _count_nonfinite(means.reshape(-1).view(np.uint64))
    bad += _count_nonfinite(covs.reshape(-1).view(np.uint64))
    step = 1 if s.shape[0] > 1 else 0
    for k in range(means.shape[0]):
        dx = means[k, 0] - s[k * step, 0]
        dy = means[k, 1] - s[k * step, 1]
        bad += dx * dx + dy * dy < 1e-12
    return bad == 0


def _chunks(size: int) -> list[slice]:
    """Consecutive slices of at most ``CHUNK`` elements covering ``range(size)``."""
    return [slice(i, min(i + CHUNK, size)) for i in range(0, size, CHUNK)]


@lru_cache(maxsize=8)
def _pairs(M: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``np.triu_indices(M, k=1)``, cached: the pairs ``(i, j)``, ``i < j``, of ``M``
    slots, in the order of the merge candidates' columns."""
    return np.triu_indices(M, k=1)


@njit(cache=True, nogil=True)
def _log_weights(
    w: NDArray[np.float64], nu: NDArray[np.float64], Pzz: NDArray[np.float64],
    log_Pzz: NDArray[np.float64], out: NDArray[np.float64],
) -> None:
    """``out (B, M)``, holding ``log w`` on entry where ``w > 0``: ``log w_j +
    log N(ν_j; 0, P_zz,j)`` minus its row's maximum, ``-inf`` at removed slots
    (``w_j = 0``, whatever ``out`` held there).

    ``nu``, ``Pzz`` and ``log_Pzz`` are flat ``(B·M,)``. The same operations, in the
    same order, as numpy's ``-0.5 (ν²/P_zz + log P_zz + log 2π)`` and ``max``: the same
    bits, in two passes per row instead of a dozen over temporaries.
    """
    B, M = w.shape
    for b in range(B):
        for j in range(M):
            k = b * M + j
            if w[b, j] > 0.0:
                out[b, j] += -0.5 * (nu[k] * nu[k] / Pzz[k] + log_Pzz[k] + _LOG_2PI)
            else:
                out[b, j] = -np.inf
        top = _row_max(out, b)
        for j in range(M):
            out[b, j] -= top


@njit(cache=True, nogil=True, inline="always")
def _row_max(a: NDArray[np.float64], b: int) -> float:
    """``a[b].max()`` as numpy's ``max``: the largest, or the first NaN if there is one."""
    top = a[b, 0]
    for j in range(1, a.shape[1]):
        if top == top and (a[b, j] > top or a[b, j] != a[b, j]):
            top = a[b, j]
    return top


@njit(cache=True, nogil=True, inline="always")
def _block_sum(a: NDArray[np.float64], b: int, lo: int, n: int) -> float:
    """``a[b, lo:lo+n].sum()`` for ``n <= 128`` as numpy sums it: in order below 8
    terms, else in 8 interleaved partial sums added as a tree, then the rest in order."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[b, i]
        return res
    r0, r1, r2, r3 = a[b, lo], a[b, lo + 1], a[b, lo + 2], a[b, lo + 3]
    r4, r5, r6, r7 = a[b, lo + 4], a[b, lo + 5], a[b, lo + 6], a[b, lo + 7]
    i = lo + 8
    while i < lo + n - n % 8:
        r0 += a[b, i]
        r1 += a[b, i + 1]
        r2 += a[b, i + 2]
        r3 += a[b, i + 3]
        r4 += a[b, i + 4]
        r5 += a[b, i + 5]
        r6 += a[b, i + 6]
        r7 += a[b, i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += a[b, i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _long_sum(a: NDArray[np.float64], b: int, n: int) -> float:
    """``a[b, :n].sum()`` for ``n > 128`` as numpy sums it: cut in two halves (the
    first a multiple of 8) summed separately and added, down to blocks of at most 128
    (:func:`_block_sum`).

    The halving tree is walked with explicit stacks, not by recursion: numba cannot
    load a cached recursive function (it segfaults, numba issue #6061).
    """
    los = np.empty(64, dtype=np.int64)  # pieces pending: start, length, halves begun
    lens = np.empty(64, dtype=np.int64)
    done = np.empty(64, dtype=np.int64)
    vals = np.empty(64)  # sums of the finished pieces, in order
    top, nv = 0, 0
    los[0], lens[0], done[0] = 0, n, 0
    while top >= 0:
        start, size = los[top], lens[top]
        if size <= 128:
            vals[nv] = _block_sum(a, b, start, size)
            nv += 1
            top -= 1
            continue
        if done[top] == 2:  # both halves summed: first + second, as numpy adds them
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            top -= 1
            continue
        half = size // 2
        half -= half % 8
        done[top] += 1
        if done[top] == 1:
            los[top + 1], lens[top + 1] = start, half
        else:
            los[top + 1], lens[top + 1] = start + half, size - half
        done[top + 1] = 0
        top += 1
    return vals[0]


@njit(cache=True, nogil=True, inline="always")
def _row_sum(a: NDArray[np.float64], b: int) -> float:
    """``a[b].sum()`` bit for bit as numpy sums a contiguous axis (its pairwise
    summation, :func:`_block_sum` and :func:`_long_sum`)."""
    n = a.shape[1]
    return _block_sum(a, b, 0, n) if n <= 128 else _long_sum(a, b, n)


@njit(cache=True, nogil=True)
def _normalise_prune(w: NDArray[np.float64], floor: float) -> None:
    """Per row of ``w (B, M)`` (unnormalised weights, in place): normalise, then
    (``floor > 0``) prune: weights below ``floor``, never the largest, go to 0, and
    the rest are renormalised.

    numpy's arithmetic in one pass: the same divisions, its pairwise sum
    (:func:`_row_sum`) and its ``max`` (NaN-propagating), so the same bits as
    ``w / w.sum(-1)`` and ``np.where(keep, w, 0)`` renormalised.
    """
    B, M = w.shape
    for b in range(B):
        total = _row_sum(w, b)
        for j in range(M):
            w[b, j] = w[b, j] / total
        if floor > 0.0:
            top = _row_max(w, b)
            for j in range(M):
                if not (w[b, j] >= floor or w[b, j] == top):
                    w[b, j] = 0.0
            total = _row_sum(w, b)
            for j in range(M):
                w[b, j] = w[b, j] / total


@njit(cache=True, nogil=True)
def _pretest_data(
    m: NDArray[np.float64], c: NDArray[np.float64], w_old: NDArray[np.float64], k0: int,
    d2_cut: float, out: NDArray[np.float64],
) -> None:
    """For the flat components ``k0 + i`` (means ``m (L, n)``, covariances
    ``c (L, n, n)``; run ``b``, slot ``j`` of ``w_old (B, M)``): the position and the
    bound of the merge pre-test (:func:`_merge_candidates`) into
    ``out[:, j, b] = x, y, s t + 10⁻³⁰⁰`` with ``t = Σ_d |c_dd|`` and
    ``s = d2_cut (1 + 10⁻¹²)``.

    A slot removed before this step gets the bound ``-inf``, which fails the
    pre-test. Slot-major (``out (3, M, B)``), the pre-test's loop over runs compiles
    to SIMD.
    """
    M = w_old.shape[1]
    slack = d2_cut * (1.0 + 1e-12)
    b, j = k0 // M, k0 % M  # stepped, not divided, per component (a division is slow)
    for i in range(m.shape[0]):
        if i > 0:
            j += 1
            if j == M:
                b, j = b + 1, 0
        out[0, j, b] = m[i, 0]
        out[1, j, b] = m[i, 1]
        if w_old[b, j] > 0.0:
            t = 0.0
            for d in range(c.shape[1]):
                t += abs(c[i, d, d])
            out[2, j, b] = slack * t + 1e-300
        else:
            out[2, j, b] = -np.inf


@njit(cache=True, nogil=True)
def _merge_candidates(
    pre: NDArray[np.float64], w: NDArray[np.float64], m: NDArray[np.float64],
    c: NDArray[np.float64], d2_cut: float, cand: NDArray[np.bool_],
) -> bool:
    """Mark in ``cand (B, P)`` (all False on entry) the merge candidates of each row:
    the pairs ``(i, j)``, ``i < j``, in the order of ``np.triu_indices(M, 1)``, of live
    components (``w (B, M)`` after pruning) with ``|Δp|² <= d2_cut tr(P_i + P_j)``
    (positions ``Δp``; means ``m (B, M, n)``, covariances ``c (B, M, n, n)``).

    That is the necessary condition of a Mahalanobis distance below ``√d2_cut``, since
    ``d² = Δmᵀ A⁻¹ Δm >= |Δm|² / tr A`` with ``A = P_i + P_j``: cheap (positions and
    traces), it rules out most pairs before any solve (the components of a range
    split are several σ apart).

    Returns
    -------
    bool
        Whether any pair is a candidate (then :func:`_merge_pairs`).

    Notes
    -----
    The exact test sums the trace of a pair term by term, as it always did (the same
    bits decide), but only in the rows where some pair passes a pre-test on the
    per-component bounds of :func:`_pretest_data` (``pre (3, M, B)``):
    ``|Δp|² <= u_i + u_j``, over all runs at once, pair by pair, which compiles to
    SIMD. Its bound exceeds the exact test's ``d2_cut tr(P_i + P_j)`` whatever the
    rounding (the roundings of both sides total ~``(2n + 4) 10⁻¹⁶`` of it, far inside
    the ``10⁻¹²`` margin, and ``10⁻³⁰⁰`` covers subnormal traces, where they are
    absolute), so a pair it rejects fails the exact test too: the candidates are
    exactly those of the exact test alone. A slot pruned at this step still has its
    bound there; the exact test drops it.
    """
    B, M = w.shape
    n = m.shape[2]
    near = np.zeros(B, dtype=np.int64)
    x, y, t = pre[0], pre[1], pre[2]
    for i in range(M):
        for j in range(i + 1, M):
            for b in range(B):
                dx = x[i, b] - x[j, b]
                dy = y[i, b] - y[j, b]
                near[b] += not dx * dx + dy * dy > t[i, b] + t[j, b]
    found = False
    for b in range(B):
        if near[b] == 0:
            continue
        p = 0
        for i in range(M):
            for j in range(i + 1, M):
                if w[b, i] > 0.0 and w[b, j] > 0.0:
                    dx = m[b, i, 0] - m[b, j, 0]
                    dy = m[b, i, 1] - m[b, j, 1]
                    tr = 0.0
                    for d in range(n):
                        tr += c[b, i, d, d] + c[b, j, d, d]
                    cand[b, p] = dx * dx + dy * dy <= d2_cut * tr
                    found |= cand[b, p]
                p += 1
    return found


@njit(cache=True, nogil=True)
def _copy_heaviest(
    w_old: NDArray[np.float64], w: NDArray[np.float64], m: NDArray[np.float64],
    c: NDArray[np.float64],
) -> None:
    """Copy, per row, the heaviest component (``np.argmax``: the first) into the slots
    removed at this step (``w = 0`` where ``w_old > 0``), in place.

    A removed slot then holds a belief as sound as the best one, should it be run at
    zero weight (:func:`_rows_to_run`).
    """
    B, M = w.shape
    n = m.shape[2]
    for b in range(B):
        h = -1
        for j in range(M):
            if w[b, j] == 0.0 and w_old[b, j] > 0.0:
                if h < 0:
                    h = 0
                    for i in range(M):
                        if w[b, i] != w[b, i]:  # np.argmax stops at the first NaN
                            h = i
                            break
                        if w[b, i] > w[b, h]:
                            h = i
                for d in range(n):
                    m[b, j, d] = m[b, h, d]
                    for e in range(n):
                        c[b, j, d, e] = c[b, h, d, e]


def _merge_pairs(
    w: NDArray[np.float64],
    means: NDArray[np.float64],
    covs: NDArray[np.float64],
    cand: NDArray[np.bool_],
    d2_cut: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Merge, per row of ``w (B, M)``, the closest candidate pair (``cand (B, P)``, of
    :func:`_merge_candidates`) if its ``d² < d2_cut``; new arrays, the inputs untouched.

    Rare (no run of the filter benchmark has a candidate), so plain numpy.
    """
    iu, ju = _pairs(w.shape[1])
    d2 = np.full(cand.shape, np.inf)
    r_c, p_c = np.nonzero(cand)
    A = covs[r_c, iu[p_c]] + covs[r_c, ju[p_c]]
    dmc = means[r_c, iu[p_c]] - means[r_c, ju[p_c]]
    d2[cand] = np.einsum("ci,ci->c", dmc, np.linalg.solve(A, dmc[..., None])[..., 0])
    best = np.argmin(d2, axis=-1)
    rows = np.flatnonzero(d2[np.arange(d2.shape[0]), best] < d2_cut)
    if rows.size == 0:
        return w, means, covs
    i, j = iu[best[rows]], ju[best[rows]]
    wi, wj = w[rows, i], w[rows, j]
    wt = wi + wj
    m = (wi[:, None] * means[rows, i] + wj[:, None] * means[rows, j]) / wt[:, None]
    di, dj = means[rows, i] - m, means[rows, j] - m
    P = (
        wi[:, None, None] * (covs[rows, i] + di[:, :, None] * di[:, None, :])
        + wj[:, None, None] * (covs[rows, j] + dj[:, :, None] * dj[:, None, :])
    ) / wt[:, None, None]
    w, means, covs = w.copy(), means.copy(), covs.copy()
    w[rows, i], w[rows, j] = wt, 0.0
    means[rows, i] = m
    covs[rows, i] = symmetrize(P)
    return w, means, covs
