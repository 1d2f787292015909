"""Regularised particle filter, batched as ``(runs, particles, n)``.

The regularised PF of Musso, Oudjane and Le Gland ("Improving regularised particle
filters", in *Sequential Monte Carlo Methods in Practice*, Springer 2001) as used
for bearings-only tracking by Ristic, Arulampalam and Gordon, *Beyond the Kalman
Filter*, Artech House 2004 (ch. 3 for the filter, ch. 6 for bearings-only tracking).

One step, for every run at once:

1. time update: each particle through the motion model (1), with its own process
   noise ``L w``, ``L Lᵀ = Q`` (the transition prior is the proposal);
2. weights: ``w_i ∝ w_i exp(−ν_i² / 2σ²)`` with the wrapped innovation
   ``ν_i = wrap(z − h(x_i))`` of (2);
3. when the effective sample size ``1 / Σ w_i²`` falls below
   ``resampling_threshold × N``: systematic resampling, then regularisation: every
   particle ``x_i`` becomes ``a x_i + (1 − a) x̄ + h D ε_i`` with ``D Dᵀ`` the weighted
   particle covariance and ``x̄`` the weighted mean before resampling,
   ``ε_i ~ N(0, I)``, ``a = sqrt(1 − h²)`` and the bandwidth
   ``h = regularisation × (4 / (N (n + 2)))^{1/(n+4)}``, the optimal one for a
   Gaussian kernel
   (Silverman's rule; Ristic et al. use the Epanechnikov kernel, whose bandwidth
   differs by a constant factor; ``regularisation = 0`` is the plain SIR filter).

Random numbers come only from the ``rng`` handed to each call: its bit generator's
64-bit words, in a fixed order (initial particles; process noise, run by run and
particle by particle; per resampling, the systematic offsets; a pending kernel's
noise), so the same seed gives the same bits on any executor.

Decisions
---------
Costs below are CPU time on the 2-core AMD EPYC (Zen 1, 2 GHz) of
``benchmarks/results/filters.md``, 10,000 particles and 20 runs batched.

* The innovation is computed as the angle between the particle's line of sight
  and the measured one, ``ν = atan2(sin z Δy − cos z Δx, cos z Δy + sin z Δx)``:
  one arctan2, already in [−π, π] (a target due south straddles ±π). The arctan2
  is compiled into the weight loop (Cephes' rational arctan after reduction to
  ``|u| <= tan(π/8)``; within 2 ulp of numpy's) and written without branches, and
  so is ``exp`` (Cephes' Padé form after a Cody-Waite reduction; within 2 ulp of
  libm's), so the weight loop vectorises: 6.6 ns per arctan2 against numpy's 29,
  4.7 per exp against 9.8, 18 ns per particle for the whole reweighting (30 when
  the arctan2 branched and exp was libm's). numba's default error model would put
  a branch to raise ZeroDivisionError at every division and stop the
  vectorisation: these loops use the numpy error model. The four-lane partial sums
  of the weights and their squares are in a fixed order (the same bits on any
  machine).
* Systematic resampling walks each run's cumulative weights once (O(N), compiled):
  the indices ``searchsorted`` would give row by row.
* Random bits: for numpy's default bit generator, PCG64, the loops run PCG64's own
  recurrence on a copy of its state and write the state back (module section
  "random bits"): the words ``rng.bit_generator.random_raw()`` would give, 3.0 ns
  each instead of 5.5 through the bit generator's function pointer (which other bit
  generators use: the same stream, slower).
* Normal deviates (process noise, kernel, initial particles) come from a 256-layer
  ziggurat (Marsaglia and Tsang 2000) compiled into the loops, two per 64-bit word:
  each 32-bit half gives 8 bits of layer, 1 of sign and 23 of abscissa, the layout
  of numpy's own float32 ziggurat (the abscissa is resolved to 2^-23 of its layer,
  ≤ 4e-7 standard deviations; the tail and wedge take 53-bit uniforms). 4.8-5.4 ns
  per normal here, against 9 for the previous one-uniform-per-normal ziggurat
  (44-bit abscissa from ``rng.random()``) and 17 for numpy's ``standard_normal``.
  The process noise takes as many normals as Q has rank (:func:`noise_factor`; 4
  for the constant-velocity model, whose Q is full rank), drawn inside the one
  compiled pass that propagates each run's particles (22 ns per particle-step,
  normals included; 50 before). Compiled calls are dear here (numba copies every
  array's descriptor and counts references): the pair's fast path is written out
  where it is used, and the rare slow path, a call, reads the tables compiled in
  rather than as arguments, which alone made the whole loop 10 % faster.
* Tried and dropped (measured): deferring the ziggurat's misses to the end of a
  run's draws (so that blocks of words could be drawn by PCG64 jumped ahead, in
  parallel) gained nothing single-threaded; a 9-bit table lookup folding the sign
  in was 13 % slower in the propagation loop; copying the rows that a resampling
  keeps while the weights pass had them in cache saved 2 % of the measurement
  update; a ``prange`` over runs in the reweighting was 2x slower in wall time with
  the second core busy (this machine's other work) and spins the OpenMP threads
  between calls. The filter runs on one core; the normals are serial by
  construction (one stream, fixed order, batched equal to run-by-run).
* Shrinkage ``a = sqrt(1 − h²)`` (Liu and West, "Combined parameter and state
  estimation in simulation-based filtering", in *Sequential Monte Carlo Methods in
  Practice*, 2001): the kernel alone adds ``h² D Dᵀ`` to the cloud's covariance at
  every resampling (13 % at 2,000 particles), which made the filter measurably
  over-dispersed (time-averaged NEES 2.8 where a consistent filter gives 4, on
  ``tests/test_pf.py``'s long-baseline case); shrinking toward the mean first keeps
  the mean and covariance of the cloud and still spreads its copies.
* The kernel's draw is merged into the next time update: a resampled particle
  ``x̃_i`` would become ``x̃_i + h D ε_i`` and then ``F(x̃_i + h D ε_i) + L w_i``; the
  two Gaussian terms are one, ``N(0, F h²DDᵀ Fᵀ + Q)``, drawn once. The belief in
  between is the kernel density ``Σ w_i N(x̃_i, h²DDᵀ)`` itself (the regularised
  filter's posterior), whose moments :meth:`ParticleFilter.moments` reports
  exactly; a measurement update that meets a pending kernel draws it first. The
  distribution of every step is the regularised PF's; the number of normal draws
  per particle and step is 4 instead of 8 (they are most of the cost).
* The kernel's ``D`` is the Cholesky factor of the weighted covariance, with a
  relative diagonal jitter of 1e-12 so that a cloud collapsed along one axis
  (``q = 0`` and a static target) still factorises.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic
from numba.np.random.generator_core import next_uint64
from numpy.typing import NDArray

from bearingsonly.filters.gaussian import safe_cholesky, symmetrize
from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = [
    "ParticleCloud",
    "ParticleFilter",
    "effective_sample_size",
    "kernel_bandwidth",
    "noise_factor",
    "particle_moments",
    "systematic_resample",
]


@dataclass(frozen=True)
class ParticleCloud:
    """A weighted particle belief.

    Attributes
    ----------
    particles : ndarray, shape (..., N, n)
        States (km, km/s).
    weights : ndarray, shape (..., N)
        Normalised weights (sum 1 over the last axis).
    resampled : ndarray of bool, shape (...)
        Whether the last measurement update resampled.
    kernel : ndarray, shape (..., n, n), optional
        Lower factor ``h D`` of the regularisation kernel still to be applied to
        every particle (zero where the last update did not resample), see the
        module notes; None when nothing is pending.
    """

    particles: NDArray[np.float64]
    weights: NDArray[np.float64]
    resampled: NDArray[np.bool_]
    kernel: NDArray[np.float64] | None = None


def effective_sample_size(weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """``1 / Σ_i w_i²`` of normalised weights ``(..., N)``; shape (...)."""
    return 1.0 / np.einsum("...i,...i->...", weights, weights)


def kernel_bandwidth(particles: int, n: int) -> float:
    """Optimal bandwidth of a Gaussian kernel, ``(4 / (N (n + 2)))^{1/(n+4)}``."""
    return float((4.0 / (particles * (n + 2))) ** (1.0 / (n + 4)))


def particle_moments(
    particles: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean ``(..., n)`` and covariance ``(..., n, n)`` of particles ``(..., N, n)``."""
    N, n = particles.shape[-2:]
    batch = weights.shape[:-1]
    mean, cov = _weighted_moments(
        np.ascontiguousarray(particles).reshape(-1, N, n),
        np.ascontiguousarray(weights).reshape(-1, N),
    )
    return mean.reshape(*batch, n), symmetrize(cov.reshape(*batch, n, n))


