"""Stage reward (23): bearing information (19) minus threat cost (21)-(22).

Over one interval of length Δt the observer flies a straight leg of (27) at constant
course and speed, and the target moves at constant velocity (zero for a static target).
The stage reward is

.. math::

    c = \\underbrace{\\frac{1}{\\sigma^2} \\int_0^{\\Delta t}
        \\frac{|\\dot\\theta(\\tau)|}{r(\\tau)^2} \\, d\\tau}_{\\text{information (19)}}
      - \\underbrace{\\varepsilon \\int_0^{\\Delta t} V(p(\\tau)) \\, d\\tau}_{\\text{threat (21)}}

with ``r`` the observer-target range (docs/design.rst, "Information term and weaving":
the paper's "distance to a static threat" in (19) is a typo) and ``|θ̇|`` rather than
``θ̇`` (a signed rate would reward no weaving).

Unit system (docs/design.rst, "Reward unit system"), explicit in :class:`RewardModel`:
ranges and threat distances in
km, time in s, and θ and σ in ``angle_unit`` (default degrees, so that with ε = 0.001 the
two terms have the paper's order of magnitude). Since θ̇ and σ carry the same unit ``u``
with ``s_u`` units per radian (``s_deg = 180/π``, ``s_rad = 1``),

.. math:: \\frac{1}{(s_u\\sigma)^2}\\int \\frac{s_u|\\dot\\theta|}{r^2}d\\tau
          = \\frac{1}{s_u} \\cdot \\frac{1}{\\sigma^2}\\int \\frac{|\\dot\\theta|}{r^2}d\\tau ,

so the information in radians is ``180/π`` times the information in degrees; the threat
term does not depend on the angle unit.

Quadrature (decision). Within a leg both bodies move in straight lines, so the relative
position ``ρ(f) = ρ₀ + f Δρ`` (``f = τ/Δt ∈ [0, 1]``) is linear. Then
``dθ/df = (ρ × Δρ) / r²`` and ``ρ × Δρ = ρ₀ × Δρ`` is the same along the whole leg, so

.. math:: \\int \\frac{|d\\theta|}{r^2} = |\\rho_0 \\times \\Delta\\rho|
          \\int_0^1 \\frac{df}{r(f)^4}
          \\approx \\frac{|\\rho_0 \\times \\Delta\\rho|}{S}
          \\sum_{j=0}^{S-1} \\frac{1}{\\max(r_j^2, r_{\\min}^2)^2},
          \\qquad r_j^2 = |\\rho_0|^2 + 2 f_j \\, \\rho_0 \\cdot \\Delta\\rho
          + f_j^2 |\\Delta\\rho|^2, \\quad f_j = \\frac{j + 1/2}{S},

the midpoint rule with ``S = substeps`` sub-steps. It needs no transcendental function
(``np.arctan2`` costs ~20 multiplies per element; the exact-Δθ rule used before, one
``atan2`` per sub-step, was 3-5x slower for S = 1-4 at the planner's ~1e6-element
batches), it is exactly zero for radial legs (``ρ₀ × Δρ = 0``) and it never forms a
bearing, so there is nothing to wrap at ±π. The arrays are processed in cache-sized
blocks. The threat term uses the midpoint rule ``ε Σ_j V(p_mid,j) Δt / S``.

Accuracy (tests/test_reward.py, against the closed form below). The leading
(Euler-Maclaurin) error of the midpoint rule is ``-|ρ₀ × Δρ| [g']₀¹ / (24 S²)`` with
``g(f) = r(f)⁻⁴``. For a leg of length ``L`` at range ``r ≫ L`` whose course makes the
angle ``α`` with the line of sight that is a relative error ≈ ``(L/(S r))² (1 - 6 cos²α)/6``:
``+(L/(S d))²/6`` for a leg starting abeam at range ``d`` (twice the exact-Δθ rule's
``/12``), down to ``-(5/6)(L/(S r))²`` for nearly radial legs, which carry little
information; the absolute error is at most ≈ ``0.29 (L/(S r))²`` times the abeam value.
At the default S = 4 the abeam error is 5.2e-7 on the paper's geometry (1 km leg at
141 km) and 1.0e-4 for a 1 km leg at 10 km; a 4 km leg passing 1 km from the target
(s = -2 .. 2) comes out -2.5 % (hand: ``2(1/1.25² + 1/3.25²) / (atan 2 + 0.4) - 1``).
For 1 km legs the largest error over all courses, relative to the abeam value, is
(measured) 1.9 %, 0.49 %, 0.12 % at 5 km for S = 1, 2, 4; 0.37 %, 0.09 %, 0.02 % at
10 km; at most 1.3e-5 at 150 km (S = 1). The rule is poor when the leg passes within
about a sub-step ``L/S`` of the target: ``1/r⁴`` is then a peak narrower than a
sub-step, and the sum is up to ~``2L/(π S d_min)`` times too large (closest approach at
a sub-step midpoint) or far too small (between midpoints); the exact value,
≈ ``π/(2 d_min²)``, dwarfs every other leg's there anyway.

The exact value along a straight relative line (perpendicular distance d, along-track s)
is ``F(s1) - F(s0)``, ``F(s) = atan(s/d)/(2d²) + s/(2d(d²+s²))``; it is not used here
because it needs an ``atan`` and cancels catastrophically when d is small against s
(nearly radial legs).

Note that ``∫|θ̇|/r² dτ = ∫|dθ|/r²`` depends only on the relative path, not on the speed
along it; ``accumulated_information`` therefore needs no time step.

Singularities (decision): ``r²`` is floored at ``range_floor_km²`` inside ``1/r⁴`` (as
the threat potential is at ``POTENTIAL_FLOOR_KM``), so a leg that passes the target
closer than the floor gives a large but finite reward. The class default is
:data:`RANGE_FLOOR_KM` (1 m); a scenario's reward takes ``[reward] range_floor_km``
(1 km by default, docs/design.rst "Range floor of the reward"). A leg exactly through
the target is radial and gives 0: the instantaneous jump of the bearing by π is not
seen by the quadrature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from bearingsonly.rewards.interface import StageReward
from bearingsonly.threats import POTENTIAL_FLOOR_KM, ThreatField

__all__ = [
    "ANGLE_UNITS",
    "RANGE_FLOOR_KM",
    "RewardModel",
    "StageReward",
    "accumulated_information",
    "accumulated_threat_cost",
    "closing_terminal_reward",
    "information_rate_perpendicular",
    "leg_threat_cost",
    "node_threat_cost",
    "orbit_radius",
    "stage_reward",
    "terminal_reward",
]

#: Angle units accepted by :class:`RewardModel`, as units per radian.
ANGLE_UNITS = {"deg": 180.0 / np.pi, "rad": 1.0}

#: Floor on the observer-target range inside 1/r⁴ and 1/r³ (km); see module notes.
RANGE_FLOOR_KM = 1e-3

#: Elements per block of the information kernel. Its sub-step loop streams about eight
#: arrays of the block size, which then stay in cache (measured on a 2-core EPYC, 512 KB
#: L2 per core, 8 MB L3: 32 K elements per block is ~2.5x faster than whole 1e6-element
#: arrays; 4 K is 2x slower again from the ~1 µs overhead of each ufunc call).
_BLOCK_ELEMENTS = 32768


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
        Unit of θ and σ inside (19). Default degrees (docs/design.rst, "Reward unit system").
    substeps : int
        Quadrature sub-steps per interval (see module notes).
    threats : ThreatField
        Threat environment of (20)-(22); empty by default.
    range_floor_km : float
        Floor on the range inside ``1/r⁴`` (km); :data:`RANGE_FLOOR_KM` (1 m) by
        default, ``[reward] range_floor_km`` (1 km by default) in a scenario's reward. A
        planner can raise it to a multiple of the belief's spread
        (``PlanningProblem.floor_sigmas``, 0 by default:
        :func:`bearingsonly.planning.mdp.belief_problem`).
    """

    sigma: float
    epsilon: float = 0.001
    angle_unit: str = "deg"
    substeps: int = 4
    threats: ThreatField = field(default_factory=ThreatField.empty)
    range_floor_km: float = RANGE_FLOOR_KM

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
        if not (np.isfinite(self.range_floor_km) and self.range_floor_km > 0.0):
            raise ValueError(
                f"RewardModel.range_floor_km must be > 0 (km), got {self.range_floor_km}"
            )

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

    # The Reward interface (bearingsonly.rewards.interface), on the functions below.

    def stage(
        self,
        observer_xy: ArrayLike,
        course: ArrayLike,
        speed: float,
        dt: float,
        target_xy: ArrayLike,
        target_velocity: ArrayLike,
    ) -> StageReward:
        """:func:`stage_reward` of this model."""
        return stage_reward(self, observer_xy, course, speed, dt, target_xy, target_velocity)

    def along_path(
        self, observer_path: ArrayLike, target_path: ArrayLike, dt: float
    ) -> StageReward:
        """:func:`accumulated_information` and :func:`accumulated_threat_cost`."""
        return StageReward(
            accumulated_information(self, observer_path, target_path),
            accumulated_threat_cost(self, observer_path, dt),
        )

    def terminal(
        self,
        distance_km: ArrayLike,
        speed: float,
        remaining_s: ArrayLike,
        orbit_km: float,
        approach_deg: float,
    ) -> NDArray[np.float64]:
        """:func:`closing_terminal_reward` of this model."""
        return closing_terminal_reward(
            self, distance_km, speed, remaining_s, orbit_km, approach_deg
        )

    def cost_to_go(
        self,
        observer_xy: ArrayLike,
        target_xy: ArrayLike,
        speed: float,
        remaining_s: ArrayLike,
    ) -> NDArray[np.float64]:
        """:func:`terminal_reward` of this model."""
        return terminal_reward(self, observer_xy, target_xy, speed, remaining_s)

    def for_belief(self, cov_xy: NDArray[np.float64], range_floor_km: float) -> RewardModel:
        """This model with ``range_floor_km`` (the information (19) does not depend on
        the belief's covariance)."""
        if range_floor_km == self.range_floor_km:
            return self
        return replace(self, range_floor_km=range_floor_km)


