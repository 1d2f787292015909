"""Validated scenario schema and loader (TOML at the door, trusted values inside).

A scenario file is TOML. Every key carries its unit in its name; angles are in
degrees here and become radians exactly once, in the helpers of :class:`Scenario`
(docs/design.rst, "Conventions and units"). Every bad input raises
:class:`ScenarioError` with a single line that names the key as a dotted path
(``observer.speed_km_s``, ``threats[1].position_km``) and the reason, e.g.
``scenario4.toml: observer.speed_km_s: must be > 0 (got -1.0)``.

Keys (docs/scenarios.rst has the full reference, generated from this schema; a
minimal file needs only ``name``, ``duration_s``, ``dt_s``, ``[target] motion, position_km``
(or ``[[targets]]``) and
``[observer] position_km``)::

    name = "scenario4"                # required; letters, digits, '_', '-', '.'
    description = ""                  # free text
    duration_s = 1800.0               # required, > 0, a whole number of steps dt_s
    dt_s = 10.0                       # required, > 0: measurement / decision interval

    [target]
    motion = "constant_velocity"      # required: "constant_velocity" (1) or "static"
    position_km = [100.0, 100.0]      # required: true initial position; |x|, |y| <= 1e4
    velocity_km_s = [0.0, 0.0]        # constant_velocity only; |vx|, |vy| <= 1
    q_km2_s3 = 1e-11                  # constant_velocity only, >= 0; design: "The value of q"
    name = "target"                   # optional; unique names, shown in results and reports
    weight = 1.0                      # > 0: the target's weight in reward.targets

    [[targets]]                       # instead of [target]: one or more targets, each with
    name = "north"                    #   the keys of [target]; not both [target] and
    motion = "static"                 #   [[targets]]
    position_km = [20.0, 60.0]

    [observer]
    position_km = [0.0, 0.0]          # required
    speed_km_s = 0.1                  # 0 < . <= 1
    course_deg = 45.0                 # initial course, counter-clockwise from east (27)
    max_turn_deg = 60.0               # 1e-6 <= max_turn <= 180: course change per step
    actions = 7                       # >= 1 course changes evenly over ±max_turn
    legs = []                         # script of strategy "scripted": e.g.
                                      # [{ course_deg = -50.0, duration_s = 900.0 }, ...]:
                                      # whole steps each, adding up to duration_s;
                                      # not limited by max_turn_deg

    [sensor]
    sigma_deg = 0.5                   # 0.001 <= . <= 90: bearing noise std (2)

    [filter]
    name = "ckf"                      # the default filter: ckf, ukf, ekf, gsckf, pf
    position_std_km = 10.0            # 0.001 <= . <= 100: P0 position std, x̂0 ~ N(x0, P0)
    velocity_std_km_s = 0.01          # 1e-6 <= . <= 1, moving targets only
    q_km2_s3 = <target.q_km2_s3>      # >= 0, moving targets only: filter's own q
    init = "gaussian"                 # or "bearing_range": along the first bearing, range prior
    range_min_km = 0.0                # >= 0: with "bearing_range", ranges <= this are redrawn
    alpha = 1.0                       # 1e-4 <= . <= 1: UKF scaled-unscented α
    beta = 2.0                        # UKF β
    kappa = 1.0                       # > -n (state size): UKF κ
    components = 8                    # 1 <= . <= 1000: GS-CKF range components (1 = CKF)
    prune_weight = 1e-4               # 0 <= . < 1: GS-CKF components lighter are removed
    merge_distance = 0.5              # >= 0: GS-CKF merges closer components (Mahalanobis)
    particles = 10000                 # >= 2: PF particles per run
    resampling_threshold = 0.5        # 0 <= . <= 1: PF resamples when ESS < this × particles
    regularisation = 1.0              # >= 0: PF kernel bandwidth × the optimal (0 = SIR)

    [reward]
    epsilon = 0.001                   # >= 0: threat weight ε of (23)
    d_lim_km = 20.0                   # > 0: default threat range d_lim of (20)-(22)
    angle_unit = "deg"                # "deg" | "rad": unit of bearings and σ in (19)
    substeps = 4                      # >= 1: quadrature sub-steps per interval (23)
    targets = "sum"                   # "sum" | "worst": several targets' criterion
    range_floor_km = 1.0              # > 0: closer bearings count as at this range in (19)
    name = "information"              # the reward: "information" (19) or "logdet"

    [planner]
    preset = "default"                # or "paper": the defaults of horizon_s, terminal,
                                      #   replan_every_s, lattice_km, cone_deg, cone_km
    horizon_s = <4 dt_s>              # T; >= dt_s, a whole number of steps (paper: 120)
    terminal = "closing"              # "closing" | "cost_to_go" (paper) | "none" (J_N = 0);
                                      #   design: "Terminal value"
    replan_every_s = <dt_s>           # planning period; >= dt_s, <= horizon_s (paper: 120)
    grid_points = 32                  # >= 1: N points of each CLVQ grid
    samples = 2000                    # >= grid_points: M Monte Carlo samples
    lattice_km = 0.0                  # >= 0: node-merging position cell (0 = exact tree;
                                      #   paper: 0.75)
    lattice_deg = 1.0                 # 0 <= . < 360: node-merging course bin (0 = none)
    substeps = 2                      # >= 1: the planner's quadrature sub-steps of (23)
    quantization = "affine"           # or "clvq": method of the CLVQ grids (quantization.py)
    orbit_km = <tightest orbit>       # > 0: range the "closing" terminal value orbits at
                                      #   (default v dt / (2 sin(max_turn / 2)): 1 km)
    cone_deg = 15.0                   # 0 <= . < 90: approach cone of the MDP (0 = none;
                                      #   paper preset: 30)
    cone_km = [3.0, 6.0]              # ranges from the estimate where the cone applies
                                      #   (paper preset: [3, 20])
    limit_floor_km = 1.0              # > 0: closest bearing range of the planning limit
    limit_width = 4                   # >= 0: beam width of the planning limit (0 = none)

    [[threats]]                       # zero or more
    position_km = [40.0, 30.0]        # required
    keepout_km = 0.0                  # >= 0: hard keep-out radius (0 = none)
    d_lim_km = <reward.d_lim_km>      # > 0: this threat's d_lim

    [mission]                         # optional; either part alone
    goal_km = [78.0, 103.0]           # final waypoint, outside every keep-out radius
    arrive_by_s = <duration_s>        # deadline: whole steps, <= duration_s, reachable
                                      #   around the keep-out radii at the observer's speed
    goal_radius_km = <v dt_s>         # >= v dt_s / 2: a step within it has arrived
    standoff_km = 0.0                 # >= 0: minimum range to the target (0 = none);
                                      #   the observer must start outside it, and the
                                      #   goal radius may not lie inside it throughout

Decisions (not fixed by the paper)
----------------------------------
* Several targets (``[[targets]]``) share the observer, the sensor, the ``[filter]``
  keys (each target gets its own filter) and the planner. ``filter.velocity_std_km_s``
  and ``filter.q_km2_s3`` are errors only when every target is static; a static
  target's filter ignores them. One target given as ``[[targets]]`` flies exactly as
  the same ``[target]``.
* Types are strict: an integer is accepted where a float is expected, nothing else
  is converted (``"0.1"`` or ``true`` for a speed is an error, so is ``7.0`` for
  ``actions``). NaN and infinities are rejected everywhere.
* A key that the chosen model would silently ignore is an error: with
  ``target.motion = "static"`` the keys ``target.velocity_km_s``,
  ``target.q_km2_s3``, ``filter.velocity_std_km_s`` and ``filter.q_km2_s3`` are not
  allowed.
* Time keys must be whole multiples of ``dt_s`` (relative tolerance 1e-9).
  ``planner.horizon_s`` may exceed ``duration_s`` (the planner looks past the end
  of the mission; truncating is the planner's business).
* The observer may not start inside or on any keep-out circle, nor within
  ``MIN_SEPARATION_KM`` = 1e-3 km (1 m) of a threat centre (the potential ``1/d``
  of (20) is unbounded there) or of the target (the bearing (2) is undefined and
  the Jacobian ``1/r²`` blows up).
* With ``max_turn_deg = 180`` and an odd number of actions, −180° and +180° are the
  same course; both are kept so that the action index stays a plain linspace.
* ``[mission]``: the goal may not lie in a keep-out radius; ``arrive_by_s`` must cover
  the straight-line time ``(|goal − start| − goal_radius_km) / v`` and the time the
  planners' reachability test asks from the start (the geodesic around the keep-out
  radii plus its turn, landing and slack margins: docs/design.rst, "Final waypoint");
  ``goal_radius_km`` at least half a leg, so that some step lands inside it.

Constructing :class:`Scenario` directly raises pydantic's ``ValidationError``; user
input goes through :func:`load_scenario` or :func:`parse_scenario`, which turn it
into :class:`ScenarioError`.
"""

