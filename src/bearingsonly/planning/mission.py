"""A final waypoint and a stand-off range: the reachability and stand-off tests.

A scenario's ``[mission]`` may ask the observer to pass within ``radius_km`` of a
goal by a deadline, and to keep ``standoff_km`` from the target. Every strategy
takes only actions that keep the goal *reachable*: from the action's end point,
at the time it is reached, the goal can still be reached by the deadline without
entering a keep-out radius. This module is the test (pure numpy over the geodesic
distances of :mod:`.geodesic`); the MDP prunes its tree with it
(:func:`bearingsonly.planning.mdp.mission_prune`).

Reachability (docs/design.rst, "Final waypoint"). From a point ``p`` with course
``c`` at time ``t`` the goal is reachable when

.. math::

   t + \\frac{\\max(D(p) - r_g, 0) + m(\\Delta) + (1 + s)\\, L}{v} \\le t_a

with ``D`` the geodesic distance to the goal around the keep-out discs (their
polygons inflated by :data:`DETOUR_MARGIN_KM`), ``r_g`` the goal radius,
``t_a`` the deadline, ``L = v Δt`` one leg, and

* ``m(Δ)`` the **turn margin**: ``Δ`` is the angle between the course and the
  direction in which ``D`` falls fastest (the first leg of the geodesic path).
  With at most ``θ`` of turn per step the observer flies ``n = ⌈Δ/θ⌉ − 1`` legs
  before one can head down the path, at angles ``φ_i = Δ − iθ`` off it; those
  legs cost ``n L`` of time and move the observer by ``d = L Σ (cos φ_i, sin φ_i)``
  (along, across the path), so the path left is at most ``D − d_along + |d_across|``
  by the triangle inequality:
  ``m(Δ) = L Σ_i (1 − cos φ_i) + L |Σ_i sin φ_i|``
  (``0`` for ``Δ ≤ θ``; ``3.73 L`` for a full reversal at ±60°).
* one leg ``L`` for **landing**: positions are taken once per step, so flying
  straight at the goal the first step inside ``r_g`` comes at most one leg after
  the distance ``D − r_g`` is covered — when ``r_g ≥ L/2``, which the scenario
  schema requires.
* ``s`` legs of **slack** (:data:`SLACK_LEGS`) for what the bound does not see:
  discrete legs cut the corners of the geodesic path, and the keep-out viability
  test turns away from discs earlier than the tangent.

An action is allowed when its end is reachable. When no action is, a strategy
*homes*: it takes the keep-out-feasible action of least required time
(:func:`required_time_s`), which is the steepest descent of the same bound.

Stand-off (docs/design.rst, "Stand-off"). Planners see only the estimate; they
keep ``standoff_km + k σ + |v̂| Δt`` from the estimated target position predicted
to the end of each leg, with ``σ`` the belief's largest position standard
deviation and ``k`` = :data:`STANDOFF_SIGMAS`; the planning limit keeps the
stand-off on the truth. The geodesic ``D`` does not go around the (moving)
stand-off disc, so with a stand-off the test adds :func:`standoff_detour_km`:
without it, a one-step planner near the target found every action that kept the
goal reachable inside the stand-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bearingsonly.planning.geodesic import DetourMap, detour_map
from bearingsonly.threats import ThreatField

__all__ = [
    "DETOUR_MARGIN_KM",
    "SAFETY_LOOKAHEAD",
    "SLACK_LEGS",
    "STANDOFF_SIGMAS",
    "Mission",
    "goal_direction",
    "make_mission",
    "reachable",
    "required_time_s",
    "segment_clear_of_disc",
    "standoff_detour_km",
    "standoff_disc_radius",
    "standoff_radius",
    "state_velocity",
    "turn_margin_km",
]

#: Legs of slack in the reachability test (module notes; measured in docs/design.rst).
SLACK_LEGS = 2.0

#: Clearance (km) added to every keep-out radius by the mission's geodesic distances.
DETOUR_MARGIN_KM = 0.25

#: Belief standard deviations added to the stand-off by the planners (module notes).
STANDOFF_SIGMAS = 2.0

#: Steps of clear continuation the strategies' masks ask of an action, past keep-out
#: radii and stand-off discs alike (``strategies.SAFETY_LOOKAHEAD``).
SAFETY_LOOKAHEAD = 3

# Finite-difference step (km) of the geodesic's gradient.
_EPS_KM = 1e-3


@dataclass(frozen=True)
class Mission:
    """A mission's waypoint and stand-off, as the planners use them.

    Attributes
    ----------
    goal : ndarray, shape (2,), or None
        Goal position (km); ``None`` when the mission has only a stand-off.
    arrive_by_s : float
        Deadline (s from the start of the mission).
    radius_km : float
        Goal radius (km): a step position within it has arrived.
    standoff_km : float
        Minimum range to the target (km; 0 = none).
    detour : DetourMap or None
        Geodesic distances to the goal around the keep-out discs.
    slack_legs : float
        Legs of slack of the reachability test.
    standoff_sigmas : float
        Belief standard deviations the planners add to the stand-off.
    """

    goal: NDArray[np.float64] | None
    arrive_by_s: float
    radius_km: float
    standoff_km: float = 0.0
    detour: DetourMap | None = None
    slack_legs: float = SLACK_LEGS
    standoff_sigmas: float = STANDOFF_SIGMAS

    @property
    def has_goal(self) -> bool:
        """Whether there is a waypoint to reach."""
        return self.goal is not None

    def arrived(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each of ``points (..., 2)`` is inside the goal radius, shape ``(...)``."""
        p = np.asarray(points, dtype=float)
        if self.goal is None:
            return np.zeros(p.shape[:-1], dtype=bool)
        return np.hypot(p[..., 0] - self.goal[0], p[..., 1] - self.goal[1]) <= self.radius_km


