"""Cubature Kalman filter (Arasaratnam and Haykin 2009), paper eqs. (9)–(18)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from bearingsonly.filters.sigma import PointRule, SigmaPointFilter, cubature

__all__ = ["CubatureKalmanFilter"]


@dataclass(frozen=True)
class CubatureKalmanFilter(SigmaPointFilter):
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

    @cached_property
    def rule(self) -> PointRule:
        """The cubature rule ``ξ = √n [I, −I]``, weights ``1/2n``."""
        return cubature(self.motion.ndim)
