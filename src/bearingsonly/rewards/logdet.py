"""A D-optimal stage reward: the log-determinant gain of the next bearings.

The information (19) grows as ``r⁻²`` without bound, so a planner on it is drawn
ever closer to the target (the bound it improves is singular at ``r → 0``). The
criterion of experiment design that the ``dopt`` baseline uses myopically
(one-step D-optimality) saturates instead: a bearing with gradient ``h`` (the
gradient of the bearing with respect to the target position, ``|h| = 1/r``,
perpendicular to the line of sight) raises the log-determinant of the position
information ``J = P⁻¹`` by

.. math:: \\log\\det(J + h h^\\top/\\sigma^2) - \\log\\det J
          = \\log\\left(1 + \\frac{h^\\top P h}{\\sigma^2}\\right)

(the matrix determinant lemma), in nats. Decision: ``P`` is the position covariance
of the belief the plan starts from, frozen over the horizon (as ``dopt`` freezes it
over its one step); the gains of successive bearings are then additive, which is
what backward induction needs, and the criterion still prefers bearings across the
long axis of the uncertainty. It over-counts the gains of many bearings (the true
``P`` shrinks as they arrive), so it is a planning reward, not a bound.

One bearing is taken every ``bearing_interval_s``; a leg of length ``Δt`` scores
``(Δt / T_b) × (1/S) Σ_j log(1 + hⱼᵀPhⱼ/σ²)`` at its ``S`` sub-step midpoints
(as (19) is integrated in :mod:`.information`), minus the same threat term
``ε ∫ V dτ``. Select it with ``[reward] name = "logdet"``; ε must then be scaled to
nats (a bearing at 10 km across a 1 km (1σ) uncertainty with σ = 1° gains
log(1 + 1 / (10 × 0.01745)²) ≈ 3.5 nats).

Terminal values use the direction average ``hᵀPh ≈ tr(P) / (2 r²)``: with
``c = tr(P) / (2σ²)`` a bearing at range ``r`` gains ``g(r) = log(1 + c/r²)``, and

.. math:: \\int g(r)\\,dr = r \\log\\left(1 + \\frac{c}{r^2}\\right)
          + 2\\sqrt{c}\\,\\arctan\\frac{r}{\\sqrt{c}}

gives the closing value in closed form (range falls at ``v cos α``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bearingsonly.rewards.information import (
    RANGE_FLOOR_KM,
    accumulated_threat_cost,
    leg_threat_cost,
)
from bearingsonly.rewards.interface import StageReward
from bearingsonly.threats import ThreatField

__all__ = ["LogDetReward"]


@dataclass(frozen=True)
class LogDetReward:
    """Log-determinant gain of the bearings minus the threat cost (module notes).

    Parameters
    ----------
    sigma : float
        Bearing noise standard deviation (rad).
    cov_xy : tuple of float
        ``(P_xx, P_xy, P_yy)`` of the position covariance (km²) the gains are taken
        against; the planner sets it to its belief's (:meth:`for_belief`).
    bearing_interval_s : float
        Time between bearings ``T_b`` (s).
    epsilon, substeps, threats, range_floor_km
        As in :class:`bearingsonly.rewards.information.RewardModel`.
    """

    sigma: float
    cov_xy: tuple[float, float, float] = (1.0, 0.0, 1.0)
    bearing_interval_s: float = 1.0
    epsilon: float = 0.0
    substeps: int = 4
    threats: ThreatField = field(default_factory=ThreatField.empty)
    range_floor_km: float = RANGE_FLOOR_KM

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f"LogDetReward.sigma must be a positive number (rad), got "
                             f"{self.sigma}")
        pxx, pxy, pyy = (float(v) for v in self.cov_xy)
        if not (pxx > 0.0 and pyy > 0.0 and pxx * pyy - pxy * pxy > 0.0):
            raise ValueError(f"LogDetReward.cov_xy must be positive definite, got {self.cov_xy}")
        if not (np.isfinite(self.bearing_interval_s) and self.bearing_interval_s > 0.0):
            raise ValueError(
                f"LogDetReward.bearing_interval_s must be > 0 (s), got {self.bearing_interval_s}"
            )
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0.0):
            raise ValueError(f"LogDetReward.epsilon must be >= 0, got {self.epsilon}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"LogDetReward.substeps must be an integer >= 1, got {self.substeps}")
        if not (np.isfinite(self.range_floor_km) and self.range_floor_km > 0.0):
            raise ValueError(
                f"LogDetReward.range_floor_km must be > 0 (km), got {self.range_floor_km}"
            )

    @property
    def unit_system(self) -> str:
        """Human-readable unit system of the reward, for reports."""
        return "information in nats (log-det gain), range in km, time in s"

    def _gain(self, rx: NDArray[np.float64], ry: NDArray[np.float64]) -> NDArray[np.float64]:
        """``log(1 + hᵀPh/σ²)`` for relative positions ``(rx, ry)`` (km)."""
        pxx, pxy, pyy = self.cov_xy
        r2 = np.maximum(rx * rx + ry * ry, self.range_floor_km**2)
        # h ∝ (-ry, rx) / r²: hᵀPh = (ry² Pxx - 2 rx ry Pxy + rx² Pyy) / r⁴.
        q = (ry * ry * pxx - 2.0 * rx * ry * pxy + rx * rx * pyy) / (r2 * r2)
        return np.log1p(q / (self.sigma * self.sigma))

    def _legs(
        self, rel0: NDArray[np.float64], drel: NDArray[np.float64], dt: float
    ) -> NDArray[np.float64]:
        """Gain of the bearings of legs ``rel0 + f drel`` (``(..., 2)``), midpoint rule."""
        S = int(self.substeps)
        out = np.zeros(np.broadcast_shapes(rel0.shape, drel.shape)[:-1])
        for j in range(S):
            f = (j + 0.5) / S
            out += self._gain(rel0[..., 0] + f * drel[..., 0], rel0[..., 1] + f * drel[..., 1])
        return out * (dt / (self.bearing_interval_s * S))

    def stage(
        self,
        observer_xy: ArrayLike,
        course: ArrayLike,
        speed: float,
        dt: float,
        target_xy: ArrayLike,
        target_velocity: ArrayLike,
    ) -> StageReward:
        """Both terms over one leg (shapes as :meth:`bearingsonly.rewards.Reward.stage`)."""
        o = np.asarray(observer_xy, dtype=float)
        a = np.asarray(course, dtype=float)
        t = np.asarray(target_xy, dtype=float)
        v = np.asarray(target_velocity, dtype=float)
        step = np.stack([speed * dt * np.cos(a), speed * dt * np.sin(a)], axis=-1)
        info = self._legs(t - o, v * dt - step, dt)
        return StageReward(info, leg_threat_cost(self, o, a, speed, dt))  # type: ignore[arg-type]

    def along_path(
        self, observer_path: ArrayLike, target_path: ArrayLike, dt: float
    ) -> StageReward:
        """Both terms of every step along flown paths ``(..., K+1, 2)`` -> ``(..., K)``."""
        o = np.asarray(observer_path, dtype=float)
        rel = np.asarray(target_path, dtype=float) - o
        info = self._legs(rel[..., :-1, :], np.diff(rel, axis=-2), dt)
        return StageReward(info, accumulated_threat_cost(self, o, dt))  # type: ignore[arg-type]

    def _c(self) -> float:
        """``tr(P) / (2σ²)`` (km²): the direction-averaged ``r² hᵀPh / σ²``."""
        pxx, _, pyy = self.cov_xy
        return 0.5 * (pxx + pyy) / (self.sigma * self.sigma)

    def _per_bearing(self, r: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.log1p(self._c() / np.maximum(r, self.range_floor_km) ** 2)

    def terminal(
        self,
        distance_km: ArrayLike,
        speed: float,
        remaining_s: ArrayLike,
        orbit_km: float,
        approach_deg: float,
    ) -> NDArray[np.float64]:
        """Closing value: the gains of the approach at ``approach_deg`` down to
        ``orbit_km`` (closed form, module notes), then of the orbit, in the time left."""
        c = self._c()
        sc = np.sqrt(c)
        a = np.deg2rad(approach_deg)
        d = np.maximum(np.asarray(distance_km, dtype=float), orbit_km)
        t = np.maximum(np.asarray(remaining_s, dtype=float), 0.0)
        closing = speed * np.cos(a)
        r_end = np.maximum(orbit_km, d - closing * t)

        def integral(r: NDArray[np.float64]) -> NDArray[np.float64]:
            return r * np.log1p(c / (r * r)) + 2.0 * sc * np.arctan(r / sc)

        approach = (integral(d) - integral(r_end)) / (closing * self.bearing_interval_s)
        t_orbit = np.maximum(t - (d - orbit_km) / closing, 0.0)
        orbit = t_orbit / self.bearing_interval_s * self._per_bearing(np.asarray(orbit_km))
        return approach + orbit

    def cost_to_go(
        self,
        observer_xy: ArrayLike,
        target_xy: ArrayLike,
        speed: float,
        remaining_s: ArrayLike,
    ) -> NDArray[np.float64]:
        """The gain per bearing at the current range, for every bearing left."""
        rel = np.asarray(target_xy, dtype=float) - np.asarray(observer_xy, dtype=float)
        r = np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
        return self._per_bearing(r) * (np.asarray(remaining_s, dtype=float)
                                       / self.bearing_interval_s)

    def for_belief(self, cov_xy: NDArray[np.float64], range_floor_km: float) -> LogDetReward:
        """This reward against the belief's position covariance ``(2, 2)`` (km²)."""
        c = np.asarray(cov_xy, dtype=float)
        return replace(
            self, cov_xy=(float(c[0, 0]), float(c[0, 1]), float(c[1, 1])),
            range_floor_km=range_floor_km,
        )
