"""Shortest flyable distance to a goal around keep-out discs (a visibility graph).

The terminal value of the planner (:func:`bearingsonly.rewards.information.closing_terminal_reward`)
needs the distance the observer still has to fly to reach the target. In open
space that is the straight-line range; behind a wall of keep-out discs (the trap
of scenario 6) it is much longer, and a straight-line distance would tell the
planner to press against the wall for ever. This module computes the geodesic
distance around the discs:

* every keep-out disc ``(c, R)`` is replaced by a regular ``sides``-gon
  circumscribed about the circle of radius ``R + margin_km`` (its edges stay
  outside the disc, so a path along them is flyable);
* the polygon vertices that lie in no other disc, plus the goal, are the nodes
  of a visibility graph whose edges are the segments that enter no disc;
  Dijkstra gives each vertex's distance to the goal;
* a query point sees the goal directly (distance = range) or goes through the
  visible vertex that minimises ``|p - v| + D(v)`` (vertices are tried in
  increasing order of that length, so the first visible one is the answer).

The vertex-to-vertex part of the graph does not depend on the goal and is
cached per threat field; a new goal costs one visibility test per vertex and a
dense Dijkstra over a few hundred vertices (compiled).

The polygon makes the distance at most ``1/cos(π/sides) - 1`` (2 % for 16 sides)
longer than the true shortest path around the circles, plus the margin.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from bearingsonly.threats import ThreatField

__all__ = ["DetourMap", "detour_map"]


@njit(cache=True, nogil=True, inline="always")
def _clear(
    px: float, py: float, qx: float, qy: float,
    cx: NDArray[np.float64], cy: NDArray[np.float64], r2: NDArray[np.float64],
) -> bool:
    """Whether the segment ``p → q`` stays outside every open disc ``(c, √r2)``."""
    dx = qx - px
    dy = qy - py
    L2 = dx * dx + dy * dy
    for i in range(cx.shape[0]):
        ex = cx[i] - px
        ey = cy[i] - py
        t = 0.0
        if L2 > 0.0:
            t = (ex * dx + ey * dy) / L2
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        gx = ex - t * dx
        gy = ey - t * dy
        if gx * gx + gy * gy < r2[i]:
            return False
    return True


@njit(cache=True, nogil=True)
def _visibility(
    vx: NDArray[np.float64], vy: NDArray[np.float64],
    cx: NDArray[np.float64], cy: NDArray[np.float64], r2: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Edge lengths of the visibility graph (``inf`` where blocked), ``out (V, V)``."""
    V = vx.shape[0]
    for a in range(V):
        out[a, a] = np.inf
        for b in range(a + 1, V):
            d = np.inf
            if _clear(vx[a], vy[a], vx[b], vy[b], cx, cy, r2):
                d = np.hypot(vx[b] - vx[a], vy[b] - vy[a])
            out[a, b] = d
            out[b, a] = d