def make_mission(
    threats: ThreatField,
    *,
    goal_km: ArrayLike | None = None,
    arrive_by_s: float = np.inf,
    radius_km: float = 0.0,
    standoff_km: float = 0.0,
    slack_legs: float = SLACK_LEGS,
    standoff_sigmas: float = STANDOFF_SIGMAS,
) -> Mission:
    """A :class:`Mission` with its geodesic map built around ``threats``' keep-out discs.

    Parameters
    ----------
    threats : ThreatField
        The full threat field (only keep-out radii count).
    goal_km : array_like, shape (2,), optional
        Goal position (km).
    arrive_by_s, radius_km, standoff_km : float
        Deadline (s), goal radius (km), stand-off (km).
    slack_legs, standoff_sigmas : float
        The margins (module notes).

    Returns
    -------
    Mission
    """
    goal = None if goal_km is None else np.asarray(goal_km, dtype=float).reshape(2)
    detour = None if goal is None else detour_map(goal, threats, margin_km=DETOUR_MARGIN_KM)
    return Mission(goal, float(arrive_by_s), float(radius_km), float(standoff_km), detour,
                   float(slack_legs), float(standoff_sigmas))


def turn_margin_km(
    delta: ArrayLike, max_turn: float, leg_km: float
) -> NDArray[np.float64]:
    """Extra path (km) to turn by ``delta`` (rad) before heading down the path (module notes).

    Parameters
    ----------
    delta : array_like
        Angle between the course and the path direction (rad; the sign is ignored).
    max_turn : float
        Largest course change per step θ (rad, > 0).
    leg_km : float
        One leg ``L = v Δt`` (km).

    Returns
    -------
    ndarray
        ``L Σ_i (1 − cos φ_i) + L |Σ_i sin φ_i|``, ``φ_i = |Δ| − iθ``, ``i = 1..n``,
        ``n = ⌈|Δ|/θ⌉ − 1``; same shape as ``delta``.

    Examples
    --------
    >>> import numpy as np
    >>> float(turn_margin_km(np.deg2rad(50.0), np.deg2rad(60.0), 1.0))  # one leg turns it
    0.0
    >>> round(float(turn_margin_km(np.pi, np.deg2rad(60.0), 1.0)), 4)  # 2 + √3
    3.7321
    """
    d = np.abs(np.asarray(delta, dtype=float))
    if max_turn <= 0:  # a single straight action: only a goal dead ahead is reachable
        return np.where(d < 1e-9, 0.0, np.inf)
    n_max = int(np.ceil(np.pi / max_turn - 1e-12))
    along = np.zeros_like(d)
    across = np.zeros_like(d)
    n = np.ceil(d / max_turn - 1e-9) - 1
    for i in range(1, n_max + 1):
        phi = d - i * max_turn
        on = n >= i
        along += np.where(on, 1.0 - np.cos(phi), 0.0)
        across += np.where(on, np.sin(phi), 0.0)
    return leg_km * (along + np.abs(across))