from __future__ import annotations

import difflib
import itertools
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from bearingsonly.models import BearingSensor, ConstantVelocity, StaticTarget
from bearingsonly.units import deg2rad, wrap_angle

if TYPE_CHECKING:
    from bearingsonly.planning.mission import Mission
    from bearingsonly.threats import ThreatField

__all__ = [
    "MIN_SEPARATION_KM",
    "FilterConfig",
    "LegConfig",
    "MissionConfig",
    "ObserverConfig",
    "PlannerConfig",
    "RewardConfig",
    "Scenario",
    "ScenarioError",
    "SensorConfig",
    "TargetConfig",
    "ThreatConfig",
    "load_scenario",
    "parse_scenario",
]

#: Smallest allowed initial distance (km) between the observer and the target or a
#: threat centre: 1 m, far below any sensible geometry, far above rounding.
MIN_SEPARATION_KM = 1e-3

# Relative tolerance for "a whole number of steps" (10 s steps of 1800 s are exact;
# 0.3 s / 0.1 s is 2.9999999999999996 in floating point).
_STEP_RTOL = 1e-9

# How many problems one error line lists before it says "(+N more)".
_MAX_LISTED = 3


class ScenarioError(ValueError):
    """A scenario that cannot be used, described in one line.

    Parameters
    ----------
    reason : str
        What is wrong, e.g. ``"must be > 0 (got -1.0)"``.
    key : str, optional
        Dotted path of the offending key, e.g. ``"observer.speed_km_s"``.
    source : str, optional
        Where the scenario came from (file name or ``"<dict>"``).

    Notes
    -----
    ``str(error)`` is ``"<source>: <key>: <reason>"`` (empty parts left out) and
    never contains a newline, so a command-line tool can print it as is.
    """

    def __init__(self, reason: str, key: str = "", source: str = "") -> None:
        self.reason = _one_line(reason)
        self.key = key
        self.source = source
        super().__init__(": ".join(part for part in (source, key, self.reason) if part))

    def __reduce__(self) -> tuple[type[ScenarioError], tuple[str, str, str]]:
        # Keep key/source when the error crosses a process boundary.
        return (type(self), (self.reason, self.key, self.source))


class _Problem(ValueError):
    """A cross-field problem raised inside a validator; ``key`` is relative to it."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


# --------------------------------------------------------------------------- types


def _as_pair(value: Any) -> Any:
    """Accept a TOML array (list) of exactly two elements as a tuple."""
    if isinstance(value, list | tuple):
        if len(value) != 2:
            raise PydanticCustomError(
                "vector_length", "must have 2 elements [x, y] (got {n})", {"n": len(value)}
            )
        return tuple(value)
    raise PydanticCustomError(
        "vector_type", "must be an array of 2 numbers [x, y] (got {kind})",
        {"kind": _kind(value)},
    )


_Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
_Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
_NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
_Count = Annotated[int, Field(strict=True, ge=1)]

#: Numerical range of the bearing noise σ (degrees): below 0.001° the information
#: 1/σ² of one bearing swamps a 10 km prior by 10¹⁴ and the bound's matrices turn
#: singular (1e-9° failed the planning limit); above 90° a bearing carries next to no
#: direction. Both ends were run with every strategy and filter.
SIGMA_DEG_RANGE = (1e-3, 90.0)
#: Numerical range of the prior's standard deviations: position (km) and velocity
#: (km/s). At 1e-300 the prior covariance is singular, at 1e300 its square overflows;
#: with 1000 km and 1 km/s the bound's covariance recursion loses its positive
#: definiteness (NaN PCRLB on scenario 4). Every corner of these ranges with σ at both
#: of its ends gave a finite bound over 30 min of scenario 4, 4 seeds.
POSITION_STD_KM_RANGE = (1e-3, 1e2)
VELOCITY_STD_KM_S_RANGE = (1e-6, 1.0)


def _within(lo: float, hi: float) -> Any:
    return Annotated[float, Field(strict=True, allow_inf_nan=False, ge=lo, le=hi)]


def _positive_up_to(hi: float) -> Any:
    return Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=hi)]


def _int_within(lo: int, hi: int) -> Any:
    return Annotated[int, Field(strict=True, ge=lo, le=hi)]


#: Largest ``[observer] actions``: one turn per degree of ±180°.
MAX_ACTIONS = 361
#: Largest coordinate of a position (km): the model's plane is a local flat map, and
#: 1e308 km validated and then overflowed the first range computed (exit 1).
COORD_KM_LIMIT = 1e4
#: Largest speed (km/s): of the observer, and of each component of a target's velocity
#: (Mach 3; a ground target or a UAV far beyond what the models are written for).
SPEED_KM_S_LIMIT = 1.0
#: Numerical range of the UKF's α: the scaled unscented transform's 1e-4 <= α <= 1
#: (at 1e-300, n + λ = 0; at 100 the sigma points are 100 σ out and the UKF diverged).
UKF_ALPHA_RANGE = (1e-4, 1.0)
#: Most GS-CKF range components: 100,000 validated and ran for hours (1,000 take 3 s
#: for 30 steps; the range-parametrised filters of the literature use tens).
MAX_COMPONENTS = 1000
#: Largest distance (km) of a radius, range or floor (keep-out, stand-off, cut-off,
#: range floors, orbit, lattice cell, cone, goal radius): 30,000 km, beyond the diagonal
#: of the ±10,000 km map, so that no value the map can use is refused. A range floor of
#: 1e300 km validated and then overflowed in the planner (exit 1).
DISTANCE_KM_LIMIT = 3e4
#: Most quadrature sub-steps (``reward.substeps``, ``planner.substeps``): 10⁹ validated
#: and then did not finish a step in a minute; 64 cost 1.5 s for 3 steps of scenario 4.
MAX_SUBSTEPS = 64
#: Most quantization points (``planner.grid_points``): 4096 (with 8192 samples) took
#: 6 min for the first 3 steps of scenario 4, 1024 took 20 s (the grids of the
#: literature have tens to hundreds of points).
MAX_GRID_POINTS = 1024
#: Longest planning horizon (steps of ``dt_s``): a thousand times the default's 4 and
#: 83 times the paper's 12; ``horizon_s = 1e12`` validated and then the memory check
#: counted its levels for longer than a minute.
MAX_HORIZON_STEPS = 1000
#: Widest beam of the planning limit: 1,000 takes 2.6 s for 3 steps of a short
#: scenario; 100,000 did not finish them in a minute and 10⁹ failed allocating 224 GiB.
MAX_LIMIT_WIDTH = 1000
#: Smallest ``[observer] max_turn_deg`` (degrees per step): 1e-306° validated and then
#: overflowed the resource check (a course bin of 2π / spacing); turns this fine are
#: below the round-off the course arithmetic is written for (1e-9 rad).
MIN_TURN_DEG = 1e-6
#: Largest process-noise intensity q (km²/s³), of the target and of the filter: at 1
#: the velocity of a 30-min run wanders by 42 km/s and every strategy and filter still
#: ended finite; 1e306 validated and then gave a NaN covariance (exit 1).
Q_LIMIT_KM2_S3 = 1.0
_Intensity = _within(0.0, Q_LIMIT_KM2_S3)
_Turn = _within(MIN_TURN_DEG, 180.0)
_Coord = _within(-COORD_KM_LIMIT, COORD_KM_LIMIT)
_Distance = _within(0.0, DISTANCE_KM_LIMIT)
_PositiveDistance = _positive_up_to(DISTANCE_KM_LIMIT)
_Substeps = _int_within(1, MAX_SUBSTEPS)
_Speed = _within(-SPEED_KM_S_LIMIT, SPEED_KM_S_LIMIT)
_Vec2 = Annotated[tuple[_Coord, _Coord], BeforeValidator(_as_pair)]
_Velocity = Annotated[tuple[_Speed, _Speed], BeforeValidator(_as_pair)]

# Attribute docstrings become the fields' descriptions: the scenario-file reference of the
# documentation is generated from them (docs/conf.py), so it cannot drift from the schema.
_MODEL_CONFIG = ConfigDict(
    frozen=True, extra="forbid", str_strip_whitespace=False, use_attribute_docstrings=True
)


# --------------------------------------------------------------------------- sections


class TargetConfig(BaseModel):
    """``[target]``, or one of ``[[targets]]``: a true target's motion and initial state (1)."""

    model_config = _MODEL_CONFIG

    name: Annotated[str, Field(strict=True, pattern=r"^[A-Za-z0-9_.\-]+$")] | None = None
    """Name of the target in results and reports; default ``"target"`` for a single target,
    ``"target<i>"`` (``i`` from 0) for the ``i``-th of ``[[targets]]``. Names are unique."""
    weight: _Positive = 1.0
    """Weight of the target in the multi-target criteria (``reward.targets``): its share of
    the weighted sum of (19), or of the uncertainty that picks the target ``"worst"`` serves.
    Ignored with one target."""
    motion: Literal["constant_velocity", "static"]
    """Target motion model: ``"constant_velocity"`` (1) or ``"static"`` (2-state, F = I, Q = 0)."""
    position_km: _Vec2
    """True initial target position ``[x, y]``."""
    velocity_km_s: _Velocity = (0.0, 0.0)
    """True initial target velocity ``[vx, vy]``; moving targets only."""
    q_km2_s3: _Intensity = 1e-11
    """Process-noise intensity q of the true motion (1); moving targets only. See the design
    decisions, "The value of q".
    """

    def initial_state(self) -> NDArray[np.float64]:
        """True initial state ``[x, y, vx, vy]`` (km, km/s), shape (4,); a static target's
        velocity is zero (it may not set one)."""
        return np.array([*self.position_km, *self.velocity_km_s], dtype=float)

    @model_validator(mode="after")
    def _static_has_no_dynamics(self) -> TargetConfig:
        if self.motion == "static":
            for key in ("velocity_km_s", "q_km2_s3"):
                if key in self.model_fields_set:
                    raise _Problem(key, 'not allowed when target.motion = "static"')
        return self


