"""Bearing-only filters, batched over leading axes: CKF, UKF and EKF.

``FILTERS`` maps the registry names used by the CLI and the Monte Carlo engine
to the classes; :func:`make_filter` builds one by name.
"""

from __future__ import annotations

from bearingsonly.filters.ckf import CubatureKalmanFilter
from bearingsonly.filters.ekf import ExtendedKalmanFilter
from bearingsonly.filters.gaussian import Gaussian, linear_predict, safe_cholesky
from bearingsonly.filters.sigma import PointRule, cubature, sigma_point_update, unscented
from bearingsonly.filters.ukf import UnscentedKalmanFilter
from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = [
    "FILTERS",
    "CubatureKalmanFilter",
    "ExtendedKalmanFilter",
    "Gaussian",
    "PointRule",
    "UnscentedKalmanFilter",
    "cubature",
    "linear_predict",
    "make_filter",
    "safe_cholesky",
    "sigma_point_update",
    "unscented",
]

FILTERS = {
    "ckf": CubatureKalmanFilter,
    "ukf": UnscentedKalmanFilter,
    "ekf": ExtendedKalmanFilter,
}


def make_filter(
    name: str, motion: MotionModel, sensor: BearingSensor
) -> CubatureKalmanFilter | UnscentedKalmanFilter | ExtendedKalmanFilter:
    """The filter registered as ``name`` (``"ckf"``, ``"ukf"`` or ``"ekf"``)."""
    try:
        cls = FILTERS[name]
    except KeyError:
        raise ValueError(
            f"unknown filter {name!r}; choose one of {', '.join(FILTERS)}"
        ) from None
    return cls(motion, sensor)
