"""The planning limit: the best observer trajectory the kinematics allow, given the truth.

How far is a planner from the best it could do? This module answers with a
*reference* that no real strategy can be: it knows the true target path. Over
the scenario's actions it searches for the observer trajectory whose final
position PCRLB (Tichavský et al. 1998) is lowest, subject to

* every leg outside every keep-out radius (as for every strategy);
* with a ``[mission]`` goal, the goal reachable by the deadline from every
  step (the same test as every strategy's, :mod:`.mission`);
* every bearing taken at least ``floor_km`` from the target. Without a floor
  the bound is singular at ``r → 0`` and the search would only measure how
  close it dared to pass (metres, on a point target).

Search (a beam search over action sequences). The beam holds ``width``
partial trajectories with their *exact* bound covariance, propagated by the
Kalman-form recursion ``P⁻ = F P Fᵀ + Q``, ``P = P⁻ - P⁻h hᵀP⁻ / (σ² + hᵀP⁻h)``
along the true target states — equal to :func:`bearingsonly.bounds.pcrlb` on the
same path. Each step expands every member by every action, drops the children
that break a constraint, and keeps the ``width`` best by a *completion score*:
the child is flown to the end of the mission by a simple rollout and scored by
the final position bound it then reaches (a ranking, not the reported value;
the process noise of the remaining time is neglected in it). The rollout

* heads ``o`` degrees off the line of sight to the true target (``o`` in
  ``offsets_deg``, the best of them counts; on the side nearer the current
  course) while farther than three legs beyond the floor — a purely myopic
  ranking never closes range, the rollouts are what make the search approach;
* then takes, step by step, the allowed action whose bearing lowers the final
  position bound most (a Kalman step on the final-time information), which
  orbits or passes the target as tightly as the floor allows;
* never enters a keep-out radius nor breaks the floor (a boxed-in rollout
  collects nothing more).

Children that reach the same position and course (to 50 m and 0.5°) keep only
the best.

Monotone in width: the result of width ``W`` is the best of the beams of widths
``W, ⌊W/2⌋, ⌊W/4⌋, …, 1`` (twice the cost of one beam), so doubling the width
never gives a worse trajectory. The reported bound is the exact recursion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.observer import observer_step
from bearingsonly.models.target import MotionModel
from bearingsonly.planning.mission import (
    Mission,
    reachable,
    required_time_s,
    standoff_detour_km,
)
from bearingsonly.threats import ThreatField, leg_feasible
from bearingsonly.units import wrap_angle

__all__ = ["DEFAULT_WIDTH", "Limit", "planning_limit", "planning_limit_targets"]

#: Default beam width.
DEFAULT_WIDTH = 4

#: Rollouts switch from line-of-sight-offset pursuit to bound-greedy steps this many
#: legs beyond the floor.
_CLOSE_LEGS = 3.0


@dataclass(frozen=True)
class Limit:
    """The planning limit of one run (see module notes).

    Attributes
    ----------
    actions : ndarray of int, shape (K,)
        Action index flown at each decision.
    observer : ndarray, shape (K+1, 2)
        Observer positions (km).
    course : ndarray, shape (K+1,)
        Course flown on the leg ending at each step (rad); ``course[0]`` the initial one.
    pcrlb : ndarray, shape (K+1,)
        Position bound ``sqrt(tr [P_k]_pos)`` (km) along the trajectory.
    min_range_km : float
        Closest range at which a bearing was taken (km).
    width : int
        Beam width of the search.
    target_pcrlb : ndarray, shape (T, K+1), optional
        Several targets (:func:`planning_limit_targets`): every target's bound; ``pcrlb``
        is then the worst of them at each step and ``min_range_km`` the closest range
        to any target. ``None`` for one target.
    """

    actions: NDArray[np.int64]
    observer: NDArray[np.float64]
    course: NDArray[np.float64]
    pcrlb: NDArray[np.float64]
    min_range_km: float
    width: int
    target_pcrlb: NDArray[np.float64] | None = None

    @property
    def final_pcrlb_km(self) -> float:
        """The bound at the last step (km)."""
        return float(self.pcrlb[-1])


@njit(cache=True, nogil=True, inline="always")
def _pos_trace(J: NDArray[np.float64], n: int) -> float:
    """``tr [J⁻¹]_pos`` for a symmetric 2x2 or 4x4 information matrix (position first)."""
    if n == 2:
        a, b, d = J[0, 0], J[0, 1], J[1, 1]
        det = a * d - b * b
        return (a + d) / det if det > 0.0 else np.inf
    # Schur complement: [J⁻¹]_pos = (A - B D⁻¹ Bᵀ)⁻¹ with J = [[A, B], [Bᵀ, D]].
    d00, d01, d11 = J[2, 2], J[2, 3], J[3, 3]
    dd = d00 * d11 - d01 * d01
    if dd <= 0.0:
        return np.inf
    i00, i01, i11 = d11 / dd, -d01 / dd, d00 / dd
    s = np.empty((2, 2))
    for r in range(2):
        for c in range(2):
            b0r, b1r = J[r, 2], J[r, 3]
            b0c, b1c = J[c, 2], J[c, 3]
            s[r, c] = J[r, c] - (b0r * (i00 * b0c + i01 * b1c) + b1r * (i01 * b0c + i11 * b1c))
    det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
    return (s[0, 0] + s[1, 1]) / det if det > 0.0 else np.inf


@njit(cache=True, nogil=True, inline="always")
def _leg_clear(
    x: float, y: float, nux: float, nuy: float, step_km: float,
    cx: NDArray[np.float64], cy: NDArray[np.float64], kr: NDArray[np.float64],
    near: NDArray[np.int64], m: int,
) -> bool:
    """Whether the leg from ``(x, y)`` along unit ``(nux, nuy)`` misses the ``near`` discs."""
    for q in range(m):
        t = near[q]
        wx, wy = cx[t] - x, cy[t] - y
        s = (wx * nux + wy * nuy) / step_km
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        gx, gy = wx - s * step_km * nux, wy - s * step_km * nuy
        if gx * gx + gy * gy < kr[t] * kr[t]:
            return False
    return True


@njit(cache=True, nogil=True)
def _rollout_scores(
    px: NDArray[np.float64], py: NDArray[np.float64],
    hx: NDArray[np.float64], hy: NDArray[np.float64],
    J0: NDArray[np.float64], start: int, truth_xy: NDArray[np.float64], dt: float,
    step_km: float, act_cos: NDArray[np.float64], act_sin: NDArray[np.float64],
    off_cos: NDArray[np.float64], off_sin: NDArray[np.float64], floor2: float,
    switch_km: float, R: float, cx: NDArray[np.float64], cy: NDArray[np.float64],
    kr: NDArray[np.float64], out: NDArray[np.float64],
) -> None:
    """Completion scores ``out (C, V)``: ``tr [J_K⁻¹]_pos`` after each rollout.

    Child ``c`` is at ``(px, py)`` with unit heading ``(hx, hy)`` at step ``start``
    with final-time information ``J0[c] (n, n)``. Rollout ``v`` heads ``off[v]``
    off the line of sight while farther than ``switch_km`` from the target, then
    takes at every step the allowed action whose bearing lowers the final
    position bound most (module notes). ``R = σ²`` (rad²).
    """
    C, n = J0.shape[0], J0.shape[1]
    K = truth_xy.shape[0] - 1
    A = act_cos.shape[0]
    T = cx.shape[0]
    J = np.empty((n, n))
    g = np.zeros(n)
    Pg = np.zeros(n)
    best_Pg = np.zeros(n)
    near = np.empty(T, dtype=np.int64)
    inv_r = 1.0 / R
    for c in range(C):
        for v in range(off_cos.shape[0]):
            # Far phase: Σ g gᵀ with g = (g0, g1, τ g0, τ g1) as nine scalar sums.
            s00 = s01 = s11 = t00 = t01 = t11 = u00 = u01 = u11 = 0.0
            x, y, ux, uy = px[c], py[c], hx[c], hy[c]
            close = False
            P = np.empty((n, n))
            for k in range(start, K):
                lx = truth_xy[k, 0] - x
                ly = truth_xy[k, 1] - y
                r = np.sqrt(lx * lx + ly * ly)
                if not close and r < switch_km:
                    # Close phase from here: the covariance form, one Kalman step a bearing.
                    _assemble(J, J0[c], s00, s01, s11, t00, t01, t11, u00, u01, u11, inv_r)
                    P = np.linalg.inv(J)
                    close = True
                m = 0
                for t in range(T):
                    ex, ey = cx[t] - x, cy[t] - y
                    lim = kr[t] + step_km
                    if ex * ex + ey * ey < lim * lim:
                        near[m] = t
                        m += 1
                tx, ty = truth_xy[k + 1, 0], truth_xy[k + 1, 1]
                tau = -(K - (k + 1)) * dt  # x_k = F^-(K-k) x_K
                best, bx2, by2, bux, buy, bS = -np.inf, 0.0, 0.0, 0.0, 0.0, 1.0
                if not close:
                    # Desired heading off[v] off the line of sight, on the side nearer
                    # the current heading.
                    lx /= r
                    ly /= r
                    co, so = off_cos[v], off_sin[v]
                    ax, ay = co * lx - so * ly, so * lx + co * ly
                    bx, by = co * lx + so * ly, -so * lx + co * ly
                    if ax * ux + ay * uy >= bx * ux + by * uy:
                        dx, dy = ax, ay
                    else:
                        dx, dy = bx, by
                for a in range(A):
                    nux = act_cos[a] * ux - act_sin[a] * uy
                    nuy = act_sin[a] * ux + act_cos[a] * uy
                    if not close:
                        score = nux * dx + nuy * dy
                        if score <= best:
                            continue
                    ex2, ey2 = x + step_km * nux, y + step_km * nuy
                    rx, ry = tx - ex2, ty - ey2
                    r2 = rx * rx + ry * ry
                    if r2 < floor2:
                        continue
                    if not _leg_clear(x, y, nux, nuy, step_km, cx, cy, kr, near, m):
                        continue
                    S = R
                    if close:
                        g[0], g[1] = ry / r2, -rx / r2
                        if n == 4:
                            g[2], g[3] = tau * g[0], tau * g[1]
                        for i in range(n):
                            acc = 0.0
                            for j in range(n):
                                acc += P[i, j] * g[j]
                            Pg[i] = acc
                        for i in range(n):
                            S += g[i] * Pg[i]
                        score = (Pg[0] * Pg[0] + Pg[1] * Pg[1]) / S  # tr_pos decrease
                        if score <= best:
                            continue
                        for i in range(n):
                            best_Pg[i] = Pg[i]
                    best, bx2, by2, bux, buy, bS = score, ex2, ey2, nux, nuy, S
                if best == -np.inf:
                    break  # boxed in: no further information credited
                x, y, ux, uy = bx2, by2, bux, buy
                if close:
                    for i in range(n):
                        for j in range(n):
                            P[i, j] -= best_Pg[i] * best_Pg[j] / bS
                    continue
                rx, ry = tx - x, ty - y
                r2 = rx * rx + ry * ry
                g0, g1 = ry / r2, -rx / r2
                a00, a01, a11 = g0 * g0, g0 * g1, g1 * g1
                s00 += a00
                s01 += a01
                s11 += a11
                t00 += tau * a00
                t01 += tau * a01
                t11 += tau * a11
                u00 += tau * tau * a00
                u01 += tau * tau * a01
                u11 += tau * tau * a11
            if close:
                out[c, v] = P[0, 0] + P[1, 1]
            else:
                _assemble(J, J0[c], s00, s01, s11, t00, t01, t11, u00, u01, u11, inv_r)
                out[c, v] = _pos_trace(J, n)


@njit(cache=True, nogil=True, inline="always")
def _assemble(
    J: NDArray[np.float64], J0: NDArray[np.float64], s00: float, s01: float, s11: float,
    t00: float, t01: float, t11: float, u00: float, u01: float, u11: float, inv_r: float,
) -> None:
    """``J = J0 + (1/σ²) Σ g gᵀ`` from the far phase's scalar sums (module notes)."""
    n = J0.shape[0]
    for i in range(n):
        for j in range(n):
            J[i, j] = J0[i, j]
    J[0, 0] += s00 * inv_r
    J[0, 1] += s01 * inv_r
    J[1, 0] += s01 * inv_r
    J[1, 1] += s11 * inv_r
    if n == 4:
        ts = (t00, t01, t11)
        us = (u00, u01, u11)
        for i in range(2):
            for j in range(2):
                J[i, 2 + j] += ts[i + j] * inv_r
                J[2 + i, j] += ts[i + j] * inv_r
                J[2 + i, 2 + j] += us[i + j] * inv_r


