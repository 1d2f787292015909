"""Compiled inner loops of the MDP: stage rewards fused with backward induction.

The planner evaluates the information term of (23) for every (node, action,
cell) of the horizon tree — millions of elements per plan — and folds it into
``V_t``. In numpy that is a dozen full-size passes over memory (and as many
fresh allocations); here it is one loop nest compiled by numba (``cache=True``:
compiled once per machine, then loaded) that stores neither the rewards nor
``Q_t``. The arithmetic is that of
:func:`bearingsonly.rewards.information.stage_reward` (midpoint rule on ``|ρ₀ × Δρ| / r⁴`` over
``S`` sub-steps, range floored at the reward model's ``range_floor_km``) and of
:func:`bearingsonly.planning.mdp.backward_induction`; ``tests/test_kernels.py``
checks both agree with those numpy references to round-off.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = [
    "closing_terminal",
    "cost_to_go_terminal",
    "expected_values",
    "fused_level",
    "information_rewards",
]


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _leg_information(
    x0: NDArray[np.float64],
    y0: NDArray[np.float64],
    vx: NDArray[np.float64],
    vy: NDArray[np.float64],
    ox: float,
    oy: float,
    k: float,
    substeps: int,
    floor2: float,
    info: NDArray[np.float64],
) -> None:
    """Information term of one leg (observer displacement ``(ox, oy)``) against every cell.

    ``x0, y0 (N,)`` are the cells relative to the leg start, ``vx, vy (N,)`` their
    displacements over the leg; the result ``k |ρ₀ × Δρ| Σ_j 1 / max(r_j², floor²)²``
    goes to ``info (N,)``. One loop over the N cells, innermost, so that it compiles
    to SIMD.
    """
    N = x0.shape[0]
    if substeps == 2:
        # The default rule, unrolled: its two terms share one division,
        # 1/a + 1/b = (a + b)/(ab) (about a sixth of the whole plan at H = 12).
        for i in range(N):
            dx = vx[i] - ox
            dy = vy[i] - oy
            ax = x0[i] + 0.25 * dx
            ay = y0[i] + 0.25 * dy
            bx = x0[i] + 0.75 * dx
            by = y0[i] + 0.75 * dy
            ra = max(ax * ax + ay * ay, floor2)
            rb = max(bx * bx + by * by, floor2)
            ra *= ra
            rb *= rb
            info[i] = k * abs(x0[i] * dy - y0[i] * dx) * (ra + rb) / (ra * rb)
        return
    inv_s = 1.0 / substeps
    for i in range(N):
        dx = vx[i] - ox
        dy = vy[i] - oy
        s = 0.0
        for j in range(substeps):
            f = (j + 0.5) * inv_s
            mx = x0[i] + f * dx
            my = y0[i] + f * dy
            r2 = max(mx * mx + my * my, floor2)
            s += 1.0 / (r2 * r2)
        info[i] = k * abs(x0[i] * dy - y0[i] * dx) * s


@njit(cache=True, nogil=True, error_model="numpy")
def information_rewards(
    node_xy: NDArray[np.float64],
    node_course: NDArray[np.float64],
    actions: NDArray[np.float64],
    grid_xy: NDArray[np.float64],
    grid_vel: NDArray[np.float64],
    step_km: float,
    dt: float,
    coef: float,
    substeps: int,
    floor2: float,
    out: NDArray[np.float64],
) -> None:
    """Information term (19) of every leg against every cell, written to ``out (P, A, N)``.

    Parameters
    ----------
    node_xy : ndarray, shape (P, 2)
        Leg start positions (km).
    node_course : ndarray, shape (P,)
        Course before the action (rad); the leg flies ``node_course + actions[a]``.
    actions : ndarray, shape (A,)
    grid_xy, grid_vel : ndarray, shape (N, 2)
        Cell positions (km) and velocities (km/s) at the leg start.
    step_km, dt : float
        Leg length ``v Δt`` (km) and ``Δt`` (s).
    coef : float
        :attr:`bearingsonly.rewards.information.RewardModel.information_coefficient`.
    substeps : int
        ``S`` of the midpoint rule.
    floor2 : float
        Squared range floor (km²).
    out : ndarray, shape (P, A, N)
    """
    P = node_xy.shape[0]
    A = actions.shape[0]
    N = grid_xy.shape[0]
    k = coef / substeps
    x0 = np.empty(N)
    y0 = np.empty(N)
    vx = grid_vel[:, 0] * dt
    vy = grid_vel[:, 1] * dt
    # cos(c + a) and sin(c + a) by the addition formulas: two trigonometric calls per
    # node instead of two per leg.
    ca = np.cos(actions) * step_km
    sa = np.sin(actions) * step_km
    for p in range(P):
        cc = np.cos(node_course[p])
        sc = np.sin(node_course[p])
        for i in range(N):
            x0[i] = grid_xy[i, 0] - node_xy[p, 0]
            y0[i] = grid_xy[i, 1] - node_xy[p, 1]
        for a in range(A):
            _leg_information(
                x0, y0, vx, vy, cc * ca[a] - sc * sa[a], sc * ca[a] + cc * sa[a], k,
                substeps, floor2, out[p, a],
            )


@njit(cache=True, nogil=True)
def expected_values(
    V: NDArray[np.float64], transition: NDArray[np.float64], out: NDArray[np.float64]
) -> None:
    """``out[n, i] = Σ_j P_ij V[n, j]``, the expectation of (31), over the nonzeros of ``P``.

    ``V (P', N)`` are the next level's values, ``transition (N, N)`` the chain's
    ``P_ij``. Its rows are sparse — a target that moves a fraction of its
    uncertainty per step reaches one to three cells of the next grid (about 5 % of
    the matrix on scenario 4 at N = 32) — so summing over the nonzeros alone does a
    twentieth of the dense product's work; at the paper planner's 35k nodes that
    product was a fifth of the plan.
    """
    P, N = V.shape
    nnz = 0
    for i in range(N):
        for j in range(N):
            if transition[i, j] != 0.0:
                nnz += 1
    indptr = np.zeros(N + 1, dtype=np.int64)
    cols = np.empty(nnz, dtype=np.int64)
    data = np.empty(nnz)
    k = 0
    for i in range(N):
        for j in range(N):
            if transition[i, j] != 0.0:
                cols[k] = j
                data[k] = transition[i, j]
                k += 1
        indptr[i + 1] = k
    for n in range(P):
        for i in range(N):
            acc = 0.0
            for k in range(indptr[i], indptr[i + 1]):
                acc += data[k] * V[n, cols[k]]
            out[n, i] = acc


@njit(cache=True, nogil=True, error_model="numpy")
def fused_level(
    node_xy: NDArray[np.float64],
    node_course: NDArray[np.float64],
    actions: NDArray[np.float64],
    grid_xy: NDArray[np.float64],
    grid_vel: NDArray[np.float64],
    threat: NDArray[np.float64],
    children: NDArray[np.int64],
    expected: NDArray[np.float64],
    step_km: float,
    dt: float,
    coef: float,
    substeps: int,
    floor2: float,
    dead_end: float,
    v_out: NDArray[np.float64],
) -> None:
    """One level of backward induction (30)–(32) with its stage rewards, values only.

    ``V[p, i] = max_a (info(p, a, i) − threat[p, a] + expected[children[p, a], i])``
    over the feasible actions (``children >= 0``), ``dead_end`` when there is none;
    ``info`` is computed as in :func:`information_rewards` and never stored.

    Parameters
    ----------
    node_xy, node_course, actions, grid_xy, grid_vel, step_km, dt, coef, substeps, floor2
        As in :func:`information_rewards`.
    threat : ndarray, shape (P, A)
        Threat term of each leg.
    children : ndarray of int, shape (P, A)
        Next-level node of each leg, ``-1`` if infeasible.
    expected : ndarray, shape (P', N)
        ``Σ_j P^t_ij V_{t+1}(n', j)`` for every next-level node ``n'``.
    dead_end : float
    v_out : ndarray, shape (P, N)
    """
    P = node_xy.shape[0]
    A = actions.shape[0]
    N = grid_xy.shape[0]
    k = coef / substeps
    x0 = np.empty(N)
    y0 = np.empty(N)
    vx = grid_vel[:, 0] * dt
    vy = grid_vel[:, 1] * dt
    ca = np.cos(actions) * step_km
    sa = np.sin(actions) * step_km
    info = np.empty(N)
    best = np.empty(N)
    for p in range(P):
        cc = np.cos(node_course[p])
        sc = np.sin(node_course[p])
        for i in range(N):
            x0[i] = grid_xy[i, 0] - node_xy[p, 0]
            y0[i] = grid_xy[i, 1] - node_xy[p, 1]
            best[i] = -np.inf
        for a in range(A):
            child = children[p, a]
            if child < 0:
                continue
            _leg_information(
                x0, y0, vx, vy, cc * ca[a] - sc * sa[a], sc * ca[a] + cc * sa[a], k,
                substeps, floor2, info,
            )
            th = threat[p, a]
            # Branch-free select on a local row, so that the loop compiles to SIMD.
            for i in range(N):
                q = info[i] - th + expected[child, i]
                best[i] = q if q > best[i] else best[i]
        for i in range(N):
            v_out[p, i] = best[i] if best[i] > -np.inf else dead_end


@njit(cache=True, nogil=True, error_model="numpy")
def closing_terminal(
    node_xy: NDArray[np.float64],
    excess: NDArray[np.float64],
    grid_xy: NDArray[np.float64],
    coef: float,
    speed: float,
    remaining_s: float,
    orbit_km: float,
    approach_rad: float,
    out: NDArray[np.float64],
) -> None:
    """The ``"closing"`` terminal value of every (node, cell), written to ``out (P, N)``.

    The arithmetic of :func:`bearingsonly.rewards.information.closing_terminal_reward` on the
    distance ``|cell - node| + excess[node]`` (``excess`` = the node's detour
    around keep-out discs, km, ``(P,)``); ``grid_xy (N, 2)`` cell positions.
    """
    P = node_xy.shape[0]
    N = grid_xy.shape[0]
    closing = speed * np.cos(approach_rad)
    half_tan = 0.5 * np.tan(approach_rad)
    t = remaining_s if remaining_s > 0.0 else 0.0
    inv_f2 = 1.0 / (orbit_km * orbit_km)
    orbit_rate = speed / (orbit_km * orbit_km * orbit_km)
    gx = np.ascontiguousarray(grid_xy[:, 0])
    gy = np.ascontiguousarray(grid_xy[:, 1])
    for p in range(P):
        nx, ny, ex = node_xy[p, 0], node_xy[p, 1], excess[p]
        row = out[p]
        # Both branches, then a select: the loop compiles to SIMD (the branch kept it
        # scalar, a third of the terminal value's time); each branch's arithmetic is
        # the one it had, so the bits are the same.
        for i in range(N):
            dx = gx[i] - nx
            dy = gy[i] - ny
            d = np.sqrt(dx * dx + dy * dy) + ex
            d = d if d > orbit_km else orbit_km
            r_end = d - closing * t
            inv_d2 = 1.0 / (d * d)
            far = coef * half_tan * (1.0 / (r_end * r_end) - inv_d2)
            t_orbit = t - (d - orbit_km) / closing
            near = coef * (half_tan * (inv_f2 - inv_d2) + orbit_rate * t_orbit)
            row[i] = far if r_end > orbit_km else near


@njit(cache=True, nogil=True, error_model="numpy")
def cost_to_go_terminal(
    node_xy: NDArray[np.float64],
    grid_xy: NDArray[np.float64],
    scale: float,
    floor2: float,
    out: NDArray[np.float64],
) -> None:
    """The ``"cost_to_go"`` terminal value of every (node, cell), written to ``out (P, N)``.

    The arithmetic of :func:`bearingsonly.rewards.information.terminal_reward`:
    ``scale / r³`` with ``r² = max(|cell - node|², floor2)`` and ``scale`` the
    information coefficient × speed × time left; ``node_xy (P, 2)``, ``grid_xy (N, 2)``.
    """
    P = node_xy.shape[0]
    N = grid_xy.shape[0]
    for p in range(P):
        for i in range(N):
            dx = grid_xy[i, 0] - node_xy[p, 0]
            dy = grid_xy[i, 1] - node_xy[p, 1]
            r2 = max(dx * dx + dy * dy, floor2)
            out[p, i] = scale / (r2 * np.sqrt(r2))
