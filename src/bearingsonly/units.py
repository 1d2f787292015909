"""Angles and units: the one place where degrees, bearings and courses meet.

Conventions (docs/design.rst)
-----------------------------
* Positions in km, time in s, speeds in km/s; angles in radians inside the code.
* A *bearing* (paper eq. (2)) is measured clockwise from +y (north):
  ``theta = atan2(x_t - x_s, y_t - y_s)``, wrapped to (-pi, pi].
* A *course* (paper eq. (27)) is measured counter-clockwise from +x (east):
  ``x += v dt cos(a)``, ``y += v dt sin(a)``.
* The two are related by ``course = pi/2 - bearing`` (both wrapped); use
  :func:`bearing_to_course` / :func:`course_to_bearing`, never the formula inline.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "bearing",
    "bearing_to_course",
    "course_to_bearing",
    "deg2rad",
    "rad2deg",
    "wrap_angle",
]


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles (rad) to the half-open interval (-pi, pi].

    Parameters
    ----------
    angle : array_like, shape (...)
        Angles in radians.

    Returns
    -------
    ndarray, shape (...)
        The same angles in (-pi, pi]; ``-pi`` maps to ``+pi``. (Round-off aside: an
        input a few ulp above an odd multiple of pi can come out as ``-pi``.)

    Examples
    --------
    >>> import numpy as np
    >>> wrap_angle([-np.pi, 3 * np.pi / 2, 4 * np.pi]) / np.pi
    array([ 1. , -0.5,  0. ])
    """
    a = np.asarray(angle, dtype=float)
    # -(( -a + pi) mod 2pi) + pi lands in (-pi, pi] (np.mod is in [0, 2pi)).
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def deg2rad(deg: ArrayLike) -> NDArray[np.float64]:
    """Degrees to radians (configuration boundary only)."""
    return np.deg2rad(np.asarray(deg, dtype=float))


def rad2deg(rad: ArrayLike) -> NDArray[np.float64]:
    """Radians to degrees (display boundary only)."""
    return np.rad2deg(np.asarray(rad, dtype=float))


def bearing(target_xy: ArrayLike, observer_xy: ArrayLike) -> NDArray[np.float64]:
    """Bearing from observer to target, eq. (2), clockwise from north (rad).

    Parameters
    ----------
    target_xy : array_like, shape (..., 2)
        Target position (km).
    observer_xy : array_like, shape (..., 2)
        Observer position (km); broadcast against ``target_xy``.

    Returns
    -------
    ndarray, shape (...)
        ``atan2(x_t - x_s, y_t - y_s)`` in (-pi, pi] (numpy's ``arctan2``: ``-pi``
        for a target due south when ``x_t - x_s`` is ``-0.0``).

    Examples
    --------
    A target due east of the observer is at bearing π/2 (clockwise from north):

    >>> import numpy as np
    >>> float(bearing([10.0, 0.0], [0.0, 0.0]) / np.pi)
    0.5
    """
    t = np.asarray(target_xy, dtype=float)
    s = np.asarray(observer_xy, dtype=float)
    return np.arctan2(t[..., 0] - s[..., 0], t[..., 1] - s[..., 1])


def bearing_to_course(theta: ArrayLike) -> NDArray[np.float64]:
    """Convert a bearing (clockwise from north) to a course (counter-clockwise from east).

    Examples
    --------
    North is bearing 0 and course π/2; east is bearing π/2 and course 0:

    >>> import numpy as np
    >>> bearing_to_course(np.array([0.0, np.pi / 2])) / np.pi
    array([0.5, 0. ])
    >>> round(float(course_to_bearing(bearing_to_course(0.3))), 12)  # one rounding each way
    0.3
    """
    return wrap_angle(0.5 * np.pi - np.asarray(theta, dtype=float))


def course_to_bearing(course: ArrayLike) -> NDArray[np.float64]:
    """Convert a course (counter-clockwise from east) to a bearing (clockwise from north)."""
    return wrap_angle(0.5 * np.pi - np.asarray(course, dtype=float))
