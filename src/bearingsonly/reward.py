"""Stage reward (23): bearing information (19) minus threat cost (21)-(22).

Over one interval of length Δt the observer flies a straight leg of (27) at constant
course and speed, and the target moves at constant velocity (zero for a static target).
The stage reward is

.. math::

    c = \\underbrace{\\frac{1}{\\sigma^2} \\int_0^{\\Delta t}
        \\frac{|\\dot\\theta(\\tau)|}{r(\\tau)^2} \\, d\\tau}_{\\text{information (19)}}
      - \\underbrace{\\varepsilon \\int_0^{\\Delta t} V(p(\\tau)) \\, d\\tau}_{\\text{threat (21)}}

with ``r`` the observer-target range (DESIGN §5: the paper's "distance to a static threat"
in (19) is a typo) and ``|θ̇|`` rather than ``θ̇`` (a signed rate would reward no weaving).

Unit system (DESIGN §2), explicit in :class:`RewardModel`: ranges and threat distances in
km, time in s, and θ and σ in ``angle_unit`` (default degrees, so that with ε = 0.001 the
two terms have the paper's order of magnitude). Since θ̇ and σ carry the same unit ``u``
with ``s_u`` units per radian (``s_deg = 180/π``, ``s_rad = 1``),

.. math:: \\frac{1}{(s_u\\sigma)^2}\\int \\frac{s_u|\\dot\\theta|}{r^2}d\\tau
          = \\frac{1}{s_u} \\cdot \\frac{1}{\\sigma^2}\\int \\frac{|\\dot\\theta|}{r^2}d\\tau ,

so the information in radians is ``180/π`` times the information in degrees; the threat
term does not depend on the angle unit.

Quadrature (decision). Within a leg both bodies move in straight lines, so the relative
position ``ρ(f) = ρ₀ + f Δρ`` (``f = τ/Δt``) is linear. The leg is split into ``S``
sub-steps; on each, the absolute bearing change between the end vectors ``u, w`` is
``|Δθ| = atan2(|u × w|, u · w)`` — exact, free of wrapping at ±π, one ``atan2`` per
sub-step (the bearing along a straight relative line is monotonic) — and it is divided by
``r²`` at the sub-step midpoint (midpoint rule, error O(S⁻²)). For a linear ``ρ`` the
cross product is the same on every sub-step, ``|ρ₀ × Δρ| / S``, and
``u · w = |ρ_mid|² − |Δρ|²/(4S²)``, so each sub-step costs a handful of scalar array
operations. The threat term uses the midpoint rule ``ε Σ_j V(p_mid,j) Δt / S``.

Accuracy (tests/test_reward.py, against the closed form below): for a leg of length L
starting abeam at range d the relative error is ≈ +(L/(S d))²/12; at the default S = 4
that is 2.6e-7 on the paper's geometry (1 km leg at 141 km), 5e-5 for a 1 km leg at
10 km, and -3.5 % for a 4 km leg passing 1 km from the target. The exact value along a
straight relative line (perpendicular distance d, along-track s) is
``F(s1) - F(s0)``, ``F(s) = atan(s/d)/(2d²) + s/(2d(d²+s²))``; it is not used here
because it cancels catastrophically when d is small against s (nearly radial legs).

Note that ``∫|θ̇|/r² dτ = ∫|dθ|/r²`` depends only on the relative path, not on the speed
along it; ``accumulated_information`` therefore needs no time step.

Singularities (decision): ``1/r²`` is clamped at ``r = RANGE_FLOOR_KM`` (as the threat
potential is at ``POTENTIAL_FLOOR_KM``), so a leg that passes over the target gives a
large but finite reward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bearingsonly.threats import ThreatField, potential

__all__ = [
    "ANGLE_UNITS",
    "RANGE_FLOOR_KM",
    "RewardModel",
    "StageReward",
    "accumulated_information",
    "accumulated_threat_cost",
    "information_rate_perpendicular",
    "stage_reward",
    "terminal_reward",
]

#: Angle units accepted by :class:`RewardModel`, as units per radian.
ANGLE_UNITS = {"deg": 180.0 / np.pi, "rad": 1.0}

#: Floor on the observer-target range inside 1/r² and 1/r³ (km); see module notes.
RANGE_FLOOR_KM = 1e-3


@dataclass(frozen=True)
class RewardModel:
    """Configuration of the reward (19), (21)-(23).

    Parameters
    ----------
    sigma : float
        Bearing noise standard deviation (rad); converted to ``angle_unit`` inside (19).
    epsilon : float
        Weight ε of the threat cost (23) (paper: 0.001 with degrees, km, s).
    angle_unit : {"deg", "rad"}
        Unit of θ and σ inside (19). Default degrees (DESIGN §2).
    substeps : int
        Quadrature sub-steps per interval (see module notes).
    threats : ThreatField
        Threat environment of (20)-(22); empty by default.
    """

    sigma: float
    epsilon: float = 0.001
    angle_unit: str = "deg"
    substeps: int = 4
    threats: ThreatField = field(default_factory=ThreatField.empty)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f"RewardModel.sigma must be a positive number (rad), got {self.sigma}")
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0.0):
            raise ValueError(f"RewardModel.epsilon must be >= 0, got {self.epsilon}")
        if self.angle_unit not in ANGLE_UNITS:
            raise ValueError(
                f"RewardModel.angle_unit must be one of {sorted(ANGLE_UNITS)}, "
                f"got {self.angle_unit!r}"
            )
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"RewardModel.substeps must be an integer >= 1, got {self.substeps}")
        if not isinstance(self.threats, ThreatField):
            raise TypeError("RewardModel.threats must be a ThreatField")

    @property
    def information_coefficient(self) -> float:
        """Factor turning ``∫|dθ|/r²`` (θ in rad, r in km) into (19) in ``angle_unit``.

        ``1 / (σ_rad² s_u)`` with ``s_u`` units per radian (see module notes).
        """
        return 1.0 / (self.sigma * self.sigma * ANGLE_UNITS[self.angle_unit])

    @property
    def unit_system(self) -> str:
        """Human-readable unit system of the reward, for reports."""
        return f"bearing and sigma in {self.angle_unit}, range in km, time in s"


@dataclass(frozen=True)
class StageReward:
    """The two terms of the stage reward (23) over one interval.

    Attributes
    ----------
    information : ndarray, shape (...)
        ``(1/σ²) ∫ |θ̇| / r² dτ`` over the leg (angle unit of the model, km, s).
    threat : ndarray, shape (...)
        ``ε ∫ V dτ`` over the leg. It depends on the observer only, so its shape is the
        broadcast of the observer position and course, which broadcasts against
        ``information``.
    """

    information: NDArray[np.float64]
    threat: NDArray[np.float64]

    @property
    def total(self) -> NDArray[np.float64]:
        """``information - threat``, broadcast."""
        return self.information - self.threat


def _information_kernel(
    coef: float,
    substeps: int,
    x0: NDArray[np.float64],
    y0: NDArray[np.float64],
    dx: NDArray[np.float64],
    dy: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``coef Σ_j |Δθ_j| / r²(mid_j)`` for the relative path ``(x0, y0) + f (dx, dy)``."""
    S = int(substeps)
    shape = np.broadcast_shapes(np.shape(x0), np.shape(y0), np.shape(dx), np.shape(dy))
    # At least 1-d so that the in-place ufuncs below also work for scalar inputs; x and y
    # components share one shape (views, no copies).
    x0, y0 = np.broadcast_arrays(np.atleast_1d(x0), np.atleast_1d(y0))
    dx, dy = np.broadcast_arrays(np.atleast_1d(dx), np.atleast_1d(dy))
    # |u x w| is the same on every sub-step for a linear relative path.
    cross = np.abs(x0 * dy - y0 * dx)
    cross *= 1.0 / S
    # r_mid^2 - u.w = |Δρ / S|^2 / 4.
    quarter = dx * dx
    quarter += dy * dy
    quarter *= 1.0 / (4.0 * S * S)
    total = np.zeros(cross.shape)
    floor2 = RANGE_FLOOR_KM * RANGE_FLOOR_KM
    for j in range(S):
        f = (j + 0.5) / S
        mx = x0 + f * dx
        my = y0 + f * dy
        r2 = np.multiply(mx, mx, out=mx)
        r2 += np.multiply(my, my, out=my)
        dot = r2 - quarter
        dtheta = np.arctan2(cross, dot, out=dot)
        np.maximum(r2, floor2, out=r2)
        dtheta /= r2
        total += dtheta
    total *= coef
    return total.reshape(shape)