def systematic_resample(weights: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.int64]:
    """Systematic resampling indices, batched over rows (Kitagawa 1996).

    Particle ``i`` of row ``r`` is copy ``j`` where ``c_{j−1} <= (u_r + i)/N < c_j``
    for the cumulative weights ``c`` of the row (the last copy covers the
    positions round-off leaves past ``c_{N−1}``). One O(N) walk per row, compiled:
    the same indices as ``searchsorted(c, (u_r + i)/N, side="right")`` row by row.

    Parameters
    ----------
    weights : ndarray, shape (R, N)
        Normalised weights.
    u : ndarray, shape (R,)
        One uniform draw in [0, 1) per row.

    Returns
    -------
    ndarray of int, shape (R, N)
        Indices into the row's particles, non-decreasing.
    """
    return _systematic_indices(np.ascontiguousarray(weights, dtype=float),
                               np.ascontiguousarray(u, dtype=float))


def noise_factor(cov: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """A factor ``G`` of a covariance with as few columns as its rank.

    Parameters
    ----------
    cov : ndarray, shape (n, n)
        Positive semi-definite (km², km²/s, km²/s²).

    Returns
    -------
    G : ndarray, shape (n, n)
        ``G Gᵀ = cov`` using only the first ``m`` columns (the others zero): the lower
        Cholesky factor when every eigenvalue is above ``1e-12 ×`` the largest, else
        the eigenvectors of those that are, scaled by their square roots.
    m : int
        The rank: the number of normals a draw ``G w`` needs (0 for ``cov = 0``).
    """
    n = cov.shape[-1]
    if not np.any(cov):
        return np.zeros((n, n)), 0
    lam, U = np.linalg.eigh(symmetrize(cov))
    keep = lam > 1e-12 * lam.max()
    m = int(keep.sum())
    if m == n:
        return np.linalg.cholesky(cov), n
    G = np.zeros((n, n))
    G[:, :m] = U[:, keep] * np.sqrt(lam[keep])
    return G, m


@dataclass(frozen=True)
class ParticleFilter:
    """Regularised particle filter for a linear-Gaussian motion model and bearings.

    Implements :class:`~bearingsonly.filters.interface.BearingFilter` on a
    :class:`ParticleCloud` (module notes).

    Parameters
    ----------
    motion : MotionModel
    sensor : BearingSensor
    particles : int
        Particles per run ``N`` (``[filter] particles``).
    resampling_threshold : float
        Resample when the effective sample size is below this fraction of ``N``
        (``[filter] resampling_threshold``; 0 never, 1 at every step).
    regularisation : float
        Multiplier of the optimal kernel bandwidth (``[filter] regularisation``;
        0 = no kernel, the SIR filter).
    """

    motion: MotionModel
    sensor: BearingSensor
    particles: int = 10_000
    resampling_threshold: float = 0.5
    regularisation: float = 1.0

    @cached_property
    def _noise_factor(self) -> tuple[NDArray[np.float64], int]:
        """``(G (n, n), m)``: process noise ``G w``, ``w ~ N(0, I_m)``, ``m = rank Q``."""
        return noise_factor(self.motion.Q)

    def initialise(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        *,
        observer_xy: NDArray[np.float64] | None = None,
        rng: np.random.Generator | None = None,
    ) -> ParticleCloud:
        """``N`` equally weighted draws from the prior ``N(mean (..., n), cov (..., n, n))``."""
        rng = _require(rng)
        mean = np.asarray(mean, dtype=float)
        cov = np.asarray(cov, dtype=float)
        batch = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2])
        n = mean.shape[-1]
        L = np.broadcast_to(safe_cholesky(cov), (*batch, n, n))
        eps = _normals(rng, int(np.prod(batch, dtype=np.int64)) * self.particles * n)
        # matmul, not einsum: one BLAS call per run instead of einsum's generic loop
        x = mean[..., None, :] + eps.reshape(*batch, self.particles, n) @ np.swapaxes(L, -1, -2)
        w = np.full((*batch, self.particles), 1.0 / self.particles)
        return ParticleCloud(x, w, np.zeros(batch, dtype=bool))

    def time_update(
        self, state: ParticleCloud, *, rng: np.random.Generator | None = None
    ) -> ParticleCloud:
        """Each particle through (1) with its own process noise, merged with the
        pending kernel draw (module notes); no draws when neither is there."""
        x = state.particles
        batch, (N, n) = x.shape[:-2], x.shape[-2:]
        F = self.motion.F
        L, m = self._noise_factor
        B = int(np.prod(batch, dtype=np.int64))
        G = np.broadcast_to(L, (B, n, n)).copy()
        rank = np.full(B, m, dtype=np.int64)
        if state.kernel is not None:
            K = state.kernel.reshape(B, n, n)
            rows = np.flatnonzero(np.any(K != 0.0, axis=(-2, -1)))
            if rows.size:
                FK = F @ K[rows]
                cov = symmetrize(FK @ np.swapaxes(FK, -1, -2) + self.motion.Q)
                for r, c in zip(rows, cov, strict=True):
                    G[r], rank[r] = noise_factor(c)
        if not rank.any():
            out = (x.reshape(-1, n) @ F.T).reshape(x.shape)
        else:
            xf = np.ascontiguousarray(x).reshape(B, N, n)
            rng = _require(rng)
            with _bits(rng) as (native, st):
                out = _propagate(xf, F, G, rank, rng, native, st, _ZIG_K, _ZIG_W)
            out = out.reshape(x.shape)
        return ParticleCloud(out, state.weights, state.resampled)

    def measurement_update(
        self,
        state: ParticleCloud,
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
        *,
        rng: np.random.Generator | None = None,
    ) -> ParticleCloud:
        """Weights by the bearing likelihood, then resampling and regularisation
        where the effective sample size is low (module notes)."""
        if state.kernel is not None:
            state = _draw_kernel(state, _require(rng))
        x, w = state.particles, state.weights
        batch, (N, n) = w.shape[:-1], x.shape[-2:]
        z = np.asarray(z, dtype=float)
        if not np.all(np.isfinite(z)):
            raise ValueError("bearing z contains NaN or inf")
        xf = np.ascontiguousarray(x).reshape(-1, N, n)
        B = xf.shape[0]
        zf = np.broadcast_to(z, batch).reshape(B)
        sf = np.ascontiguousarray(
            np.broadcast_to(np.asarray(observer_xy, dtype=float), (*batch, 2)).reshape(B, 2))
        wf = np.empty((B, N))
        ess = _reweight(xf, np.ascontiguousarray(w).reshape(B, N), np.sin(zf), np.cos(zf), sf,
                        0.5 / self.sensor.R, wf)
        # Threshold 1 resamples at every step: with equal weights the ESS is N only up
        # to round-off, which a bare ``<`` would leave to chance.
        need = (ess < self.resampling_threshold * N) | (self.resampling_threshold >= 1.0)
        if not need.any():
            return ParticleCloud(x, wf.reshape(w.shape), need.reshape(batch))
        rng = _require(rng)
        rows = np.flatnonzero(need)
        u = rng.random(rows.size)
        idx = systematic_resample(wf[rows], u)
        out = np.empty_like(xf)
        for b in np.flatnonzero(~need):  # the resampled rows are written below
            out[b] = xf[b]
        kernel = None
        if self.regularisation > 0.0:
            centre, S = particle_moments(xf[rows], wf[rows])
            h = min(self.regularisation * kernel_bandwidth(N, n), 1.0)
            _resample_rows(out, xf, rows, idx, centre, np.sqrt(1.0 - h * h))
            kernel = np.zeros((B, n, n))
            kernel[rows] = h * _kernel_factor(S)
            kernel = kernel.reshape(*batch, n, n)
        else:
            _resample_rows(out, xf, rows, idx, np.zeros((rows.size, n)), 1.0)
        wf[rows] = 1.0 / N
        return ParticleCloud(out.reshape(x.shape), wf.reshape(w.shape), need.reshape(batch),
                             kernel)

    def moments(self, state: ParticleCloud) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Weighted mean and covariance of the particles (:func:`particle_moments`),
        plus the pending kernel's covariance ``h² D Dᵀ`` (module notes)."""
        mean, cov = particle_moments(state.particles, state.weights)
        if state.kernel is not None:
            cov = cov + state.kernel @ np.swapaxes(state.kernel, -1, -2)
        return mean, cov


