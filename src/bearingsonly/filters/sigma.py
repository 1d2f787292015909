"""Sigma-point rules and the one sigma-point measurement update they share.

The CKF and the UKF differ only in their points and weights (a family is
one kernel plus data): :func:`cubature` and :func:`unscented` give the rules,
:func:`sigma_point_update` applies either one to a bearing measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bearingsonly.filters.gaussian import (
    LinearGaussianFilter,
    check_bearings,
    safe_cholesky,
    symmetrize,
)
from bearingsonly.models.measurement import BearingSensor
from bearingsonly.units import wrap_angle

__all__ = [
    "PointRule",
    "SigmaPointFilter",
    "cubature",
    "sigma_point_terms",
    "sigma_point_update",
    "unscented",
]


@dataclass(frozen=True)
class PointRule:
    """Unit sigma points and weights.

    Attributes
    ----------
    xi : ndarray, shape (m, n)
        Points of the standard normal; ``X_i = x̂ + S ξ_i`` with ``S Sᵀ = P`` (11).
    wm, wc : ndarray, shape (m,)
        Weights of the mean and of the covariances.
    """

    xi: NDArray[np.float64]
    wm: NDArray[np.float64]
    wc: NDArray[np.float64]


def cubature(n: int) -> PointRule:
    """Third-degree spherical-radial cubature rule: ``2n`` points ``√n [I, -I]``, weights 1/2n."""
    xi = np.sqrt(n) * np.concatenate([np.eye(n), -np.eye(n)])
    w = np.full(2 * n, 1.0 / (2 * n))
    return PointRule(xi=xi, wm=w, wc=w.copy())


def unscented(n: int, alpha: float, beta: float, kappa: float) -> PointRule:
    """Scaled unscented transform (Julier 2002; Wan and van der Merwe 2000).

    ``λ = α²(n + κ) − n``; points ``0`` and ``±√(n + λ) e_i``; weights
    ``wm_0 = λ/(n+λ)``, ``wc_0 = wm_0 + 1 − α² + β``, others ``1/(2(n+λ))``.
    With ``α = 1, β = 0, κ = 0`` the centre weight vanishes and the rule equals
    :func:`cubature` (plus a zero-weight centre point).
    """
    lam = alpha**2 * (n + kappa) - n
    c = n + lam
    if c <= 0:
        raise ValueError(f"unscented parameters give n + lambda = {c:.3g} <= 0")
    xi = np.sqrt(c) * np.concatenate([np.zeros((1, n)), np.eye(n), -np.eye(n)])
    w = np.full(2 * n + 1, 1.0 / (2 * c))
    wm = w.copy()
    wc = w.copy()
    wm[0] = lam / c
    wc[0] = lam / c + 1.0 - alpha**2 + beta
    return PointRule(xi=xi, wm=wm, wc=wc)


def sigma_point_update(
    rule: PointRule,
    sensor: BearingSensor,
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    z: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Measurement update (10)–(18) with sigma points regenerated from ``P_{k|k-1}``.

    .. math::
        \hat z = \sum_i w_i Z_i,\quad
        P_{zz} = \sum_i w_i (Z_i - \hat z)^2 + R,\quad
        P_{xz} = \sum_i w_i (X_i - \hat x)(Z_i - \hat z),\quad
        W = P_{xz} / P_{zz}

    Bearings are angles: each point's bearing is taken relative to the bearing of
    the predicted mean and wrapped *before* averaging (points straddle ±π for a
    target due south), and the innovation is wrapped. Moments are accumulated
    about their means (the centred form of (14)–(15)), which is the same in
    exact arithmetic and does not lose digits to ``E[ZZᵀ] − ẑẑᵀ``. The points'
    bearings relative to ``h(x̂)`` are computed directly as the angle between
    ``x̂ − s`` and ``X_i − s`` (one arctan2, already wrapped), which equals
    ``wrap(h(X_i) − h(x̂))`` without its cancellation; ``sensor`` supplies
    ``h(x̂)`` and ``R``.

    Parameters
    ----------
    rule : PointRule
    sensor : BearingSensor
    mean : ndarray, shape (..., n)
        Predicted mean ``x̂_{k|k-1}`` (km, km/s).
    cov : ndarray, shape (..., n, n)
        Predicted covariance ``P_{k|k-1}``.
    z : ndarray, shape (...)
        Measured bearing (rad).
    observer_xy : ndarray, shape (..., 2)
        Observer position at the measurement (km).

    Returns
    -------
    mean, cov : ndarray, shapes (..., n) and (..., n, n)
        Posterior ``x̂_{k|k}`` (17) and ``P_{k|k}`` (18), symmetrised.
    """
    mean_u, cov_u, _, _ = sigma_point_terms(rule, sensor, mean, cov, z, observer_xy)
    return mean_u, cov_u