class LegConfig(BaseModel):
    """One scripted leg of ``[observer] legs``: a course held for a duration."""

    model_config = _MODEL_CONFIG

    course_deg: _Finite
    """Course held on the leg, counter-clockwise from east (27)."""
    duration_s: _Positive
    """Duration of the leg; a whole number of steps."""


class ObserverConfig(BaseModel):
    """``[observer]``: initial state and kinematic limits of the UAV (27).

    ``legs`` is the script the ``scripted`` strategy flies: each leg's course
    (counter-clockwise from east, as ``course_deg``) is held for its duration;
    the durations add up to ``duration_s`` and each is a whole number of steps.
    ``max_turn_deg`` does not limit the course change between two legs.
    """

    model_config = _MODEL_CONFIG

    position_km: _Vec2
    """Initial observer position ``[x, y]``."""
    speed_km_s: _positive_up_to(SPEED_KM_S_LIMIT) = 0.1
    """Constant observer speed v of (27)."""
    course_deg: _Finite = 45.0
    """Initial course, counter-clockwise from east (27)."""
    max_turn_deg: _Turn = 60.0
    """Largest course change per step; the actions spread evenly over ±max_turn_deg."""
    # At most 361 (every degree of ±180°): the turn set is built as an array before any
    # memory check, and 2**31 actions allocated 16 GiB in `validate`.
    actions: Annotated[int, Field(strict=True, ge=1, le=MAX_ACTIONS)] = 7
    """Number of course changes to choose from each step (7: −60°, −40°, …, +60°)."""
    legs: tuple[LegConfig, ...] = ()
    """The script of the ``scripted`` strategy: courses held for durations (whole steps,
    adding up to ``duration_s``); not limited by ``max_turn_deg``."""


class SensorConfig(BaseModel):
    """``[sensor]``: bearing noise of (2)."""

    model_config = _MODEL_CONFIG

    sigma_deg: _within(*SIGMA_DEG_RANGE) = 0.5
    """Bearing noise standard deviation σ of (2); between 0.001° and 90° (a numerical
    range: outside it the bound's matrices are singular or the bearing is noise)."""

    def __call__(self) -> BearingSensor:
        """``BearingSensor(sigma)`` with σ in radians (2).

        Decision: ``scenario.sensor`` is the ``[sensor]`` section (so
        ``scenario.sensor.sigma_deg`` is the number from the file) and the public
        contract also asks for ``scenario.sensor()`` to return the model object;
        a callable section serves both without renaming the TOML key.
        """
        return BearingSensor(sigma=float(deg2rad(self.sigma_deg)))


class FilterConfig(BaseModel):
    """``[filter]``: which filter, its parameters, its prior and its process noise.

    ``init = "gaussian"`` draws ``x̂0 ~ N(x0, P0)`` per run; ``"bearing_range"`` is
    the bearing-plus-range-prior initialisation (docs/design.rst, "Initial estimate"),
    whose details belong to the initialisation routine (the std keys keep their meaning
    as 1-σ priors).

    ``name`` is the filter a run uses when none is named (``simulate``, and
    ``bearingsonly run`` without ``--filters``). The parameter keys are each
    filter's own (:func:`bearingsonly.filters.make_filter`); every filter of a
    campaign takes its keys from here, so they may all be given at once:
    ``alpha, beta, kappa`` (UKF, scaled unscented transform), ``components``,
    ``prune_weight``, ``merge_distance`` (GS-CKF), ``particles``,
    ``resampling_threshold``, ``regularisation`` (PF).
    """

    model_config = _MODEL_CONFIG

    name: Annotated[str, Field(strict=True)] = "ckf"
    """The filter a run uses when none is named: a key of ``bearingsonly.filters.FILTERS``."""
    position_std_km: _within(*POSITION_STD_KM_RANGE) = 10.0
    """Prior position standard deviation of P0; with ``init = "bearing_range"``, the range
    prior σ_r. Between 0.001 and 100 km (a numerical range: beyond it P0 is singular, or
    the bound's recursion loses precision).
    """
    velocity_std_km_s: _within(*VELOCITY_STD_KM_S_RANGE) = 0.01
    """Prior velocity standard deviation of P0; moving targets only. Between 10⁻⁶ and
    1 km/s (a numerical range, as ``position_std_km``)."""
    q_km2_s3: _Intensity | None = None
    """The filter's own q (a mismatch study); default: ``target.q_km2_s3``. Moving targets only."""
    init: Literal["gaussian", "bearing_range"] = "gaussian"
    """Initial estimate: ``"gaussian"`` draws x̂0 ~ N(x0, P0); ``"bearing_range"`` places it
    along the first bearing at a range drawn from N(r0, σ_r²).
    """
    range_min_km: _Distance = 0.0
    """With ``init = "bearing_range"``: a range draw at or below this is drawn again, from
    the run's own stream (the literature's rejection of near-zero prior ranges; 0 = only
    the non-positive draws).
    """
    alpha: _within(*UKF_ALPHA_RANGE) = 1.0
    """UKF: scaled-unscented α (λ = α²(n + κ) − n)."""
    beta: _Finite = 2.0
    """UKF: β (2 is optimal for a Gaussian prior)."""
    kappa: _Finite = 1.0
    """UKF: κ, > −n (the state size)."""
    components: _int_within(1, MAX_COMPONENTS) = 8
    """GS-CKF: number of range components (1 = the CKF)."""
    prune_weight: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, lt=1)] = 1e-4
    """GS-CKF: components lighter than this are removed."""
    merge_distance: _NonNegative = 0.5
    """GS-CKF: components closer than this Mahalanobis distance merge (0 = never)."""
    particles: Annotated[int, Field(strict=True, ge=2)] = 10_000
    """PF: particles per run."""
    resampling_threshold: Annotated[
        float, Field(strict=True, allow_inf_nan=False, ge=0, le=1)
    ] = 0.5
    """PF: resample when the effective sample size is below this fraction of particles."""
    regularisation: _NonNegative = 1.0
    """PF: kernel bandwidth as a multiple of the optimal one (0 = plain SIR)."""

    @model_validator(mode="after")
    def _known_filter(self) -> FilterConfig:
        from bearingsonly.filters import FILTERS  # lazy: filters import the models only

        if self.name not in FILTERS:
            raise _Problem(
                "name", f"unknown filter {self.name!r}; choose from {', '.join(FILTERS)}"
            )
        return self

    def params(self) -> dict[str, Any]:
        """The filter parameter keys, as :func:`bearingsonly.filters.make_filter` takes them."""
        from bearingsonly.filters import FILTERS, filter_parameters

        keys = {p for name in FILTERS for p in filter_parameters(name)}
        return {k: getattr(self, k) for k in sorted(keys)}


