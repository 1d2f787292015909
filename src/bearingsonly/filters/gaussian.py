"""Gaussian beliefs and the linear time update shared by every filter.

A belief is a mean ``(..., n)`` and covariance ``(..., n, n)`` over any leading
(batch) axes; filters are configuration only and never hold a belief.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = [
    "Gaussian",
    "LinearGaussianFilter",
    "check_bearings",
    "linear_predict",
    "safe_cholesky",
    "symmetrize",
]

# Relative jitter tried, in turn, when a covariance is PSD to round-off but its
# Cholesky factorisation fails (tiny negative pivots after many updates).
_JITTERS = (1e-12, 1e-9)


@dataclass(frozen=True)
class Gaussian:
    """A Gaussian belief ``N(mean, cov)``: ``mean (..., n)``, ``cov (..., n, n)``."""

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]


def symmetrize(
    cov: NDArray[np.float64], out: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """``(P + Pᵀ) / 2`` over the last two axes, into ``out`` if given (not ``cov``)."""
    if out is None:
        return 0.5 * (cov + np.swapaxes(cov, -1, -2))
    np.add(cov, np.swapaxes(cov, -1, -2), out=out)
    out *= 0.5
    return out


def safe_cholesky(
    cov: NDArray[np.float64], *, check_finite: bool = True
) -> NDArray[np.float64]:
    """Lower Cholesky factor ``S`` with ``S Sᵀ = P`` (eq. (10)), batched.

    Falls back to a small diagonal jitter (relative to the largest variance of
    each matrix) when round-off makes a positive semi-definite matrix fail;
    a covariance that is genuinely not positive definite is an error. Only the
    matrices that fail get the jitter (found by halving the batch), so every other
    member of a batch (another run, another component) keeps the factor it has alone.

    Parameters
    ----------
    cov : ndarray, shape (..., n, n)
    check_finite : bool
        Reject NaN/inf first (default). ``False`` only for a caller that has
        checked the whole batch ``cov`` is a slice of (the check costs a call and a
        pass per slice otherwise).

    Raises
    ------
    ValueError
        If ``cov`` holds NaN/inf or a matrix that is not positive definite.
    """
    # Checked first: LAPACK does not fail on NaN, it returns a NaN factor.
    if check_finite and not np.all(np.isfinite(cov)):
        raise ValueError("covariance contains NaN or inf")
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        pass
    n = cov.shape[-1]
    return _factor_apart(np.reshape(cov, (-1, n, n))).reshape(cov.shape)


def _factor_apart(batch: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cholesky factors of ``batch (B, n, n)``, jittering only the matrices that fail.

    The batch is halved until each failing matrix is alone (LAPACK factors every
    matrix of a batch on its own, so the others' factors are the ones the whole batch
    would have given).
    """
    try:
        return np.linalg.cholesky(batch)
    except np.linalg.LinAlgError:
        pass
    if batch.shape[0] > 1:
        half = batch.shape[0] // 2
        return np.concatenate([_factor_apart(batch[:half]), _factor_apart(batch[half:])])
    P = batch[0]
    scale = np.max(np.abs(np.diagonal(P)))
    eye = np.eye(P.shape[-1])
    for jitter in _JITTERS:
        try:
            return np.linalg.cholesky(P + jitter * scale * eye)[None]
        except np.linalg.LinAlgError:
            continue
    lowest = float(np.min(np.linalg.eigvalsh(symmetrize(P))))
    raise ValueError(f"covariance is not positive definite (smallest eigenvalue {lowest:.3g})")