def goal_direction(detour: DetourMap, points: ArrayLike) -> NDArray[np.float64]:
    """Direction (rad, a course (27)) in which the geodesic distance falls fastest.

    The first leg of the shortest path around the discs: minus the gradient of
    ``D``, by central differences of 1 m. Shape ``(...)`` for
    ``points (..., 2)``.
    """
    p = np.asarray(points, dtype=float)
    ex, ey = np.array([_EPS_KM, 0.0]), np.array([0.0, _EPS_KM])
    dx = detour.distance(p + ex) - detour.distance(p - ex)
    dy = detour.distance(p + ey) - detour.distance(p - ey)
    return np.arctan2(-dy, -dx)


def standoff_detour_km(radius_km: float) -> float:
    """Extra path (km) a path to the goal may need to stay out of a stand-off disc.

    Going around a disc of radius ρ instead of across it costs at most half its
    circumference minus its diameter, ``(π − 2) ρ``. The geodesic distance knows only
    the keep-out radii; this allowance keeps "the goal reachable" and "the stand-off
    kept" satisfiable together (module notes).
    """
    return (np.pi - 2.0) * max(float(radius_km), 0.0)


def required_time_s(
    mission: Mission,
    points: ArrayLike,
    course: ArrayLike,
    speed: float,
    dt: float,
    max_turn: float,
    extra_km: float = 0.0,
) -> NDArray[np.float64]:
    """Time (s) the reachability test requires to reach the goal from ``points``.

    ``(max(D − r_g, 0) + m(Δ) + (1 + s) L + extra) / v`` (module notes); ``0`` at
    points already inside the goal radius.

    Parameters
    ----------
    mission : Mission
        With a goal.
    points : array_like, shape (..., 2)
        Positions (km).
    course : array_like, shape (...)
        Course flown on the leg that reached each point (rad).
    speed, dt : float
        Observer speed (km/s) and step (s).
    max_turn : float
        Largest course change per step (rad).
    extra_km : float
        Path to add (km): :func:`standoff_detour_km` of the planners' stand-off.

    Returns
    -------
    ndarray, shape (...)
    """
    assert mission.detour is not None
    p = np.asarray(points, dtype=float)
    leg = speed * dt
    dist = mission.detour.distance(p)
    delta = np.angle(np.exp(1j * (goal_direction(mission.detour, p) - np.asarray(course))))
    need = (
        np.maximum(dist - mission.radius_km, 0.0)
        + turn_margin_km(delta, max_turn, leg)
        + (1.0 + mission.slack_legs) * leg
        + extra_km
    )
    return np.where(mission.arrived(p), 0.0, need / speed)