def _kernel_factor(S: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lower Cholesky factor of ``S (R, n, n)`` with a 1e-12 relative diagonal jitter."""
    d = np.diagonal(S, axis1=-2, axis2=-1)
    tiny = np.finfo(float).tiny
    return np.linalg.cholesky(S + np.eye(S.shape[-1]) * (1e-12 * d + tiny)[..., None, :])


# ---------------------------------------------------------------- compiled inner loops
# Each particle's 4x4 products, its normal draws and its likelihood in one pass over
# (runs, N, n) (numpy would make a dozen passes, each with a temporary of that size).

# ---- random bits: the Generator's own 64-bit words
# Every draw reads the 64-bit words ``rng.bit_generator.random_raw()`` would return,
# in order. For the PCG64 bit generator (``np.random.default_rng``'s) the filter runs
# PCG64's own recurrence (O'Neill 2014, the XSL-RR 128/64 variant numpy ships) on a
# copy of the generator's state inlined in the loops, and writes the advanced state
# back, holding the bit generator's lock meanwhile (:func:`_bits`): the same words as
# through the bit generator's function pointer (5.5 ns per word measured here), at
# 3.0 ns. Any other bit generator is read through that
# pointer (:func:`numba.np.random.generator_core.next_uint64`), word for word the same
# stream.
_PCG_MULT_HI = np.uint64(2549297995355413924)  # PCG_DEFAULT_MULTIPLIER_128, numpy's pcg64.h
_PCG_MULT_LO = np.uint64(4865540595714422341)
_MASK64 = (1 << 64) - 1


@intrinsic
def _mulhi(typingctx, a, b):
    """High 64 bits of the 128-bit product of two uint64 (one ``mul`` instruction)."""
    sig = types.uint64(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        return builder.trunc(builder.lshr(p, ir.Constant(i128, 64)), ir.IntType(64))

    return sig, codegen


@njit(cache=True, nogil=True, inline="always")
def _pcg_step(
    hi: np.uint64, lo: np.uint64, ihi: np.uint64, ilo: np.uint64
) -> tuple[np.uint64, np.uint64, np.uint64]:
    """One PCG64 step ``s ← s M + inc (mod 2^128)`` and the output ``rotr(hi ^ lo,
    hi >> 58)`` of the new state (numpy's ``pcg64_next64``): ``(hi, lo, word)``."""
    nlo = lo * _PCG_MULT_LO
    nhi = _mulhi(lo, _PCG_MULT_LO) + lo * _PCG_MULT_HI + hi * _PCG_MULT_LO
    lo = nlo + ilo
    hi = nhi + ihi + np.uint64(lo < nlo)  # the carry of the low half
    v = hi ^ lo
    r = hi >> np.uint64(58)
    return hi, lo, (v >> r) | (v << ((np.uint64(64) - r) & np.uint64(63)))


@njit(cache=True, nogil=True, inline="always")
def _word(
    rng: np.random.Generator, native: bool, hi: np.uint64, lo: np.uint64, ihi: np.uint64,
    ilo: np.uint64,
) -> tuple[np.uint64, np.uint64, np.uint64]:
    """The next 64-bit word of the stream and the new PCG64 state ``(hi, lo)``: a
    :func:`_pcg_step` when ``native``, else the bit generator's ``next_uint64``."""
    if native:
        return _pcg_step(hi, lo, ihi, ilo)
    return hi, lo, next_uint64(rng.bit_generator)


@contextmanager
def _bits(rng: np.random.Generator) -> Iterator[tuple[bool, NDArray[np.uint64]]]:
    """``(native, state)`` for the compiled loops, under the bit generator's lock.

    ``native`` for a PCG64 bit generator: ``state`` then holds its 128-bit state and
    increment as ``[hi, lo, inc hi, inc lo]``, and the advanced state is written
    back on exit (its buffered 32-bit half, which the loops never read, is kept).
    Otherwise the loops call the bit generator itself and ``state`` is unused.
    """
    bg = rng.bit_generator
    with bg.lock:
        if type(bg) is not np.random.PCG64:
            yield False, np.zeros(4, dtype=np.uint64)
            return
        state = bg.state
        s = state["state"]
        st = np.array([s["state"] >> 64, s["state"] & _MASK64, s["inc"] >> 64,
                       s["inc"] & _MASK64], dtype=np.uint64)
        yield True, st
        s["state"] = (int(st[0]) << 64) | int(st[1])
        bg.state = state


@njit(cache=True, nogil=True)
def _fill_words(
    rng: np.random.Generator, native: bool, st: NDArray[np.uint64], out: NDArray[np.uint64]
) -> None:
    """Fill ``out`` with the stream's next words (:func:`_word`); advances ``st``."""
    hi, lo, ihi, ilo = st[0], st[1], st[2], st[3]
    for j in range(out.size):
        hi, lo, out[j] = _word(rng, native, hi, lo, ihi, ilo)
    st[0], st[1] = hi, lo


def _words(rng: np.random.Generator, size: int) -> NDArray[np.uint64]:
    """``size`` words as the loops read them (for the tests and the benchmark)."""
    out = np.empty(size, dtype=np.uint64)
    with _bits(rng) as (native, st):
        _fill_words(rng, native, st, out)
    return out


# ---- normal deviates
# Ziggurat (Marsaglia and Tsang, "The ziggurat method for generating random
# variables", J. Stat. Software 5(8), 2000) with 256 layers for the standard normal,
# two per 64-bit word: each 32-bit half (the low one first) gives 8 bits for the
# layer, 1 for the sign and 23 for the abscissa, the layout of numpy's own float32
# ziggurat (``random_standard_normal_f``). The fast path (98.5 % of draws) takes
# only its half; the rest (wedge, tail, retry) takes whole fresh words, the tail and
# wedge uniforms with 53 bits.
_ZIG_R = 3.6541528853610088  # start of the tail (256 layers)
_ZIG_V = 4.92867323399e-3  # area of each layer under exp(-x²/2)
_ZIG_BITS = 23


def _ziggurat_tables() -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Acceptance thresholds ``k (256,)``, abscissa scales ``w (256,)``, densities ``f (257,)``.

    Layer ``i >= 1`` is the rectangle ``[0, x_i] × [f(x_i), f(x_{i+1})]`` with
    ``x_1 = R``, ``f(x_{i+1}) = f(x_i) + V / x_i`` and ``x_256 = 0`` (``f(x) = e^{-x²/2}``);
    layer 0 is the base strip ``[0, V / f(R)] × [0, f(R)]``, whose part beyond ``R``
    stands for the tail. A uniform abscissa ``x = U x_i`` is accepted at once when
    ``x < x_{i+1}`` (``U 2^23 < k_i``).
    """
    x = np.empty(257)
    x[0] = _ZIG_V / np.exp(-0.5 * _ZIG_R * _ZIG_R)
    x[1] = _ZIG_R
    for i in range(1, 255):
        x[i + 1] = np.sqrt(-2.0 * np.log(np.exp(-0.5 * x[i] * x[i]) + _ZIG_V / x[i]))
    x[256] = 0.0
    f = np.exp(-0.5 * x * x)
    k = np.floor(x[1:] / x[:-1] * 2.0**_ZIG_BITS).astype(np.int64)
    w = x[:-1] * 2.0**-_ZIG_BITS
    return k, w, f


_ZIG_K, _ZIG_W, _ZIG_F = _ziggurat_tables()


@njit(cache=True, nogil=True, inline="always")
def _zig_half(
    u: np.uint64, zk: NDArray[np.int64], zw: NDArray[np.float64]
) -> tuple[float, int, float, bool]:
    """Fast path of one 32-bit half ``u``: ``(|x|, layer, sign, accepted)``."""
    i = np.int64(u & np.uint64(255))
    rabs = np.int64((u >> np.uint64(9)) & np.uint64(0x7FFFFF))
    sign = 1.0 - 2.0 * np.float64((u >> np.uint64(8)) & np.uint64(1))
    return rabs * zw[i], i, sign, rabs < zk[i]


@njit(cache=True, nogil=True)
def _zig_slow(
    rng: np.random.Generator, native: bool, hi: np.uint64, lo: np.uint64, ihi: np.uint64,
    ilo: np.uint64, i: int, x: float,
) -> tuple[float, np.uint64, np.uint64]:
    """``|X|`` after a half in layer ``i`` (abscissa ``x``) missed the fast path, and the
    new state: the tail beyond R (layer 0; Marsaglia 1964), else the wedge test, else a
    fresh draw (layer and abscissa from a fresh word's low half; the first sign stays).

    The tables are the module's, compiled in: as arguments, their descriptors were
    copied at every call, and the mere presence of that call in the draw loops made
    the propagation 10 % slower (24.6 against 22.1 ns per particle-step).
    """
    scale = 1.0 / 9007199254740992.0  # 2^-53
    zk, zw, zf = _ZIG_K, _ZIG_W, _ZIG_F
    while True:
        if i == 0:
            while True:
                hi, lo, a = _word(rng, native, hi, lo, ihi, ilo)
                hi, lo, b = _word(rng, native, hi, lo, ihi, ilo)
                ea = -np.log(1.0 - np.float64(a >> np.uint64(11)) * scale) / _ZIG_R
                eb = -np.log(1.0 - np.float64(b >> np.uint64(11)) * scale)
                if eb + eb > ea * ea:
                    return _ZIG_R + ea, hi, lo
        hi, lo, c = _word(rng, native, hi, lo, ihi, ilo)
        if zf[i] + np.float64(c >> np.uint64(11)) * scale * (zf[i + 1] - zf[i]) < np.exp(
                -0.5 * x * x):
            return x, hi, lo
        hi, lo, c = _word(rng, native, hi, lo, ihi, ilo)
        x, i, _, ok = _zig_half(c & np.uint64(0xFFFFFFFF), zk, zw)
        if ok:
            return x, hi, lo


@njit(cache=True, nogil=True)
def _fill_normals(
    rng: np.random.Generator, native: bool, st: NDArray[np.uint64], out: NDArray[np.float64],
    zk: NDArray[np.int64], zw: NDArray[np.float64],
) -> None:
    """Fill ``out`` with standard normals in order, two per word (the low half, then
    the high half; an odd count leaves its last word's high half unused); advances
    ``st``.

    Written for speed: the fast path inline, the rare rest in :func:`_zig_slow`; the
    sign applied without a branch (a coin toss mispredicts half the time). The pair's
    code is repeated in :func:`_propagate4_row` rather than called: a compiled call
    taking the Generator and the tables costs more than the pair.
    """
    hi, lo, ihi, ilo = st[0], st[1], st[2], st[3]
    n = out.size
    low = np.uint64(0xFFFFFFFF)
    for j in range(0, n, 2):
        hi, lo, word = _word(rng, native, hi, lo, ihi, ilo)
        x0, i0, s0, ok0 = _zig_half(word & low, zk, zw)
        x1, i1, s1, ok1 = _zig_half(word >> np.uint64(32), zk, zw)
        if not ok0:
            x0, hi, lo = _zig_slow(rng, native, hi, lo, ihi, ilo, i0, x0)
        out[j] = x0 * s0
        if j + 1 < n:
            if not ok1:
                x1, hi, lo = _zig_slow(rng, native, hi, lo, ihi, ilo, i1, x1)
            out[j + 1] = x1 * s1
    st[0], st[1] = hi, lo

def _normals(rng: np.random.Generator, size: int) -> NDArray[np.float64]:
    """``size`` standard normal deviates of :func:`_fill_normals` (for its tests)."""
    out = np.empty(size)
    with _bits(rng) as (native, st):
        _fill_normals(rng, native, st, out, _ZIG_K, _ZIG_W)
    return out


# arctan of |u| <= tan(π/8) as u + u z P(z)/Q(z), z = u² (the rational approximation of
# Cephes' atan.c, S. L. Moshier; within 2 ulp of numpy's arctan2 in tests/test_pf.py).
_AT_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
         -1.228866684490136173410e2, -6.485021904942025371773e1)
_AT_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
         4.853903996359136964868e2, 1.945506571482613964425e2)
_PI = float(np.pi)
_TAN_PI_8 = 0.41421356237309503


@njit(cache=True, nogil=True, inline="always")
def _angle(y: float, x: float) -> float:
    """``atan2(y, x)`` in ``[−π, π]`` (0 at the origin), 2x faster than libm's here.

    Branch-free (every choice a select), so that the weight loop vectorises:
    ``t = min/max`` of ``|x|, |y|``; above ``tan(π/8)`` the reduction
    ``atan t = π/4 + atan((t − 1)/(t + 1))`` is taken as one quotient
    ``(min − max)/(min + max)``.
    """
    ax, ay = abs(x), abs(y)
    swap = ay > ax
    lo = ax if swap else ay
    hi = ay if swap else ax
    big = lo > _TAN_PI_8 * hi
    num = lo - hi if big else lo
    den = lo + hi if big else hi
    den = den if hi > 0.0 else 1.0  # the origin: u = 0
    u = num / den
    z = u * u
    p = (((_AT_P[0] * z + _AT_P[1]) * z + _AT_P[2]) * z + _AT_P[3]) * z + _AT_P[4]
    q = ((((z + _AT_Q[0]) * z + _AT_Q[1]) * z + _AT_Q[2]) * z + _AT_Q[3]) * z + _AT_Q[4]
    a = (0.25 * _PI if big else 0.0) + (u + u * z * p / q)
    a = 0.5 * _PI - a if swap else a
    a = _PI - a if x < 0.0 else a
    return math.copysign(a, y)


@intrinsic
def _as_float(typingctx, i):
    """The float64 whose bits are the int64 ``i``."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def _as_int(typingctx, f):
    """The int64 whose bits are the float64 ``f``."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # Cephes/fdlibm split of ln 2: k LN2_HI exact
_LN2_LO = 1.90821492927058770002e-10
_ROUND = 6755399441055744.0  # 1.5 2^52: adding it rounds to an integer in the low bits
_EXP_P = (1.26177193074810590878e-4, 3.02994407707441961300e-2, 9.99999999999999999910e-1)
_EXP_Q = (3.00198505138664455042e-6, 2.52448340349684104192e-3, 2.27265548208155028766e-1,
          2.00000000000000000009e0)


@njit(cache=True, nogil=True, inline="always")
def _exp_neg(v: float) -> float:
    """``exp(v)`` for ``v <= 0`` (0 below −746), within 2 ulp of libm's, branch-free
    so that the loop around it vectorises (libm's ``exp`` is a call per element).

    ``v = k ln 2 + r`` with ``|r| <= ln 2 / 2`` (Cody-Waite, ``k`` rounded by the
    1.5 2^52 shift, which also leaves ``k`` in the low bits); ``e^r`` by Cephes'
    Padé form ``1 + 2 r P(r²) / (Q(r²) − r P(r²))`` (exp.c, S. L. Moshier); ``2^k``
    as two factors ``2^{k1} 2^{k2}`` built from their bits, each a normal number down
    to ``k = −1077``, so the result rounds once, into the subnormals if it must.
    """
    v = v if v > -746.0 else -746.0
    t = v * _LOG2E + _ROUND
    k = t - _ROUND
    r = (v - k * _LN2_HI) - k * _LN2_LO
    rr = r * r
    px = r * ((_EXP_P[0] * rr + _EXP_P[1]) * rr + _EXP_P[2])
    qx = ((_EXP_Q[0] * rr + _EXP_Q[1]) * rr + _EXP_Q[2]) * rr + _EXP_Q[3]
    e = 1.0 + 2.0 * (px / (qx - px))
    ki = _as_int(t) - _as_int(_ROUND)
    k1 = ki >> 1
    return e * _as_float((k1 + 1023) << 52) * _as_float((ki - k1 + 1023) << 52)


@njit(cache=True, nogil=True, error_model="numpy")
def _exps(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_exp_neg` elementwise (for the tests)."""
    out = np.empty(v.size)
    for i in range(v.size):
        out[i] = _exp_neg(v[i])
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _angles(y: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_angle` elementwise (for the tests)."""
    out = np.empty(y.size)
    for i in range(y.size):
        out[i] = _angle(y[i], x[i])
    return out


@njit(cache=True, nogil=True)
def _propagate(
    x: NDArray[np.float64], F: NDArray[np.float64], G: NDArray[np.float64],
    rank: NDArray[np.int64], rng: np.random.Generator, native: bool, st: NDArray[np.uint64],
    zk: NDArray[np.int64], zw: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``F x_bp + G_b w_bp`` for every particle of ``x (B, N, n)``, ``w ~ N(0, I_m)``
    with ``m = rank[b]`` normals per particle (the first ``m`` columns of ``G_b``);
    a row with ``m = 0`` draws nothing. Draws in C order of (b, p, j), each row's as
    one :func:`_fill_normals` call would; advances ``st``."""
    B, N, n = x.shape
    out = np.empty_like(x)
    buf = np.empty(N * n)
    for b in range(B):
        m = rank[b]
        if n == 4 and m == 4:  # written out, draws in the loop: ~3x faster
            _propagate4_row(x[b], F, G[b], rng, native, st, out[b], zk, zw)
            continue
        w = buf[: N * m]
        _fill_normals(rng, native, st, w, zk, zw)
        for p in range(N):
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += F[i, j] * x[b, p, j]
                for j in range(m):
                    acc += G[b, i, j] * w[p * m + j]
                out[b, p, i] = acc
    return out


@njit(cache=True, nogil=True)
def _propagate4_row(
    x: NDArray[np.float64], F: NDArray[np.float64], G: NDArray[np.float64],
    rng: np.random.Generator, native: bool, st: NDArray[np.uint64], out: NDArray[np.float64],
    zk: NDArray[np.int64], zw: NDArray[np.float64],
) -> None:
    """One row of :func:`_propagate` for ``n = m = 4``: the same normals as
    :func:`_fill_normals` (two words per particle) and the same arithmetic, the draws
    in the loop instead of through a buffer; ``G`` is lower triangular there (full
    rank: :func:`noise_factor`'s Cholesky factor)."""
    f00, f01, f02, f03 = F[0, 0], F[0, 1], F[0, 2], F[0, 3]
    f10, f11, f12, f13 = F[1, 0], F[1, 1], F[1, 2], F[1, 3]
    f20, f21, f22, f23 = F[2, 0], F[2, 1], F[2, 2], F[2, 3]
    f30, f31, f32, f33 = F[3, 0], F[3, 1], F[3, 2], F[3, 3]
    g00 = G[0, 0]
    g10, g11 = G[1, 0], G[1, 1]
    g20, g21, g22 = G[2, 0], G[2, 1], G[2, 2]
    g30, g31, g32, g33 = G[3, 0], G[3, 1], G[3, 2], G[3, 3]
    hi, lo, ihi, ilo = st[0], st[1], st[2], st[3]
    low = np.uint64(0xFFFFFFFF)
    for p in range(x.shape[0]):
        hi, lo, word = _word(rng, native, hi, lo, ihi, ilo)
        w0, i0, s0, ok0 = _zig_half(word & low, zk, zw)
        w1, i1, s1, ok1 = _zig_half(word >> np.uint64(32), zk, zw)
        if not ok0:
            w0, hi, lo = _zig_slow(rng, native, hi, lo, ihi, ilo, i0, w0)
        if not ok1:
            w1, hi, lo = _zig_slow(rng, native, hi, lo, ihi, ilo, i1, w1)
        hi, lo, word = _word(rng, native, hi, lo, ihi, ilo)
        w2, i2, s2, ok2 = _zig_half(word & low, zk, zw)
        w3, i3, s3, ok3 = _zig_half(word >> np.uint64(32), zk, zw)
        if not ok2:
            w2, hi, lo = _zig_slow(rng, native, hi, lo, ihi, ilo, i2, w2)
        if not ok3:
            w3, hi, lo = _zig_slow(rng, native, hi, lo, ihi, ilo, i3, w3)
        w0, w1, w2, w3 = w0 * s0, w1 * s1, w2 * s2, w3 * s3
        x0, x1, x2, x3 = x[p, 0], x[p, 1], x[p, 2], x[p, 3]
        out[p, 0] = f00 * x0 + f01 * x1 + f02 * x2 + f03 * x3 + g00 * w0
        out[p, 1] = f10 * x0 + f11 * x1 + f12 * x2 + f13 * x3 + g10 * w0 + g11 * w1
        out[p, 2] = (f20 * x0 + f21 * x1 + f22 * x2 + f23 * x3
                     + g20 * w0 + g21 * w1 + g22 * w2)
        out[p, 3] = (f30 * x0 + f31 * x1 + f32 * x2 + f33 * x3
                     + g30 * w0 + g31 * w1 + g32 * w2 + g33 * w3)
    st[0], st[1] = hi, lo


@njit(cache=True, nogil=True)
def _add_kernel(
    x: NDArray[np.float64], rows: NDArray[np.int64], K: NDArray[np.float64],
    rng: np.random.Generator, native: bool, st: NDArray[np.uint64], zk: NDArray[np.int64],
    zw: NDArray[np.float64],
) -> None:
    """``x[rows[r], p] += K[r] ε_rp`` in place, ``ε ~ N(0, I)`` (a :func:`_fill_normals`
    call per row); advances ``st``."""
    N, n = x.shape[1], x.shape[2]
    e = np.empty(N * n)
    for r in range(rows.size):
        b = rows[r]
        _fill_normals(rng, native, st, e, zk, zw)
        for p in range(N):
            for i in range(n):
                acc = 0.0
                for j in range(i + 1):
                    acc += K[r, i, j] * e[p * n + j]
                x[b, p, i] += acc


@njit(cache=True, nogil=True)
def _weighted_moments(
    x: NDArray[np.float64], w: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean ``(B, n)`` and centred covariance ``(B, n, n)`` of ``x (B, N, n)``."""
    B, N, n = x.shape
    mean = np.zeros((B, n))
    cov = np.zeros((B, n, n))
    if n == 4:  # written out: ~3x faster than the loops
        for b in range(B):
            _moments4_row(x[b], w[b], mean[b], cov[b])
        return mean, cov
    d = np.empty(n)
    for b in range(B):
        for p in range(N):
            for i in range(n):
                mean[b, i] += w[b, p] * x[b, p, i]
        for p in range(N):  # second pass about the mean: no E[xxᵀ] − x̄x̄ᵀ cancellation
            for i in range(n):
                d[i] = x[b, p, i] - mean[b, i]
            for i in range(n):
                wi = w[b, p] * d[i]
                for j in range(i + 1):
                    cov[b, i, j] += wi * d[j]
        for i in range(n):
            for j in range(i):
                cov[b, j, i] = cov[b, i, j]
    return mean, cov


@njit(cache=True, nogil=True)
def _moments4_row(
    x: NDArray[np.float64], w: NDArray[np.float64], mean: NDArray[np.float64],
    cov: NDArray[np.float64],
) -> None:
    """One row of :func:`_weighted_moments` for ``n = 4`` (the same two passes)."""
    m0 = m1 = m2 = m3 = 0.0
    for p in range(x.shape[0]):
        wp = w[p]
        m0 += wp * x[p, 0]
        m1 += wp * x[p, 1]
        m2 += wp * x[p, 2]
        m3 += wp * x[p, 3]
    c00 = c10 = c11 = c20 = c21 = c22 = c30 = c31 = c32 = c33 = 0.0
    for p in range(x.shape[0]):
        d0, d1, d2, d3 = x[p, 0] - m0, x[p, 1] - m1, x[p, 2] - m2, x[p, 3] - m3
        wp = w[p]
        w0, w1, w2, w3 = wp * d0, wp * d1, wp * d2, wp * d3
        c00 += w0 * d0
        c10 += w1 * d0
        c11 += w1 * d1
        c20 += w2 * d0
        c21 += w2 * d1
        c22 += w2 * d2
        c30 += w3 * d0
        c31 += w3 * d1
        c32 += w3 * d2
        c33 += w3 * d3
    mean[0], mean[1], mean[2], mean[3] = m0, m1, m2, m3
    cov[0, 0], cov[1, 1], cov[2, 2], cov[3, 3] = c00, c11, c22, c33
    cov[1, 0] = cov[0, 1] = c10
    cov[2, 0] = cov[0, 2] = c20
    cov[2, 1] = cov[1, 2] = c21
    cov[3, 0] = cov[0, 3] = c30
    cov[3, 1] = cov[1, 3] = c31
    cov[3, 2] = cov[2, 3] = c32


@njit(cache=True, nogil=True, error_model="numpy")
def _reweight(
    x: NDArray[np.float64], w: NDArray[np.float64], sz: NDArray[np.float64],
    cz: NDArray[np.float64], s: NDArray[np.float64], half_inv_R: float,
    out: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Normalised ``out = w exp(−ν²/2R)`` for particles ``x (B, N, n)``; returns the
    effective sample sizes ``(B,)``.

    ``ν = atan2(sin z Δy − cos z Δx, cos z Δy + sin z Δx)`` is the wrapped innovation
    ``z − θ(x)``, the angle from the particle's line of sight to the measured one
    (``Δ = x − s``). The exponent is
    taken relative to its row maximum; a row whose products all underflow is redone
    in the log domain (``log w − ν²/2R``).

    Written as passes that vectorise (the numpy error model: a division by zero
    makes inf or nan instead of a branch to raise; :func:`_angle` and
    :func:`_exp_neg` branch-free) and scalar passes that only compare or add; the
    sums run in four interleaved partial sums (fixed order: the same bits on any
    machine).
    """
    B, N, _ = x.shape
    ess = np.empty(B)
    ll = np.empty(N)
    ya = np.empty(N)
    xa = np.empty(N)
    for b in range(B):
        sb, cb, ox, oy = sz[b], cz[b], s[b, 0], s[b, 1]
        xb = x[b]
        for p in range(N):  # arctan2's arguments first, contiguous: 2x faster
            dx = xb[p, 0] - ox
            dy = xb[p, 1] - oy
            ya[p] = sb * dy - cb * dx
            xa[p] = cb * dy + sb * dx
        for p in range(N):  # vectorised
            nu = _angle(ya[p], xa[p])
            ll[p] = -half_inv_R * nu * nu
        top = -np.inf
        for p in range(N):
            top = ll[p] if ll[p] > top else top
        row = out[b]
        for p in range(N):  # vectorised
            row[p] = w[b, p] * _exp_neg(ll[p] - top)
        total, sq = _sum_and_squares(row)
        if not total > 0.0:  # every product underflowed: the log domain
            top = -np.inf
            for p in range(N):
                v = ll[p] + np.log(w[b, p]) if w[b, p] > 0.0 else -np.inf
                ll[p] = v
                if v > top:
                    top = v
            for p in range(N):
                row[p] = _exp_neg(ll[p] - top)
            total, sq = _sum_and_squares(row)
        inv = 1.0 / total
        for p in range(N):  # vectorised
            row[p] *= inv
        ess[b] = total * total / sq
    return ess


@njit(cache=True, nogil=True, inline="always")
def _sum_and_squares(a: NDArray[np.float64]) -> tuple[float, float]:
    """``(Σ a, Σ a²)`` in four interleaved partial sums (independent adds in flight)."""
    s0 = s1 = s2 = s3 = 0.0
    q0 = q1 = q2 = q3 = 0.0
    n4 = a.size - a.size % 4
    for p in range(0, n4, 4):
        a0, a1, a2, a3 = a[p], a[p + 1], a[p + 2], a[p + 3]
        s0 += a0
        s1 += a1
        s2 += a2
        s3 += a3
        q0 += a0 * a0
        q1 += a1 * a1
        q2 += a2 * a2
        q3 += a3 * a3
    for p in range(n4, a.size):
        s0 += a[p]
        q0 += a[p] * a[p]
    return (s0 + s1) + (s2 + s3), (q0 + q1) + (q2 + q3)


@njit(cache=True, nogil=True)
def _systematic_indices(w: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.int64]:
    """:func:`systematic_resample` by one merge-like walk per row (O(N))."""
    R, N = w.shape
    idx = np.empty((R, N), dtype=np.int64)
    for r in range(R):
        j = 0
        c = w[r, 0]
        for i in range(N):
            pos = (u[r] + i) / N
            # The first j with c_j > pos (searchsorted, side "right", on the row's
            # cumulative sums); the last position covers the rest (c_{N-1} = 1 up to
            # round-off).
            while c <= pos and j < N - 1:
                j += 1
                c += w[r, j]
            idx[r, i] = j
    return idx


@njit(cache=True, nogil=True)
def _resample_rows(
    out: NDArray[np.float64], x: NDArray[np.float64], rows: NDArray[np.int64],
    idx: NDArray[np.int64], centre: NDArray[np.float64], a: float,
) -> None:
    """``out[b, p] = a x[b, idx[r, p]] + (1 − a) centre[r]`` for ``b = rows[r]``
    (resampling with the kernel's shrinkage; ``a = 1`` is plain resampling)."""
    N, n = x.shape[1], x.shape[2]
    for r in range(rows.size):
        b = rows[r]
        for p in range(N):
            for i in range(n):
                out[b, p, i] = a * x[b, idx[r, p], i] + (1.0 - a) * centre[r, i]


def _draw_kernel(state: ParticleCloud, rng: np.random.Generator) -> ParticleCloud:
    """Apply a pending kernel explicitly (a measurement update right after another)."""
    x = state.particles
    N, n = x.shape[-2:]
    K = state.kernel.reshape(-1, n, n)
    rows = np.flatnonzero(np.any(K != 0.0, axis=(-2, -1)))
    xf = x.reshape(-1, N, n).copy()
    with _bits(rng) as (native, st):
        _add_kernel(xf, rows, K[rows], rng, native, st, _ZIG_K, _ZIG_W)
    return ParticleCloud(xf.reshape(x.shape), state.weights, state.resampled)


def _require(rng: np.random.Generator | None) -> np.random.Generator:
    if rng is None:
        raise ValueError("the particle filter draws random numbers: pass rng (a numpy Generator)")
    return rng