def linear_predict(
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    F: NDArray[np.float64],
    Q: NDArray[np.float64],
    out: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Time update (9) of a linear-Gaussian motion model.

    .. math:: \hat x_{k|k-1} = F \hat x_{k-1},\qquad P_{k|k-1} = F P_{k-1} F^T + Q

    The paper's input ``u`` (3) is absent: the state is the target's absolute
    state and the observer enters only the measurement (docs/design.rst).

    Parameters
    ----------
    mean : ndarray, shape (..., n)
    cov : ndarray, shape (..., n, n)
    F, Q : ndarray, shape (n, n)
    out : (ndarray, ndarray), optional
        Arrays of the result's shapes to write it into (the same numbers).

    Returns
    -------
    mean, cov : ndarray, shapes (..., n) and (..., n, n)
    """
    n = F.shape[-1]
    mean_p = mean @ F.T
    # F P Fᵀ as two plain (B·n, n) @ (n, n) products: a broadcast ``F @ cov``
    # over a (B, n, n) stack runs B tiny matmuls and is ~3x slower.
    # (P Fᵀ)ᵀ = F Pᵀ, so this forms F Pᵀ Fᵀ, whose symmetric part equals that
    # of F P Fᵀ: no symmetry of the input is assumed.
    PFt = (np.ascontiguousarray(cov).reshape(-1, n) @ F.T).reshape(cov.shape)
    FP = np.ascontiguousarray(np.swapaxes(PFt, -1, -2))
    cov_p = (FP.reshape(-1, n) @ F.T).reshape(cov.shape)
    if out is None:
        return mean_p, symmetrize(cov_p) + Q
    out[0][...] = mean_p
    symmetrize(cov_p, out=out[1])
    np.add(out[1], Q, out=out[1])
    return out


def check_bearings(
    mean: NDArray[np.float64], z: NDArray[np.float64], observer_xy: NDArray[np.float64]
) -> None:
    """Reject inputs that would silently turn a bearing update into NaN.

    Raises
    ------
    ValueError
        On NaN/inf bearings, NaN states, or an observer on top of the estimate
        (range below 1 mm, where the bearing is undefined).
    """
    if (isinstance(mean, np.ndarray) and mean.dtype == np.float64 and mean.ndim == 1
            and mean.shape[0] >= 2 and _float64_scalar(z)
            and isinstance(observer_xy, np.ndarray) and observer_xy.dtype == np.float64
            and observer_xy.shape == (2,)):
        # One run (every step of every case): the same tests on Python floats, the same
        # IEEE arithmetic, at a tenth of the array calls' cost (a fifth of a CKF update).
        zf, m = float(z), mean.tolist()
        ox, oy = observer_xy.tolist()
        if not math.isfinite(zf):
            raise ValueError("bearing z contains NaN or inf")
        if not all(map(math.isfinite, m)):
            raise ValueError("state mean contains NaN or inf")
        dx, dy = m[0] - ox, m[1] - oy
        if dx * dx + dy * dy < 1e-12:
            raise ValueError(_ON_TOP)
        return
    if not np.all(np.isfinite(z)):
        raise ValueError("bearing z contains NaN or inf")
    if not np.all(np.isfinite(mean)):
        raise ValueError("state mean contains NaN or inf")
    d = mean[..., :2] - observer_xy
    if np.any(d[..., 0] ** 2 + d[..., 1] ** 2 < 1e-12):
        raise ValueError(_ON_TOP)


_ON_TOP = "observer is on top of the target estimate (range 0): bearing undefined"


def _float64_scalar(z: object) -> bool:
    # Python floats are IEEE doubles: other dtypes (float32, int64, longdouble) would
    # be tested in another arithmetic than the array path's, and decide differently.
    if type(z) is float:
        return True
    return isinstance(z, (np.float64, np.ndarray)) and z.dtype == np.float64 and z.ndim == 0


@dataclass(frozen=True)
class LinearGaussianFilter:
    """What every filter here shares: its configuration and the linear time update (9).

    Subclasses define ``update(mean, cov, z, observer_xy) -> (mean, cov)``; the
    methods of the common interface (:mod:`bearingsonly.filters.interface`) wrap
    ``predict`` and ``update`` on a :class:`Gaussian` belief.

    Parameters
    ----------
    motion : MotionModel
        Target model (``ConstantVelocity`` or ``StaticTarget``).
    sensor : BearingSensor
    """

    motion: MotionModel
    sensor: BearingSensor

    def predict(
        self, mean: NDArray[np.float64], cov: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Time update (9): ``(x̂_{k-1|k-1}, P_{k-1|k-1}) -> (x̂_{k|k-1}, P_{k|k-1})``."""
        return linear_predict(mean, cov, self.motion.F, self.motion.Q)

    def update(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        raise NotImplementedError

    # ---- the common filter interface (bearingsonly.filters.interface) on Gaussian beliefs

    def initialise(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        *,
        observer_xy: NDArray[np.float64] | None = None,
        rng: np.random.Generator | None = None,
    ) -> Gaussian:
        """The prior itself, ``Gaussian(mean, cov)`` (``observer_xy`` and ``rng`` unused)."""
        return Gaussian(np.asarray(mean, dtype=float), np.asarray(cov, dtype=float))

    def time_update(self, state: Gaussian, *, rng: np.random.Generator | None = None) -> Gaussian:
        """:meth:`predict` on a :class:`Gaussian` (``rng`` unused)."""
        return Gaussian(*self.predict(state.mean, state.cov))

    def measurement_update(
        self,
        state: Gaussian,
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
        *,
        rng: np.random.Generator | None = None,
    ) -> Gaussian:
        """:meth:`update` on a :class:`Gaussian` (``rng`` unused)."""
        return Gaussian(*self.update(state.mean, state.cov, z, observer_xy))

    def moments(self, state: Gaussian) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(state.mean, state.cov)``."""
        return state.mean, state.cov