def reachable(
    mission: Mission,
    points: ArrayLike,
    course: ArrayLike,
    time_s: ArrayLike,
    speed: float,
    dt: float,
    max_turn: float,
    extra_km: float = 0.0,
) -> NDArray[np.bool_]:
    """Whether the goal is still reachable by the deadline from each point (module notes).

    Parameters
    ----------
    mission : Mission
    points : array_like, shape (..., 2)
        Positions (km) at ``time_s``.
    course : array_like, shape (...)
        Course flown on the leg that reached each point (rad).
    time_s : array_like, broadcast to (...)
        Mission time at the points (s).
    speed, dt, max_turn : float
    extra_km : float
        Path to add (km), as in :func:`required_time_s`.

    Returns
    -------
    ndarray of bool, shape (...)
        All true for a mission without a goal.
    """
    p = np.asarray(points, dtype=float)
    if not mission.has_goal:
        return np.ones(p.shape[:-1], dtype=bool)
    need = required_time_s(mission, p, course, speed, dt, max_turn, extra_km)
    return np.asarray(time_s) + need <= mission.arrive_by_s + 1e-9


def state_velocity(mean: NDArray[np.float64]) -> NDArray[np.float64]:
    """The velocity ``(2,)`` of a target state ``(n,)`` (km/s): zeros for a static one."""
    return mean[2:4] if mean.shape[0] >= 4 else np.zeros(2)


def standoff_radius(mission: Mission, cov: NDArray[np.float64], velocity: ArrayLike,
                    dt: float) -> float:
    """The planners' stand-off from the estimate (km): ``standoff + k σ + |v̂| Δt``.

    Parameters
    ----------
    mission : Mission
    cov : ndarray, shape (n, n)
        Belief covariance (position first, km²).
    velocity : array_like, shape (2,)
        Estimated target velocity (km/s; zeros for a static target).
    dt : float
        Step (s): the target moves at most ``|v̂| Δt`` within a leg.

    Returns
    -------
    float
        0 when the mission has no stand-off.
    """
    if mission.standoff_km <= 0:
        return 0.0
    sigma = float(np.sqrt(max(np.linalg.eigvalsh(np.asarray(cov)[:2, :2])[-1], 0.0)))
    return mission.standoff_km + mission.standoff_sigmas * sigma + float(
        np.hypot(*np.asarray(velocity, dtype=float)[:2])) * dt


def standoff_disc_radius(radius: float, velocity: ArrayLike, dt: float,
                         lookahead: int = SAFETY_LOOKAHEAD) -> float:
    """Radius (km) of the stand-off disc the strategies keep out of, as a keep-out radius.

    The stand-off ``radius`` (:func:`standoff_radius`) widened by the target's motion
    over ``lookahead`` legs, ``|v̂| lookahead Δt``: the strategies test an action's
    continuation against the disc of the decision, and the target moves meanwhile. The
    MDP's tree prunes its legs with the same radius
    (:func:`bearingsonly.planning.mdp.mission_prune`).

    Parameters
    ----------
    radius : float
        :func:`standoff_radius` of the same belief (km; 0 = no stand-off).
    velocity : array_like, shape (2,)
        Estimated target velocity (km/s).
    dt : float
        Step (s).
    lookahead : int
        Legs of continuation.

    Returns
    -------
    float
        0 when ``radius`` is 0 (no stand-off).
    """
    if radius <= 0:
        return 0.0
    return radius + float(np.hypot(*np.asarray(velocity, dtype=float)[:2])) * lookahead * dt


def segment_clear_of_disc(
    start: ArrayLike, end: ArrayLike, centre: ArrayLike, radius: float
) -> NDArray[np.bool_]:
    """Whether each segment ``start → end`` stays outside the open disc ``(centre, radius)``.

    Parameters
    ----------
    start, end : array_like, shape (..., 2)
        Segment ends (km).
    centre : array_like, shape (..., 2)
        Disc centre (km), broadcast against the segments.
    radius : float
        Disc radius (km); ``0`` clears every segment.

    Returns
    -------
    ndarray of bool, shape (...)
    """
    a = np.asarray(start, dtype=float)
    b = np.asarray(end, dtype=float)
    c = np.asarray(centre, dtype=float)
    ab = b - a
    ac = c - a
    L2 = np.sum(ab * ab, axis=-1)
    t = np.clip(np.sum(ac * ab, axis=-1) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    g = ac - t[..., None] * ab
    return np.sum(g * g, axis=-1) >= radius * radius