class RewardConfig(BaseModel):
    """``[reward]``: stage reward (23) = information (19) − ε × threat potential (20)-(22).

    ``angle_unit`` fixes the unit system of (19) (docs/design.rst, "Reward unit
    system"): with ``"deg"`` the bearing rate and σ are in degrees, so that ε = 0.001
    balances the two terms as in the paper; ranges and threat distances are always km,
    time s.
    """

    model_config = _MODEL_CONFIG

    epsilon: _NonNegative = 0.001
    """Threat weight ε of the stage reward (23)."""
    d_lim_km: _PositiveDistance = 20.0
    """Default cut-off distance d_lim of the threat potential (20)-(22); a threat may set its
    own.
    """
    angle_unit: Literal["deg", "rad"] = "deg"
    """Unit of the bearings and σ inside the information term (19): ``"deg"`` gives the paper's
    magnitudes with ε = 0.001.
    """
    substeps: _Substeps = 4
    """Quadrature sub-steps per interval when the flown path is scored (23)."""
    targets: Literal["sum", "worst"] = "sum"
    """How several targets make one criterion (docs/design.rst, "Several targets"):
    ``"sum"``, the weighted sum of (19) over the targets; ``"worst"``, the information of
    the least-known target (the largest weighted position uncertainty). No effect with one
    target."""
    range_floor_km: _PositiveDistance = 1.0
    """Floor on the observer-target range inside the information term (km): a bearing
    taken closer counts as one taken at this range. The information (19) is singular
    at r → 0; with a floor of 1 m the accumulated objective was decided by legs that
    happened to pass within metres of the target. 1 km is the planning limit's floor
    (``[planner] limit_floor_km``). See docs "Range floor of the reward".
    """
    name: str = "information"
    """The stage reward, a name of :data:`bearingsonly.rewards.REWARDS`:
    ``"information"`` (the paper's bearing information (19) minus ε × threat cost) or
    ``"logdet"`` (the log-determinant gain of the bearings against the planner's
    belief, in nats, minus ε × threat cost; scale ε to nats). See docs "Rewards".
    """

    @model_validator(mode="after")
    def _known_reward(self) -> RewardConfig:
        from bearingsonly.rewards import REWARDS  # lazy, as the filter registry

        if self.name not in REWARDS:
            raise _Problem(
                "name", f"unknown reward {self.name!r}; choose from {', '.join(REWARDS)}"
            )
        return self


#: Horizon of the default planner, in steps (``horizon_s = 4 dt_s``; it re-plans every
#: step, ``replan_every_s = dt_s``).
DEFAULT_HORIZON_STEPS = 4

#: ``[planner] preset``: defaults of the keys that differ between the measured best
#: planner ("default": a 4-step exact tree re-planned every step with the closing
#: terminal value) and the paper's ("paper": T = 120 s re-planned every 120 s, the
#: cost-to-go terminal value, a 0.75 km merging lattice). Keys given explicitly win.
PLANNER_PRESETS: dict[str, dict[str, Any]] = {
    "default": {"terminal": "closing", "lattice_km": 0.0, "cone_deg": 15.0,
                "cone_km": (3.0, 6.0)},
    "paper": {"horizon_s": 120.0, "replan_every_s": 120.0, "terminal": "cost_to_go",
              "lattice_km": 0.75, "cone_deg": 30.0},
}


class PlannerConfig(BaseModel):
    """``[planner]``: horizon, terminal reward, quantization, node merging and the limit."""

    model_config = _MODEL_CONFIG

    preset: Literal["default", "paper"] = "default"
    """Defaults of ``horizon_s``, ``replan_every_s``, ``terminal``, ``lattice_km``,
    ``cone_deg`` and ``cone_km``: ``"default"`` (4 steps, every step, ``"closing"``, 0,
    15° within 3–6 km: the measured best planner) or ``"paper"`` (120 s, 120 s,
    ``"cost_to_go"``, 0.75 km, 30° within 3–20 km: the paper's, with the product's
    cone). Keys given explicitly win.
    """
    horizon_s: _Positive = 40.0
    """Planning horizon T; a whole number of steps, may exceed ``duration_s``; default
    ``4 dt_s`` (``preset = "paper"``: 120 s)."""
    terminal: Literal["closing", "cost_to_go", "none"] = "closing"
    """Terminal reward J_N: ``"closing"`` (information of closing the distance still to fly,
    around keep-out discs, then orbiting, for the time left), ``"cost_to_go"``
    (perpendicular-flight information rate × remaining time) or ``"none"`` (J_N = 0).
    """
    replan_every_s: _Positive = 10.0
    """Planning period: the MDP plans anew every this many seconds (<= ``horizon_s``, whole
    steps); default ``dt_s``, every step (``preset = "paper"``: 120 s).
    """
    grid_points: _int_within(1, MAX_GRID_POINTS) = 32
    """Points N of each quantization grid Γ_k."""
    samples: _Count = 2000
    """Monte Carlo samples M that learn the grids and count the transitions (>= ``grid_points``)."""
    lattice_km: _Distance = 0.0
    """Position cell of observer-node merging (0: no merging, the exact tree)."""
    lattice_deg: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, lt=360)] = 1.0
    """Course bin of observer-node merging (0: none)."""
    substeps: _Substeps = 2
    """The planner's own quadrature sub-steps of (23) (coarser than ``reward.substeps``)."""
    quantization: Literal["affine", "clvq"] = "affine"
    """How the grids are learnt: ``"affine"`` (the standard-normal optimum, mapped) or
    ``"clvq"`` (CLVQ (7) on the samples).
    """
    orbit_km: _PositiveDistance | None = None
    """Range (km) the ``"closing"`` terminal value orbits at; default the tightest orbit the
    turn rate allows, ``v dt / (2 sin(max_turn / 2))`` (1 km for 1 km legs and ±60°).
    """
    cone_deg: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, lt=90)] = 30.0
    """Approach cone of the MDP (degrees; 0: none): within ``cone_km`` of the estimate no leg
    heads within this angle of it.
    """
    cone_km: Annotated[tuple[_Distance, _Distance], BeforeValidator(_as_pair)] = (
        3.0, 20.0)
    """``[near, far]`` ranges (km) from the estimate between which the approach cone applies."""
    limit_floor_km: _PositiveDistance = 1.0
    """Closest range (km) of any bearing on the planning limit's trajectory."""
    limit_width: _int_within(0, MAX_LIMIT_WIDTH) = 4
    """Beam width of the planning limit's search (0: no limit is computed)."""

    @model_validator(mode="before")
    @classmethod
    def _preset_defaults(cls, data: Any) -> Any:
        preset = data.get("preset", "default") if isinstance(data, Mapping) else None
        # A non-string preset (a list, a table) is left to the field's own check.
        if isinstance(preset, str) and preset in PLANNER_PRESETS:
            return {**PLANNER_PRESETS[preset], **data}
        return data

    @model_validator(mode="after")
    def _cone_order(self) -> PlannerConfig:
        if self.cone_km[0] > self.cone_km[1]:
            raise _Problem("cone_km", f"must be [near, far] with near <= far (got "
                                      f"{list(self.cone_km)})")
        return self

    @model_validator(mode="after")
    def _enough_samples(self) -> PlannerConfig:
        if self.samples < self.grid_points:
            raise _Problem(
                "samples",
                f"must be >= planner.grid_points = {self.grid_points} (got {self.samples})",
            )
        return self


