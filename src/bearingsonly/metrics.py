"""Monte Carlo metrics (paper section 7): pure functions over arrays.

Shapes follow the campaign layout: a run axis, then ``K+1`` steps, then the state or
position axis. Every function takes an ``axis`` (the run axis, default 0) where it
averages over runs, and leading batch axes (cases) pass through.

* :func:`position_rmse` is the paper's (33),
  ``RMSE(k) = ( (1/M) Σ_j ‖x_k − x̂_k^j‖² )^{1/2}`` over the M runs, with the position
  part ``[x, y]`` of the state (the paper's figures plot position RMSE).
* :func:`axis_rmse` is the same per axis (figures 3, 7, 11 plot X and Y errors).
* :func:`rms_bound` combines per-run PCRLBs: each run has its own observer path and so
  its own bound ``b_j(k)`` on its mean square error; the RMSE over the runs is then
  bounded by ``((1/M) Σ_j b_j(k)²)^{1/2}``, which is what an RMSE curve is drawn
  against (decision, docs/design.rst "The bound on every RMSE plot": the paper shows
  "the PCRLB" without saying how per-run bounds are combined). Strictly this holds for
  paths fixed in advance; in closed loop each path depends on its own bearings, and
  the per-path bound is the literature's customary reference rather than a proven
  bound.
* :func:`leg_threat_distance` and :func:`keepout_violations` look at the straight
  observer *legs*, not only at the step positions: a leg can pass closer to a threat
  than either end point (decision: the keep-out test is the one of
  :func:`bearingsonly.threats.leg_feasible`, ``clearance < 0``, so a step counts as a
  violation exactly when the leg that ends there was infeasible; this includes every
  step whose position lies strictly inside a radius).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bearingsonly.threats import ThreatField, segment_clearance

__all__ = [
    "accumulated_information",
    "axis_rmse",
    "keepout_violations",
    "leg_threat_distance",
    "nees_band",
    "nees_mean",
    "plan_time_ms_median",
    "position_rmse",
    "rms_bound",
    "squared_position_error",
]


def squared_position_error(truth: ArrayLike, estimate: ArrayLike) -> NDArray[np.float64]:
    """``(x̂ − x)² + (ŷ − y)²`` (km²).

    Parameters
    ----------
    truth, estimate : array_like, shape (..., n), n >= 2
        States whose first two entries are the position ``[x, y]`` (km).

    Returns
    -------
    ndarray, shape (...)
    """
    d = np.asarray(estimate, dtype=float)[..., :2] - np.asarray(truth, dtype=float)[..., :2]
    return d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]


def position_rmse(truth: ArrayLike, estimate: ArrayLike, axis: int = 0) -> NDArray[np.float64]:
    """Position RMSE (33) over the runs.

    .. math:: \\mathrm{RMSE}(k) = \\Big(\\frac{1}{M}\\sum_{j=1}^{M}
              \\lVert \\mathbf{p}_k - \\hat{\\mathbf{p}}_k^j \\rVert_2^2\\Big)^{1/2}

    Parameters
    ----------
    truth, estimate : array_like, shape (..., M, K+1, n)
        True and estimated states (km, km/s); only ``[..., :2]`` is used.
    axis : int
        The run axis of ``truth``/``estimate`` *without* their last (state) axis; the
        default 0 is the leading axis.

    Returns
    -------
    ndarray
        The input shape without the run and state axes, e.g. (K+1,) (km).

    Examples
    --------
    Two runs, one step: position errors of 3-4-5 and 0 km give ``sqrt(25 / 2)``.

    >>> import numpy as np
    >>> truth = np.zeros((2, 1, 4))
    >>> estimate = np.array([[[3.0, 4.0, 0.0, 0.0]], [[0.0, 0.0, 0.0, 0.0]]])
    >>> position_rmse(truth, estimate)
    array([3.53553391])
    """
    return np.sqrt(np.mean(squared_position_error(truth, estimate), axis=axis))


def axis_rmse(truth: ArrayLike, estimate: ArrayLike, axis: int = 0) -> NDArray[np.float64]:
    """Per-axis RMSE ``((1/M) Σ_j (x_k − x̂_k^j)²)^{1/2}`` for x and y.

    Parameters
    ----------
    truth, estimate : array_like, shape (..., M, K+1, n)
    axis : int
        Run axis, counted on the arrays without their state axis (as in
        :func:`position_rmse`).

    Returns
    -------
    ndarray, shape (..., K+1, 2)
        ``[..., 0]`` the x RMSE, ``[..., 1]`` the y RMSE (km).
    """
    d = np.asarray(estimate, dtype=float)[..., :2] - np.asarray(truth, dtype=float)[..., :2]
    ax = axis if axis >= 0 else axis - 1  # the kept last axis shifts negative indices
    return np.sqrt(np.mean(d * d, axis=ax))


def rms_bound(bound: ArrayLike, axis: int = 0) -> NDArray[np.float64]:
    """Root mean square of per-run position bounds (see module notes).

    Parameters
    ----------
    bound : array_like, shape (..., M, K+1)
        ``sqrt(tr [J_k⁻¹]_pos)`` of each run (km).
    axis : int
        Run axis.

    Returns
    -------
    ndarray, shape (..., K+1)
        ``((1/M) Σ_j b_j(k)²)^{1/2}`` (km), directly comparable with (33).

    Examples
    --------
    >>> rms_bound([[3.0], [4.0]])  # sqrt((9 + 16) / 2)
    array([3.53553391])
    """
    b = np.asarray(bound, dtype=float)
    return np.sqrt(np.mean(b * b, axis=axis))


def nees_mean(nees: ArrayLike) -> float:
    """Mean normalised estimation error squared over every element given.

    For a consistent filter of an ``n``-state model the mean is ``n`` (χ²ₙ).
    The caller chooses the steps (the campaign summary uses steps ``1..K``, the ones
    with a measurement). NaN where a NEES is undefined is ignored; an all-NaN or
    empty input gives NaN.
    """
    a = np.asarray(nees, dtype=float)
    finite = ~np.isnan(a)
    if not finite.any():
        return float("nan")
    return float(np.mean(a[finite]))


def nees_band(
    runs: int, n: int, level: float = 0.95, steps: int = 1
) -> tuple[float, float]:
    """Two-sided ``level`` band of the run-averaged NEES of a consistent filter.

    With ``R`` independent runs of an ``n``-state filter, ``R × (mean NEES)`` is
    χ² with ``R n`` degrees of freedom (Bar-Shalom, Li and Kirubarajan, *Estimation
    with Applications to Tracking and Navigation*, Wiley 2001, §5.4.2), so the band
    of one step is ``χ²_{Rn}((1 ∓ level)/2) / R``.

    With ``steps = K > 1`` the band is simultaneous over a window of ``K`` steps: a
    consistent filter stays inside it at *every* step of the window with probability
    at least ``level``, whatever the correlation between the steps (Bonferroni: each
    tail gets ``(1 - level) / (2K)``). The one-step band is pointwise: a consistent
    filter leaves it at about one step in twenty, so "inside at every step of a
    window" judged against it fails consistent filters most of the time.

    Parameters
    ----------
    runs : int
        Runs ``R`` averaged.
    n : int
        State size.
    level : float
        Probability of the band, in (0, 1).
    steps : int
        Steps ``K >= 1`` the band must hold over jointly.

    Returns
    -------
    lo, hi : float

    Examples
    --------
    >>> [round(b, 2) for b in nees_band(100, 4)]
    [3.46, 4.57]
    >>> [round(b, 2) for b in nees_band(100, 4, steps=61)]
    [3.12, 5.01]
    """
    from scipy.stats import chi2

    if steps < 1:
        raise ValueError(f"nees_band: steps must be >= 1, got {steps}")
    tail = 0.5 * (1.0 - level) / steps
    lo, hi = chi2.ppf([tail, 1.0 - tail], runs * n) / runs
    return float(lo), float(hi)


def accumulated_information(information: ArrayLike, axis: int = -1) -> NDArray[np.float64]:
    """Accumulated information (19) of each run: the sum of its per-leg terms.

    Parameters
    ----------
    information : array_like, shape (..., K)
        Per-leg ``(1/σ²) ∫ |θ̇| / r² dτ`` (reward's unit system). NaN entries (a step
        without a leg, such as step 0 in the campaign layout) are skipped.
    axis : int
        Step axis.

    Returns
    -------
    ndarray, shape (...)
    """
    return np.nansum(np.asarray(information, dtype=float), axis=axis)


def leg_threat_distance(observer: ArrayLike, field: ThreatField) -> NDArray[np.float64]:
    """Distance from each observer leg to the nearest threat centre.

    Parameters
    ----------
    observer : array_like, shape (..., K+1, 2)
        Observer positions at the steps (km); leg ``k`` goes from step ``k`` to ``k+1``.
    field : ThreatField

    Returns
    -------
    ndarray, shape (..., K)
        ``min_i min_{p on leg} ‖p − q_i‖`` (km); ``inf`` when there are no threats.
        Keep-out radii and cut-offs are ignored.
    """
    p = np.asarray(observer, dtype=float)
    if field.n_threats == 0:
        return np.full((*p.shape[:-2], p.shape[-2] - 1), np.inf)
    # segment_clearance subtracts the keep-out radius; add it back for the plain distance.
    gap = segment_clearance(p[..., :-1, :], p[..., 1:, :], field) + field.keepout
    return np.min(gap, axis=-1)


def keepout_violations(observer: ArrayLike, field: ThreatField) -> NDArray[np.bool_]:
    """Which observer legs enter a keep-out radius (see module notes).

    Parameters
    ----------
    observer : array_like, shape (..., K+1, 2)
        Observer positions (km).
    field : ThreatField

    Returns
    -------
    ndarray of bool, shape (..., K)
        True where some point of leg ``k → k+1`` lies strictly inside the keep-out
        circle of a threat with a radius > 0 (``clearance < 0``). Its sum is the
        number of violating run-steps.
    """
    p = np.asarray(observer, dtype=float)
    if field.n_threats == 0:
        return np.zeros((*p.shape[:-2], p.shape[-2] - 1), dtype=bool)
    clearance = segment_clearance(p[..., :-1, :], p[..., 1:, :], field)
    inside = (clearance < 0.0) & (field.keepout > 0.0)
    return np.any(inside, axis=-1)


def plan_time_ms_median(plan_time_s: ArrayLike) -> float:
    """Median planning time per decision (ms) over every planning call given.

    Parameters
    ----------
    plan_time_s : array_like, any shape
        Wall times of planning calls (s); NaN marks padding (no call).

    Returns
    -------
    float
        NaN when there was no planning call (strategies that do not plan).
    """
    t = np.asarray(plan_time_s, dtype=float).ravel()
    t = t[~np.isnan(t)]
    if t.size == 0:
        return float("nan")
    return float(np.median(t) * 1e3)
