"""The campaign summary (``summary.json``): metrics per case, streamed over the runs."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bearingsonly.config import Scenario
from bearingsonly.metrics import (
    accumulated_information,
    keepout_violations,
    leg_threat_distance,
    plan_time_ms_median,
    squared_position_error,
)
from bearingsonly.montecarlo.records import BLOCK, LIMIT_VARIABLES, RUN_VARIABLES, target_axis
from bearingsonly.threats import ThreatField

__all__ = ["DIVERGENCE_FACTOR", "Accumulator", "mission_terms", "summarize"]

#: A run has diverged when its final error exceeds this many times its final PCRLB
#: (or is not finite).
DIVERGENCE_FACTOR = 10.0


def mission_terms(scenario: Scenario) -> dict[str, Any]:
    """The ``[mission]`` keywords of :class:`Accumulator` for a scenario (empty without one)."""
    if scenario.mission is None:
        return {}
    return {
        "goal": scenario.goal(),
        "goal_radius_km": scenario.goal_radius_km(),
        "arrive_step": round(scenario.arrive_by_s() / scenario.dt_s),
        "standoff_km": scenario.standoff_km(),
    }


class Accumulator:
    """Streaming reductions over runs (fed in run order, so the bits never vary).

    Per-target quantities are kept with a target axis, ``(C, T, K+1)``; with one
    target the outputs drop it again (the single-target layout). ``goal`` (km, shape
    (2,)), ``goal_radius_km``, ``arrive_step`` and ``standoff_km`` are the scenario's
    ``[mission]`` (:func:`mission_terms`): the closest step position to the goal up to
    the deadline step, and the steps whose true range to a target is below the
    stand-off, are counted per case.
    """

    def __init__(self, n_cases: int, steps: int, field: ThreatField, n_targets: int = 1,
                 names: Sequence[str] = (), weights: Sequence[float] = (),
                 criterion: str | None = None, *,
                 goal: NDArray[np.float64] | None = None, goal_radius_km: float = 0.0,
                 arrive_step: int = 0, standoff_km: float = 0.0) -> None:
        T = n_targets
        self.criterion = criterion
        shape = (n_cases, T, steps + 1)
        self.field = field
        self.goal = goal
        self.goal_radius_km = goal_radius_km
        self.arrive_step = arrive_step
        self.standoff_km = standoff_km
        self.goal_miss: list[NDArray[np.float64]] = []
        self.standoff_violations = np.zeros(n_cases, dtype=np.int64)
        self.n_targets = T
        self.names = tuple(names) or (("target",) if T == 1 else
                                      tuple(f"target{t}" for t in range(T)))
        self.weights = np.asarray(weights if len(weights) else np.ones(T), dtype=float)
        self.runs = 0
        self.sq = np.zeros(shape)
        self.sq_x = np.zeros(shape)
        self.sq_y = np.zeros(shape)
        self.b2 = np.zeros(shape)
        self.b2_x = np.zeros(shape)
        self.b2_y = np.zeros(shape)
        self.info = np.zeros((n_cases, T))
        self.threat = np.zeros(n_cases)
        self.min_distance = np.full(n_cases, np.inf)
        self.violations = np.zeros(n_cases, dtype=np.int64)
        self.nees_sum = np.zeros((n_cases, T))
        self.nees_count = np.zeros((n_cases, T), dtype=np.int64)
        self.plan: list[list[NDArray[np.float64]]] = [[] for _ in range(n_cases)]
        # Per-run values (R per case and target: small next to the per-step arrays).
        self.per_run: dict[str, list[NDArray[np.float64]]] = {
            k: [] for k in ("objective", "final_error", "final_pcrlb", "final_range",
                            "min_range")
        }
        self.limit_final: list[float] = []
        self.limit_min_range: list[float] = []

    def add(self, rec: Mapping[str, NDArray[Any]]) -> None:
        T = self.n_targets

        def tgt(name: str) -> NDArray[Any]:
            return target_axis(rec, name, T)

        truth, est = tgt("truth"), tgt("estimate")  # (C, T, K+1, 4)
        d = est[..., :2] - truth[..., :2]
        self.sq += squared_position_error(truth, est)
        self.sq_x += d[..., 0] * d[..., 0]
        self.sq_y += d[..., 1] * d[..., 1]
        b, bxy = tgt("pcrlb_run"), tgt("pcrlb_axis_run")
        self.b2 += b * b
        self.b2_x += bxy[..., 0] * bxy[..., 0]
        self.b2_y += bxy[..., 1] * bxy[..., 1]
        information = tgt("information")[..., 1:]  # (C, T, K)
        self.info += accumulated_information(information)
        self.threat += np.nansum(rec["threat_cost"][:, 1:], axis=-1)
        observer = rec["observer"]
        self.min_distance = np.minimum(
            self.min_distance, np.min(leg_threat_distance(observer, self.field), axis=-1)
        )
        self.violations += np.sum(keepout_violations(observer, self.field), axis=-1)
        nees = tgt("nees")[..., 1:]  # steps with a measurement (metrics.nees_mean)
        finite = ~np.isnan(nees)
        self.nees_sum += np.where(finite, nees, 0.0).sum(axis=-1)
        self.nees_count += finite.sum(axis=-1)
        for c, times in enumerate(rec["plan_time_s"]):
            self.plan[c].append(times[~np.isnan(times)])
        err = np.sqrt(squared_position_error(truth[..., -1:, :], est[..., -1:, :]))[..., 0]
        rel = truth[..., :2] - observer[:, None]  # (C, T, K+1, 2)
        rng = np.hypot(rel[..., 0], rel[..., 1])  # (C, T, K+1)
        # (23) along the flown path: the weighted information of every target minus the
        # threat cost (with one target, weight 1: the single-target objective).
        weighted = information if T == 1 else information * self.weights[:, None]
        self.per_run["objective"].append(
            np.nansum(weighted.sum(axis=1) - rec["threat_cost"][:, 1:], axis=-1)
        )
        self.per_run["final_error"].append(err)
        self.per_run["final_pcrlb"].append(b[..., -1])
        self.per_run["final_range"].append(rng[..., -1])
        self.per_run["min_range"].append(rng[..., 1:].min(axis=-1))  # steps with a bearing
        if self.goal is not None:
            to_goal = observer[:, : self.arrive_step + 1] - self.goal
            self.goal_miss.append(np.hypot(to_goal[..., 0], to_goal[..., 1]).min(axis=-1))
        if self.standoff_km > 0:
            # Run-steps (steps with a bearing) inside the stand-off of any target: a step
            # inside two targets' counts once, as with one target.
            self.standoff_violations += np.sum(
                np.any(rng[:, :, 1:] < self.standoff_km, axis=1), axis=-1)
        if "limit_pcrlb" in rec:
            # Several targets: the largest final bound (what planning_efficiency divides
            # by; the limit minimises its [reward] targets criterion, weighted).
            self.limit_final.append(float(np.max(target_axis(rec, "limit_pcrlb", T, 0)[:, -1])))
            self.limit_min_range.append(float(rec["limit_min_range"]))
        self.runs += 1

    def per_step(self) -> dict[str, NDArray[np.float64]]:
        """Per-step statistics, ``(C, K+1)`` with one target, ``(C, T, K+1)`` with more."""
        R = self.runs
        out = {
            "rmse": np.sqrt(self.sq / R),
            "rmse_x": np.sqrt(self.sq_x / R),
            "rmse_y": np.sqrt(self.sq_y / R),
            "pcrlb": np.sqrt(self.b2 / R),
            "pcrlb_x": np.sqrt(self.b2_x / R),
            "pcrlb_y": np.sqrt(self.b2_y / R),
        }
        return {k: v[:, 0] for k, v in out.items()} if self.n_targets == 1 else out

    def summary(
        self, scenario: str, seed: int, cases: Sequence[tuple[str, str]]
    ) -> dict[str, Any]:
        R = self.runs
        s = {k: np.sqrt(v / R) for k, v in (("rmse", self.sq), ("rmse_x", self.sq_x),
                                            ("rmse_y", self.sq_y), ("pcrlb", self.b2))}
        per_run = {k: np.stack(v, axis=-1) for k, v in self.per_run.items()}  # (C, [T,] R)
        limit = np.asarray(self.limit_final, dtype=float)
        limit_rms = float(np.sqrt(np.mean(limit**2))) if limit.size else math.nan
        entries = []
        for c, (strategy, filt) in enumerate(cases):
            # The headline keys of several targets are the worst target's: the largest
            # final RMSE (the first of ties).
            w = int(np.argmax(np.nan_to_num(s["rmse"][c, :, -1], nan=np.inf)))
            count = int(self.nees_count[c].sum())
            err, bound = per_run["final_error"][c], per_run["final_pcrlb"][c]  # (T, R)
            bad = ~np.isfinite(err) | (err > DIVERGENCE_FACTOR * bound)
            diverged = int(np.sum(bad.any(axis=0)))
            info = self.info[c] / R
            # planning_efficiency compares like with like: the limit's value is, per run,
            # the largest final bound over the targets (RMS over runs), so the case's is
            # too. With one target that is final_pcrlb_km itself.
            comparable = (s["pcrlb"][c, 0, -1] if self.n_targets == 1
                          else np.sqrt(np.mean(np.max(bound, axis=0) ** 2)))
            entry = {
                "strategy": strategy,
                "filter": filt,
                "final_rmse_km": _num(s["rmse"][c, w, -1]),
                "mean_rmse_km": _num(np.mean(s["rmse"][c, w])),
                "final_rmse_x_km": _num(s["rmse_x"][c, w, -1]),
                "final_rmse_y_km": _num(s["rmse_y"][c, w, -1]),
                "final_pcrlb_km": _num(s["pcrlb"][c, w, -1]),
                "fisher_information": _num(info[0] if self.n_targets == 1
                                           else np.sum(self.weights * info)),
                "threat_cost": _num(self.threat[c] / R),
                "min_threat_distance_km": _num(self.min_distance[c]),
                "keepout_violations": int(self.violations[c]),
                "nees_mean": _num(self.nees_sum[c].sum() / count) if count else None,
                "plan_time_ms_median": _num(
                    plan_time_ms_median(np.concatenate(self.plan[c] or [np.zeros(0)]))
                ),
                "planning_s_per_run": _num(
                    np.mean([t.sum() for t in self.plan[c]]) if self.plan[c] else 0.0
                ),
                "objective_median": _num(np.median(per_run["objective"][c])),
                "final_error_median_km": _num(np.median(err[w])),
                "final_error_p95_km": _num(np.percentile(err[w], 95)),
                "final_error_max_km": _num(np.max(err[w])),
                "final_range_median_km": _num(np.median(per_run["final_range"][c, w])),
                "min_range_median_km": _num(np.median(per_run["min_range"][c, w])),
                "diverged_runs": diverged,
                "planning_efficiency": _num(comparable / limit_rms),
                "targets": [
                    {
                        "name": self.names[t],
                        "weight": float(self.weights[t]),
                        "final_rmse_km": _num(s["rmse"][c, t, -1]),
                        "final_pcrlb_km": _num(s["pcrlb"][c, t, -1]),
                        "mean_rmse_km": _num(np.mean(s["rmse"][c, t])),
                        "final_error_median_km": _num(np.median(err[t])),
                        "fisher_information": _num(info[t]),
                    }
                    for t in range(self.n_targets)
                ],
            }
            if self.n_targets > 1:
                entry["worst_target"] = self.names[w]
            if self.goal is not None:
                miss = np.stack(self.goal_miss, axis=1)[c]  # (R,)
                entry["goal_reached_runs"] = int(np.sum(miss <= self.goal_radius_km))
                entry["goal_miss_max_km"] = _num(np.max(miss))
            if self.standoff_km > 0:
                entry["standoff_violations"] = int(self.standoff_violations[c])
            entries.append(entry)
        out = {
            "scenario": scenario,
            "runs": R,
            "seed": seed,
            "limit_final_pcrlb_km": _num(limit_rms),
            "limit_min_range_km": _num(
                np.min(self.limit_min_range) if self.limit_min_range else math.nan
            ),
            "cases": entries,
        }
        if self.n_targets > 1:
            out["reward_targets"] = self.criterion
        return out


def _num(x: Any) -> float | None:
    """A JSON number: NaN and infinities (no data, no threats) become ``null``."""
    v = float(x)
    return v if math.isfinite(v) else None


def summarize(dataset: Any, scenario: Scenario) -> dict[str, Any]:
    """The campaign summary (``summary.json``) of a results dataset.

    Parameters
    ----------
    dataset : xarray.Dataset
        A ``results.nc`` layout (module notes); runs are read a block at a time.
    scenario : Scenario
        The campaign's scenario (for its threats).

    Returns
    -------
    dict
        ``{"scenario", "runs", "seed", "limit_final_pcrlb_km", "limit_min_range_km",
        "cases": [...]}``; each case holds ``strategy``,
        ``filter``, ``final_rmse_km`` (33) at the last step, ``mean_rmse_km`` (mean of (33)
        over steps 0..K), ``final_rmse_x_km``, ``final_rmse_y_km``, ``final_pcrlb_km``
        (:func:`bearingsonly.metrics.rms_bound`), ``fisher_information`` (the reward's
        information term accumulated, mean over runs: (19), or the log-det gain in
        nats with ``[reward] name = "logdet"``), ``threat_cost`` (ε∫V, mean over runs),
        ``min_threat_distance_km`` (legs, all runs; ``null`` without threats),
        ``keepout_violations`` (violating run-steps), ``nees_mean`` (runs and steps
        1..K), ``plan_time_ms_median`` (``null`` when nothing planned),
        ``planning_s_per_run`` (planning wall time of a run, mean), and over the runs'
        values: ``objective_median`` (accumulated (23), information minus threat
        cost, along the flown path), ``final_error_median_km``,
        ``final_error_p95_km``, ``final_error_max_km``, ``final_range_median_km``,
        ``min_range_median_km`` (closest range of a bearing), ``diverged_runs``
        (final error above :data:`DIVERGENCE_FACTOR` × the run's final PCRLB, or
        not finite) and ``planning_efficiency`` (``final_pcrlb_km`` over the
        planning limit's, root mean square over the same runs; ``null`` without a
        limit; several targets below). With a ``[mission]`` goal also
        ``goal_reached_runs`` (runs with a step position inside the goal radius at or
        before the deadline) and ``goal_miss_max_km`` (over the runs, the closest such
        step position's distance to the goal); with a stand-off
        ``standoff_violations`` (run-steps 1..K whose *true* range is below
        ``standoff_km``). Top level: ``limit_final_pcrlb_km`` (that RMS) and
        ``limit_min_range_km`` (closest range on any run's limit trajectory). The same
        function as the campaign's, so the result is identical to its ``summary.json``.

        Every case also has ``targets``: per target ``name``, ``weight``,
        ``final_rmse_km``, ``final_pcrlb_km``, ``mean_rmse_km``,
        ``final_error_median_km`` and ``fisher_information`` (one entry with one
        target). With several targets the case's own keys are the *worst* target's
        (largest final RMSE, named by ``worst_target``): ``final_rmse_km``,
        ``mean_rmse_km``, ``final_rmse_x_km``, ``final_rmse_y_km``,
        ``final_pcrlb_km``, ``final_error_*``, ``final_range_median_km`` and
        ``min_range_median_km``; ``fisher_information``
        is the weighted sum over the targets, ``objective_median`` the weighted
        information minus the threat cost, ``nees_mean`` the mean over every target,
        ``diverged_runs`` the runs in which any target diverged. The limit's value
        ``limit_final_pcrlb_km`` is, per run, the largest final bound over the targets
        (root mean square over the runs), and ``planning_efficiency`` divides the case's
        bound taken the same way by it: the largest target's, which need not be the
        worst-RMSE target of ``final_pcrlb_km``. The top level then has ``reward_targets``.
    """
    cases = [
        (str(s), str(f))
        for s, f in zip(dataset["strategy"].values, dataset["filter"].values, strict=True)
    ]
    R = int(dataset.sizes["run"])
    T = int(dataset.sizes.get("target", 1))
    acc = Accumulator(
        len(cases), int(dataset.sizes["step"]) - 1, scenario.threat_field(), n_targets=T,
        names=[str(n) for n in dataset["target"].values] if T > 1 else scenario.target_names(),
        weights=(np.asarray(dataset["target_weight"].values) if T > 1
                 else scenario.target_weights()),
        criterion=str(dataset.attrs.get("reward_targets", scenario.reward.targets)),
        **mission_terms(scenario),
    )
    for r0 in range(0, R, BLOCK):
        r1 = min(r0 + BLOCK, R)
        block = {
            name: np.asarray(dataset[name].isel(run=slice(r0, r1)).values, dtype=var.dtype)
            for name, var in RUN_VARIABLES.items()
        }
        for name, var in LIMIT_VARIABLES.items():
            if name in dataset:  # files written before the limit existed have none
                block[name] = np.asarray(
                    dataset[name].isel(run=slice(r0, r1)).values, dtype=var.dtype
                )
        for i in range(r1 - r0):
            acc.add({name: a[i] if name in LIMIT_VARIABLES else a[:, i]
                     for name, a in block.items()})
    return acc.summary(str(dataset.attrs.get("scenario", scenario.name)),
                       int(dataset.attrs["seed"]), cases)