@njit(cache=True, nogil=True)
def _query(
    px: NDArray[np.float64], py: NDArray[np.float64], gx: float, gy: float,
    vx: NDArray[np.float64], vy: NDArray[np.float64], vd: NDArray[np.float64],
    cx: NDArray[np.float64], cy: NDArray[np.float64], r2: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Geodesic distance of every point ``p`` to the goal, ``out (M,)``."""
    cost = np.empty(vx.shape[0])
    for m in range(px.shape[0]):
        direct = np.hypot(gx - px[m], gy - py[m])
        if _clear(px[m], py[m], gx, gy, cx, cy, r2):
            out[m] = direct
            continue
        # Vertices in increasing order of the length of a path through them (a stable
        # sort: the lower index first on a tie): the first visible one is the answer.
        # Sorted once rather than found by repeated argmin: a blocked point of
        # scenarios 4 and 6 tries 25 of 66 vertices on average.
        V = vx.shape[0]
        for v in range(V):
            cost[v] = np.hypot(vx[v] - px[m], vy[v] - py[m]) + vd[v]
        best = np.inf
        for v in np.argsort(cost, kind="mergesort"):
            if cost[v] == np.inf:
                break
            if _clear(px[m], py[m], vx[v], vy[v], cx, cy, r2):
                best = cost[v]
                break
        if best == np.inf:
            # A point that sees a vertex, but only vertices cut off from the goal, is
            # cut off too (inf); one that sees no vertex at all (inside a disc) falls
            # back to the range.
            best = direct
            for v in range(V):
                if _clear(px[m], py[m], vx[v], vy[v], cx, cy, r2):
                    best = np.inf
                    break
        out[m] = best


@njit(cache=True, nogil=True)
def _goal_edges(
    gx: float, gy: float, vx: NDArray[np.float64], vy: NDArray[np.float64],
    cx: NDArray[np.float64], cy: NDArray[np.float64], r2: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Length of the edge from the goal to every vertex, ``inf`` where a disc blocks it."""
    for v in range(vx.shape[0]):
        if _clear(gx, gy, vx[v], vy[v], cx, cy, r2):
            out[v] = np.hypot(vx[v] - gx, vy[v] - gy)
        else:
            out[v] = np.inf


@njit(cache=True, nogil=True)
def _dijkstra(w: NDArray[np.float64], source: int) -> NDArray[np.float64]:
    """Shortest distances from ``source`` over a dense symmetric graph ``w (V, V)`` (inf = none)."""
    V = w.shape[0]
    dist = np.full(V, np.inf)
    done = np.zeros(V, dtype=np.bool_)
    dist[source] = 0.0
    for _ in range(V):
        u, du = -1, np.inf
        for i in range(V):
            if not done[i] and dist[i] < du:
                u, du = i, dist[i]
        if u < 0:
            break
        done[u] = True
        for i in range(V):
            nd = du + w[u, i]
            if nd < dist[i]:
                dist[i] = nd
    return dist


@dataclass(frozen=True)
class DetourMap:
    """Geodesic distances to one goal around keep-out discs (see module notes).

    Attributes
    ----------
    goal : ndarray, shape (2,)
        The goal (km).
    centres : ndarray, shape (T, 2)
    radii : ndarray, shape (T,)
        The keep-out discs that count (those not containing the goal), km.
    vertices : ndarray, shape (V, 2)
        Visibility-graph vertices (km).
    vertex_distance : ndarray, shape (V,)
        Geodesic distance of each vertex to the goal (km; ``inf`` if cut off).
    """

    goal: NDArray[np.float64]
    centres: NDArray[np.float64]
    radii: NDArray[np.float64]
    vertices: NDArray[np.float64]
    vertex_distance: NDArray[np.float64]

    def distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Geodesic distance (km) of ``points (..., 2)`` to the goal, shape ``(...)``.

        Equal to the straight-line range where the segment to the goal enters no
        disc; never shorter than it; ``inf`` where the discs cut the point off from
        the goal (every vertex it sees is cut off); the straight-line range for a point
        inside a disc (it sees no vertex).
        """
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 2)
        if self.radii.size == 0:
            return np.hypot(*(self.goal - p).T).T.reshape(p.shape[:-1])
        out = np.empty(flat.shape[0])
        _query(
            np.ascontiguousarray(flat[:, 0]), np.ascontiguousarray(flat[:, 1]),
            float(self.goal[0]), float(self.goal[1]),
            np.ascontiguousarray(self.vertices[:, 0]), np.ascontiguousarray(self.vertices[:, 1]),
            self.vertex_distance, np.ascontiguousarray(self.centres[:, 0]),
            np.ascontiguousarray(self.centres[:, 1]), self.radii**2, out,
        )
        return out.reshape(p.shape[:-1])


def detour_map(
    goal: ArrayLike, threats: ThreatField, *, margin_km: float = 0.05, sides: int = 16
) -> DetourMap:
    """Build the visibility graph of ``threats``' keep-out discs toward ``goal``.

    Parameters
    ----------
    goal : array_like, shape (2,)
        Goal position (km), e.g. the target estimate.
    threats : ThreatField
        Only discs with a positive keep-out radius count; a disc that contains the
        goal is ignored (no path could end there otherwise).
    margin_km : float
        Clearance added to every radius before the polygon is built.
    sides : int
        Vertices per disc (≥ 3).

    Returns
    -------
    DetourMap
    """
    g = np.asarray(goal, dtype=float).reshape(2)
    field = threats.keepouts()
    c = np.asarray(field.centres, dtype=float).reshape(-1, 2)
    R = np.asarray(field.keepout, dtype=float).reshape(-1)
    outside = np.hypot(*(c - g).T) > R if R.size else np.zeros(0, dtype=bool)
    c, R = c[outside], R[outside]
    if R.size == 0:
        return DetourMap(g, c, R, np.zeros((0, 2)), np.zeros(0))
    if outside.all():
        verts, w = _vertex_graph(c.tobytes(), R.tobytes(), float(margin_km), int(sides))
    else:
        verts, w = _vertex_graph.__wrapped__(c.tobytes(), R.tobytes(), float(margin_km), int(sides))
    # The goal's edges, then distances from the goal (the graph is undirected).
    V = verts.shape[0]
    full = np.empty((V + 1, V + 1))
    full[:V, :V] = w
    gx = np.empty(V + 1)
    _goal_edges(float(g[0]), float(g[1]), np.ascontiguousarray(verts[:, 0]),
                np.ascontiguousarray(verts[:, 1]), np.ascontiguousarray(c[:, 0]),
                np.ascontiguousarray(c[:, 1]), R**2, gx[:V])
    gx[V] = np.inf
    full[V, :] = gx
    full[:, V] = gx
    dist = _dijkstra(full, V)
    return DetourMap(g, c, R, verts, dist[:V])


@functools.lru_cache(maxsize=32)
def _vertex_graph(
    centres: bytes, radii: bytes, margin_km: float, sides: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Polygon vertices ``(V, 2)`` and their visibility-graph edge lengths ``(V, V)``."""
    c = np.frombuffer(centres, dtype=float).reshape(-1, 2)
    R = np.frombuffer(radii, dtype=float)
    angles = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (S, 2)
    rp = (R + margin_km) / np.cos(np.pi / sides)
    verts = (c[:, None, :] + rp[:, None, None] * ring[None, :, :]).reshape(-1, 2)
    # Vertices inside another (inflated) disc can lie on no flyable path.
    d2 = ((verts[:, None, :] - c[None, :, :]) ** 2).sum(axis=-1)
    verts = np.ascontiguousarray(verts[np.all(d2 >= (R + margin_km) ** 2 * (1 - 1e-12), axis=1)])
    w = np.empty((verts.shape[0], verts.shape[0]))
    _visibility(
        np.ascontiguousarray(verts[:, 0]), np.ascontiguousarray(verts[:, 1]),
        np.ascontiguousarray(c[:, 0]), np.ascontiguousarray(c[:, 1]), R**2, w,
    )
    for a in (verts, w):
        a.flags.writeable = False
    return verts, w
