"""Observer kinematics, eq. (27): constant speed, course counter-clockwise from east."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["observer_leg", "observer_step"]


def observer_step(
    position: ArrayLike, course: ArrayLike, speed: float, dt: float
) -> NDArray[np.float64]:
    """Position after one step of (27).

    Parameters
    ----------
    position : array_like, shape (..., 2)
        Observer position (km).
    course : array_like, shape (...)
        Course (rad, counter-clockwise from +x) held during the step.
    speed : float
        Speed v (km/s).
    dt : float
        Step Δt (s).

    Returns
    -------
    ndarray, shape (..., 2)
        ``position + v dt [cos a, sin a]``.
    """
    a = np.asarray(course, dtype=float)
    step = speed * dt * np.stack([np.cos(a), np.sin(a)], axis=-1)
    return np.asarray(position, dtype=float) + step


def observer_leg(
    position: ArrayLike, course: ArrayLike, speed: float, dt: float, fractions: ArrayLike
) -> NDArray[np.float64]:
    """Points along a straight leg of (27) at the given fractions of the step.

    Parameters
    ----------
    position : array_like, shape (..., 2)
    course : array_like, shape (...)
    speed, dt : float
    fractions : array_like, shape (S,)
        Fractions of Δt in [0, 1].

    Returns
    -------
    ndarray, shape (..., S, 2)
    """
    a = np.asarray(course, dtype=float)[..., None]
    f = np.asarray(fractions, dtype=float)
    d = speed * dt * f
    p = np.asarray(position, dtype=float)[..., None, :]
    return p + np.stack([d * np.cos(a), d * np.sin(a)], axis=-1)