class ThreatConfig(BaseModel):
    """``[[threats]]``: one static threat (20)-(22) with an optional hard keep-out radius."""

    model_config = _MODEL_CONFIG

    position_km: _Vec2
    """Threat position ``[x, y]``."""
    keepout_km: _Distance = 0.0
    """Hard keep-out radius: no leg may enter it (0: none)."""
    d_lim_km: _PositiveDistance | None = None
    """This threat's cut-off distance d_lim; default: ``reward.d_lim_km``."""


class MissionConfig(BaseModel):
    """``[mission]``: a final waypoint to reach by a deadline, and a stand-off range.

    With ``goal_km`` every strategy takes only actions from which the goal can still be
    reached by ``arrive_by_s`` without entering a keep-out radius, and steers to it
    when nothing else keeps it reachable (docs/design.rst, "Final waypoint"). A run has
    arrived when a step position before or at the deadline lies within
    ``goal_radius_km`` of the goal; after that the observer is free. ``standoff_km`` is
    a minimum range to the target: the planners keep it from the estimate with a
    margin, the planning limit on the truth, and reports count the steps that break it
    on the truth. Either part may be given alone.
    """

    model_config = _MODEL_CONFIG

    goal_km: _Vec2 | None = None
    """Final waypoint ``[x, y]`` (km); outside every keep-out radius, and not with the whole
    goal radius inside a target's stand-off at every step the observer could arrive by the
    deadline (on the target's nominal path). Default: none."""
    arrive_by_s: _Positive | None = None
    """Deadline (s from the start) to be inside the goal radius: <= ``duration_s``, a whole
    number of steps, and long enough to fly there around the keep-out radii at the
    observer's speed. Default: ``duration_s``. Only with ``goal_km``.
    """
    goal_radius_km: _PositiveDistance | None = None
    """Radius (km) of the goal: a step position within it has arrived; at least half a leg
    (``observer.speed_km_s × dt_s / 2``) so that a step can land inside it. Default: one leg
    (``observer.speed_km_s × dt_s``). Only with ``goal_km``.
    """
    standoff_km: _Distance = 0.0
    """Minimum range (km) to the target (0: none); the observer must start farther away.
    The planning limit's closest bearing range (``planner.limit_floor_km``) becomes this.
    """

    @model_validator(mode="after")
    def _goal_keys_need_a_goal(self) -> MissionConfig:
        if self.goal_km is None:
            for key in ("arrive_by_s", "goal_radius_km"):
                if getattr(self, key) is not None:
                    raise _Problem(key, "needs mission.goal_km")
        return self


_SECTIONS: dict[str, type[BaseModel]] = {
    "legs": LegConfig,
    "target": TargetConfig,
    "observer": ObserverConfig,
    "sensor": SensorConfig,
    "filter": FilterConfig,
    "reward": RewardConfig,
    "planner": PlannerConfig,
    "threats": ThreatConfig,
    "mission": MissionConfig,
    "targets": TargetConfig,
}


# --------------------------------------------------------------------------- scenario

#: A scenario name: letters, digits, ``_``, ``-``, ``.``, not dots alone (it names a
#: directory under ``results/``; ``..`` would leave it).
_NAME_PATTERN = r"^[A-Za-z0-9_.\-]*[A-Za-z0-9_\-][A-Za-z0-9_.\-]*$"


def _step_defaults(dt: float) -> dict[str, float]:
    """The default preset's horizon and period, counted in steps of ``dt`` (s)."""
    return {"horizon_s": DEFAULT_HORIZON_STEPS * float(dt), "replan_every_s": float(dt)}


