"""Posterior Cramér–Rao lower bound (Tichavský, Muravchik and Nehorai 1998).

The PCRLB bounds the mean-square error of *any* estimator of the target state
given the bearings along one observer trajectory (a Bayesian bound: no
unbiasedness needed). Every RMSE plot shows it (docs/design.rst, "The bound on every
RMSE plot").
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.target import MotionModel

__all__ = ["ON_TARGET_KM", "pcrlb", "position_bound"]


#: Range below which a bearing counts as taken on the target (1 mm): it adds no
#: information to the bound (:func:`pcrlb`).
ON_TARGET_KM = 1e-6


def pcrlb(
    truth: NDArray[np.float64],
    observer: NDArray[np.float64],
    motion: MotionModel,
    sensor: BearingSensor,
    P0: NDArray[np.float64],
    *,
    form: Literal["auto", "information", "covariance"] = "auto",
) -> NDArray[np.float64]:
    r"""Bound covariances ``J_k⁻¹`` for steps ``0..K``.

    Recursion (``J₀ = P₀⁻¹``, one bearing at each step ``1..K``), with the
    measurement information ``Hᵀ R⁻¹ H`` evaluated on the true state (the
    expectation over the truth is the Monte Carlo average of the returned
    bounds when several truths are given):

    * information form (Q invertible):

      .. math::
         J_k = D^{22} - D^{21} (J_{k-1} + D^{11})^{-1} D^{12},\quad
         D^{11} = F^T Q^{-1} F,\ D^{12} = -F^T Q^{-1},\
         D^{22} = Q^{-1} + H_k^T R^{-1} H_k

    * covariance-prediction form (Q = 0, e.g. a static target):
      ``J_k = (F J_{k-1}^{-1} F^T + Q)^{-1} + H_k^T R^{-1} H_k``.

    Both are the same recursion when F is invertible; ``form="auto"`` picks the
    information form exactly when Q is invertible (Tichavský's form, as specified).
    Accuracy note (tests/test_bounds.py, against a 50-digit reference): with the
    built-in ``q = 1e-11 km²/s³`` the information form loses about 5e-5 relative
    to cancellation (``Q⁻¹ ~ 1e11`` against ``J ~ 1e-2``), while the
    covariance-prediction form is exact to 1e-12; pass ``form="covariance"`` when
    that matters (plots do not: 5e-5 is far below the Monte Carlo noise).
    A bearing taken on the target (within :data:`ON_TARGET_KM`) is undefined and adds
    no information.

    Parameters
    ----------
    truth : ndarray, shape (..., K+1, n)
        True target states at steps ``0..K`` (km, km/s).
    observer : ndarray, shape (..., K+1, 2)
        Observer positions at the same steps (km).
    motion : MotionModel
    sensor : BearingSensor
    P0 : ndarray, shape (..., n, n)
        Prior covariance at step 0.
    form : {"auto", "information", "covariance"}

    Returns
    -------
    ndarray, shape (..., K+1, n, n)
        Bound covariances, ``[..., 0, :, :] == P0``.
    """
    truth = np.asarray(truth, dtype=float)
    observer = np.asarray(observer, dtype=float)
    F, Q = motion.F, motion.Q
    n = F.shape[0]
    q_invertible = np.linalg.matrix_rank(Q) == n
    if form == "auto":
        form = "information" if q_invertible else "covariance"
    if form == "information" and not q_invertible:
        raise ValueError("the information form of the PCRLB needs an invertible Q")

    K = truth.shape[-2] - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        H = sensor.jacobian(truth[..., 1:, :], observer[..., 1:, :])  # (..., K, n)
    # A bearing taken on the target (within ON_TARGET_KM: an observer that flies onto a
    # target point lands there to round-off, 7e-15 km in the case found) is undefined:
    # it adds no information. Its Jacobian, 0/0 or ~1/r, made J singular and the run fail.
    d = truth[..., 1:, :2] - observer[..., 1:, :]
    on_target = d[..., 0] ** 2 + d[..., 1] ** 2 < ON_TARGET_KM**2
    H = np.where(on_target[..., None], 0.0, H)
    info_z = H[..., :, None] * H[..., None, :] / sensor.R  # (..., K, n, n)
    batch = np.broadcast_shapes(truth.shape[:-2], observer.shape[:-2], np.shape(P0)[:-2])
    out = np.empty((*batch, K + 1, n, n))
    out[..., 0, :, :] = P0
    J = np.linalg.inv(np.broadcast_to(P0, (*batch, n, n)))
    if form == "information":
        Qi = np.linalg.inv(Q)
        D11 = F.T @ Qi @ F
        D12 = -F.T @ Qi
        for k in range(K):
            J = Qi + info_z[..., k, :, :] - D12.T @ np.linalg.solve(J + D11, D12)
            J = 0.5 * (J + np.swapaxes(J, -1, -2))
            out[..., k + 1, :, :] = np.linalg.inv(J)
    else:
        for k in range(K):
            P_pred = F @ out[..., k, :, :] @ F.T + Q
            J = np.linalg.inv(P_pred) + info_z[..., k, :, :]
            J = 0.5 * (J + np.swapaxes(J, -1, -2))
            out[..., k + 1, :, :] = np.linalg.inv(J)
    return out


def position_bound(bound: NDArray[np.float64]) -> NDArray[np.float64]:
    """Position RMSE bound ``sqrt(tr([J⁻¹]_pos))`` (km) from covariances ``(..., n, n)``."""
    return np.sqrt(bound[..., 0, 0] + bound[..., 1, 1])