def _threat_kernel(
    model: RewardModel,
    p0: NDArray[np.float64],
    dp: NDArray[np.float64],
    dt: float,
) -> NDArray[np.float64]:
    """``ε Σ_j V(p0 + f_j dp) dt / S`` (midpoint rule), shapes (..., 2) -> (...)."""
    shape = np.broadcast_shapes(p0.shape, dp.shape)[:-1]
    if model.epsilon == 0.0 or model.threats.n_threats == 0:
        return np.zeros(shape)  # nothing to integrate; same result, no work
    S = int(model.substeps)
    f = (np.arange(S) + 0.5) / S
    mids = p0[..., None, :] + f[:, None] * dp[..., None, :]  # (..., S, 2)
    v = potential(mids, model.threats).sum(axis=-1)
    return v * (model.epsilon * dt / S)


def stage_reward(
    model: RewardModel,
    observer_xy: ArrayLike,
    course: ArrayLike,
    speed: float,
    dt: float,
    target_xy: ArrayLike,
    target_velocity: ArrayLike,
) -> StageReward:
    """Stage reward (23) over one interval, by sub-step quadrature.

    .. math:: c = \\frac{1}{\\sigma^2}\\int_0^{\\Delta t}\\frac{|\\dot\\theta|}{r^2}d\\tau
              - \\varepsilon\\int_0^{\\Delta t} V(p(\\tau))\\,d\\tau

    Parameters
    ----------
    model : RewardModel
    observer_xy : array_like, shape (..., 2)
        Observer position at the start of the leg (km).
    course : array_like, shape (...)
        Course held during the leg (rad, counter-clockwise from +x, eq. (27)).
    speed : float
        Observer speed (km/s).
    dt : float
        Interval Δt (s).
    target_xy : array_like, shape (..., 2)
        Target position at the start of the leg (km).
    target_velocity : array_like, shape (..., 2)
        Target velocity (km/s); zeros for a static target.

    Returns
    -------
    StageReward
        ``information`` has the broadcast shape of all inputs; ``threat`` the broadcast
        shape of ``observer_xy[..., 0]`` and ``course``. All leading shapes broadcast,
        e.g. observer ``(B, 1, 2)`` with target ``(1, N, 2)`` gives ``(B, N)``.
    """
    o = np.asarray(observer_xy, dtype=float)
    t = np.asarray(target_xy, dtype=float)
    tv = np.asarray(target_velocity, dtype=float)
    a = np.asarray(course, dtype=float)
    step = speed * dt
    ox = step * np.cos(a)  # observer displacement over the leg (km)
    oy = step * np.sin(a)
    dx = tv[..., 0] * dt - ox  # relative (target - observer) displacement
    dy = tv[..., 1] * dt - oy
    info = _information_kernel(
        model.information_coefficient,
        model.substeps,
        t[..., 0] - o[..., 0],
        t[..., 1] - o[..., 1],
        dx,
        dy,
    )
    threat = _threat_kernel(model, o, np.stack([ox, oy], axis=-1), dt)
    return StageReward(information=info, threat=threat)


