"""Extended Kalman filter: bearing update linearised at the predicted mean."""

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
from bearingsonly.units import wrap_angle

__all__ = ["ExtendedKalmanFilter"]


@dataclass(frozen=True)
class ExtendedKalmanFilter(LinearGaussianFilter):
    r"""EKF for a linear target model observed by bearings.

    .. math::
        H = \left[\tfrac{\Delta y}{r^2}, -\tfrac{\Delta x}{r^2}, 0, 0\right],\quad
        S = H P H^T + σ^2,\quad W = P H^T / S,\quad
        \hat x^+ = \hat x + W\,\mathrm{wrap}(z - h(\hat x)),\quad
        P^+ = P - S W W^T

    Same interface and batching as :class:`~bearingsonly.filters.CubatureKalmanFilter`.
    """

    def update(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Measurement update with the bearing ``z`` (rad) seen from ``observer_xy`` (km)."""
        check_bearings(mean, z, observer_xy)
        # The same door check as the sigma-point filters (which need the factor
        # anyway): a covariance with a negative direction the Jacobian does not
        # see would otherwise pass silently.
        safe_cholesky(cov)
        H = self.sensor.jacobian(mean, observer_xy)
        PH = np.einsum("...ij,...j->...i", cov, H)
        S = np.einsum("...i,...i->...", H, PH) + self.sensor.R
        gain = PH / S[..., None]
        innovation = wrap_angle(z - self.sensor.h(mean, observer_xy))
        mean_u = mean + gain * innovation[..., None]
        cov_u = cov - S[..., None, None] * gain[..., :, None] * gain[..., None, :]
        return mean_u, symmetrize(cov_u)