def _information_kernel(
    coef: float,
    substeps: int,
    floor2: float,
    x0: ArrayLike,
    y0: ArrayLike,
    dx: ArrayLike,
    dy: ArrayLike,
    ox: ArrayLike | None = None,
    oy: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """``coef |ρ₀ × Δρ| (1/S) Σ_j 1 / max(r²(f_j), floor²)²`` for ``ρ(f) = ρ₀ + f Δρ``.

    ``ρ₀ = (x0, y0)``, ``Δρ = (dx, dy) - (ox, oy)`` (target minus observer displacement;
    ``ox, oy`` omitted = 0), ``f_j = (j + 1/2) / S``; all shapes broadcast. The work is
    done in blocks of leading-axis rows so that the temporaries stay in cache (the planner
    passes ~1e6 elements); taking the two displacements apart lets each block form its
    own part of the full-size ``Δρ``.
    """
    args = [None if v is None else np.asarray(v, dtype=float) for v in (x0, y0, dx, dy, ox, oy)]
    shape = np.broadcast_shapes(*(v.shape for v in args if v is not None))
    full = shape or (1,)
    args = [None if v is None else v.reshape((1,) * (len(full) - v.ndim) + v.shape) for v in args]
    out = np.empty(full)
    rows = max(1, _BLOCK_ELEMENTS // max(1, math.prod(full[1:])))
    for i in range(0, full[0], rows):
        # Inputs of length 1 along the leading axis broadcast against every block.
        blk = [v if v is None or v.shape[0] == 1 else v[i : i + rows] for v in args]
        _information_block(coef, int(substeps), floor2, *blk, out=out[i : i + rows])
    return out.reshape(shape)


def _information_block(
    coef: float,
    S: int,
    floor2: float,
    x0: NDArray[np.float64],
    y0: NDArray[np.float64],
    dx: NDArray[np.float64],
    dy: NDArray[np.float64],
    ox: NDArray[np.float64] | None,
    oy: NDArray[np.float64] | None,
    out: NDArray[np.float64],
) -> None:
    """One block of :func:`_information_kernel`, written into ``out`` (full block shape)."""
    if ox is not None and oy is not None:
        dx = np.subtract(dx, ox, out=np.empty(out.shape))
        dy = np.subtract(dy, oy, out=np.empty(out.shape))
    # Full-size copies once: broadcast operands (planner: ρ₀ is (P, 1, N) against Δρ
    # (P, A, N)) make every later operation ~2x slower per element than contiguous ones.
    x0 = np.broadcast_to(x0, out.shape).copy()
    y0 = np.broadcast_to(y0, out.shape).copy()
    # r²(f) = a + 2 f (b + (f/2) c) with a = |ρ₀|², b = ρ₀ · Δρ, c = |Δρ|²: four array
    # operations per sub-step instead of forming ρ(f_j).
    a = x0 * x0
    a += y0 * y0
    c = dx * dx
    c += dy * dy
    b = np.multiply(x0, dx, out=np.empty(out.shape))
    buf = np.multiply(y0, dy, out=np.empty(out.shape))
    b += buf
    k = coef / S
    for j in range(S):
        f = (j + 0.5) / S
        np.multiply(c, 0.5 * f, out=buf)
        buf += b
        buf *= 2.0 * f
        buf += a
        np.maximum(buf, floor2, out=buf)
        buf *= buf
        if j == 0:
            np.divide(k, buf, out=out)
        else:
            np.divide(k, buf, out=buf)
            out += buf
    # |ρ × Δρ| = |ρ₀ × Δρ| on the whole leg (the Δρ × Δρ term vanishes).
    np.multiply(x0, dy, out=buf)
    np.multiply(y0, dx, out=a)
    buf -= a
    np.abs(buf, out=buf)
    out *= buf


def _threat_kernel(
    model: RewardModel,
    p0: NDArray[np.float64],
    dp: NDArray[np.float64],
    dt: float,
) -> NDArray[np.float64]:
    """``ε Σ_j V(p0 + f_j dp) dt / S`` (midpoint rule), shapes (..., 2) -> (...).

    The same arithmetic as :func:`bearingsonly.threats.potential`, compiled
    (:func:`_threat_sum`). Calling ``potential`` on ``(..., S, 2)`` midpoints was ~4x
    slower (planner: 35 000 legs, 6 threats, S = 2): its broadcasts and its sum run
    over a last axis of length ``L``, a few elements per inner loop; the array
    version that replaced it, threat by threat over the batch, still made and read
    eight temporaries of the batch's size per threat and sub-step (a sixth of an
    MDP plan on scenario 4, with the node test that skipped far nodes).
    """
    shape = np.broadcast_shapes(p0.shape, dp.shape)[:-1]
    field = model.threats
    if model.epsilon == 0.0 or field.n_threats == 0:
        return np.zeros(shape)  # nothing to integrate; same result, no work
    # One contiguous copy per coordinate, the layout the kernel's loop vectorises over.
    x0, y0, dx, dy = (np.ascontiguousarray(np.broadcast_to(a[..., k], shape), dtype=float)
                      .reshape(-1) for a in (p0, dp) for k in (0, 1))
    total = np.empty(x0.size)
    _threat_sum(x0, y0, dx, dy, np.ascontiguousarray(field.centres),
                field.d_lim * field.d_lim, POTENTIAL_FLOOR_KM * POTENTIAL_FLOOR_KM,
                int(model.substeps), model.epsilon * dt / int(model.substeps), total)
    return total.reshape(shape)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _potential_at(x: float, y: float, cx: float, cy: float, lim2: float, floor2: float
                  ) -> float:
    """One threat's potential (22) at ``(x, y)``: ``1 / max(d, floor)`` within the cut-off
    (``d² <= lim2``), else 0.0 (a select, so that the callers' loops vectorise)."""
    ex = x - cx
    ey = y - cy
    d2 = ex * ex + ey * ey
    v = 1.0 / np.sqrt(max(d2, floor2))
    return v if d2 <= lim2 else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _threat_sum(
    x0: NDArray[np.float64], y0: NDArray[np.float64], dx: NDArray[np.float64],
    dy: NDArray[np.float64], centres: NDArray[np.float64], lim2: NDArray[np.float64],
    floor2: float, S: int, scale: float, out: NDArray[np.float64],
) -> None:
    """Loop of :func:`_threat_kernel` over legs from ``(x0, y0)`` by ``(dx, dy)``
    (contiguous, ``(M,)`` each) into ``out (M,)``.

    Sub-steps outer and threats inner, as :func:`bearingsonly.threats.potential` sums
    them, with its operations one by one (numba contracts no multiply-add into a fused
    one without ``fastmath``), so the bits are the array version's. The innermost loop
    runs over the legs without a branch (the cut-off is a select: adding 0.0 to a
    positive sum changes no bit), so it vectorises.
    """
    M = x0.shape[0]
    out[:] = 0.0
    for j in range(S):
        f = (j + 0.5) / S
        for i in range(centres.shape[0]):
            cx, cy, lim = centres[i, 0], centres[i, 1], lim2[i]
            for m in range(M):
                out[m] += _potential_at(x0[m] + f * dx[m], y0[m] + f * dy[m], cx, cy, lim,
                                        floor2)
    for m in range(M):
        out[m] *= scale


def node_threat_cost(
    model: RewardModel,
    position: NDArray[np.float64],
    course: NDArray[np.float64],
    speed: float,
    dt: float,
) -> NDArray[np.float64]:
    """Threat term of every leg of a set of nodes, ``(P, A)``.

    Equal, bit for bit, to ``leg_threat_cost(model, position[:, None], course, ...)``,
    without its broadcast copies (a planner's tree level has one start per node and
    ``A`` legs from it; the copies were most of the MDP's threat time).

    Parameters
    ----------
    model : RewardModel
    position : ndarray, shape (P, 2)
        Start of each node's legs (km).
    course : ndarray, shape (P, A)
        Course of each leg (rad).
    speed, dt : float
        Observer speed (km/s) and leg duration (s).

    Returns
    -------
    ndarray, shape (P, A)
    """
    field = model.threats
    out = np.zeros(np.shape(course))
    if model.epsilon == 0.0 or field.n_threats == 0 or out.size == 0:
        return out
    scale = model.epsilon * dt / int(model.substeps)
    if not math.isfinite(scale):
        # 0 × inf is NaN in leg_threat_cost for a leg that feels no threat; the skip
        # below would write 0.0 there.
        return leg_threat_cost(model, np.asarray(position)[:, None, :], course, speed, dt)
    pos = np.asarray(position, dtype=float)
    step = speed * dt
    # A threat beyond d_lim of a node's whole leg adds exactly 0.0 to every sub-step's
    # sum: skipping it changes no bit, and a node no threat reaches is 0 without any
    # work (most of a tree, far from the threats). The margin covers the round-off of
    # the sub-step points, which scales with the coordinates, not with the step (a
    # step of 1e-13 km at 6000 km was skipped with a margin relative to the step).
    far = field.d_lim + step
    reach = far + 1e-9 * (np.abs(pos).sum(axis=1)[:, None] + (np.abs(field.centres).sum(axis=1)
                                                             + far))
    gx = pos[:, 0, None] - field.centres[:, 0]
    gy = pos[:, 1, None] - field.centres[:, 1]
    near = gx * gx + gy * gy <= reach * reach  # (P, L)
    close = np.flatnonzero(near.any(axis=1))
    if close.size == 0:
        return out
    a = np.asarray(course, dtype=float)[close]
    dx, dy = step * np.cos(a), step * np.sin(a)
    result = np.empty(a.shape)
    _node_threat_sum(np.ascontiguousarray(pos[close]), dx, dy,
                     np.ascontiguousarray(near[close]), np.ascontiguousarray(field.centres),
                     field.d_lim * field.d_lim, POTENTIAL_FLOOR_KM * POTENTIAL_FLOOR_KM,
                     int(model.substeps), scale, result)
    out[close] = result
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _node_threat_sum(
    pos: NDArray[np.float64], dx: NDArray[np.float64], dy: NDArray[np.float64],
    near: NDArray[np.bool_], centres: NDArray[np.float64], lim2: NDArray[np.float64],
    floor2: float, S: int, scale: float, out: NDArray[np.float64],
) -> None:
    """Loop of :func:`node_threat_cost`: legs ``(P, A)`` from ``pos (P, 2)``, summing the
    threats ``near (P, L)`` marks.

    Per leg, the operations of :func:`_threat_sum` in its order (sub-steps outer,
    threats inner), so the bits are the same.
    """
    P, A = dx.shape
    L = centres.shape[0]
    acc = np.empty(A)
    for p in range(P):
        x0, y0 = pos[p, 0], pos[p, 1]
        acc[:] = 0.0
        for j in range(S):
            f = (j + 0.5) / S
            for i in range(L):
                if not near[p, i]:
                    continue
                cx, cy, lim = centres[i, 0], centres[i, 1], lim2[i]
                for a in range(A):
                    acc[a] += _potential_at(x0 + f * dx[p, a], y0 + f * dy[p, a], cx, cy, lim,
                                            floor2)
        for a in range(A):
            out[p, a] = acc[a] * scale


def leg_threat_cost(
    model: RewardModel, observer_xy: ArrayLike, course: ArrayLike, speed: float, dt: float
) -> NDArray[np.float64]:
    """Threat term ``ε ∫ V dτ`` of (23) alone, for legs from ``observer_xy (..., 2)``.

    Equal to ``stage_reward(...).threat`` (it depends on the observer only).
    """
    o = np.asarray(observer_xy, dtype=float)
    a = np.asarray(course, dtype=float)
    step = speed * dt
    dp = np.stack([step * np.cos(a), step * np.sin(a)], axis=-1)
    return _threat_kernel(model, o, dp, dt)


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
    # The relative (target - observer) displacement is formed block by block inside the
    # kernel: its full broadcast shape is the largest array of the planner.
    info = _information_kernel(
        model.information_coefficient,
        model.substeps,
        model.range_floor_km**2,
        t[..., 0] - o[..., 0],
        t[..., 1] - o[..., 1],
        tv[..., 0] * dt,
        tv[..., 1] * dt,
        ox,
        oy,
    )
    return StageReward(information=info, threat=leg_threat_cost(model, o, a, speed, dt))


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
        Rate (angle-unit^-1 km^-2 s^-1), range floored at the model's
        ``range_floor_km`` (the floor of the stage information (19)).
    """
    t = np.asarray(target_xy, dtype=float)
    o = np.asarray(observer_xy, dtype=float)
    # Component-wise (no (..., 2) temporary) and sqrt of the sum of squares rather
    # than np.hypot (~15x slower here; no overflow risk at km scales).
    dx = t[..., 0] - o[..., 0]
    dy = t[..., 1] - o[..., 1]
    dx *= dx
    dy *= dy
    dx += dy
    r2 = np.maximum(dx, model.range_floor_km**2)
    return model.information_coefficient * speed / (r2 * np.sqrt(r2))


def terminal_reward(
    model: RewardModel,
    observer_xy: ArrayLike,
    target_xy: ArrayLike,
    speed: float,
    remaining_s: ArrayLike,
) -> NDArray[np.float64]:
    """Cost-to-go terminal reward ``J_N`` (26), (28) (docs/design.rst, "Terminal value").

    .. math:: J_N = \\frac{v}{\\sigma^2 r_N^3} \\, T_{\\mathrm{rem}}

    The paper names ``J_N`` but does not define it. Decision (docs/design.rst, "Terminal
    value"): the information rate of perpendicular flight at the terminal node, held for the
    remaining mission time. It rewards ending a horizon closer to the target (it grows as
    ``r⁻³``), which is what makes the planner close range; it ignores threats and the range
    change during the remaining time, so it is an estimate, not a bound. ``J_N = 0`` is the
    other option (the caller simply does not add this term).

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


def closing_terminal_reward(
    model: RewardModel,
    distance_km: ArrayLike,
    speed: float,
    remaining_s: ArrayLike,
    orbit_km: float,
    approach_deg: float = 45.0,
) -> NDArray[np.float64]:
    """Terminal value ``J_N`` that credits the range still to be closed.

    The information (19) an observer collects in the time left if it flies toward
    the target at ``α = approach_deg`` off the line of sight until the range is
    ``r_f = orbit_km``, then orbits at ``r_f`` (static target, constant speed
    ``v``). On the approach ``dr/dτ = -v cos α`` and ``|θ̇| = v sin α / r``, so

    .. math::
        \\int \\frac{|\\dot\\theta|}{r^2} d\\tau = \\frac{\\tan\\alpha}{2}
            \\left(\\frac{1}{r_e^2} - \\frac{1}{d^2}\\right),\\qquad
        r_e = \\max(r_f,\\ d - v\\cos\\alpha\\, T_{\\mathrm{rem}}),

    and the orbit adds ``v t_o / r_f³`` for the ``t_o = T_rem - (d - r_f)/(v cos α)``
    seconds left after arriving (if positive). ``d`` is the distance still to fly
    (the straight-line range, or the detour around keep-out discs,
    :mod:`bearingsonly.planning.geodesic`); ``d < r_f`` counts as ``r_f``.

    Decision (replacing :func:`terminal_reward` as the default): the cost-to-go of
    :func:`terminal_reward` holds the horizon's end range for the whole time left,
    so it credits closing only through ``r_N⁻³`` and, over a long horizon, the
    threat term outweighs it at long range; this value grows linearly with the
    time saved on the approach (slope ``v / r_f³`` per second saved), which is
    what makes a planner close range first and look later. It ignores threats
    and the target's motion over the time left: an estimate, not a bound.

    Parameters
    ----------
    model : RewardModel
    distance_km : array_like, shape (...)
        Distance still to fly to the target (km).
    speed : float
        Observer speed (km/s).
    remaining_s : array_like, shape (...) or scalar
        Mission time left after the horizon (s).
    orbit_km : float
        Range ``r_f`` held at the end (km; the tightest orbit the turn rate allows,
        see :func:`orbit_radius`).
    approach_deg : float
        ``α`` (degrees, 0 < α < 90).

    Returns
    -------
    ndarray, shape (...)
        ``J_N`` in the units of the information term (19).
    """
    a = np.deg2rad(approach_deg)
    d = np.maximum(np.asarray(distance_km, dtype=float), orbit_km)
    t = np.maximum(np.asarray(remaining_s, dtype=float), 0.0)
    closing = speed * np.cos(a)
    r_end = np.maximum(orbit_km, d - closing * t)
    approach = 0.5 * np.tan(a) * (1.0 / r_end**2 - 1.0 / d**2)
    t_orbit = np.maximum(t - (d - orbit_km) / closing, 0.0)
    return model.information_coefficient * (approach + speed * t_orbit / orbit_km**3)


def orbit_radius(speed: float, dt: float, max_turn: float) -> float:
    """Radius (km) of the tightest closed orbit of legs ``v Δt`` turning ``max_turn`` (rad).

    The circumradius ``v Δt / (2 sin(max_turn / 2))`` of the regular polygon the
    observer flies when it turns by the largest action at every step; one leg
    ``v Δt`` when it cannot turn (``max_turn = 0``).
    """
    if max_turn <= 0:
        return float(speed * dt)
    return float(speed * dt / (2.0 * np.sin(0.5 * min(max_turn, np.pi))))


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
        model.information_coefficient, model.substeps, model.range_floor_km**2,
        r0[..., 0], r0[..., 1], d[..., 0], d[..., 1],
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
