"""Cubature Kalman filter (Arasaratnam and Haykin 2009), paper eqs. (9)–(18)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from bearingsonly.filters.gaussian import linear_predict
from bearingsonly.filters.sigma import PointRule, cubature, sigma_point_update
from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = ["CubatureKalmanFilter"]


@dataclass(frozen=True)
class CubatureKalmanFilter:
    r"""CKF for a linear target model observed by bearings.

    Configuration only: every call takes and returns a belief, batched over any
    leading axes (``mean (..., n)``, ``cov (..., n, n)``, ``z (...)``,
    ``observer_xy (..., 2)``). The time update is linear (9); the measurement
    update regenerates the ``2n`` cubature points ``X_i = x̂_{k|k-1} + S ξ_i``
    from the *predicted* covariance ``P_{k|k-1} = S Sᵀ`` (10)–(11).

    Parameters
    ----------
    motion : MotionModel
        Target model (``ConstantVelocity`` or ``StaticTarget``).
    sensor : BearingSensor
    """

    motion: MotionModel
    sensor: BearingSensor

    @cached_property
    def rule(self) -> PointRule:
        """The cubature rule ``ξ = √n [I, −I]``, weights ``1/2n``."""
        return cubature(self.motion.ndim)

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
        """Measurement update (10)–(18): bearing ``z`` (rad) seen from ``observer_xy`` (km)."""
        return sigma_point_update(self.rule, self.sensor, mean, cov, z, observer_xy)
