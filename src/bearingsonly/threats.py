"""Threat environment: potential field (20)-(22) and hard keep-out radii.

Design decisions: docs/design.rst, "Threats and keep-out radii".

A threat ``i`` is a point ``q_i`` (km) with a cut-off distance ``d_lim_i`` (km) and an
optional hard keep-out radius ``R_i`` (km, 0 = none). The potential at a point ``p`` is

.. math::

    V(p) = \\sum_{i : d_i \\le d_{\\lim,i}} \\frac{1}{\\max(d_i, d_{\\min})},
    \\qquad d_i = \\lVert p - q_i \\rVert ,

the paper's (22) with the cut-off applied per threat (the paper's single
``d`` is read as "the distance to that threat") and a documented floor
``d_min = POTENTIAL_FLOOR_KM`` against the 1/d singularity at a threat centre.

Keep-out radii are a hard constraint beyond the paper: a straight leg is infeasible when
any point of it (not only its end point) lies strictly inside a keep-out circle; a leg
tangent to the circle is feasible. Every function accepts a field with ``L = 0`` threats
and then returns zeros (potential), ``inf`` (distance) or ``True`` (feasibility).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_D_LIM_KM",
    "POTENTIAL_FLOOR_KM",
    "ThreatField",
    "leg_feasible",
    "min_threat_distance",
    "potential",
    "potential_grid",
    "segment_clearance",
]

#: Default per-threat cut-off distance of (22), km (paper section 7: d_lim = 20 km).
DEFAULT_D_LIM_KM = 20.0

#: Floor on the distance inside 1/d (km). Decision (not in the paper): V = 1/d is singular
#: at a threat centre; clamping d at 1 m caps a single threat's potential at 1000 km^-1,
#: which is far above anything a feasible observer meets yet keeps every value finite.
POTENTIAL_FLOOR_KM = 1e-3


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=float)  # own copy, so freezing cannot affect the caller's array
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class ThreatField:
    """Static threats: centres, per-threat cut-off and keep-out radius.

    Parameters
    ----------
    centres : array_like, shape (L, 2)
        Threat positions (km). ``L`` may be 0.
    d_lim : array_like, shape (L,) or scalar
        Cut-off distance of (22) per threat (km): threat ``i`` contributes ``1/d_i`` only
        when ``d_i <= d_lim_i``. A scalar is broadcast to every threat.
    keepout : array_like, shape (L,) or scalar
        Hard keep-out radius per threat (km); 0 imposes nothing. A scalar is broadcast.

    Notes
    -----
    The arrays are copied and made read-only so that the dataclass is truly frozen;
    equality and hashing compare the array contents.
    """

    centres: np.ndarray
    d_lim: np.ndarray
    keepout: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.centres, dtype=float)
        if c.size == 0:
            c = c.reshape(0, 2)
        if c.ndim != 2 or c.shape[1] != 2:
            raise ValueError(f"ThreatField.centres must have shape (L, 2), got {c.shape}")
        n = c.shape[0]
        fields = {"centres": c}
        for name in ("d_lim", "keepout"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.ndim == 0:
                v = np.full(n, float(v))
            if v.shape != (n,):
                raise ValueError(f"ThreatField.{name} must have shape ({n},), got {v.shape}")
            if np.any(~(v >= 0.0)):
                raise ValueError(f"ThreatField.{name} must be >= 0 (km), got {v}")
            fields[name] = v
        if not np.all(np.isfinite(c)):
            raise ValueError("ThreatField.centres must be finite")
        for name, v in fields.items():
            object.__setattr__(self, name, _readonly(v))

    @classmethod
    def empty(cls) -> ThreatField:
        """A field without threats (``L = 0``)."""
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    @property
    def n_threats(self) -> int:
        """Number of threats ``L``."""
        return int(self.centres.shape[0])

    def nearby(self, point: ArrayLike, reach: float) -> ThreatField:
        """The threats that can matter within ``reach`` km of ``point``.

        Keeps threat ``i`` when its centre is within ``reach + max(d_lim_i, R_i)`` of
        ``point``: farther away neither its potential (cut off at ``d_lim``) nor its
        keep-out radius can touch a path that stays within ``reach`` of ``point``.
        """
        d = np.hypot(*(self.centres - np.asarray(point, dtype=float)).T)
        return self._subset(d <= reach + np.maximum(self.d_lim, self.keepout))

    def keepouts(self) -> ThreatField:
        """The threats with a keep-out radius (``R_i > 0``): the ones feasibility tests need."""
        return self._subset(self.keepout > 0)

    def _subset(self, keep: NDArray[np.bool_]) -> ThreatField:
        # A subset of a validated field is valid: built without __post_init__'s checks
        # and copies (a twentieth of a plan's time when every plan and every strategy
        # step took two or three subsets).
        if keep.all():
            return self
        out = object.__new__(ThreatField)
        for name in ("centres", "d_lim", "keepout"):
            a = getattr(self, name)[keep]  # boolean indexing: a fresh array
            a.flags.writeable = False
            object.__setattr__(out, name, a)
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ThreatField):
            return NotImplemented
        return (
            np.array_equal(self.centres, other.centres)
            and np.array_equal(self.d_lim, other.d_lim)
            and np.array_equal(self.keepout, other.keepout)
        )

    def __hash__(self) -> int:
        return hash((self.centres.tobytes(), self.d_lim.tobytes(), self.keepout.tobytes()))


def _squared_distances(points: ArrayLike, field: ThreatField) -> NDArray[np.float64]:
    """Squared distances (..., L) from points (..., 2) to every threat centre (km²)."""
    p = np.asarray(points, dtype=float)
    # Component-wise rather than a (..., L, 2) difference and a norm: about 2x faster.
    dx = p[..., 0, None] - field.centres[:, 0]
    dy = p[..., 1, None] - field.centres[:, 1]
    dx *= dx
    dy *= dy
    dx += dy
    return dx


def potential(points: ArrayLike, field: ThreatField) -> NDArray[np.float64]:
    """Threat potential V(p) of (20)-(22).

    .. math:: V(p) = \\sum_i [d_i \\le d_{\\lim,i}] \\, / \\max(d_i, d_{\\min})

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Positions (km).
    field : ThreatField

    Returns
    -------
    ndarray, shape (...)
        Potential (km^-1); 0 where no threat is within its cut-off, or when ``L = 0``.
        Distances below ``POTENTIAL_FLOOR_KM`` are clamped to it (see module notes).
    """
    d2 = _squared_distances(points, field)
    # d <= d_lim  <=>  d² <= d_lim² (both non-negative); max(d, floor) = sqrt(max(d², floor²)).
    inv = np.maximum(d2, POTENTIAL_FLOOR_KM * POTENTIAL_FLOOR_KM)
    np.sqrt(inv, out=inv)
    np.divide(1.0, inv, out=inv)
    inv[d2 > field.d_lim * field.d_lim] = 0.0
    return inv.sum(axis=-1)


def min_threat_distance(points: ArrayLike, field: ThreatField) -> NDArray[np.float64]:
    """Distance from each point to the nearest threat centre.

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Positions (km).
    field : ThreatField

    Returns
    -------
    ndarray, shape (...)
        Distance (km) to the nearest centre, ``inf`` when ``L = 0``. Cut-offs and
        keep-out radii are ignored.
    """
    return np.sqrt(np.min(_squared_distances(points, field), axis=-1, initial=np.inf))


def segment_clearance(start: ArrayLike, end: ArrayLike, field: ThreatField) -> NDArray[np.float64]:
    """Clearance of straight segments from every threat's keep-out circle.

    Parameters
    ----------
    start, end : array_like, shape (..., 2)
        Segment end points (km); broadcast against each other. A zero-length segment
        is a point.
    field : ThreatField

    Returns
    -------
    ndarray, shape (..., L)
        ``min_{p on [start, end]} |p - q_i| - R_i`` (km). Negative means the segment
        enters the keep-out radius of threat ``i``; 0 means it touches the circle.
    """
    return np.sqrt(_segment_gap2(start, end, field)) - field.keepout


def _segment_gap2(start: ArrayLike, end: ArrayLike, field: ThreatField) -> NDArray[np.float64]:
    """Squared minimum distance (..., L) from segments start -> end to each centre (km²)."""
    # Broadcast first (views) so that the in-place updates below have the full shape.
    a, b = np.broadcast_arrays(np.asarray(start, dtype=float), np.asarray(end, dtype=float))
    ax, ay = a[..., 0, None], a[..., 1, None]  # (..., 1)
    sx, sy = b[..., 0, None] - ax, b[..., 1, None] - ay
    rx = field.centres[:, 0] - ax  # (..., L): centre relative to the start
    ry = field.centres[:, 1] - ay
    seg_len2 = sx * sx + sy * sy
    # Fraction along the segment of the closest point, clipped to [0, 1]; a zero-length
    # segment (seg_len2 = 0) uses its start point.
    t = rx * sx + ry * sy
    t /= np.where(seg_len2 > 0.0, seg_len2, np.inf)
    np.clip(t, 0.0, 1.0, out=t)
    rx -= t * sx
    ry -= t * sy
    rx *= rx
    ry *= ry
    rx += ry
    return rx


def leg_feasible(start: ArrayLike, end: ArrayLike, field: ThreatField) -> NDArray[np.bool_]:
    """Whether straight legs stay outside every keep-out radius.

    Design decisions: docs/design.rst, "Threats and keep-out radii".

    Parameters
    ----------
    start, end : array_like, shape (..., 2)
        Leg end points (km); broadcast against each other.
    field : ThreatField

    Returns
    -------
    ndarray of bool, shape (...)
        True when no point of the whole leg lies strictly inside any keep-out circle
        (a tangent leg is feasible). A radius of 0 imposes nothing; ``L = 0`` gives True.

    Notes
    -----
    Decision: the keep-out disc is open (distance < R violates, distance = R does not);
    a violation count elsewhere should use the same test, ``clearance < 0``.
    """
    # Same arithmetic as segment_clearance (not gap² >= R², which can differ by one ulp at
    # tangency), so that feasible here <=> clearance >= 0 there, bit for bit.
    ok = segment_clearance(start, end, field) >= 0.0
    ok |= field.keepout <= 0.0
    return np.all(ok, axis=-1)


def potential_grid(
    field: ThreatField,
    xlim: tuple[float, float],
    ylim: tuple[float, float],
    n: int = 200,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Potential sampled on a regular grid, for contour plots.

    Parameters
    ----------
    field : ThreatField
    xlim, ylim : (float, float)
        Grid extent (km).
    n : int
        Points per axis.

    Returns
    -------
    X, Y, V : ndarray, shape (n, n)
        ``np.meshgrid`` coordinates (``indexing='xy'``: rows follow y) and V(X, Y) (km^-1).
    """
    x = np.linspace(xlim[0], xlim[1], n)
    y = np.linspace(ylim[0], ylim[1], n)
    X, Y = np.meshgrid(x, y)
    V = potential(np.stack([X, Y], axis=-1), field)
    return X, Y, V
