"""Maneuver strategies with one interface, chosen by name (``STRATEGIES``).

Every strategy answers one question per step: given the filter belief and the
observer state, which course change (an index into ``problem.actions``) to fly
next. All of them

* choose only *feasible* actions, whose whole leg stays outside every keep-out
  radius, checked at the observer's true position;
* with a ``[mission]``, choose only actions that keep the final waypoint reachable by
  its deadline and keep the stand-off from the estimate, and steer to the goal when
  nothing else keeps it (:func:`allowed_actions`, :mod:`.mission`);
* when no action is feasible, take the one whose end point is farthest from the
  nearest threat (:func:`escape_action`);
* draw randomness only from the ``rng`` they are given.

A strategy instance keeps the memory of one run (the MDP's current plan, the
fixed strategy's course) and is made fresh for each run by :func:`make_strategy`.

``mdp``
    The finite-horizon MDP (:mod:`.mdp`), re-planned every ``replan_steps``;
    within a planning period it follows its tree and, at step ``t``, weighs the
    cells of ``Γ_t`` by the current filter posterior projected on them
    (docs/design.rst, "Root rule").
``greedy``
    One-step lookahead on the same reward (stage reward plus the same terminal
    term one step ahead), computed directly, without the tree.
``random``
    Uniform over the feasible actions.
``fixed``
    A straight course toward the initial estimate; turns toward it at the maximum
    rate when it is not reachable in one step and deviates from it as little as
    the keep-out radii require.
``perpendicular``
    The classic bearing-rate heuristic: fly perpendicular to the estimated line
    of sight. Of the two perpendicular courses it takes the one nearer the
    current course (the smaller turn), so it never reverses its sense of
    rotation about the target without cause — reversing would undo the bearing
    spread it has built; an exact tie (flying straight at the estimate) turns
    counter-clockwise.
``dopt``
    One-step D-optimal control: the feasible action that maximises
    ``det J⁺``, the filter's posterior information after the next bearing,
    predicted from its mean and covariance,
    ``J⁺ = (F P Fᵀ + Q)⁻¹ + h hᵀ / σ²``. By the matrix determinant lemma
    ``det J⁺ = det(F P Fᵀ + Q)⁻¹ (1 + hᵀ P⁻ h / σ²)``, so it maximises the
    predicted bearing variance ``hᵀ P⁻ h``, with ``h`` the bearing gradient at the
    predicted mean seen from the leg's end.
``oracle``
    Flies the trajectory of the planning limit (:mod:`.limit`), which is computed
    from the *true* target path: a reference, never a real strategy. It is made
    by the simulation, which alone knows the truth.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray

from bearingsonly.models.observer import observer_step
from bearingsonly.planning.geodesic import detour_map
from bearingsonly.planning.lattice import Level
from bearingsonly.planning.mdp import (
    Plan,
    PlanningProblem,
    belief_problem,
    expected_action_values,
    plan,
    plan_targets,
    target_coefficients,
    terminal_values,
)
from bearingsonly.planning.mission import (
    SAFETY_LOOKAHEAD,
    reachable,
    required_time_s,
    standoff_detour_km,
    standoff_disc_radius,
    standoff_radius,
    state_velocity,
)
from bearingsonly.quantization import quantize_process
from bearingsonly.threats import ThreatField, leg_feasible
from bearingsonly.units import bearing, bearing_to_course, wrap_angle

__all__ = [
    "REFERENCE_STRATEGIES",
    "SAFETY_LOOKAHEAD",
    "STRATEGIES",
    "DOptimalStrategy",
    "Decision",
    "DecisionContext",
    "FixedStrategy",
    "GreedyStrategy",
    "MDPStrategy",
    "OracleStrategy",
    "PerpendicularStrategy",
    "RandomStrategy",
    "Strategy",
    "allowed_actions",
    "escape_action",
    "feasible_actions",
    "focus_target",
    "make_strategy",
    "position_uncertainty",
    "standoff_discs",
    "viable_actions",
    "with_discs",
    "with_targets",
]


@dataclass(frozen=True)
class DecisionContext:
    """What a strategy sees at a decision (never the truth).

    Attributes
    ----------
    step : int
        Mission step ``k`` of the decision (the leg flown is ``k → k+1``).
    observer_xy : ndarray, shape (2,)
        Observer position (km).
    course : float
        Current course (rad).
    mean, cov : ndarray, shapes (n,) and (n, n)
        Filter posterior at step ``k``.
    remaining_steps : int
        Legs left in the mission including this one (≥ 1).
    goal_reached : bool
        Whether the observer has been inside the mission's goal radius at some
        step so far (the observer's own record; false without a goal).
    targets : tuple of (mean, cov), length T
        Every target's filter posterior when there are several (``()`` with one);
        ``mean, cov`` are then those of target ``focus`` (:func:`with_targets`).
    weights : ndarray, shape (T,)
        The targets' weights (``()`` with one target).
    criterion : {"sum", "worst"}
        ``[reward] targets``: how the targets make one criterion.
    focus : int
        Index of the target ``mean, cov`` belong to.
    """

    step: int
    observer_xy: NDArray[np.float64]
    course: float
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    remaining_steps: int
    goal_reached: bool = False
    targets: tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...] = ()
    weights: NDArray[np.float64] | tuple[()] = ()
    criterion: str = "sum"
    focus: int = 0


def position_uncertainty(cov: NDArray[np.float64]) -> float:
    """``tr P_pos`` (km²) of a filter covariance (n, n): the target's position uncertainty."""
    return float(cov[0, 0] + cov[1, 1])


def focus_target(
    targets: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
    weights: NDArray[np.float64],
) -> int:
    """The least-known target: ``argmax_t w_t tr P_pos,t`` (first of ties)."""
    return int(np.argmax([w * position_uncertainty(c) for (_, c), w in
                          zip(targets, weights, strict=True)]))


def with_targets(
    ctx: DecisionContext,
    targets: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
    weights: NDArray[np.float64],
    criterion: str,
) -> DecisionContext:
    """``ctx`` carrying every target's posterior, ``mean, cov`` those of the focus target.

    The focus (:func:`focus_target`) is the target that strategies which do not
    evaluate the reward (``fixed``, ``perpendicular``, ``random``) serve, under either
    criterion; the planners (``mdp``, ``greedy``, ``dopt``) weigh all targets.
    """
    focus = focus_target(targets, weights)
    mean, cov = targets[focus]
    return dataclasses.replace(ctx, mean=mean, cov=cov, targets=tuple(targets),
                               weights=np.asarray(weights, dtype=float),
                               criterion=criterion, focus=focus)


@dataclass(frozen=True)
class Decision:
    """A strategy's answer: the action index, and the time spent planning (s) if it planned.

    ``course`` (rad), when set, is the course to fly instead of ``course +
    actions[action]``: a scripted course outside the action set (``action`` is
    then ``-1``).
    """

    action: int
    plan_time_s: float | None = None
    timings: dict[str, float] | None = None
    course: float | None = None


class Strategy(Protocol):
    """One run's maneuver strategy."""

    name: str

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision: ...


def feasible_actions(
    observer_xy: NDArray[np.float64],
    course: float,
    problem: PlanningProblem,
    lookahead: int = SAFETY_LOOKAHEAD,
) -> NDArray[np.bool_]:
    """Mask ``(A,)`` of the actions strategies may take: :func:`viable_actions`, or,
    when none is viable, the actions whose own leg is clear (possibly none)."""
    viable, leg_ok = _viability(observer_xy, course, problem, lookahead)
    return viable if viable.any() else leg_ok


def viable_actions(
    observer_xy: NDArray[np.float64],
    course: float,
    problem: PlanningProblem,
    lookahead: int = SAFETY_LOOKAHEAD,
) -> NDArray[np.bool_]:
    """Mask ``(A,)`` of the actions whose leg and some ``lookahead``-step continuation are clear."""
    return _viability(observer_xy, course, problem, lookahead)[0]


def _viability(
    observer_xy: NDArray[np.float64],
    course: float,
    problem: PlanningProblem,
    lookahead: int,
    extra: Sequence[tuple[NDArray[np.float64], float]] = (),
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Mask ``(A,)`` of the actions that are safe to fly from ``(observer_xy, course)``.

    An action is feasible when its leg avoids every keep-out radius *and* at least
    one sequence of ``lookahead`` further actions from its end does too. When no
    action passes that test, the actions whose own leg is clear are returned;
    when none is, the mask is empty and strategies take :func:`escape_action`.

    Decision: a leg-only test is not enough for one-step strategies (random,
    greedy, fixed): flying straight at a keep-out circle, the observer reaches a
    point from which every turn of at most ±max_turn enters it. Requiring a clear
    continuation of ``lookahead`` steps (3 steps of ±60° turn the observer around)
    keeps every strategy out of such dead ends; it is a truncated viability test
    over the ``A^lookahead`` continuations, exact, searched depth first
    (:func:`_viability_search`: it stops at the first clear continuation, so it
    usually tests a few legs per action).

    ``extra``: more discs ``(centre, radius)`` to keep out of (the mission's
    stand-off around each target's estimate, :func:`allowed_actions`).
    """
    A = problem.actions.shape[0]
    if problem.reward.threats.n_threats == 0 and not extra:
        return np.ones(A, dtype=bool), np.ones(A, dtype=bool)
    turn = problem.max_turn
    # Legs a hard turn needs to turn the observer round, counted as the lookahead is
    # (SAFETY_LOOKAHEAD legs after an action; a caller one leg further on passes one
    # less): more than the lookahead below ±60°, where the hard-turn test below applies.
    turn_round = math.ceil(np.pi / turn - 1e-9) if turn > 0 and lookahead > 0 else 0
    turn_round -= SAFETY_LOOKAHEAD - lookahead
    # Only keep-out circles within reach of the lookahead (or turning) legs matter.
    field = problem.reward.threats.nearby(
        observer_xy, (max(lookahead, turn_round) + 1) * problem.speed * problem.dt
    ).keepouts()
    field = with_discs(field, extra)
    if field.n_threats == 0:
        return np.ones(A, dtype=bool), np.ones(A, dtype=bool)
    viable = np.zeros(A, dtype=bool)
    leg_ok = np.zeros(A, dtype=bool)
    xy = np.asarray(observer_xy, dtype=float)
    actions = np.asarray(problem.actions, dtype=float)
    _viability_search(
        float(xy[0]), float(xy[1]), float(course), actions,
        problem.speed * problem.dt, np.ascontiguousarray(field.centres, dtype=float),
        np.asarray(field.keepout, dtype=float), lookahead, viable, leg_ok,
    )
    if turn_round > lookahead and viable.any():
        # Below ±60° the lookahead's legs do not turn the observer round: an action must
        # also leave a clear hard turn (every leg at the largest turn, one way or the
        # other) that does, which keeps it from flying into a disc it can no longer turn
        # away from (a sufficient test, linear in its depth).
        _hard_turn_check(float(xy[0]), float(xy[1]), float(course), actions,
                         float(actions.min()), float(actions.max()),
                         problem.speed * problem.dt,
                         np.ascontiguousarray(field.centres, dtype=float),
                         np.asarray(field.keepout, dtype=float), turn_round, viable)
    return viable, leg_ok


def with_discs(
    field: ThreatField, discs: Sequence[tuple[NDArray[np.float64], float]]
) -> ThreatField:
    """``field`` with more discs ``(centre (2,), radius)`` to keep out of (the mission's
    stand-off discs, :func:`standoff_discs`); discs of radius 0 are left out."""
    keep = [(np.asarray(c, dtype=float).reshape(1, 2), float(r)) for c, r in discs if r > 0]
    if not keep:
        return field
    return ThreatField(
        centres=np.vstack([field.centres, *(c for c, _ in keep)]),
        d_lim=np.append(field.d_lim, np.ones(len(keep))),
        keepout=np.append(field.keepout, [r for _, r in keep]),
    )


@njit(cache=True, nogil=True)
def _hard_turn_check(
    x: float, y: float, course: float, actions: NDArray[np.float64], left: float,
    right: float, step_km: float, centres: NDArray[np.float64],
    keepout: NDArray[np.float64], steps: int, viable: NDArray[np.bool_],
) -> None:
    """Clear ``viable[a]`` unless, after action ``a``, ``steps`` legs all turning by
    ``left`` (or all by ``right``) are clear (:func:`_viability`)."""
    two_pi = 2.0 * np.pi
    for a in range(actions.shape[0]):
        if not viable[a]:
            continue
        c0 = np.pi - np.mod(np.pi - (course + actions[a]), two_pi)
        x0 = x + step_km * np.cos(c0)
        y0 = y + step_km * np.sin(c0)
        ok = False
        for turn in (left, right):
            px, py, c = x0, y0, c0
            clear = True
            for _ in range(steps):
                c = np.pi - np.mod(np.pi - (c + turn), two_pi)
                nx = px + step_km * np.cos(c)
                ny = py + step_km * np.sin(c)
                if not _leg_clear(px, py, nx, ny, centres, keepout):
                    clear = False
                    break
                px, py = nx, ny
            if clear:
                ok = True
                break
        viable[a] = ok


@njit(cache=True, nogil=True)
def _leg_clear(
    x0: float, y0: float, x1: float, y1: float,
    centres: NDArray[np.float64], keepout: NDArray[np.float64],
) -> bool:
    """:func:`~bearingsonly.threats.leg_feasible` of one leg, with the same arithmetic."""
    sx = x1 - x0
    sy = y1 - y0
    seg_len2 = sx * sx + sy * sy
    for i in range(centres.shape[0]):
        if keepout[i] <= 0.0:
            continue
        rx = centres[i, 0] - x0
        ry = centres[i, 1] - y0
        t = (rx * sx + ry * sy) / seg_len2 if seg_len2 > 0.0 else 0.0
        t = min(max(t, 0.0), 1.0)
        rx -= t * sx
        ry -= t * sy
        if np.sqrt(rx * rx + ry * ry) - keepout[i] < 0.0:
            return False
    return True


@njit(cache=True, nogil=True)
def _viability_search(
    x: float, y: float, course: float, actions: NDArray[np.float64], step_km: float,
    centres: NDArray[np.float64], keepout: NDArray[np.float64], lookahead: int,
    viable: NDArray[np.bool_], leg_ok: NDArray[np.bool_],
) -> None:
    """Depth-first search of :func:`_viability`, stopping at the first clear continuation.

    Exact over all ``A^lookahead`` continuations of every first action, yet it
    usually tests a few legs per action: in the open the first continuation tried is
    clear. It replaced a breadth-first frontier merged on a 0.1 km / 0.01 rad lattice
    (an approximation, and a fifth of every strategy's time near threats).
    """
    A = actions.shape[0]
    two_pi = 2.0 * np.pi
    px = np.empty(lookahead + 1)
    py = np.empty(lookahead + 1)
    pc = np.empty(lookahead + 1)
    idx = np.zeros(lookahead + 1, dtype=np.int64)
    for a in range(A):
        c = np.pi - np.mod(np.pi - (course + actions[a]), two_pi)  # units.wrap_angle
        ex = x + step_km * np.cos(c)
        ey = y + step_km * np.sin(c)
        if not _leg_clear(x, y, ex, ey, centres, keepout):
            continue
        leg_ok[a] = True
        if lookahead == 0:
            viable[a] = True
            continue
        px[0], py[0], pc[0] = ex, ey, c
        d = 0
        idx[0] = 0
        while d >= 0:
            if idx[d] == A:  # every continuation from depth d is blocked: back up
                d -= 1
                if d >= 0:
                    idx[d] += 1
                continue
            c = np.pi - np.mod(np.pi - (pc[d] + actions[idx[d]]), two_pi)
            nx = px[d] + step_km * np.cos(c)
            ny = py[d] + step_km * np.sin(c)
            if not _leg_clear(px[d], py[d], nx, ny, centres, keepout):
                idx[d] += 1
            elif d == lookahead - 1:
                viable[a] = True
                break
            else:
                d += 1
                px[d], py[d], pc[d] = nx, ny, c
                idx[d] = 0


def allowed_actions(ctx: DecisionContext, problem: PlanningProblem) -> NDArray[np.bool_]:
    """Mask ``(A,)`` of the actions a strategy may take at ``ctx``, mission included.

    Without a ``[mission]`` this is :func:`feasible_actions`. With one, among the
    keep-out-feasible actions, in this order of precedence:

    1. those whose end keeps the goal reachable by the deadline
       (:func:`.mission.reachable`; skipped once the goal has been reached) and
       whose leg keeps the planners' stand-off from the estimate predicted to
       the leg's end (:func:`.mission.standoff_radius`), with a clear
       continuation as for the keep-out radii (:func:`viable_actions`);
    2. failing that, those that keep the goal reachable (the waypoint before the
       stand-off: the deadline is the mission's, the stand-off a margin) — or, when
       no leg keeps the stand-off at all (the observer is inside its disc or at its
       edge heading in), the one of them whose end is farthest from the estimate;
    3. failing that, *homing*: the single feasible action of least required time
       to the goal (:func:`.mission.required_time_s`), i.e. steer to the goal.

    Decision (docs/design.rst, "Final waypoint"): keep-out radii come first (they
    are hard), then the waypoint, then the stand-off. The mask is empty only when
    no action is keep-out feasible (strategies then take :func:`escape_action`).
    With several targets the stand-off is kept from every target's estimate (one
    disc each); "farthest from the estimate" is then farthest from the nearest
    one, and the reachability test adds the detour around the largest disc.
    """
    feasible = feasible_actions(ctx.observer_xy, ctx.course, problem)
    m = problem.mission
    if m is None or not feasible.any():
        return feasible
    p = problem
    new_course = wrap_angle(ctx.course + p.actions)
    ends = observer_step(ctx.observer_xy, new_course, p.speed, p.dt)
    clear = np.ones_like(feasible)
    discs, centre, radius = standoff_discs(ctx, p)
    if discs:
        viable, leg_ok = _viability(ctx.observer_xy, ctx.course, p, SAFETY_LOOKAHEAD, discs)
        clear = viable if viable.any() else leg_ok
    if not m.has_goal or ctx.goal_reached:
        both = feasible & clear
        if both.any():
            return both
        return feasible if clear.any() else _farthest(feasible, ends, centre)
    t_end = (ctx.step + 1) * p.dt
    extra = standoff_detour_km(radius)
    reach = reachable(m, ends, new_course, t_end, p.speed, p.dt, p.max_turn, extra)
    if (feasible & reach & clear).any():
        return feasible & reach & clear
    if (feasible & reach).any():
        # No leg keeps the stand-off at all: leave the discs as fast as the goal allows.
        return feasible & reach if clear.any() else _farthest(feasible & reach, ends, centre)
    need = required_time_s(m, ends, new_course, p.speed, p.dt, p.max_turn, extra)
    homing = np.zeros_like(feasible)
    homing[int(np.argmin(np.where(feasible, need, np.inf)))] = True
    return homing


def standoff_discs(
    ctx: DecisionContext, problem: PlanningProblem
) -> tuple[list[tuple[NDArray[np.float64], float]], NDArray[np.float64], float]:
    """The mission's stand-off discs around the target estimates, as strategies keep them.

    Returns the discs ``(centre, radius)`` (each estimate predicted one leg ahead, the
    radius :func:`.mission.standoff_radius` widened by the target's motion over the
    lookahead legs), every target's centre ``(T, 2)`` and the largest radius (0 without
    a stand-off).
    """
    m, p = problem.mission, problem
    centres, discs, radius = [], [], 0.0
    for mean, cov in ctx.targets or ((ctx.mean, ctx.cov),):
        velocity = state_velocity(mean)
        r = standoff_radius(m, cov, velocity, p.dt) if m is not None else 0.0
        if r <= 0:
            centres.append(mean[:2])
            continue
        # The stand-off disc is kept out of like a keep-out radius, with the same
        # lookahead, and widened by the target's motion over the lookahead legs: a
        # one-leg test against the disc at the leg's end let greedy fly to the edge of
        # a disc that then moved onto it (7 run-steps inside the true stand-off in 50
        # runs of scenario4_goal).
        centres.append(mean[:2] + velocity * p.dt)
        discs.append((centres[-1], standoff_disc_radius(r, velocity, p.dt)))
        radius = max(radius, r)
    return discs, np.array(centres), radius


def _farthest(
    mask: NDArray[np.bool_], ends: NDArray[np.float64], centres: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """One-hot ``(A,)``: the action of ``mask`` whose end is farthest from the nearest
    of ``centres (C, 2)``."""
    gap = np.hypot(*(ends[:, None, :] - centres[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    d = np.where(mask, gap, -np.inf)
    out = np.zeros_like(mask)
    out[int(np.argmax(d))] = True
    return out


def _fallback(mask: NDArray[np.bool_], ctx: DecisionContext, problem: PlanningProblem) -> int:
    """The action of an allowed mask no value picked: its first, or the escape when empty."""
    ok = np.flatnonzero(mask)
    return int(ok[0]) if ok.size else escape_action(ctx.observer_xy, ctx.course, problem)


def escape_action(
    observer_xy: NDArray[np.float64], course: float, problem: PlanningProblem
) -> int:
    """The action whose end point is farthest from the keep-out disc nearest the observer.

    Used when no action is feasible (the observer is boxed in: every leg enters a
    keep-out radius). Only threats with a keep-out radius count, the nearest by its
    edge: a potential-only threat (``keepout_km = 0``) blocks nothing, and steering
    away from one could take the observer deeper into the disc that does.
    """
    field: ThreatField = problem.reward.threats.keepouts()
    if field.n_threats == 0:
        return int(np.argmin(np.abs(problem.actions)))
    d_now = np.hypot(*(field.centres - observer_xy).T) - field.keepout
    nearest = field.centres[int(np.argmin(d_now))]
    new_course = wrap_angle(course + problem.actions)
    ends = observer_step(observer_xy, new_course, problem.speed, problem.dt)
    return int(np.argmax(np.hypot(*(ends - nearest).T)))


def _best_feasible(values: NDArray[np.float64], feasible: NDArray[np.bool_]) -> int | None:
    """Index of the largest finite value among feasible actions (first on ties)."""
    masked = np.where(feasible & np.isfinite(values), values, -np.inf)
    if not np.isfinite(masked).any():
        return None
    return int(np.argmax(masked))


def _cell_weights(
    plan_: Plan, t: int, mean: NDArray[np.float64], cov: NDArray[np.float64], samples: int,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """The filter posterior ``N(mean, cov)`` projected on ``Γ_t`` (sampled, ``(N,)``)."""
    L = np.linalg.cholesky(cov)
    x = mean + rng.standard_normal((samples, mean.shape[0])) @ L.T
    cells = plan_.quantization.project(t, x)
    n = plan_.quantization.grids.shape[1]
    return np.bincount(cells, minlength=n) / samples


class MDPStrategy:
    """The paper's planner: finite-horizon MDP over a CLVQ chain (see module notes)."""

    name = "mdp"

    def __init__(self, problem: PlanningProblem, replan_steps: int) -> None:
        self.problem = problem
        self.replan_steps = replan_steps
        self._plan: Plan | None = None
        self._offset = 0
        self._node = 0

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        p = self.problem
        planned = None
        if (
            self._plan is None
            or self._offset >= min(self.replan_steps, self._plan.horizon)
            or self._node < 0
        ):
            start = time.perf_counter()
            H = min(p.horizon, ctx.remaining_steps)
            remaining_s = (ctx.remaining_steps - H) * p.dt
            if ctx.targets:
                self._plan = plan_targets(
                    ctx.targets, np.asarray(ctx.weights), ctx.criterion, ctx.observer_xy,
                    ctx.course, p, remaining_s=remaining_s, horizon=H, rng=rng,
                    start_s=ctx.step * p.dt, goal_reached=ctx.goal_reached,
                )
            else:
                self._plan = plan(
                    ctx.mean, ctx.cov, ctx.observer_xy, ctx.course, p,
                    remaining_s=remaining_s, horizon=H, rng=rng,
                    start_s=ctx.step * p.dt, goal_reached=ctx.goal_reached,
                )
            planned = time.perf_counter() - start
            self._offset, self._node = 0, 0
        t = self._offset
        # Several targets: the cells are the plan's primary target's.
        mean, cov = ctx.targets[self._plan.primary] if ctx.targets else (ctx.mean, ctx.cov)
        if t == 0:
            # The plan's own root values: action_values(0, 0, the cells' weights at 0).
            values = self._plan.root_values
        else:
            weights = _cell_weights(self._plan, t, mean, cov, p.samples, rng)
            values = self._plan.action_values(t, self._node, weights)
        feasible = allowed_actions(ctx, p)
        action = _best_feasible(values, feasible)
        if action is None:
            action = _fallback(feasible, ctx, p)
        # Follow the tree; a leg the (merged) tree had no child for (or pruned) forces
        # a re-plan.
        self._node = int(self._plan.levels[t].children[self._node, action])
        self._offset += 1
        timings = self._plan.timings if planned is not None else None
        return Decision(action, planned, timings)


class GreedyStrategy:
    """One-step lookahead on the MDP's reward, with its own (one-step) quantization."""

    name = "greedy"

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem

    def action_values(
        self, ctx: DecisionContext, *, rng: np.random.Generator
    ) -> NDArray[np.float64]:
        """``Σ_i p_0(i) [c(a, i) + Σ_j P_ij J_N(child_a, j)]`` for every action, ``(A,)``.

        Several targets: ``Σ_t c_t E_t[info_t(a) + J_N,t] − s × threat(a)`` with the
        coefficients of :func:`~.mdp.target_coefficients`, each target's expectation
        over its own one-step quantization; under ``"worst"`` only the primary's
        terminal value ``J_N`` counts (as :func:`~.mdp.plan_targets`).
        """
        if ctx.targets:
            return self._target_values(ctx, rng)
        p = belief_problem(self.problem, ctx.cov)
        quant = quantize_process(
            ctx.mean, ctx.cov, p.motion, 1, p.grid_points, p.samples,
            rng=rng, method=p.quantization,
        )
        g0, g1 = quant.grids[0], quant.grids[1]
        vel = g0[:, 2:4] if g0.shape[1] >= 4 else np.zeros((g0.shape[0], 2))
        new_course = wrap_angle(ctx.course + p.actions)  # (A,)
        r = p.reward.stage(
            ctx.observer_xy, new_course[:, None], p.speed, p.dt,
            g0[None, :, :2], vel[None, :, :],
        )
        stage = r.information - r.threat  # (A, N)
        ends = observer_step(ctx.observer_xy, new_course, p.speed, p.dt)
        remaining_s = (ctx.remaining_steps - 1) * p.dt
        leaf = Level(ends, new_course, np.empty((len(ends), 0), dtype=np.int64))
        detour = detour_map(ctx.mean[:2], p.reward.threats) if p.terminal == "closing" else None
        term = terminal_values(leaf, g1, p, remaining_s, detour)  # (A, N)
        q = stage + term @ quant.transitions[0].T
        # The same leg test as the MDP tree (safety lookahead is applied in decide()).
        q[~leg_feasible(ctx.observer_xy, ends, p.reward.threats)] = -np.inf
        return expected_action_values(q, quant.weights[0])

    def _target_values(self, ctx: DecisionContext, rng: np.random.Generator
                       ) -> NDArray[np.float64]:
        primary, coef, threat_scale = target_coefficients(
            [c for _, c in ctx.targets], np.asarray(ctx.weights), ctx.criterion)
        new_course = wrap_angle(ctx.course + self.problem.actions)  # (A,)
        ends = observer_step(ctx.observer_xy, new_course, self.problem.speed, self.problem.dt)
        remaining_s = (ctx.remaining_steps - 1) * self.problem.dt
        leaf = Level(ends, new_course, np.empty((len(ends), 0), dtype=np.int64))
        total = np.zeros(len(ends))
        threat = np.zeros(len(ends))
        for t, (mean, cov) in enumerate(ctx.targets):
            p = belief_problem(self.problem.for_target(t), cov)
            quant = quantize_process(mean, cov, p.motion, 1, p.grid_points, p.samples,
                                     rng=rng, method=p.quantization)
            g0, g1 = quant.grids[0], quant.grids[1]
            vel = g0[:, 2:4] if g0.shape[1] >= 4 else np.zeros((g0.shape[0], 2))
            r = p.reward.stage(ctx.observer_xy, new_course[:, None], p.speed, p.dt,
                               g0[None, :, :2], vel[None, :, :])
            threat = np.broadcast_to(r.threat, (len(ends), 1))[:, 0]
            if ctx.criterion == "sum" or t == primary:  # as plan_targets: "worst" heads
                detour = (detour_map(mean[:2], p.reward.threats) if p.terminal == "closing"
                          else None)  # for the least-known target alone
                term = terminal_values(leaf, g1, p, remaining_s, detour) @ quant.transitions[0].T
            else:
                term = np.zeros((len(ends), g1.shape[0]))
            q = np.broadcast_to(r.information, term.shape) + term
            total += coef[t] * (q @ quant.weights[0])
        values = total - threat_scale * threat
        values[~leg_feasible(ctx.observer_xy, ends, self.problem.reward.threats)] = -np.inf
        return values

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        start = time.perf_counter()
        values = self.action_values(ctx, rng=rng)
        feasible = allowed_actions(ctx, self.problem)
        action = _best_feasible(values, feasible)
        if action is None:
            action = _fallback(feasible, ctx, self.problem)
        return Decision(action, time.perf_counter() - start)


class RandomStrategy:
    """Uniform choice among the feasible actions."""

    name = "random"

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        start = time.perf_counter()
        feasible = np.flatnonzero(allowed_actions(ctx, self.problem))
        if feasible.size == 0:
            action = escape_action(ctx.observer_xy, ctx.course, self.problem)
        else:
            action = int(feasible[rng.integers(feasible.size)])
        return Decision(action, time.perf_counter() - start)


def _toward(ctx: DecisionContext, problem: PlanningProblem, course: float) -> int:
    """The feasible action whose new course is nearest ``course`` (smallest turn on ties)."""
    miss = np.abs(wrap_angle(ctx.course + problem.actions - course))
    order = np.lexsort((np.abs(problem.actions), np.round(miss, 12)))
    feasible = allowed_actions(ctx, problem)
    ok = order[feasible[order]]
    return int(ok[0]) if ok.size else escape_action(ctx.observer_xy, ctx.course, problem)


def _line_of_sight(ctx: DecisionContext) -> float:
    """Course (rad, (27)) from the observer toward the estimated target position."""
    return float(bearing_to_course(bearing(ctx.mean[:2], ctx.observer_xy)))


class FixedStrategy:
    """Straight course toward the initial estimate (set at the first decision)."""

    name = "fixed"

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem
        self._goal: float | None = None

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        start = time.perf_counter()
        if self._goal is None:
            self._goal = _line_of_sight(ctx)
        action = _toward(ctx, self.problem, self._goal)
        return Decision(action, time.perf_counter() - start)


class PerpendicularStrategy:
    """Fly perpendicular to the estimated line of sight (module notes: which side)."""

    name = "perpendicular"

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem

    @staticmethod
    def desired_course(ctx: DecisionContext) -> float:
        """The perpendicular course nearer the current course (rad); +90° on a tie."""
        los = _line_of_sight(ctx)
        left, right = wrap_angle(los + 0.5 * np.pi), wrap_angle(los - 0.5 * np.pi)
        turn_left = abs(wrap_angle(left - ctx.course))
        turn_right = abs(wrap_angle(right - ctx.course))
        return float(left if turn_left <= turn_right + 1e-12 else right)

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        start = time.perf_counter()
        action = _toward(ctx, self.problem, self.desired_course(ctx))
        return Decision(action, time.perf_counter() - start)


class DOptimalStrategy:
    """One-step D-optimal control on the filter's prediction (module notes)."""

    name = "dopt"

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem

    def action_values(self, ctx: DecisionContext) -> NDArray[np.float64]:
        """``hᵀ P⁻ h`` of every action, ``(A,)`` (rad²).

        The predicted bearing variance seen from each action's leg end (``h`` in
        rad/km, ``P⁻`` in km²); ``log det J⁺ = const + log(1 + value / σ²)``.

        Several targets: ``Σ_t c_t log(1 + hₜᵀ P⁻ₜ hₜ / σ²)`` (nats), the coefficients of
        :func:`~.mdp.target_coefficients` (the weighted log-det of the block-diagonal
        joint information for ``"sum"``).
        """
        if ctx.targets:
            _, coef, _ = target_coefficients([c for _, c in ctx.targets],
                                             np.asarray(ctx.weights), ctx.criterion)
            gains = [np.log1p(self._variance(ctx, t, m, c) / self.problem.sigma_rad**2)
                     for t, (m, c) in enumerate(ctx.targets)]
            return np.sum([k * g for k, g in zip(coef, gains, strict=True)], axis=0)
        return self._variance(ctx, None, ctx.mean, ctx.cov)

    def _variance(self, ctx: DecisionContext, target: int | None, mean: NDArray[np.float64],
                  cov: NDArray[np.float64]) -> NDArray[np.float64]:
        p = self.problem if target is None else self.problem.for_target(target)
        F, Q = p.motion.F, p.motion.Q
        x_pred = F @ mean
        P_pred = F @ cov @ F.T + Q
        ends = observer_step(ctx.observer_xy, wrap_angle(ctx.course + p.actions), p.speed,
                             p.dt)
        d = x_pred[:2] - ends  # (A, 2)
        r2 = np.maximum(d[:, 0] ** 2 + d[:, 1] ** 2, 1e-12)
        h = np.stack([d[:, 1] / r2, -d[:, 0] / r2], axis=-1)  # position part of (2)'s gradient
        return np.einsum("ai,ij,aj->a", h, P_pred[:2, :2], h)

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        start = time.perf_counter()
        p = self.problem
        values = self.action_values(ctx)
        feasible = allowed_actions(ctx, p)
        # Largest value; among equals the smallest turn.
        order = np.lexsort((np.abs(p.actions), -np.round(values / values.max(), 12)))
        ok = order[feasible[order]]
        action = int(ok[0]) if ok.size else escape_action(ctx.observer_xy, ctx.course, p)
        return Decision(action, time.perf_counter() - start)


class OracleStrategy:
    """Replays the action sequence of the planning limit (see :mod:`.limit`)."""

    name = "oracle"

    def __init__(self, problem: PlanningProblem, actions: NDArray[np.int64]) -> None:
        self.problem = problem
        self.actions = np.asarray(actions, dtype=np.int64)

    def decide(self, ctx: DecisionContext, *, rng: np.random.Generator) -> Decision:
        return Decision(int(self.actions[ctx.step]))


STRATEGIES = {
    "mdp": MDPStrategy,
    "greedy": GreedyStrategy,
    "dopt": DOptimalStrategy,
    "perpendicular": PerpendicularStrategy,
    "random": RandomStrategy,
    "fixed": FixedStrategy,
    "oracle": OracleStrategy,
}

#: Strategies that plan with knowledge of the truth (references, labelled "limit").
REFERENCE_STRATEGIES = frozenset({"oracle"})


def make_strategy(
    name: str,
    problem: PlanningProblem,
    replan_steps: int = 1,
    legs: Sequence[tuple[float, int]] = (),
    **options: object,
) -> Strategy:
    """A fresh strategy registered as ``name`` for one run.

    Parameters
    ----------
    name : str
        A key of :data:`STRATEGIES`.
    problem : PlanningProblem
    replan_steps : int
        The MDP's planning period (steps); ignored by the others.
    legs : sequence of (float, int)
        ``(course rad, steps)`` pairs (:meth:`Scenario.observer_legs`): the script of
        the ``scripted`` strategy; the others ignore it.
    **options
        Passed to the strategy's constructor when it takes them (``actions`` of
        ``oracle``).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the valid ones), or ``oracle``
        without its ``actions``.
    """
    if name not in STRATEGIES:
        raise ValueError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGIES)}")
    if name == "mdp":
        return MDPStrategy(problem, replan_steps)
    if name == "scripted":
        return STRATEGIES[name](problem, legs)
    if name == "oracle":
        if "actions" not in options:
            raise ValueError("strategy 'oracle' needs the limit's actions (made by simulate())")
        return OracleStrategy(problem, options["actions"])  # type: ignore[arg-type]
    return STRATEGIES[name](problem)


from bearingsonly.planning.scripted import ScriptedStrategy  # noqa: E402  (imports this module)

STRATEGIES["scripted"] = ScriptedStrategy