def sigma_point_terms(
    rule: PointRule,
    sensor: BearingSensor,
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    z: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
    out: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    *,
    check: bool = True,
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
]:
    """:func:`sigma_point_update` and the terms a Gaussian-sum filter weighs by.

    ``out``, if given, is a pair of arrays of the posterior's shapes that receive the
    mean and covariance (the same numbers; a batch in slices writes in place).
    ``check=False`` skips the input checks (:func:`check_bearings`, a finite
    covariance): only for a caller that has made them once on the whole batch these
    inputs are slices of, since per slice they cost a few dozen µs of calls.

    Returns
    -------
    mean, cov : ndarray, shapes (..., n) and (..., n, n)
        Posterior, as :func:`sigma_point_update`.
    innovation : ndarray, shape (...)
        Wrapped innovation ``wrap(z − ẑ)`` (rad).
    Pzz : ndarray, shape (...)
        Innovation variance ``P_zz`` (14) including ``R`` (rad²): the predicted
        bearing is ``N(ẑ, P_zz)``, the likelihood of a Gaussian-sum component.
    """
    if check:
        check_bearings(mean, z, observer_xy)
    S = safe_cholesky(cov, check_finite=check)
    n = mean.shape[-1]
    # Point offsets S ξ_i (11) as columns, shape (..., n, m): one plain
    # (B·n, n) @ (n, m) product (a broadcast matmul or einsum over the batch is
    # several times slower for these tiny matrices).
    dX = (S.reshape(-1, n) @ rule.xi.T).reshape((*S.shape[:-1], rule.xi.shape[0]))
    # Bearing (2) of each point relative to the bearing of the predicted mean,
    # wrapped (points straddle ±π for a target due south). With d = x̂ − s and
    # point offset a = S ξ_i, the clockwise angle from d to d + a is
    # atan2(a × d, d · (d + a)) with a × d = a_x d_y − a_y d_x: already in (−π, π], one
    # arctan2 for all points,
    # and free of the cancellation of h(X_i) − h(x̂) for nearby points.
    d = mean[..., :2] - observer_xy
    dx, dy = d[..., 0, None], d[..., 1, None]
    ax, ay = dX[..., 0, :], dX[..., 1, :]
    dZ = np.arctan2(ax * dy - ay * dx, dx * (dx + ax) + dy * (dy + ay))
    z_ref = sensor.h(mean, observer_xy)
    dz_mean = dZ @ rule.wm
    dZc = dZ - dz_mean[..., None]
    Pzz = (dZc * dZc) @ rule.wc + sensor.R
    # Both rules are symmetric about the mean (Σ w ξ = 0), so X_i − x̂ = S ξ_i.
    Pxz = np.einsum("...im,...m->...i", dX, dZc * rule.wc)
    gain = Pxz / Pzz[..., None]
    innovation = wrap_angle(z - (z_ref + dz_mean))
    # W P_zz Wᵀ = W P_xzᵀ (18): one outer product instead of two.
    cov_u = cov - gain[..., :, None] * Pxz[..., None, :]
    if out is None:
        return mean + gain * innovation[..., None], symmetrize(cov_u), innovation, Pzz
    np.add(mean, gain * innovation[..., None], out=out[0])
    return out[0], symmetrize(cov_u, out=out[1]), innovation, Pzz


@dataclass(frozen=True)
class SigmaPointFilter(LinearGaussianFilter):
    """A filter whose measurement update is :func:`sigma_point_update` with its ``rule``.

    Subclasses define the ``rule`` property (:class:`PointRule`); the CKF and the
    UKF are exactly that and nothing else (one kernel plus data).
    """

    @property
    def rule(self) -> PointRule:
        raise NotImplementedError

    def update(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Measurement update (10)–(18): bearing ``z`` (rad) seen from ``observer_xy`` (km)."""
        return sigma_point_update(self.rule, self.sensor, mean, cov, z, observer_xy)
