"""The tree of observer nodes over a planning horizon, with optional lattice merging.

A node is an observer (position, course) at a step of the horizon. Each of the
``A`` actions (course changes) leads to a child one step of (27) later. The full
tree has ``A^H`` leaves (7¹² for the paper's T = 120 s), so nodes whose position
falls in the same ``lattice_km`` cell and whose course falls in the same
``lattice_deg`` bin are merged into one node (docs/design.rst, "Planning horizon
and node merging"); the lattice is anchored at the root and aligned with its
course, so a plan does not change when the whole scene is shifted or rotated.
The representative of a merged node is the first child that reached it (a
deterministic choice); a leg whose child's representative lies inside a keep-out
radius is infeasible, like one that enters it. With
``lattice_km = 0`` nothing merges and the tree is exact.

Courses are an exact lattice already when the action set is evenly spread
(course = initial course + multiples of the action spacing), so merging only ever
moves positions: by up to a cell diagonal at each merge (the representative is
anywhere in its cell), and the moves add up along a path.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bearingsonly.models.observer import observer_step
from bearingsonly.threats import ThreatField, leg_feasible
from bearingsonly.units import wrap_angle

__all__ = ["Level", "build_tree"]


@dataclass(frozen=True)
class Level:
    """Nodes of one step of the horizon.

    Attributes
    ----------
    position : ndarray, shape (P, 2)
        Node positions (km).
    course : ndarray, shape (P,)
        Course held on the leg that reached the node (rad).
    children : ndarray of int, shape (P, A)
        Index of each action's child in the next level, ``-1`` where the leg is
        infeasible (it enters a keep-out radius). Empty ``(P, 0)`` at the last level.
    """

    position: NDArray[np.float64]
    course: NDArray[np.float64]
    children: NDArray[np.int64]

    @property
    def size(self) -> int:
        return int(self.course.shape[0])


def _merge_keys(
    position: NDArray[np.float64],
    course: NDArray[np.float64],
    lattice_km: float,
    lattice_deg: float,
) -> NDArray[np.int64]:
    ix = np.rint(position[:, 0] / lattice_km).astype(np.int64)
    iy = np.rint(position[:, 1] / lattice_km).astype(np.int64)
    nc = max(1, round(360.0 / lattice_deg))
    ic = np.rint(np.mod(np.rad2deg(course), 360.0) / lattice_deg).astype(np.int64) % nc
    ix -= ix.min()
    iy -= iy.min()
    ny = int(iy.max()) + 1
    return (ix * ny + iy) * nc + ic


def build_tree(
    observer_xy: NDArray[np.float64],
    course: float,
    actions: NDArray[np.float64],
    speed: float,
    dt: float,
    horizon: int,
    threats: ThreatField,
    *,
    lattice_km: float = 0.0,
    lattice_deg: float = 1.0,
) -> list[Level]:
    """Expand the observer tree ``horizon`` steps from ``(observer_xy, course)``.

    The tree's shape does not depend on where it starts nor on the initial
    course: it is built once per (actions, speed, dt, horizon, lattice) at the
    origin with course 0 — the merging lattice is anchored at the root and
    aligned with its course — and cached; a call rotates it by ``course``,
    shifts it to ``observer_xy`` and marks the legs that enter a keep-out radius
    infeasible (children ``-1``).
    Nodes reachable only through infeasible legs stay in the tree, unreachable.

    Parameters
    ----------
    observer_xy : ndarray, shape (2,)
        Observer position at the decision (km).
    course : float
        Current course (rad, counter-clockwise from +x).
    actions : ndarray, shape (A,)
        Course changes (rad).
    speed, dt : float
        Observer speed (km/s) and step (s).
    horizon : int
        Number of steps H (≥ 1).
    threats : ThreatField
        Keep-out radii make legs infeasible (children ``-1``).
    lattice_km, lattice_deg : float
        Merge cell size; ``lattice_km = 0`` keeps the exact tree.

    Returns
    -------
    list of Level, length H + 1
        ``levels[0]`` is the root alone.
    """
    root = np.asarray(observer_xy, dtype=float).reshape(2)
    free = _free_tree(
        tuple(float(a) for a in actions), float(speed), float(dt), int(horizon),
        float(lattice_km), float(lattice_deg),
    )
    c, s = np.cos(course), np.sin(course)
    rotation = np.array([[c, -s], [s, c]])
    # Only keep-out radii within reach of the horizon can make a leg infeasible.
    near = threats.nearby(root, horizon * speed * dt).keepouts()
    positions = [level.position @ rotation.T + root for level in free]
    levels = []
    for t, level in enumerate(free):
        pos = positions[t]
        crs = wrap_angle(level.course + course)
        children = level.children
        if near.n_threats and children.size:
            # A leg can only enter a radius whose circle its start is within one leg
            # of (a merged child's representative: one leg and a cell diagonal); the
            # exact tests run on those nodes only.
            reach = speed * dt + (np.sqrt(2.0) * lattice_km if lattice_km > 0 else 0.0)
            d2 = ((pos[:, None, :] - near.centres[None, :, :]) ** 2).sum(axis=-1)
            close = np.flatnonzero(np.any(d2 < (near.keepout + reach) ** 2, axis=1))
            if close.size:
                ends = observer_step(
                    pos[close, None, :], crs[close, None] + np.asarray(actions)[None, :],
                    speed, dt,
                )
                clear = leg_feasible(pos[close, None, :], ends, near)
                if lattice_km > 0:
                    # A merged child flies on from its representative, which can lie
                    # up to a cell diagonal from this leg's end, inside a disc the leg
                    # itself misses: every leg out of it would be infeasible, a dead
                    # end reached by a feasible leg. Such a child is not reachable.
                    rep = positions[t + 1][children[close]]
                    gap2 = ((rep[..., None, :] - near.centres) ** 2).sum(axis=-1)
                    clear &= ~np.any(gap2 < near.keepout**2, axis=-1)
                children = children.copy()
                children[close] = np.where(clear, children[close], -1)
        levels.append(Level(pos, crs, children))
    return levels


@functools.lru_cache(maxsize=16)
def _free_tree(
    actions: tuple[float, ...],
    speed: float,
    dt: float,
    horizon: int,
    lattice_km: float,
    lattice_deg: float,
) -> tuple[Level, ...]:
    """The threat-free tree rooted at the origin with course 0 (read-only: it is shared)."""
    act = np.array(actions)
    levels: list[Level] = []
    pos = np.zeros((1, 2))
    crs = np.zeros(1)
    A = len(act)
    for _ in range(horizon):
        child_course = wrap_angle(crs[:, None] + act[None, :])  # (P, A)
        cand_pos = observer_step(pos[:, None, :], child_course, speed, dt).reshape(-1, 2)
        cand_course = child_course.ravel()
        if lattice_km > 0:
            keys = _merge_keys(cand_pos, cand_course, lattice_km, lattice_deg)
            _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
            # np.unique sorts by key; renumber by first occurrence so that node order
            # follows the (parent, action) order, independent of the key encoding.
            order = np.argsort(first, kind="stable")
            rank = np.empty_like(order)
            rank[order] = np.arange(order.size)
            children = rank[inverse.ravel()]
            keep = first[order]
            cand_pos, cand_course = cand_pos[keep], cand_course[keep]
        else:
            children = np.arange(cand_course.size)
        levels.append(_frozen(Level(pos, crs, children.reshape(-1, A).astype(np.int64))))
        pos, crs = cand_pos, cand_course
    levels.append(_frozen(Level(pos, crs, np.empty((pos.shape[0], 0), dtype=np.int64))))
    return tuple(levels)


def _frozen(level: Level) -> Level:
    for a in (level.position, level.course, level.children):
        a.flags.writeable = False
    return level