def _bearing_step(
    P: NDArray[np.float64], h: NDArray[np.float64], motion: MotionModel, sensor: BearingSensor
) -> NDArray[np.float64]:
    """One step of the bound in Kalman form, ``(C, n, n)`` from ``P (C, n, n)``, ``h (C, n)``.

    ``P⁻ = F P Fᵀ + Q``, ``P = P⁻ - P⁻h hᵀP⁻ / (σ² + hᵀP⁻h)``, symmetrised.
    """
    F, Q = motion.F, motion.Q
    Pp = F @ P @ F.T + Q
    Ph = np.einsum("cij,cj->ci", Pp, h)
    S = sensor.R + np.einsum("ci,ci->c", h, Ph)
    Pn = Pp - Ph[:, :, None] * Ph[:, None, :] / S[:, None, None]
    return 0.5 * (Pn + np.swapaxes(Pn, 1, 2))


def _to_final(P: NDArray[np.float64], Fi: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Information at the final step, ``Fiᵀ P⁻¹ Fi`` with ``Fi = F^-m`` (no process noise)."""
    J = np.linalg.inv(P)
    return J if Fi is None else Fi.T @ J @ Fi


def _keep_distinct(
    offset: NDArray[np.float64], course: NDArray[np.float64], score: NDArray[np.float64],
    width: int,
) -> NDArray[np.intp]:
    """Indices of the ``width`` best-scored children, one per (position, course) cell.

    Duplicates would waste the beam. The cell is 50 m and 0.5°; ``offset (C, 2)`` is
    the child's position relative to the start (one int64 key: within ±50 000 km).
    The result is in increasing order of ``score``.
    """
    order = np.argsort(score, kind="stable")
    e = offset[order]
    ix = np.rint(e[:, 0] / 0.05).astype(np.int64) + (1 << 20)
    iy = np.rint(e[:, 1] / 0.05).astype(np.int64) + (1 << 20)
    ic = np.rint(np.mod(np.rad2deg(course[order]), 360.0) / 0.5).astype(np.int64)
    _, first = np.unique((ic << 42) | (ix << 21) | iy, return_index=True)
    keep = order[np.sort(first)][:width]
    return keep[np.argsort(score[keep], kind="stable")]


def _backtrack(
    chosen: NDArray[np.int64], parents: NDArray[np.int64], member: int
) -> NDArray[np.int64]:
    """The action sequence ``(K,)`` that led to beam ``member`` at the last step."""
    K = chosen.shape[0]
    seq = np.empty(K, dtype=np.int64)
    for k in range(K - 1, -1, -1):
        seq[k] = chosen[k, member]
        member = int(parents[k, member])
    return seq


def _goal_start(
    mission: Mission | None, actions: NDArray[np.float64], floor_km: float,
    observer_xy: NDArray[np.float64],
) -> tuple[bool, float, float, NDArray[np.bool_]]:
    """A beam's goal constants: whether there is a goal, the largest turn (rad), the
    detour (km) the reachability test adds, and the root's reached flag ``(1,)``.

    With a stand-off, the way to the goal may have to go around the floor's disc.
    """
    goal = mission is not None and mission.has_goal
    extra = standoff_detour_km(floor_km) if goal and mission.standoff_km > 0 else 0.0  # type: ignore[union-attr]
    reached = np.array([goal and bool(mission.arrived(observer_xy))])  # type: ignore[union-attr]
    return goal, float(np.max(np.abs(actions))), extra, reached


def _best_final(
    final: NDArray[np.float64], reached: NDArray[np.bool_], goal: bool
) -> tuple[int, float]:
    """The best final member and its value: among the members that reached the goal when
    any did (one that missed loses); ``inf`` when the best missed it."""
    ranked = np.where(reached, final, np.inf) if goal and reached.any() else final
    best = int(np.argmin(ranked))
    return best, np.inf if goal and not bool(reached[best]) else float(final[best])


def _admit(
    start: NDArray[np.float64],
    ends: NDArray[np.float64],
    new_crs: NDArray[np.float64],
    floor_ok: NDArray[np.bool_],
    field: ThreatField,
    reached: NDArray[np.bool_],
    k: int,
    speed: float,
    dt: float,
    max_turn: float,
    mission: Mission | None,
    extra: float,
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The children a beam step keeps, and whether each child has reached the goal.

    ``start, ends (C, 2)``, ``new_crs (C,)``: every child's leg (``C = B A``, parent
    ``c // A``); ``floor_ok (C,)``: its bearing keeps the floor; ``reached (B,)``: the
    parents' goal flags. A child is kept when its leg misses every keep-out radius,
    keeps the floor and (with a goal) keeps the goal reachable by the deadline
    (:func:`.mission.reachable`, ``extra`` km of detour) or has reached it.
    """
    A = ends.shape[0] // reached.shape[0]
    goal = mission is not None and mission.has_goal
    clear = leg_feasible(start, ends, field) if field.n_threats else np.ones(ends.shape[0], bool)
    child_reached = np.repeat(reached, A)
    reach = np.ones(ends.shape[0], dtype=bool)
    if goal:
        assert mission is not None
        child_reached = child_reached | mission.arrived(ends)
        reach = child_reached | reachable(mission, ends, new_crs, (k + 1) * dt, speed, dt,
                                          max_turn, extra)
    idx = np.flatnonzero(clear & reach & floor_ok)
    if idx.size == 0:
        # Every child breaks a constraint. Home to the goal (the child of least
        # required time, as every strategy does) among those that keep the floor,
        # then among the clear ones; without a goal relax the floor; boxed in
        # (every leg enters a radius), take the child ending farthest from the
        # nearest threat, as every strategy's escape does.
        if goal:
            assert mission is not None
            need = required_time_s(mission, ends, new_crs, speed, dt, max_turn, extra)
            for ok in (clear & floor_ok, clear):
                if ok.any():
                    idx = np.array([int(np.argmin(np.where(ok, need, np.inf)))])
                    break
        if idx.size == 0:
            idx = np.flatnonzero(clear)
        if idx.size == 0:
            d = np.hypot(*(ends[:, None, :] - field.centres[None]).transpose(2, 0, 1))
            idx = np.array([int(np.argmax(d.min(axis=1)))])
    return idx, child_reached


def _beam(
    truth: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
    course: float,
    P0: NDArray[np.float64],
    motion: MotionModel,
    sensor: BearingSensor,
    actions: NDArray[np.float64],
    speed: float,
    dt: float,
    field: ThreatField,
    floor_km: float,
    width: int,
    offsets_deg: tuple[float, ...],
    mission: Mission | None = None,
) -> tuple[NDArray[np.int64], float]:
    """One beam search; the action sequence and final ``tr [P_K]_pos`` of its best member."""
    K = truth.shape[0] - 1
    n = motion.ndim
    F = motion.F
    A = actions.shape[0]
    step_km = speed * dt
    floor2 = floor_km * floor_km
    pos = np.asarray(observer_xy, dtype=float).reshape(1, 2)
    crs = np.array([float(course)])
    P = np.asarray(P0, dtype=float)[None]
    parents = np.zeros((K, width), dtype=np.int64)
    chosen = np.zeros((K, width), dtype=np.int64)
    cx = np.ascontiguousarray(field.centres[:, 0])
    cy = np.ascontiguousarray(field.centres[:, 1])
    kr = np.ascontiguousarray(field.keepout, dtype=float)
    off = np.deg2rad(np.asarray(offsets_deg, dtype=float))
    act_cos, act_sin = np.cos(actions), np.sin(actions)
    Finv = np.linalg.inv(F)
    switch_km = floor_km + _CLOSE_LEGS * step_km
    goal, max_turn, extra, reached = _goal_start(mission, actions, floor_km, pos[0])
    for k in range(K):
        new_crs = wrap_angle(crs[:, None] + actions[None, :]).ravel()  # (B*A,)
        start = np.repeat(pos, A, axis=0)
        ends = observer_step(start, new_crs, speed, dt)
        rel = truth[k + 1, :2] - ends
        r2 = rel[:, 0] ** 2 + rel[:, 1] ** 2
        idx, child_reached = _admit(start, ends, new_crs, r2 >= floor2, field, reached, k,
                                    speed, dt, max_turn, mission, extra)
        parent, act = idx // A, idx % A
        # Exact Kalman-form bound update with the bearing at step k+1.
        x = np.broadcast_to(truth[k + 1], (idx.size, n))
        Pn = _bearing_step(P[parent], sensor.jacobian(x, ends[idx]), motion, sensor)
        if k + 1 < K:
            Fi = None if n == 2 else np.linalg.matrix_power(Finv, K - k - 1)
            J0 = np.ascontiguousarray(_to_final(Pn, Fi))
            scores = np.empty((idx.size, off.size))
            _rollout_scores(
                np.ascontiguousarray(ends[idx, 0]), np.ascontiguousarray(ends[idx, 1]),
                np.cos(new_crs[idx]), np.sin(new_crs[idx]), J0, k + 1,
                np.ascontiguousarray(truth[:, :2]), dt, step_km, act_cos, act_sin,
                np.cos(off), np.sin(off), floor2, switch_km, sensor.R, cx, cy, kr, scores,
            )
            score = scores.min(axis=1)
        else:
            score = Pn[:, 0, 0] + Pn[:, 1, 1]
        keep = _keep_distinct(ends[idx] - observer_xy, new_crs[idx], score, width)
        parents[k, : keep.size] = parent[keep]
        chosen[k, : keep.size] = act[keep]
        pos, crs, P = ends[idx[keep]], new_crs[idx[keep]], Pn[keep]
        reached = child_reached[idx[keep]]
    best, value = _best_final(P[:, 0, 0] + P[:, 1, 1], reached, goal)
    return _backtrack(chosen, parents, best), value


def planning_limit(
    truth: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
    course: float,
    P0: NDArray[np.float64],
    motion: MotionModel,
    sensor: BearingSensor,
    actions: NDArray[np.float64],
    speed: float,
    dt: float,
    threats: ThreatField,
    *,
    floor_km: float = 1.0,
    width: int = DEFAULT_WIDTH,
    offsets_deg: tuple[float, ...] = (15.0, 30.0, 45.0),
    mission: Mission | None = None,
) -> Limit:
    """Search the observer trajectory of lowest final position PCRLB (module notes).

    Parameters
    ----------
    truth : ndarray, shape (K+1, m)
        True target states at steps ``0..K`` (km, km/s; the first ``motion.ndim``
        entries are used).
    observer_xy : ndarray, shape (2,)
        Observer start (km).
    course : float
        Initial course (rad, (27)).
    P0 : ndarray, shape (n, n)
        Prior covariance of the bound (the run's filter prior).
    motion : MotionModel
        The true target model (its F and Q enter the bound).
    sensor : BearingSensor
    actions : ndarray, shape (A,)
        Course changes (rad).
    speed, dt : float
        Observer speed (km/s) and step (s).
    threats : ThreatField
        Keep-out radii constrain every leg.
    floor_km : float
        Minimum range of every bearing (km, > 0).
    width : int
        Beam width (≥ 1).
    offsets_deg : tuple of float
        Line-of-sight offsets of the ranking rollouts (degrees; 0 = straight at
        the target, 90 = perpendicular).
    mission : Mission, optional
        A final waypoint: every member keeps it reachable
        (:func:`bearingsonly.planning.mission.reachable`, on the true observer
        path) or homes to it, and a member that reached it beats one that did not.
        Its stand-off is ``floor_km`` (the caller's).

    Returns
    -------
    Limit
    """
    if not floor_km > 0:
        raise ValueError(f"floor_km must be > 0, got {floor_km}")
    if int(width) != width or width < 1:
        raise ValueError(f"width must be an integer >= 1, got {width}")
    n = motion.ndim
    truth = np.asarray(truth, dtype=float)[:, :n]
    field = threats.keepouts()
    actions = np.asarray(actions, dtype=float)
    best_seq, best_val = None, np.inf
    w = int(width)
    while w >= 1:
        # A beam whose best member missed the goal scores inf: any that arrived wins.
        seq, val = _beam(truth, observer_xy, course, P0, motion, sensor, actions, speed, dt,
                         field, floor_km, w, offsets_deg, mission)
        if val < best_val or best_seq is None:
            best_seq, best_val = seq, val
        w //= 2
    assert best_seq is not None
    return _replay(best_seq, truth, observer_xy, course, P0, motion, sensor, actions,
                   speed, dt, int(width))


def _replay(
    seq: NDArray[np.int64],
    truth: NDArray[np.float64],
    observer_xy: NDArray[np.float64],
    course: float,
    P0: NDArray[np.float64],
    motion: MotionModel,
    sensor: BearingSensor,
    actions: NDArray[np.float64],
    speed: float,
    dt: float,
    width: int,
) -> Limit:
    """Fly ``seq`` and evaluate its exact bound (Kalman form)."""
    K = seq.shape[0]
    obs = np.empty((K + 1, 2))
    crs = np.empty(K + 1)
    obs[0], crs[0] = observer_xy, course
    bound = np.empty(K + 1)
    P = np.asarray(P0, dtype=float)
    bound[0] = np.sqrt(P[0, 0] + P[1, 1])
    ranges = np.empty(K)
    for k in range(K):
        crs[k + 1] = wrap_angle(crs[k] + actions[seq[k]])
        obs[k + 1] = observer_step(obs[k], crs[k + 1], speed, dt)
        P = _bearing_step(P[None], sensor.jacobian(truth[k + 1], obs[k + 1])[None], motion,
                          sensor)[0]
        bound[k + 1] = np.sqrt(P[0, 0] + P[1, 1])
        ranges[k] = np.hypot(*(truth[k + 1, :2] - obs[k + 1]))
    return Limit(seq, obs, crs, bound, float(ranges.min()) if K else np.inf, width)


# --------------------------------------------------------------------------- several targets


def _criterion(traces: NDArray[np.float64], weights: NDArray[np.float64], mode: str
               ) -> NDArray[np.float64]:
    """Multi-target value of final traces ``(C, T)``: ``Σ w tr`` ("sum") or ``max w tr``."""
    weighted = traces * weights[None, :]
    return weighted.sum(axis=1) if mode == "sum" else weighted.max(axis=1)


def _beam_targets(
    truths: list[NDArray[np.float64]],
    observer_xy: NDArray[np.float64],
    course: float,
    P0s: list[NDArray[np.float64]],
    motions: list[MotionModel],
    sensor: BearingSensor,
    actions: NDArray[np.float64],
    speed: float,
    dt: float,
    field: ThreatField,
    floor_km: float,
    width: int,
    offsets_deg: tuple[float, ...],
    weights: NDArray[np.float64],
    mode: str,
    mission: Mission | None = None,
) -> tuple[NDArray[np.int64], float]:
    """:func:`_beam` for several targets: each member carries one bound per target.

    A child is ranked by the criterion (:func:`_criterion`) of the targets' completion
    scores, each the single-target rollout score from the child (an optimistic value
    per target: its rollout serves that target alone); the floor holds for every
    target, and a ``mission`` goal as in :func:`_beam`. The best final member is
    chosen by the exact criterion.
    """
    T = len(truths)
    K = truths[0].shape[0] - 1
    A = actions.shape[0]
    step_km = speed * dt
    floor2 = floor_km * floor_km
    pos = np.asarray(observer_xy, dtype=float).reshape(1, 2)
    crs = np.array([float(course)])
    Ps = [np.asarray(P, dtype=float)[None] for P in P0s]
    parents = np.zeros((K, width), dtype=np.int64)
    chosen = np.zeros((K, width), dtype=np.int64)
    cx = np.ascontiguousarray(field.centres[:, 0])
    cy = np.ascontiguousarray(field.centres[:, 1])
    kr = np.ascontiguousarray(field.keepout, dtype=float)
    off = np.deg2rad(np.asarray(offsets_deg, dtype=float))
    act_cos, act_sin = np.cos(actions), np.sin(actions)
    Finvs = [np.linalg.inv(m.F) for m in motions]
    switch_km = floor_km + _CLOSE_LEGS * step_km
    goal, max_turn, extra, reached = _goal_start(mission, actions, floor_km, pos[0])
    final = np.zeros(1)
    for k in range(K):
        new_crs = wrap_angle(crs[:, None] + actions[None, :]).ravel()  # (B*A,)
        start = np.repeat(pos, A, axis=0)
        ends = observer_step(start, new_crs, speed, dt)
        far = np.ones(ends.shape[0], dtype=bool)
        for truth in truths:
            rel = truth[k + 1, :2] - ends
            far &= rel[:, 0] ** 2 + rel[:, 1] ** 2 >= floor2
        idx, child_reached = _admit(start, ends, new_crs, far, field, reached, k, speed, dt,
                                    max_turn, mission, extra)
        parent, act = idx // A, idx % A
        Pns = []
        scores = np.empty((idx.size, T))
        for t in range(T):
            n = motions[t].ndim
            x = np.broadcast_to(truths[t][k + 1], (idx.size, n))
            Pn = _bearing_step(Ps[t][parent], sensor.jacobian(x, ends[idx]), motions[t], sensor)
            Pns.append(Pn)
            if k + 1 < K:
                Fi = None if n == 2 else np.linalg.matrix_power(Finvs[t], K - k - 1)
                J0 = np.ascontiguousarray(_to_final(Pn, Fi))
                per = np.empty((idx.size, off.size))
                _rollout_scores(
                    np.ascontiguousarray(ends[idx, 0]), np.ascontiguousarray(ends[idx, 1]),
                    np.cos(new_crs[idx]), np.sin(new_crs[idx]), J0, k + 1,
                    np.ascontiguousarray(truths[t][:, :2]), dt, step_km, act_cos, act_sin,
                    np.cos(off), np.sin(off), floor2, switch_km, sensor.R, cx, cy, kr, per,
                )
                scores[:, t] = per.min(axis=1)
            else:
                scores[:, t] = Pn[:, 0, 0] + Pn[:, 1, 1]
        score = _criterion(scores, weights, mode)
        keep = _keep_distinct(ends[idx] - observer_xy, new_crs[idx], score, width)
        parents[k, : keep.size] = parent[keep]
        chosen[k, : keep.size] = act[keep]
        pos, crs = ends[idx[keep]], new_crs[idx[keep]]
        Ps = [Pn[keep] for Pn in Pns]
        reached = child_reached[idx[keep]]
        if k + 1 == K:
            final = _criterion(np.stack([P[:, 0, 0] + P[:, 1, 1] for P in Ps], axis=1),
                               weights, mode)
    best, value = _best_final(final, reached, goal)
    return _backtrack(chosen, parents, best), value


def planning_limit_targets(
    truths: list[NDArray[np.float64]],
    observer_xy: NDArray[np.float64],
    course: float,
    P0s: list[NDArray[np.float64]],
    motions: list[MotionModel],
    sensor: BearingSensor,
    actions: NDArray[np.float64],
    speed: float,
    dt: float,
    threats: ThreatField,
    *,
    weights: NDArray[np.float64] | None = None,
    criterion: str = "worst",
    floor_km: float = 1.0,
    width: int = DEFAULT_WIDTH,
    offsets_deg: tuple[float, ...] = (15.0, 30.0, 45.0),
    mission: Mission | None = None,
) -> Limit:
    """The planning limit of several targets seen from one observer.

    The search of :func:`planning_limit` (beam, rollouts, monotone in width) with one
    bound per target, minimising at the final step ``max_t w_t tr [P_t,K]_pos``
    (``criterion = "worst"``: the least-known target's bound) or
    ``Σ_t w_t tr [P_t,K]_pos`` (``"sum"``). Every bearing keeps ``floor_km`` from every
    target.

    Parameters
    ----------
    truths : list of ndarray, each shape (K+1, m)
        Every target's true states.
    P0s : list of ndarray, each (n_t, n_t)
        Every target's prior.
    motions : list of MotionModel
        Every target's true model.
    weights : ndarray, shape (T,), optional
        Target weights (default 1).
    criterion : {"worst", "sum"}
    observer_xy, course, sensor, actions, speed, dt, threats, floor_km, width, offsets_deg
        As in :func:`planning_limit`.
    mission : Mission, optional
        As in :func:`planning_limit`: the goal reachable by its deadline from every
        step (``floor_km`` is the stand-off where the mission has one).

    Returns
    -------
    Limit
        With ``target_pcrlb (T, K+1)``; ``pcrlb`` the worst target's bound per step.
    """
    if not floor_km > 0:
        raise ValueError(f"floor_km must be > 0, got {floor_km}")
    if int(width) != width or width < 1:
        raise ValueError(f"width must be an integer >= 1, got {width}")
    if criterion not in ("worst", "sum"):
        raise ValueError(f"criterion must be 'worst' or 'sum', got {criterion!r}")
    T = len(truths)
    w_t = np.ones(T) if weights is None else np.asarray(weights, dtype=float)
    truths = [np.asarray(x, dtype=float)[:, : m.ndim] for x, m in zip(truths, motions,
                                                                       strict=True)]
    field = threats.keepouts()
    actions = np.asarray(actions, dtype=float)
    best_seq, best_val = None, np.inf
    w = int(width)
    while w >= 1:
        # As planning_limit: a beam whose best member missed the goal scores inf.
        seq, val = _beam_targets(truths, observer_xy, course, P0s, motions, sensor, actions,
                                 speed, dt, field, floor_km, w, offsets_deg, w_t, criterion,
                                 mission)
        if val < best_val or best_seq is None:
            best_seq, best_val = seq, val
        w //= 2
    assert best_seq is not None
    each = [_replay(best_seq, x, observer_xy, course, P0, m, sensor, actions, speed, dt,
                    int(width)) for x, P0, m in zip(truths, P0s, motions, strict=True)]
    bounds = np.stack([lim.pcrlb for lim in each])
    first = each[0]
    return Limit(first.actions, first.observer, first.course, bounds.max(axis=0),
                 min(lim.min_range_km for lim in each), int(width), target_pcrlb=bounds)