class Scenario(BaseModel):
    """A validated, immutable scenario; see the module docstring for every key.

    Derived quantities (radians, step counts, model objects) are computed by the
    properties and methods below, never stored, so the model stays a plain
    record of what the file says.
    """

    model_config = _MODEL_CONFIG

    name: Annotated[str, Field(strict=True, pattern=_NAME_PATTERN)]
    """Scenario name; letters, digits, ``_``, ``-``, ``.`` (not dots alone: the name is
    a directory under ``results/``)."""
    description: Annotated[str, Field(strict=True)] = ""
    """Free text, shown in reports."""
    duration_s: _Positive
    """Mission duration: a whole number K of steps ``dt_s``."""
    dt_s: _Positive
    """Measurement and decision interval Δt."""
    target: TargetConfig | None = None
    """The ``[target]`` table: one target. Required unless ``[[targets]]`` is given."""
    targets: tuple[TargetConfig, ...] = ()
    """The ``[[targets]]`` array of tables: one or more targets, each with the keys of
    ``[target]``; all are tracked from the same observer. Give it or ``[target]``, not
    both."""
    observer: ObserverConfig
    """The ``[observer]`` table."""
    sensor: SensorConfig = Field(default_factory=SensorConfig)
    """The ``[sensor]`` table."""
    filter: FilterConfig = Field(default_factory=FilterConfig)
    """The ``[filter]`` table."""
    reward: RewardConfig = Field(default_factory=RewardConfig)
    """The ``[reward]`` table."""
    planner: PlannerConfig = Field(default_factory=PlannerConfig)
    """The ``[planner]`` table."""
    threats: tuple[ThreatConfig, ...] = ()
    """The ``[[threats]]`` array of tables (zero or more)."""
    mission: MissionConfig | None = None
    """The ``[mission]`` table: final waypoint and stand-off (default: none)."""

    @model_validator(mode="before")
    @classmethod
    def _default_planner_steps(cls, data: Any) -> Any:
        # The default planner's horizon and period are counted in steps of dt_s, so
        # that any dt_s gets a whole number of them.
        if not isinstance(data, Mapping):
            return data
        planner = data.get("planner", {})
        dt = data.get("dt_s")
        if (
            isinstance(planner, Mapping)
            and planner.get("preset", "default") == "default"
            and type(dt) in (int, float)
            and math.isfinite(dt)
            and dt > 0
        ):
            return {**data, "planner": {**_step_defaults(dt), **planner}}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        dt = self.dt_s
        _whole_steps("duration_s", self.duration_s, dt)
        _whole_steps("planner.horizon_s", self.planner.horizon_s, dt)
        if self.planner.horizon_s > MAX_HORIZON_STEPS * dt * (1 + _STEP_RTOL):
            raise _Problem(
                "planner.horizon_s",
                f"must be at most {MAX_HORIZON_STEPS} steps of dt_s = {dt:g} s "
                f"(<= {MAX_HORIZON_STEPS * dt:g}; got {self.planner.horizon_s:g})",
            )
        _whole_steps("planner.replan_every_s", self.planner.replan_every_s, dt)
        if self.planner.replan_every_s > self.planner.horizon_s * (1 + _STEP_RTOL):
            raise _Problem(
                "planner.replan_every_s",
                f"must be <= planner.horizon_s = {self.planner.horizon_s!r} "
                f"(got {self.planner.replan_every_s!r})",
            )
        _check_legs(self.observer.legs, self.duration_s, dt)
        if self.target is None and not self.targets:
            raise _Problem("target", "required key missing (or give [[targets]])")
        if self.target is not None and self.targets:
            raise _Problem("targets", "give either [target] or [[targets]], not both")
        names = self.target_names()
        for i, name in enumerate(names):
            if name in names[:i]:
                raise _Problem(f"targets[{i}].name", f"duplicate target name {name!r}")
        all_static = all(t.motion == "static" for t in self.target_list)
        # Every target has its own filter: the smallest state (2, static) decides.
        n = 2 if any(t.motion == "static" for t in self.target_list) else 4
        if self.filter.kappa <= -n:
            raise _Problem(
                "filter.kappa",
                f"must be > -{n} (the state size), so that n + lambda > 0 "
                f"(got {self.filter.kappa!r})",
            )
        if all_static:
            for key in ("velocity_std_km_s", "q_km2_s3"):
                if key in self.filter.model_fields_set:
                    what = ("target.motion" if self.target is not None
                            else "every targets[i].motion")
                    raise _Problem(f"filter.{key}", f'not allowed when {what} = "static"')
        obs = np.asarray(self.observer.position_km)
        for i, tgt in enumerate(self.target_list):
            r = float(np.hypot(*(np.asarray(tgt.position_km) - obs)))
            if r < MIN_SEPARATION_KM:
                key = "target" if self.target is not None else f"targets[{i}]"
                raise _Problem(
                    f"{key}.position_km",
                    f"target starts on the observer (distance {r:.3g} km < "
                    f"{MIN_SEPARATION_KM:g} km): the bearing is undefined",
                )
        for i, threat in enumerate(self.threats):
            d = float(np.hypot(*(np.asarray(threat.position_km) - obs)))
            if threat.keepout_km > 0 and d <= threat.keepout_km:
                where, rel = ("inside", "<") if d < threat.keepout_km else ("on the edge of", "=")
                raise _Problem(
                    f"threats[{i}]",
                    f"observer starts {where} the keep-out radius "
                    f"(distance {d:.6g} km {rel} {threat.keepout_km:.6g} km)",
                )
            if d < MIN_SEPARATION_KM:
                raise _Problem(
                    f"threats[{i}]",
                    f"observer starts on the threat centre (distance {d:.3g} km < "
                    f"{MIN_SEPARATION_KM:g} km): the potential 1/d is unbounded",
                )
        if self.mission is not None:
            # The stand-off is to every target: the nearest one decides.
            nearest = min(float(np.hypot(*(np.asarray(t.position_km) - obs)))
                          for t in self.target_list)
            self._check_mission(obs, nearest)
        return self

    def _check_mission(self, obs: NDArray[np.float64], r: float) -> None:
        """The ``[mission]`` against the rest of the scenario (one problem, its key)."""
        m = self.mission
        assert m is not None
        if m.standoff_km > 0 and r <= m.standoff_km:
            raise _Problem(
                "mission.standoff_km",
                f"the observer starts within the stand-off of the target (distance "
                f"{r:.6g} km <= {m.standoff_km:g} km)",
            )
        if m.goal_km is None:
            return
        goal = np.asarray(m.goal_km, dtype=float)
        for i, threat in enumerate(self.threats):
            d = float(np.hypot(*(np.asarray(threat.position_km) - goal)))
            if threat.keepout_km > 0 and d <= threat.keepout_km:
                raise _Problem(
                    "mission.goal_km",
                    f"inside the keep-out radius of threats[{i}] (distance {d:.6g} km <= "
                    f"{threat.keepout_km:g} km)",
                )
        leg = self.observer.speed_km_s * self.dt_s
        radius = self.goal_radius_km()
        if radius < 0.5 * leg * (1 - _STEP_RTOL):
            raise _Problem(
                "mission.goal_radius_km",
                f"must be >= half a leg, observer.speed_km_s x dt_s / 2 = {0.5 * leg:g} km, "
                f"so that a step can land inside it (got {radius:g})",
            )
        deadline = self.arrive_by_s()
        if m.arrive_by_s is not None:
            _whole_steps("mission.arrive_by_s", m.arrive_by_s, self.dt_s)
            if m.arrive_by_s > self.duration_s * (1 + _STEP_RTOL):
                raise _Problem(
                    "mission.arrive_by_s",
                    f"must be <= duration_s = {self.duration_s:g} (got {m.arrive_by_s:g})",
                )
        speed = self.observer.speed_km_s
        straight = max(float(np.hypot(*(goal - obs))) - radius, 0.0) / speed
        if straight > deadline:
            raise _Problem(
                "mission.arrive_by_s",
                f"{deadline:g} s is shorter than the straight-line time to the goal, "
                f"{straight:.6g} s at observer.speed_km_s = {speed:g}",
            )
        need = _required_s(self)
        if not np.isfinite(need):
            raise _Problem(
                "mission.goal_km",
                "the keep-out radii enclose the goal: no path from the observer reaches it",
            )
        if need > deadline:
            raise _Problem(
                "mission.arrive_by_s",
                f"{deadline:g} s is shorter than the {need:.6g} s the planners need to reach "
                f"the goal around the keep-out radii (with the turn and landing margins)",
            )
        if m.standoff_km > 0:
            self._check_goal_outside_standoff(goal, radius, straight, deadline)

    def _check_goal_outside_standoff(self, goal: NDArray[np.float64], radius: float,
                                     earliest_s: float, deadline: float) -> None:
        """Refuse a goal whose whole radius stays inside one target's stand-off from the
        first step the observer could arrive to the deadline (the target's nominal path).

        The distance from a point moving on a straight line is convex in time, so the
        farthest goal point over those steps is at one of the two end steps. (A goal
        covered only by the union of several targets' discs is not detected.)
        """
        m = self.mission
        assert m is not None
        first = math.ceil(earliest_s / self.dt_s * (1 - _STEP_RTOL)) * self.dt_s
        last = round(deadline / self.dt_s) * self.dt_s
        for i, t in enumerate(self.target_list):
            x0 = t.initial_state()
            far = max(float(np.hypot(*(x0[:2] + s * x0[2:] - goal))) for s in (first, last))
            far += radius
            if far < m.standoff_km:
                which = "the target" if self.target is not None else f"targets[{i}]"
                raise _Problem(
                    "mission.goal_km",
                    f"the goal radius lies within the stand-off of {which} at every "
                    f"step the observer could arrive by the deadline (farthest goal point "
                    f"{far:.6g} km < {m.standoff_km:g} km)",
                )

    # ---- mission

    def arrive_by_s(self) -> float:
        """The final waypoint's deadline (s): ``mission.arrive_by_s`` or ``duration_s``."""
        m = self.mission
        return self.duration_s if m is None or m.arrive_by_s is None else m.arrive_by_s

    def goal_radius_km(self) -> float:
        """The goal radius (km): ``mission.goal_radius_km`` or one leg ``speed × dt_s``."""
        m = self.mission
        if m is None or m.goal_radius_km is None:
            return self.observer.speed_km_s * self.dt_s
        return m.goal_radius_km

    def goal(self) -> NDArray[np.float64] | None:
        """The final waypoint (km), shape (2,), or ``None``."""
        m = self.mission
        return None if m is None or m.goal_km is None else np.array(m.goal_km, dtype=float)

    def standoff_km(self) -> float:
        """The stand-off range to the target (km; 0 = none)."""
        return 0.0 if self.mission is None else self.mission.standoff_km

    def limit_floor_km(self) -> float:
        """Closest bearing range of the planning limit: the stand-off where there is one,
        else ``planner.limit_floor_km``."""
        s = self.standoff_km()
        return s if s > 0 else self.planner.limit_floor_km

    def planning_mission(self) -> Mission | None:
        """The mission as the planners use it (:class:`bearingsonly.planning.mission.Mission`)."""
        if self.mission is None:
            return None
        from bearingsonly.planning.mission import make_mission  # lazy, as threat_field

        return make_mission(
            self.threat_field(), goal_km=self.goal(), arrive_by_s=self.arrive_by_s(),
            radius_km=self.goal_radius_km(), standoff_km=self.standoff_km(),
        )

    # ---- step counts

    @property
    def steps(self) -> int:
        """Number of measurement steps K = duration_s / dt_s."""
        return round(self.duration_s / self.dt_s)

    @property
    def horizon_steps(self) -> int:
        """Planning horizon H = horizon_s / dt_s (>= 1; the paper's T = 120 s is 12)."""
        return round(self.planner.horizon_s / self.dt_s)

    @property
    def replan_steps(self) -> int:
        """Planning period in steps, 1 <= replan_steps <= horizon_steps."""
        return round(self.planner.replan_every_s / self.dt_s)

    # ---- targets

    @property
    def target_list(self) -> tuple[TargetConfig, ...]:
        """The targets, ``([target],)`` or ``[[targets]]``, in file order (T >= 1)."""
        return (self.target,) if self.target is not None else self.targets

    @property
    def n_targets(self) -> int:
        """Number of targets T."""
        return len(self.target_list)

    def target_names(self) -> tuple[str, ...]:
        """Names of the targets, shape (T,): as given, or ``"target"`` / ``"target<i>"``."""
        if self.target is not None:
            return (self.target.name or "target",)
        return tuple(t.name or f"target{i}" for i, t in enumerate(self.targets))

    def target_weights(self) -> NDArray[np.float64]:
        """The targets' ``weight`` keys, shape (T,)."""
        return np.array([t.weight for t in self.target_list], dtype=float)

    def target_scenario(self, index: int) -> Scenario:
        """The scenario as seen by target ``index`` alone: ``[target]`` = that target.

        Everything target-specific (:meth:`motion`, :meth:`filter_motion`,
        :meth:`initial_target_state`, :meth:`prior_cov`, the filter, the bound) is
        derived from the view, so a multi-target run reuses the single-target code
        per target. The view is not re-validated (the scenario was) and is not meant
        to be written out. ``target_scenario(0)`` of a single-target scenario is the
        scenario itself.
        """
        if self.target is not None:
            if index != 0:
                raise IndexError(f"target index {index} out of range (1 target)")
            return self
        tgt = self.targets[index]
        return self.model_copy(update={"target": tgt, "targets": ()})

    @property
    def _primary(self) -> TargetConfig:
        return self.target_list[0]

    @property
    def is_static(self) -> bool:
        """True for a static (first) target (2-state model)."""
        return self._primary.motion == "static"

    # ---- models

    def motion(self) -> ConstantVelocity | StaticTarget:
        """The true target's model: ``ConstantVelocity(dt_s, q)`` (1) or ``StaticTarget()``."""
        if self.is_static:
            return StaticTarget()
        return ConstantVelocity(dt=self.dt_s, q=self._primary.q_km2_s3)

    def filter_motion(self) -> ConstantVelocity | StaticTarget:
        """The model the filter assumes: as :meth:`motion` but with ``filter.q_km2_s3`` if given."""
        if self.is_static:
            return StaticTarget()
        q = self.filter.q_km2_s3
        return ConstantVelocity(dt=self.dt_s, q=self._primary.q_km2_s3 if q is None else q)

    def sensor_model(self) -> BearingSensor:
        """The bearing sensor (2); the same as ``scenario.sensor()``."""
        return self.sensor()

    def actions_rad(self) -> NDArray[np.float64]:
        """Course changes (rad), shape (A,), evenly spread over ±max_turn; ``[0]`` if A = 1."""
        a, turn = self.observer.actions, self.observer.max_turn_deg
        if a == 1:
            return np.zeros(1)
        return deg2rad(np.linspace(-turn, turn, a))

    def filter_params(self) -> dict[str, Any]:
        """The ``[filter]`` parameter keys for :func:`bearingsonly.filters.make_filter`."""
        return self.filter.params()

    def observer_legs(self) -> tuple[tuple[float, int], ...]:
        """The scripted legs as ``(course (rad, wrapped), steps)`` pairs; ``()`` without legs."""
        return tuple(
            (float(wrap_angle(deg2rad(leg.course_deg))), round(leg.duration_s / self.dt_s))
            for leg in self.observer.legs
        )

    def observer_position(self) -> NDArray[np.float64]:
        """Initial observer position (km), shape (2,)."""
        return np.array(self.observer.position_km, dtype=float)

    def observer_course(self) -> float:
        """Initial observer course (rad, counter-clockwise from east, wrapped to (-π, π])."""
        return float(wrap_angle(deg2rad(self.observer.course_deg)))

    def initial_target_state(self) -> NDArray[np.float64]:
        """True initial target state ``[x, y, vx, vy]`` (km, km/s), shape (4,).

        A static target gets zero velocity; its filter state is the first two
        entries (``initial_target_state()[:motion().ndim]``).
        """
        return self._primary.initial_state()

    def prior_cov(self) -> NDArray[np.float64]:
        """Initial covariance P0 (n, n) for the filter's state: n = 2 (static) or 4 (CV).

        Diagonal: position std² (km²), then velocity std² (km²/s²).
        """
        p = self.filter.position_std_km**2
        if self.is_static:
            return np.diag([p, p])
        v = self.filter.velocity_std_km_s**2
        return np.diag([p, p, v, v])

    def threat_d_lim_km(self) -> NDArray[np.float64]:
        """Per-threat d_lim (km), shape (L,): the threat's own value or ``reward.d_lim_km``."""
        d = self.reward.d_lim_km
        return np.array(
            [d if t.d_lim_km is None else t.d_lim_km for t in self.threats], dtype=float
        )

    def threat_field(self) -> ThreatField:
        """The threats as a :class:`bearingsonly.threats.ThreatField` (L may be 0)."""
        from bearingsonly.threats import ThreatField  # lazy: config must import without it

        centres = np.array([t.position_km for t in self.threats], dtype=float).reshape(-1, 2)
        keepout = np.array([t.keepout_km for t in self.threats], dtype=float)
        return ThreatField(centres=centres, d_lim=self.threat_d_lim_km(), keepout=keepout)

    # ---- derivation

    def to_dict(self) -> dict[str, Any]:
        """The keys that were given, as ``parse_scenario`` accepts them: the other defaults
        are left out, but not the planner keys the preset and ``dt_s`` filled in
        (``horizon_s``, ``replan_every_s`` and the preset's keys), which count as given."""
        return self.model_dump(exclude_unset=True)

    def with_overrides(
        self, overrides: Mapping[str, Any] | None = None, /, **kwargs: Any
    ) -> Scenario:
        """A new, re-validated scenario with some keys changed.

        Parameters
        ----------
        overrides : mapping, optional
            Dotted paths to new values: ``{"observer.speed_km_s": 0.2,
            "threats[0].keepout_km": 5.0, "threats": []}``. ``None`` removes a key
            (back to its default).
        **kwargs
            The same with ``__`` for the dots: ``observer__speed_km_s=0.2``.

        A change of ``planner.preset``, of the whole ``planner`` or of ``dt_s`` first
        drops the planner keys equal to what the current preset and ``dt_s`` filled in,
        so that the new preset (or step) fills them in again: overriding ``planner.preset
        = "paper"`` gives the paper's planner, as writing it in the file does. (A key the
        file gave equal to its filled-in value is dropped as well.)

        Raises
        ------
        ScenarioError
            If a path does not exist or the result is invalid.
        """
        changes = dict(overrides or {})
        changes.update({k.replace("__", "."): v for k, v in kwargs.items()})
        data = self.to_dict()
        if any(p in ("dt_s", "planner", "planner.preset") for p in changes):
            data = self._without_filled_planner_keys(data)
        for path, value in changes.items():
            _set_path(data, path, value)
        return parse_scenario(data, source=f"{self.name} (overridden)")

    def _without_filled_planner_keys(self, data: dict[str, Any]) -> dict[str, Any]:
        """``data`` without the planner keys equal to the ones its preset and dt filled in."""
        planner = data.get("planner")
        if not isinstance(planner, dict):
            return data
        filled = dict(PLANNER_PRESETS[self.planner.preset])
        if self.planner.preset == "default":
            filled.update(_step_defaults(self.dt_s))
        kept = {k: v for k, v in planner.items()
                if not (k in filled and _as_value(v) == _as_value(filled[k]))}
        return {**data, "planner": kept}


