"""Finite-horizon MDP over observer nodes × quantized target cells, eqs. (28)–(32).

State ``(n, i)``: observer node ``n`` of the horizon tree (:mod:`.lattice`) and
target cell ``i`` of the CLVQ grid ``Γ_t`` (:mod:`bearingsonly.quantization`).
The target chain does not depend on the observer (docs/design.rst, "Conventions and units"), so one
quantization serves every action. Backward induction (30)–(32):

.. math::
    V_H(n, j) = J_N(n, j),\\qquad
    Q_t(n, a, i) = c_t(n, a, i) + \\sum_j P^t_{ij}\\, V_{t+1}(\\mathrm{child}(n, a), j),\\qquad
    V_t(n, i) = \\max_{a\\ \\mathrm{feasible}} Q_t(n, a, i)

and the root action ``argmax_a Σ_i p_0(i) Q_0(root, a, i)`` (docs/design.rst, "Root rule").

Decisions the paper leaves open
-------------------------------
* The stage reward ``c((g, i), a, (h, j))`` of (32) is taken at the start cell:
  ``c_t(n, a, i)`` integrates (23) along the observer leg ``n → child(n, a)`` and
  the target's constant-velocity leg from grid point ``Γ_t(i)`` (position and
  velocity). Making it depend on ``j`` as well would cost ``N`` times more reward
  evaluations for a difference of one step of target motion.
* Terminal reward ``J_N``: ``"closing"`` (default) is the information of closing
  the distance still to fly — around keep-out discs (:mod:`.geodesic`) — at 45°
  off the line of sight, then orbiting, for the mission time left
  (:func:`bearingsonly.rewards.information.closing_terminal_reward`); ``"cost_to_go"`` (the
  paper-era default) is the perpendicular-flight information rate at the
  terminal node and cell times the time left; ``"none"`` is ``J_N = 0``.
* Infeasible actions (legs entering a keep-out radius) are excluded from the max;
  a node with no feasible action gets the value :data:`DEAD_END`, a large finite
  penalty (finite so that ``0 × value`` stays 0 in the expectation).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from bearingsonly.models.target import MotionModel
from bearingsonly.planning.geodesic import DetourMap, detour_map
from bearingsonly.planning.kernels import (
    closing_terminal,
    cost_to_go_terminal,
    expected_values,
    fused_level,
    information_rewards,
)
from bearingsonly.planning.lattice import Level, build_tree
from bearingsonly.planning.mission import (
    Mission,
    reachable,
    segment_clear_of_disc,
    standoff_detour_km,
    standoff_disc_radius,
    standoff_radius,
    state_velocity,
)
from bearingsonly.quantization import Quantization, quantize_process
from bearingsonly.rewards import Reward
from bearingsonly.rewards.information import RewardModel, node_threat_cost
from bearingsonly.threats import ThreatField
from bearingsonly.units import wrap_angle

__all__ = [
    "DEAD_END",
    "Plan",
    "PlanningProblem",
    "approach_cone",
    "backward_induction",
    "belief_problem",
    "expected_action_values",
    "mission_prune",
    "plan",
    "plan_targets",
    "solve",
    "stage_rewards",
    "target_coefficients",
    "terminal_values",
]

#: Value of a node from which no action is feasible.
DEAD_END = -1.0e9

#: Cell (km) on which the detour of the "closing" terminal value is evaluated.
_DETOUR_CELL_KM = 0.25


@dataclass(frozen=True)
class PlanningProblem:
    """Everything the planner needs besides the belief and the observer state.

    Attributes
    ----------
    motion : MotionModel
        The filter's target model (the planner never sees the true one).
    reward : Reward
        Reward (23) with its threat field (:mod:`bearingsonly.rewards`); the built-in
        :class:`~bearingsonly.rewards.information.RewardModel` runs in the compiled
        fused kernel, any other reward through its :meth:`~Reward.stage`.
    actions : ndarray, shape (A,)
        Course changes (rad).
    speed, dt : float
        Observer speed (km/s) and step (s).
    horizon : int
        Steps H of a plan (the paper's T / Δt).
    terminal : {"closing", "cost_to_go", "none"}
        Terminal value ``J_N`` (module notes).
    grid_points, samples : int
        N and M of the quantization.
    lattice_km, lattice_deg : float
        Node merging (0 km = exact tree).
    quantization : {"affine", "clvq"}
        Method of :func:`bearingsonly.quantization.quantize_process`.
    orbit_km : float
        Range held at the end by the ``"closing"`` terminal value (km); the value
        uses ``max(orbit_km, orbit_sigmas × σ)`` with ``σ`` the belief's largest
        position standard deviation (:func:`belief_problem`).
    orbit_sigmas, floor_sigmas : float
        Belief standard deviations of the orbit and of the stage information's
        range floor (:func:`belief_problem`).
    cone_deg, cone_km : float, (float, float)
        Approach cone (:func:`approach_cone`): between ``cone_km[0]`` and
        ``cone_km[1]`` from the estimate no leg heads within ``cone_deg`` of it
        (0 = no cone).
    approach_deg : float
        Approach angle off the line of sight of the ``"closing"`` value (degrees).
    target_motions : tuple of MotionModel
        Several targets: every target's filter model, in scenario order (``motion`` is
        the first's); ``()`` with one target.
    sigma_rad : float
        Bearing noise σ (rad): the D-optimal baseline's log-det gain of several targets.
    mission : Mission, optional
        The scenario's final waypoint and stand-off (:mod:`.mission`); ``None``
        for none.
    goal_in_tree : bool
        Whether the tree, besides the root, drops the legs that lose the goal
        (:func:`mission_prune`); off by default (docs/design.rst, "Final waypoint": the
        measured alternative). The root's actions keep the goal either way
        (:func:`bearingsonly.planning.strategies.allowed_actions`).
    """

    motion: MotionModel
    reward: Reward
    actions: NDArray[np.float64]
    speed: float
    dt: float
    horizon: int
    terminal: Literal["closing", "cost_to_go", "none"] = "closing"
    grid_points: int = 32
    samples: int = 2000
    lattice_km: float = 0.75
    lattice_deg: float = 1.0
    quantization: Literal["affine", "clvq"] = "affine"
    orbit_km: float = 1.0
    orbit_sigmas: float = 2.0
    floor_sigmas: float = 0.0
    approach_deg: float = 45.0
    cone_deg: float = 30.0
    cone_km: tuple[float, float] = (3.0, 20.0)
    target_motions: tuple[MotionModel, ...] = ()
    sigma_rad: float = float(np.deg2rad(0.5))
    mission: Mission | None = None
    goal_in_tree: bool = False

    def for_target(self, index: int) -> PlanningProblem:
        """The problem of target ``index`` (its own filter model); ``self`` with one."""
        if not self.target_motions or self.target_motions[index] is self.motion:
            return self
        return dataclasses.replace(self, motion=self.target_motions[index])

    @property
    def max_turn(self) -> float:
        """Largest course change of one step (rad)."""
        return float(np.max(np.abs(self.actions)))


def mission_prune(
    levels: list[Level],
    mean_path: NDArray[np.float64],
    problem: PlanningProblem,
    *,
    start_s: float,
    goal_reached: bool = False,
    standoff_km: float = 0.0,
    disc_km: float | None = None,
) -> list[Level]:
    """Mark infeasible the legs that lose the goal or break the stand-off.

    A leg is pruned when it comes within ``disc_km`` of the predicted estimate
    ``mean_path[t + 1]`` anywhere along it or, unless ``goal_reached``, when the goal
    is no longer reachable from its end (:func:`.mission.reachable`). Nodes whose
    every leg is pruned take the dead-end value, so the tree steers away from them.

    Decision: the tree keeps the disc the strategies' mask keeps at every decision
    (:func:`.mission.standoff_disc_radius`, the whole leg), so that it plans only
    what the mask will let it fly. With a smaller disc (the stand-off radius alone,
    tested at the leg's end) the tree planned orbits inside the mask's disc; the
    mask then found no clear leg and sent the observer away from the target (100
    paired runs of ``scenario4_goal`` with its goal 5 km from the target's end:
    objective median 1888 against greedy's 2038; with the mask's disc 2049 against
    2038, and 2065 against 2036 on the next 100 seeds).

    Decision (docs/design.rst, "Final waypoint"): :func:`plan` asks only for the
    stand-off by default and leaves the goal to the root's mask
    (:attr:`PlanningProblem.goal_in_tree`): with the goal in the tree, the closing
    terminal value, which credits an orbit the deadline does not leave, parked the
    leaves on the edge of the reachable set and the observer left the target early
    (100 paired runs of ``scenario4_goal``: objective median 505 against 607 at the
    root only, RMS final PCRLB 0.0472 against 0.0448 km).

    Parameters
    ----------
    levels : list of Level
    mean_path : ndarray, shape (H + 1, 2)
        Predicted estimate position at each level's step (km).
    problem : PlanningProblem
        With its ``mission``.
    start_s : float
        Mission time of the root (s).
    goal_reached : bool
        The goal was reached already (or is not to be tested): only the stand-off
        prunes.
    standoff_km : float
        The planners' stand-off from the estimate (:func:`.mission.standoff_radius`):
        the goal test's detour allowance.
    disc_km : float, optional
        Radius of the stand-off disc the legs keep out of (km); default
        ``standoff_km``.

    Returns
    -------
    list of Level
    """
    m = problem.mission
    if m is None:
        return levels
    test_goal = m.has_goal and not goal_reached
    disc = standoff_km if disc_km is None else disc_km
    if not test_goal and disc <= 0:
        return levels
    out = []
    for t, level in enumerate(levels[:-1]):
        nxt = levels[t + 1]
        children = level.children
        valid = children >= 0
        if not valid.any():
            out.append(level)
            continue
        ok = np.ones(nxt.size, dtype=bool)
        if test_goal:
            ok &= reachable(m, nxt.position, nxt.course, start_s + (t + 1) * problem.dt,
                            problem.speed, problem.dt, problem.max_turn,
                            standoff_detour_km(standoff_km))
        child = np.maximum(children, 0)
        edge_ok = ok[child]  # (P, A)
        if disc > 0:
            edge_ok &= segment_clear_of_disc(level.position[:, None, :], nxt.position[child],
                                             mean_path[t + 1], disc)
        if edge_ok[valid].all():
            out.append(level)
            continue
        pruned = np.where(valid & ~edge_ok, -1, children)
        out.append(Level(level.position, level.course, pruned))
    out.append(levels[-1])
    return out


def approach_cone(
    levels: list[Level], mean_path: NDArray[np.float64], problem: PlanningProblem
) -> list[Level]:
    """Mark infeasible the legs that head within ``cone_deg`` of the estimate.

    Decision: the closing terminal value makes pure pursuit the fastest way to
    its orbit, and pure pursuit leaves the range unobservable (the bearing does
    not change): a Gaussian filter then reaches close range with a range error of
    kilometres, turns overconfident and diverges when the bearing finally swings
    (measured on a 10-minute approach: one run in sixteen ended 3.5 km off, NEES
    9e4). Between ``cone_km[0]`` and ``cone_km[1]`` from the predicted estimate
    ``mean_path[t]`` no leg may head within ``cone_deg`` of it, which keeps a
    bearing rate of at least ``v sin(cone) / r``; farther out, where bearings
    barely constrain the range anyway, and at close range the planner is free.
    With the action spread wider than the cone, every node keeps a feasible leg.

    Parameters
    ----------
    levels : list of Level
    mean_path : ndarray, shape (H + 1, 2)
        Predicted estimate position at each level's step (km).
    problem : PlanningProblem

    Returns
    -------
    list of Level
        The same levels with ``children`` set to ``-1`` on the legs inside the cone.
    """
    if problem.cone_deg <= 0:
        return levels
    near, far = problem.cone_km
    half = np.deg2rad(problem.cone_deg)
    out = []
    for t, level in enumerate(levels[:-1]):
        rel = mean_path[t] - level.position  # (P, 2)
        r = np.hypot(rel[:, 0], rel[:, 1])
        inside = np.flatnonzero((r > near) & (r < far))
        if inside.size == 0:
            out.append(level)
            continue
        los = np.arctan2(rel[inside, 1], rel[inside, 0])
        course = level.course[inside, None] + problem.actions[None, :]
        blocked = np.abs(wrap_angle(course - los[:, None])) < half
        children = level.children.copy()
        children[inside] = np.where(blocked, -1, children[inside])
        out.append(Level(level.position, level.course, children))
    out.append(levels[-1])
    return out


def belief_problem(problem: PlanningProblem, cov: NDArray[np.float64]) -> PlanningProblem:
    """``problem`` with its close-range model widened to the belief's spread.

    With ``σ`` the belief's largest position standard deviation (km):

    * the closing orbit becomes ``max(orbit_km, orbit_sigmas σ)``;
    * the range floor of the stage information becomes
      ``max(reward.range_floor_km, floor_sigmas σ)``.

    Decision: the planner evaluates (19) on a few quantized cells of an uncertain
    belief. Taken at face value, ``1/r⁴`` at a cell point rewards flying through
    the uncertainty cloud — where the bearing turns fastest and a Gaussian filter
    diverges — and an orbit of ``orbit_km`` around a target known to ±10 km
    cannot be flown. Measured on the trap scenario with neither: one run in four
    ended 123 km off after flying straight into the cloud. Neither widening
    changes anything once the belief is tighter than the floor and orbit. With a
    mission stand-off the orbit is at least ``standoff + k σ``
    (:func:`.mission.standoff_radius` without the target's motion).
    """
    sigma = float(np.sqrt(max(np.linalg.eigvalsh(np.asarray(cov)[:2, :2])[-1], 0.0)))
    orbit = max(problem.orbit_km, problem.orbit_sigmas * sigma)
    if problem.mission is not None and problem.mission.standoff_km > 0:
        # An orbit inside the stand-off cannot be flown either.
        orbit = max(orbit, problem.mission.standoff_km
                    + problem.mission.standoff_sigmas * sigma)
    floor = max(problem.reward.range_floor_km, problem.floor_sigmas * sigma)
    reward = problem.reward.for_belief(np.asarray(cov)[:2, :2], floor)
    if orbit == problem.orbit_km and reward is problem.reward:
        return problem
    return dataclasses.replace(problem, orbit_km=orbit, reward=reward)


def _fused(reward: Reward) -> bool:
    """Whether the compiled kernels compute this reward (the built-in one exactly)."""
    return type(reward) is RewardModel


@dataclass(frozen=True)
class Plan:
    """A solved horizon: the tree, the chain and the state values.

    Only the values ``V_t (P_t, N)`` are kept (``A`` times less memory than
    ``Q_t``); the action values of the one node the observer is at are
    recomputed from them on demand (:meth:`q_row`), with the same kernel.

    Attributes
    ----------
    levels : list of Level, length H + 1
    quantization : Quantization
    values : list of ndarray, length H + 1
        ``V_t`` of shape ``(P_t, N)``; ``values[H]`` is the terminal reward.
    problem : PlanningProblem
        The problem solved (threats restricted to the horizon's reach).
    root_values : ndarray, shape (A,)
        ``Σ_i p_0(i) Q_0(root, a, i)``; ``-inf`` for infeasible actions.
    timings : dict
        Seconds spent in ``quantization``, ``tree`` (the tree, its approach cone and
        mission pruning), ``threat`` (the threat term), ``induction`` (the rest of the
        backward induction and the terminal value) and ``root`` (the root's action
        values); :func:`plan_targets` adds ``others`` (the other targets' terms).
    extra : list of ndarray, length H
        Several targets (:func:`plan_targets`): the node-level terms ``e_t (P_t, A)``
        added to every cell's stage reward (the other targets' expected information);
        ``[]`` with one target.
    primary : int
        Index of the target whose chain the plan solves (0 with one target).
    """

    levels: list[Level]
    quantization: Quantization
    values: list[NDArray[np.float64]]
    problem: PlanningProblem
    root_values: NDArray[np.float64]
    timings: dict[str, float] = field(default_factory=dict)
    extra: list[NDArray[np.float64]] = field(default_factory=list)
    primary: int = 0

    @property
    def horizon(self) -> int:
        return len(self.values) - 1

    def q_row(self, t: int, node: int) -> NDArray[np.float64]:
        """``Q_t(node, a, i)`` of one node, shape ``(A, N)``; ``-inf`` if infeasible."""
        level = self.levels[t]
        sub = Level(level.position[node : node + 1], level.course[node : node + 1],
                    level.children[node : node + 1])
        children = sub.children[0]
        info, threat = _leg_rewards(sub, self.quantization.grids[t], self.problem)
        if (children < 0).all():
            return np.full(info[0].shape, -np.inf)
        # Only this node's children: (A, N) @ (N, N), not the whole next level.
        V = self.values[t + 1][np.maximum(children, 0)]
        q = info[0] - threat[0][:, None] + V @ self.quantization.transitions[t].T
        if self.extra:
            q += self.extra[t][node][:, None]
        q[children < 0] = -np.inf
        return q

    def action_values(
        self, t: int, node: int, cell_weights: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """``Σ_i p(i) Q_t(node, a, i)`` for cell weights ``p (N,)``; -inf if infeasible."""
        return expected_action_values(self.q_row(t, node), cell_weights)


def expected_action_values(
    q: NDArray[np.float64], cell_weights: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``Σ_i p(i) Q(a, i)`` for ``q (A, N)``; infeasible rows (``-inf``) stay ``-inf``.

    The masking keeps ``0 × -inf`` (an empty cell of an infeasible action) from
    turning into NaN.
    """
    infeasible = np.isneginf(q[:, 0])
    values = np.where(infeasible[:, None], 0.0, q) @ cell_weights
    values[infeasible] = -np.inf
    return values


def _target_legs(grid: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions and velocities ``(N, 2)`` of grid points (zero velocity for 2-state grids)."""
    xy = grid[:, :2]
    vel = grid[:, 2:4] if grid.shape[1] >= 4 else np.zeros_like(xy)
    return xy, vel


def stage_rewards(
    levels: list[Level],
    grids: NDArray[np.float64],
    actions: NDArray[np.float64],
    reward: Reward,
    speed: float,
    dt: float,
) -> list[NDArray[np.float64]]:
    """Stage rewards ``c_t(n, a, i)`` (23) for every level, shape ``(P_t, A, N)``.

    Parameters
    ----------
    levels : list of Level, length H + 1
    grids : ndarray, shape (H + 1, N, n)
        Quantization grids ``Γ_t``.
    actions : ndarray, shape (A,)
    reward : Reward
    speed, dt : float
    """
    out = []
    for t, level in enumerate(levels[:-1]):
        xy, vel = _target_legs(grids[t])
        course = level.course[:, None] + actions[None, :]  # (P, A)
        r = reward.stage(
            level.position[:, None, None, :],
            course[:, :, None],
            speed,
            dt,
            xy[None, None, :, :],
            vel[None, None, :, :],
        )
        out.append(r.information - r.threat)
    return out


def terminal_values(
    level: Level,
    grid: NDArray[np.float64],
    problem: PlanningProblem,
    remaining_s: float,
    detour: DetourMap | None = None,
) -> NDArray[np.float64]:
    """``J_N(n, j)`` at the last level, shape ``(P_H, N)`` (module notes).

    Parameters
    ----------
    level : Level
        The horizon's last level (``P_H`` nodes).
    grid : ndarray, shape (N, n)
        ``Γ_H``.
    problem : PlanningProblem
        Its ``terminal``, ``reward``, ``speed``, ``orbit_km`` and ``approach_deg``.
    remaining_s : float
        Mission time left after the horizon (s).
    detour : DetourMap, optional
        For ``"closing"``: distances around keep-out discs to the target estimate;
        a node's detour (geodesic minus straight-line distance to the estimate) is
        added to its range to every cell. Straight-line ranges when omitted.
    """
    if problem.terminal == "none" or remaining_s <= 0:
        return np.zeros((level.size, grid.shape[0]))
    xy, _ = _target_legs(grid)
    if problem.terminal == "cost_to_go":
        if _fused(problem.reward):
            out = np.empty((level.size, grid.shape[0]))
            # Compiled twin of reward.terminal_reward (about 3 ms of numpy temporaries
            # over the 9k leaves of the paper's tree).
            cost_to_go_terminal(
                np.ascontiguousarray(level.position), np.ascontiguousarray(xy),
                problem.reward.information_coefficient * problem.speed * float(remaining_s),
                problem.reward.range_floor_km**2, out,
            )
            return out
        return problem.reward.cost_to_go(
            level.position[:, None, :], xy[None, :, :], problem.speed, remaining_s
        )
    excess = np.zeros(level.size)
    if detour is not None and detour.radii.size:
        # The detour varies slowly (Lipschitz ≤ 2): evaluated once per 0.25 km cell
        # of the nodes, not per node (a 4-step exact tree has 2401 leaves in ~300 cells).
        cell = np.rint(level.position / _DETOUR_CELL_KM).astype(np.int64)
        cell -= cell.min(axis=0)
        key = cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1]
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        at = np.rint(level.position[first] / _DETOUR_CELL_KM) * _DETOUR_CELL_KM
        ex = detour.distance(at) - np.hypot(*(detour.goal - at).T)
        excess = np.maximum(ex, 0.0)[inverse.ravel()]
    if not _fused(problem.reward):
        rel = xy[None, :, :] - level.position[:, None, :]
        distance = np.hypot(rel[..., 0], rel[..., 1]) + excess[:, None]
        return problem.reward.terminal(
            distance, problem.speed, remaining_s, problem.orbit_km, problem.approach_deg
        )
    out = np.empty((level.size, grid.shape[0]))
    # Compiled twin of reward.closing_terminal_reward on |cell - node| + excess.
    closing_terminal(
        np.ascontiguousarray(level.position), excess, np.ascontiguousarray(xy),
        problem.reward.information_coefficient, problem.speed, float(remaining_s),
        problem.orbit_km, np.deg2rad(problem.approach_deg), out,
    )
    return out


def backward_induction(
    levels: list[Level],
    rewards: list[NDArray[np.float64]],
    transitions: NDArray[np.float64],
    terminal: NDArray[np.float64],
) -> list[NDArray[np.float64]]:
    """Backward induction (30)–(32).

    Parameters
    ----------
    levels : list of Level, length H + 1
    rewards : list of ndarray, ``(P_t, A, N)``
    transitions : ndarray, shape (H, N, N)
        ``P^t_{ij}``; rows sum to 1.
    terminal : ndarray, shape (P_H, N)

    Returns
    -------
    list of ndarray, length H
        ``Q_t (P_t, A, N)``, ``-inf`` where the action is infeasible.
    """
    H = len(rewards)
    V = terminal
    q_values: list[NDArray[np.float64]] = [np.empty(0)] * H
    for t in range(H - 1, -1, -1):
        children = levels[t].children
        # E[V_{t+1}(child, j) | i] for every next node, then gathered per (n, a).
        expected = V @ transitions[t].T  # (P_{t+1}, N)
        if expected.shape[0] == 0:  # every leg of this level is infeasible
            expected = np.full((1, V.shape[1]), DEAD_END)
        Q = rewards[t] + expected[np.maximum(children, 0)]
        Q[children < 0] = -np.inf
        q_values[t] = Q
        V = Q.max(axis=1)
        V[~np.isfinite(V)] = DEAD_END
    return q_values


def _expected(V: NDArray[np.float64], transition: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Σ_j P_ij V(n', j)`` for every node ``n'`` of the next level, ``(P', N)``."""
    if V.shape[0] == 0:  # every leg of the level above is infeasible
        return np.full((1, V.shape[1]), DEAD_END)
    expected = np.empty((V.shape[0], transition.shape[0]))
    expected_values(np.ascontiguousarray(V), np.ascontiguousarray(transition), expected)
    return expected


def _leg_rewards(
    level: Level, grid: NDArray[np.float64], problem: PlanningProblem
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Information ``(P, A, N)`` and threat ``(P, A)`` terms of a level's legs (kernel)."""
    return _leg_information(level, grid, problem), _level_threat(level, problem)


def _leg_information(
    level: Level, grid: NDArray[np.float64], problem: PlanningProblem
) -> NDArray[np.float64]:
    """Information term ``(P, A, N)`` of a level's legs against the cells of ``grid``."""
    actions, reward = problem.actions, problem.reward
    xy, vel = _target_legs(grid)
    if not _fused(reward):
        course = level.course[:, None] + actions[None, :]
        r = reward.stage(
            level.position[:, None, None, :], course[:, :, None], problem.speed, problem.dt,
            xy[None, None, :, :], vel[None, None, :, :],
        )
        return np.broadcast_to(r.information, (level.size, actions.shape[0], grid.shape[0]))
    info = np.empty((level.size, actions.shape[0], grid.shape[0]))
    information_rewards(
        level.position, level.course, actions, np.ascontiguousarray(xy),
        np.ascontiguousarray(vel), problem.speed * problem.dt, problem.dt,
        reward.information_coefficient, reward.substeps, reward.range_floor_km**2, info,
    )
    return info


def _level_threat(level: Level, problem: PlanningProblem) -> NDArray[np.float64]:
    """Threat term ``(P, A)`` of every leg of a level (:func:`node_threat_cost`, which
    evaluates it only where a threat is within reach and writes exactly 0 elsewhere)."""
    course = level.course[:, None] + problem.actions[None, :]
    return node_threat_cost(problem.reward, level.position, course, problem.speed, problem.dt)


def solve(
    levels: list[Level],
    grids: NDArray[np.float64],
    transitions: NDArray[np.float64],
    terminal: NDArray[np.float64],
    problem: PlanningProblem,
    extra: list[NDArray[np.float64]] | None = None,
) -> tuple[list[NDArray[np.float64]], dict[str, float]]:
    """Backward induction with the stage rewards computed inside the compiled kernel.

    The same values as :func:`stage_rewards` followed by :func:`backward_induction`
    (to round-off), without ever storing the stage rewards or ``Q_t``. ``extra``
    (several targets, :func:`plan_targets`): node-level terms ``(P_t, A)`` added to
    every cell's stage reward; the kernel takes them as a negative threat term.

    Returns
    -------
    values : list of ndarray, length H + 1
        ``V_t (P_t, N)``, ``values[H] = terminal``.
    spent : dict
        Seconds spent on the threat term (``"threat"``), the rest being the kernel.
    """
    H = len(levels) - 1
    reward = problem.reward
    values: list[NDArray[np.float64]] = [np.empty(0)] * H + [terminal]
    if not _fused(reward):
        rewards = stage_rewards(levels, grids, problem.actions, reward, problem.speed, problem.dt)
        if extra:
            rewards = [r + e[:, :, None] for r, e in zip(rewards, extra, strict=True)]
        q = backward_induction(levels, rewards, transitions, terminal)
        for t in range(H):
            V = q[t].max(axis=1)
            V[~np.isfinite(V)] = DEAD_END
            values[t] = V
        return values, {"threat": 0.0}
    spent = 0.0
    for t in range(H - 1, -1, -1):
        level = levels[t]
        start = time.perf_counter()
        threat = _level_threat(level, problem)
        if extra:
            threat = threat - extra[t]
        spent += time.perf_counter() - start
        xy, vel = _target_legs(grids[t])
        V = np.empty((level.size, grids.shape[1]))
        fused_level(
            level.position, level.course, problem.actions, np.ascontiguousarray(xy),
            np.ascontiguousarray(vel), threat, level.children,
            _expected(values[t + 1], transitions[t]), problem.speed * problem.dt, problem.dt,
            reward.information_coefficient, reward.substeps, reward.range_floor_km**2, DEAD_END, V,
        )
        values[t] = V
    return values, {"threat": spent}


def _with_threats(problem: PlanningProblem, field: ThreatField) -> PlanningProblem:
    """``problem`` whose reward sees only ``field`` (the threats within the horizon's reach:
    the others change nothing and cost work)."""
    return dataclasses.replace(problem, reward=dataclasses.replace(problem.reward, threats=field))


def _mean_path(quant: Quantization) -> NDArray[np.float64]:
    """The estimate's predicted path ``(H + 1, 2)``: the cells' weighted mean per step."""
    return np.einsum("tn,tnd->td", quant.weights, quant.grids[:, :, :2])


def plan(
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
    course: float,
    problem: PlanningProblem,
    *,
    remaining_s: float,
    horizon: int | None = None,
    rng: np.random.Generator,
    start_s: float = 0.0,
    goal_reached: bool = False,
) -> Plan:
    """Quantize the belief, build the observer tree and solve the MDP.

    Parameters
    ----------
    mean : ndarray, shape (n,)
        Filter posterior mean at the decision (km, km/s).
    cov : ndarray, shape (n, n)
        Filter posterior covariance.
    observer_xy : ndarray, shape (2,)
    course : float
        Current course (rad).
    problem : PlanningProblem
    remaining_s : float
        Mission time left after this plan's horizon (s), for the cost-to-go.
    horizon : int, optional
        Steps of this plan (defaults to ``problem.horizon``; shorter near the end).
    rng : numpy.random.Generator
        Draws the quantization samples.
    start_s : float
        Mission time of the decision (s), for the final waypoint's deadline.
    goal_reached : bool
        Whether the observer has reached the final waypoint already.

    Returns
    -------
    Plan
    """
    H = problem.horizon if horizon is None else horizon
    mission = problem.mission
    standoff = disc = 0.0
    if mission is not None:
        velocity = state_velocity(mean)
        standoff = standoff_radius(mission, cov, velocity, problem.dt)
        disc = standoff_disc_radius(standoff, velocity, problem.dt)
    problem = belief_problem(problem, cov)
    detour = (
        detour_map(mean[:2], problem.reward.threats) if problem.terminal == "closing" else None
    )
    # Threats out of reach of this horizon change nothing; dropping them saves work.
    local = problem.reward.threats.nearby(observer_xy, H * problem.speed * problem.dt)
    problem = _with_threats(problem, local)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    quant = quantize_process(
        mean, cov, problem.motion, H, problem.grid_points, problem.samples,
        rng=rng, method=problem.quantization,
    )
    t1 = time.perf_counter()
    levels = build_tree(
        observer_xy, course, problem.actions, problem.speed, problem.dt, H,
        problem.reward.threats, lattice_km=problem.lattice_km, lattice_deg=problem.lattice_deg,
    )
    mean_path = _mean_path(quant)
    levels = approach_cone(levels, mean_path, problem)
    # The goal is kept at the root (the strategy's mask), not in the tree: the closing
    # terminal value credits an orbit the deadline does not leave, so a tree that must
    # keep the goal at every level parks its leaves on the edge of the set it can still
    # leave from, H legs ahead, and the observer leaves the target early
    # (docs/design.rst, "Final waypoint").
    levels = mission_prune(levels, mean_path, problem, start_s=start_s,
                           goal_reached=goal_reached or not problem.goal_in_tree,
                           standoff_km=standoff, disc_km=disc)
    t2 = time.perf_counter()
    term = terminal_values(levels[-1], quant.grids[-1], problem, remaining_s, detour)
    values, spent = solve(levels, quant.grids, quant.transitions, term, problem)
    t3 = time.perf_counter()
    result = Plan(levels, quant, values, problem, np.empty(0))
    root_values = expected_action_values(result.q_row(0, 0), quant.weights[0])
    t4 = time.perf_counter()
    timings.update(
        quantization=t1 - t0,
        tree=t2 - t1,
        threat=spent["threat"],
        induction=(t3 - t2) - spent["threat"],
        root=t4 - t3,
    )
    return dataclasses.replace(result, root_values=root_values, timings=timings)


# --------------------------------------------------------------------------- several targets


def target_coefficients(
    covs: list[NDArray[np.float64]] | tuple[NDArray[np.float64], ...],
    weights: NDArray[np.float64],
    criterion: str,
) -> tuple[int, NDArray[np.float64], float]:
    """The primary target, the targets' coefficients and the threat scale of a criterion.

    With ``u_t = w_t tr P_pos,t`` (km², the weighted position uncertainty) the primary
    is ``p = argmax_t u_t``, the least-known target. The combined stage value is
    ``Σ_t c_t info_t − s × threat`` with

    * ``"sum"``: ``c_t = w_t / w_p``, ``s = 1 / w_p`` (the weighted sum of (19) minus
      the threat cost, divided by ``w_p`` so that the primary's term is the plain
      reward; the argmax is unchanged);
    * ``"worst"``: ``c_t = u_t / u_p`` (1 for the primary, the others by their share of
      its uncertainty), ``s = 1``.

    Parameters
    ----------
    covs : sequence of ndarray, each (n_t, n_t)
        The targets' filter covariances.
    weights : ndarray, shape (T,)
    criterion : {"sum", "worst"}

    Returns
    -------
    primary : int
    coefficients : ndarray, shape (T,)
        ``c_primary = 1``.
    threat_scale : float
    """
    w = np.asarray(weights, dtype=float)
    u = w * np.array([float(c[0, 0] + c[1, 1]) for c in covs])
    p = int(np.argmax(u))
    if criterion == "sum":
        return p, w / w[p], 1.0 / float(w[p])
    if criterion == "worst":
        return p, u / u[p], 1.0
    raise ValueError(f"criterion must be 'sum' or 'worst', got {criterion!r}")


def plan_targets(
    targets: list[tuple[NDArray[np.float64], NDArray[np.float64]]]
    | tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...],
    weights: NDArray[np.float64],
    criterion: str,
    observer_xy: NDArray[np.float64],
    course: float,
    problem: PlanningProblem,
    *,
    remaining_s: float,
    horizon: int | None = None,
    rng: np.random.Generator,
    start_s: float = 0.0,
    goal_reached: bool = False,
) -> Plan:
    """:func:`plan` for several targets: backward induction over one target's chain.

    The joint chain of T targets with N cells each has N^T states. Instead the plan
    solves (30)-(32) over (observer node × cells of the *primary* target's chain,
    :func:`target_coefficients`) and adds every other target's expected stage
    information over its own marginal chain as a node-level term,
    ``e_t(n, a) = Σ_o c_o Σ_i p^o_t(i) info_o(n, a, i)``, and its expected terminal
    value ``Σ_o c_o Σ_j p^o_H(j) J_N,o(n, j)`` to the terminal value of every cell
    (docs/design.rst, "Several targets"). Under ``"worst"`` the terminal value is the
    primary's alone: the terminal value says where to head for the rest of the mission,
    and that is the least-known target; the others count by their share in the stage
    rewards only (adding their closing values drew the observer to a compromise point
    and left the far target worst: 0.18 km against 0.075 km worst-target final RMSE on
    the first 10 runs of ``three_targets``). Exact for the sum when the targets'
    information does not depend on each other's cells (it does not: each bearing
    depends on one target), except that the other targets' values are averaged over
    their marginals rather than conditioned (an open-loop expectation for them).

    Cost: T quantizations and T information evaluations over the tree per plan (the
    primary's inside the fused kernel), one induction; the approach cone holds for
    every target's predicted estimate, and so does a ``[mission]`` stand-off
    (:func:`mission_prune` once per target, on its own predicted estimate and
    stand-off radius). The others' closing values use straight-line distances (no
    detour map).

    Parameters
    ----------
    targets : sequence of (mean, cov)
        Every target's filter posterior.
    weights : ndarray, shape (T,)
    criterion : {"sum", "worst"}
    observer_xy, course, problem, remaining_s, horizon, rng, start_s, goal_reached
        As in :func:`plan`; ``problem.target_motions`` gives every target's model.

    Returns
    -------
    Plan
        Of the primary target (``primary``), with the others' terms in ``extra``.
    """
    H = problem.horizon if horizon is None else horizon
    primary, coef, threat_scale = target_coefficients([c for _, c in targets], weights,
                                                      criterion)
    mean, cov = targets[primary]
    base = problem.for_target(primary)
    prob = belief_problem(base, cov)
    detour = detour_map(mean[:2], prob.reward.threats) if prob.terminal == "closing" else None
    local = prob.reward.threats.nearby(observer_xy, H * prob.speed * prob.dt)
    prob = _with_threats(prob, local)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    quant = quantize_process(mean, cov, prob.motion, H, prob.grid_points, prob.samples,
                             rng=rng, method=prob.quantization)
    others = []
    paths = {primary: _mean_path(quant)}  # every target's predicted estimate, primary first
    for o, (m_o, c_o) in enumerate(targets):
        if o == primary:
            continue
        p_o = belief_problem(problem.for_target(o), c_o)
        p_o = _with_threats(p_o, local)
        q_o = quantize_process(m_o, c_o, p_o.motion, H, p_o.grid_points, p_o.samples,
                               rng=rng, method=p_o.quantization)
        others.append((float(coef[o]), p_o, q_o))
        paths[o] = _mean_path(q_o)
    t1 = time.perf_counter()
    levels = build_tree(
        observer_xy, course, prob.actions, prob.speed, prob.dt, H, local,
        lattice_km=prob.lattice_km, lattice_deg=prob.lattice_deg,
    )
    for path in paths.values():
        levels = approach_cone(levels, path, prob)
    if problem.mission is not None:
        # As plan(): the stand-off in the tree, now from every target; the goal
        # (tested once) only with goal_in_tree.
        for o, (m_o, c_o) in enumerate(targets):
            v_o = state_velocity(m_o)
            standoff = standoff_radius(problem.mission, c_o, v_o, problem.dt)
            levels = mission_prune(
                levels, paths[o], prob, start_s=start_s,
                goal_reached=goal_reached or not problem.goal_in_tree or o > 0,
                standoff_km=standoff, disc_km=standoff_disc_radius(standoff, v_o, problem.dt))
    t2 = time.perf_counter()
    extra = [np.zeros((level.size, prob.actions.shape[0])) for level in levels[:-1]]
    if threat_scale != 1.0:
        for t, level in enumerate(levels[:-1]):
            extra[t] -= (threat_scale - 1.0) * _level_threat(level, prob)
    term = terminal_values(levels[-1], quant.grids[-1], prob, remaining_s, detour)
    for c, p_o, q_o in others:
        for t, level in enumerate(levels[:-1]):
            extra[t] += c * (_leg_information(level, q_o.grids[t], p_o) @ q_o.weights[t])
        if criterion == "sum":  # "worst": the primary's terminal value alone (notes)
            term_o = terminal_values(levels[-1], q_o.grids[-1], p_o, remaining_s, None)
            term = term + c * (term_o @ q_o.weights[-1])[:, None]
    t3 = time.perf_counter()
    values, spent = solve(levels, quant.grids, quant.transitions, term, prob, extra)
    t4 = time.perf_counter()
    result = Plan(levels, quant, values, prob, np.empty(0), extra=extra, primary=primary)
    root_values = expected_action_values(result.q_row(0, 0), quant.weights[0])
    t5 = time.perf_counter()
    timings.update(
        quantization=t1 - t0,
        tree=t2 - t1,
        others=t3 - t2,
        threat=spent["threat"],
        induction=(t4 - t3) - spent["threat"],
        root=t5 - t4,
    )
    return dataclasses.replace(result, root_values=root_values, timings=timings)