def information_rate_perpendicular(
    model: RewardModel, observer_xy: ArrayLike, target_xy: ArrayLike, speed: float
) -> NDArray[np.float64]:
    """Information rate of (19) for flight perpendicular to the line of sight.

    With ``|θ̇| = v / r`` (rad/s, static target) the integrand of (19) is

    .. math:: \\frac{1}{\\sigma^2}\\frac{|\\dot\\theta|}{r^2} = \\frac{v}{\\sigma^2 r^3}

    in the model's angle unit (``σ`` and ``θ̇`` both in ``angle_unit``).

    Parameters
    ----------
    model : RewardModel
    observer_xy, target_xy : array_like, shape (..., 2)
        Positions (km); broadcast.
    speed : float
        Observer speed (km/s).

    Returns
    -------
    ndarray, shape (...)
        Rate (angle-unit^-1 km^-2 s^-1), range floored at ``RANGE_FLOOR_KM``.
    """
    d = np.asarray(target_xy, dtype=float) - np.asarray(observer_xy, dtype=float)
    r = np.maximum(np.hypot(d[..., 0], d[..., 1]), RANGE_FLOOR_KM)
    return model.information_coefficient * speed / (r * r * r)


def terminal_reward(
    model: RewardModel,
    observer_xy: ArrayLike,
    target_xy: ArrayLike,
    speed: float,
    remaining_s: ArrayLike,
) -> NDArray[np.float64]:
    """Cost-to-go terminal reward ``J_N`` (26), (28) (DESIGN §5).

    .. math:: J_N = \\frac{v}{\\sigma^2 r_N^3} \\, T_{\\mathrm{rem}}

    The paper names ``J_N`` but does not define it. Decision (DESIGN §5): the information
    rate of perpendicular flight at the terminal node, held for the remaining mission
    time. It rewards ending a horizon closer to the target (it grows as ``r⁻³``), which is
    what makes the planner close range; it ignores threats and the range change during
    the remaining time, so it is an estimate, not a bound. ``J_N = 0`` is the other option
    (the caller simply does not add this term).

    Parameters
    ----------
    model : RewardModel
    observer_xy, target_xy : array_like, shape (..., 2)
        Positions at the end of the horizon (km); broadcast.
    speed : float
        Observer speed (km/s).
    remaining_s : array_like, shape (...) or scalar
        Mission time left after the horizon (s).

    Returns
    -------
    ndarray, shape (...)
        ``J_N`` in the units of the information term.
    """
    rate = information_rate_perpendicular(model, observer_xy, target_xy, speed)
    return rate * np.asarray(remaining_s, dtype=float)


