"""Unscented Kalman filter: the sigma-point update with the scaled unscented rule."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from bearingsonly.filters.gaussian import linear_predict
from bearingsonly.filters.sigma import PointRule, sigma_point_update, unscented
from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = ["UnscentedKalmanFilter"]


@dataclass(frozen=True)
class UnscentedKalmanFilter:
    r"""UKF for a linear target model observed by bearings.

    Same interface and batching as :class:`~bearingsonly.filters.CubatureKalmanFilter`.

    Parameters
    ----------
    motion : MotionModel
    sensor : BearingSensor
    alpha, beta, kappa : float
        Scaled-unscented parameters, ``λ = α²(n + κ) − n``. Defaults
        ``α = 1, β = 2, κ = 1``: ``2n + 1`` points at ``±√(n+1)`` with a positive
        centre weight ``1/(n+1)`` for every state size (the classical
        ``α = 1e-3`` gives a centre weight near ``−10⁶`` and loses positive
        definiteness at these ranges; Julier's ``κ = 3 − n`` is negative for
        ``n = 4``), and ``β = 2``, optimal for Gaussian priors. These defaults do
        *not* coincide with the CKF; ``α = 1, β = 0, κ = 0`` does, exactly.
    """

    motion: MotionModel
    sensor: BearingSensor
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 1.0

    @cached_property
    def rule(self) -> PointRule:
        """The scaled unscented rule for this state size."""
        return unscented(self.motion.ndim, self.alpha, self.beta, self.kappa)

    def predict(
        self, mean: NDArray[np.float64], cov: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Time update (9), linear (the unscented transform of a linear map is exact)."""
        return linear_predict(mean, cov, self.motion.F, self.motion.Q)

    def update(
        self,
        mean: NDArray[np.float64],
        cov: NDArray[np.float64],
        z: NDArray[np.float64],
        observer_xy: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Measurement update with the bearing ``z`` (rad) seen from ``observer_xy`` (km)."""
        return sigma_point_update(self.rule, self.sensor, mean, cov, z, observer_xy)