def _as_value(v: Any) -> Any:
    return tuple(v) if isinstance(v, (list, tuple)) else v


def _required_s(scenario: Scenario) -> float:
    """Time (s) the reachability test requires from the observer's start (mission.py)."""
    from bearingsonly.planning.mission import required_time_s, standoff_detour_km

    mission = scenario.planning_mission()
    assert mission is not None
    # A goal the discs cut off is inf (the caller says so in one line), not a warning.
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(required_time_s(
            mission, scenario.observer_position(), scenario.observer_course(),
            scenario.observer.speed_km_s, scenario.dt_s,
            float(np.max(np.abs(scenario.actions_rad()))),
            standoff_detour_km(mission.standoff_km),
        ))


# --------------------------------------------------------------------------- loading


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line for a missing or unreadable file, a TOML syntax error (with the
        parser's message and position) or an invalid value (with its dotted key).
    """
    p = Path(path)
    source = str(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError("file not found", source=source) from None
    except IsADirectoryError:
        raise ScenarioError("is a directory, not a scenario file", source=source) from None
    except OSError as exc:
        raise ScenarioError(f"cannot read ({exc.strerror or exc})", source=source) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"invalid TOML: not UTF-8 text ({exc.reason})", source=source) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML: {exc}", source=source) from None
    return parse_scenario(data, source=source)


def parse_scenario(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate an in-memory scenario (the dict ``tomllib`` would produce).

    Parameters
    ----------
    data : mapping
        Keys as in the module docstring.
    source : str
        Name used at the start of error messages.

    Raises
    ------
    ScenarioError
        The first problems found, on one line, each with its dotted key.

    Examples
    --------
    >>> s = parse_scenario({
    ...     "name": "tiny", "duration_s": 100.0, "dt_s": 10.0,
    ...     "target": {"motion": "static", "position_km": [10.0, 5.0]},
    ...     "observer": {"position_km": [0.0, 0.0], "speed_km_s": 0.2},
    ... })
    >>> s.steps, s.observer.speed_km_s, s.observer.actions  # actions: the default
    (10, 0.2, 7)
    >>> parse_scenario({**s.to_dict(), "observer": {"position_km": [0.0, 0.0],
    ...                                              "speed_km_s": -1.0}})
    Traceback (most recent call last):
    ...
    bearingsonly.config.ScenarioError: <dict>: observer.speed_km_s: must be > 0 (got -1.0)
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f"a scenario must be a table (got {_kind(data)})", source=source)
    try:
        return Scenario.model_validate(dict(data))
    except ValidationError as exc:
        problems = [_describe(err) for err in exc.errors(include_url=False)]
    key, reason = problems[0]
    if len(problems) > 1:
        rest = "; ".join(f"{k}: {r}" for k, r in problems[1:_MAX_LISTED])
        more = len(problems) - _MAX_LISTED
        reason = f"{reason}; {rest}" + (f" (+{more} more)" if more > 0 else "")
    raise ScenarioError(reason, key=key, source=source)


# --------------------------------------------------------------------------- helpers


def _whole_steps(key: str, value: float, dt: float) -> None:
    """Raise unless ``value`` is a whole number (>= 1) of steps ``dt``."""
    n = value / dt
    if n < 1 - _STEP_RTOL:
        raise _Problem(key, f"must be >= dt_s = {dt!r} (got {value!r})")
    if not np.isfinite(n):
        # value / dt overflowed (1e308 s at 0.5 s steps): round() would raise.
        raise _Problem(key, f"must be a finite number of steps of dt_s = {dt!r} "
                            f"(got {value!r} / {dt!r} = inf)")
    if abs(n - round(n)) > _STEP_RTOL * max(1.0, n):
        raise _Problem(
            key, f"must be a whole number of steps of dt_s = {dt!r} (got {value!r} = {n:.6g} steps)"
        )


def _check_legs(legs: tuple[LegConfig, ...], duration: float, dt: float) -> None:
    """Each leg a whole number of steps, and the legs adding up to the duration."""
    for i, leg in enumerate(legs):
        _whole_steps(f"observer.legs[{i}].duration_s", leg.duration_s, dt)
    if legs:
        steps = sum(round(leg.duration_s / dt) for leg in legs)
        if steps != round(duration / dt):
            total = sum(leg.duration_s for leg in legs)
            raise _Problem(
                "observer.legs",
                f"durations add up to {total:g} s, not duration_s = {duration:g} s",
            )


def _kind(value: Any) -> str:
    """TOML's name for the type of a value."""
    names = {
        bool: "boolean", int: "integer", float: "float", str: "string",
        dict: "table", list: "array", tuple: "array", type(None): "nothing",
    }
    return names.get(type(value), type(value).__name__)


def _show(value: Any) -> str:
    """A short, single-line rendering of an offending value."""
    text = str(value) if isinstance(value, float) and not math.isfinite(value) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _path(loc: tuple[Any, ...] | list[Any]) -> str:
    """``("threats", 1, "position_km")`` -> ``"threats[1].position_km"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


_OPS = {
    "greater_than": ("gt", ">"),
    "greater_than_equal": ("ge", ">="),
    "less_than": ("lt", "<"),
    "less_than_equal": ("le", "<="),
}

_TYPE_WORDS = {
    "float_type": "a number",
    "int_type": "an integer",
    "string_type": "a string",
    "model_type": "a table",
    "dict_type": "a table",
    "tuple_type": "an array",
    "list_type": "an array",
}


def _describe(err: Mapping[str, Any]) -> tuple[str, str]:
    """One pydantic error -> (dotted key, reason)."""
    loc = tuple(err.get("loc", ()))
    kind = err["type"]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    key = _path(loc)
    if kind == "value_error" and isinstance(ctx.get("error"), _Problem):
        problem = ctx["error"]
        sep = "" if problem.key.startswith("[") or not key else "."
        return key + sep + problem.key, problem.reason
    if kind == "missing":
        return key, "required key missing"
    if kind == "extra_forbidden":
        return key, "unknown key" + _suggest(loc)
    if kind == "finite_number":
        return key, f"must be a finite number (got {_show(value)})"
    if kind in _OPS:
        name, op = _OPS[kind]
        return key, f"must be {op} {_num(ctx.get(name))} (got {_show(value)})"
    if kind in _TYPE_WORDS:
        return key, f"must be {_TYPE_WORDS[kind]} (got {_kind(value)} {_show(value)})"
    if kind == "literal_error":
        return key, f"must be one of {ctx.get('expected')} (got {_show(value)})"
    if kind == "string_pattern_mismatch":
        alone = ", and not dots alone" if key == "name" else ""
        return key, f"must use only letters, digits, '_', '-', '.'{alone} (got {_show(value)})"
    msg = str(err.get("msg", kind))
    msg = msg.removeprefix("Value error, ")
    return key, msg


def _suggest(loc: tuple[Any, ...]) -> str:
    """`` (did you mean 'x'?)`` or the list of valid keys, for an unknown key."""
    parent = [p for p in loc[:-1] if not isinstance(p, int)]
    model = Scenario if not parent else _SECTIONS.get(str(parent[-1]))
    if model is None or not loc:
        return ""
    valid = list(model.model_fields)
    close = difflib.get_close_matches(str(loc[-1]), valid, n=1)
    if close:
        return f" (did you mean '{close[0]}'?)"
    return " (valid keys: " + ", ".join(valid) + ")"


_TOKEN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b][i]...`` from a dotted path such as ``threats[0].keepout_km``."""
    steps: list[str | int] = []
    for token in path.split("."):
        m = _TOKEN.match(token)
        if m is None:
            raise ScenarioError("not a valid key path", key=path, source="with_overrides")
        steps.append(m.group(1))
        steps.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    node: Any = data
    for here, nxt in itertools.pairwise(steps):
        if isinstance(here, int):
            if not isinstance(node, list) or here >= len(node):
                raise ScenarioError("index out of range", key=path, source="with_overrides")
            node = node[here]
        else:
            if here not in node or node[here] is None:
                node[here] = [] if isinstance(nxt, int) else {}
            elif isinstance(node[here], tuple):
                node[here] = list(node[here])
            node = node[here]
    last = steps[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ScenarioError("index out of range", key=path, source="with_overrides")
        node[last] = value
    elif value is None:
        node.pop(last, None)
    else:
        node[last] = value


def _num(bound: Any) -> str:
    """A bound as the user would write it: ``0`` rather than ``0.0``."""
    return f"{bound:g}" if isinstance(bound, int | float) else str(bound)