def accumulated_information(
    model: RewardModel, observer_path: ArrayLike, target_path: ArrayLike
) -> NDArray[np.float64]:
    """Per-step information (19) along simulated trajectories.

    Both paths are interpolated linearly inside each step and integrated with the same
    quadrature as :func:`stage_reward` (``model.substeps`` sub-steps), so a straight
    observer leg gives exactly the stage reward's information term. No time step is
    needed: ``∫|θ̇|/r² dτ = ∫|dθ|/r²`` depends only on the relative path.

    Parameters
    ----------
    model : RewardModel
    observer_path, target_path : array_like, shape (..., K+1, 2)
        Positions (km) at the step times; broadcast.

    Returns
    -------
    ndarray, shape (..., K)
        Contribution of each step; ``np.cumsum(..., axis=-1)`` gives figure 12's curves.
    """
    rel = np.asarray(target_path, dtype=float) - np.asarray(observer_path, dtype=float)
    d = np.diff(rel, axis=-2)
    r0 = rel[..., :-1, :]
    return _information_kernel(
        model.information_coefficient, model.substeps, r0[..., 0], r0[..., 1], d[..., 0], d[..., 1]
    )


def accumulated_threat_cost(
    model: RewardModel, observer_path: ArrayLike, dt: float
) -> NDArray[np.float64]:
    """Per-step threat cost ``ε ∫ V dτ`` (21)-(22) along simulated observer paths.

    Linear interpolation inside each step and the midpoint rule with ``model.substeps``
    sub-steps, as in :func:`stage_reward`.

    Parameters
    ----------
    model : RewardModel
    observer_path : array_like, shape (..., K+1, 2)
        Observer positions (km) at the step times.
    dt : float
        Step length (s).

    Returns
    -------
    ndarray, shape (..., K)
    """
    p = np.asarray(observer_path, dtype=float)
    return _threat_kernel(model, p[..., :-1, :], np.diff(p, axis=-2), dt)
