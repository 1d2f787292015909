"""Run execution: the seed of a run and the closed-loop flights of all its cases."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bearingsonly.config import Scenario
from bearingsonly.montecarlo.errors import RunError
from bearingsonly.montecarlo.records import empty_record
from bearingsonly.planning.limit import Limit
from bearingsonly.simulation import (
    limit_shared_by_runs,
    run_limit,
    simulate,
    target_world_draws,
)

__all__ = ["run_one", "run_seed"]


def run_seed(seed: int, run: int) -> np.random.SeedSequence:
    """Seed of run ``run``: ``SeedSequence(seed, spawn_key=(run,))``.

    Equal to ``SeedSequence(seed).spawn(runs)[run]`` for any ``runs > run``.
    """
    return np.random.SeedSequence(seed, spawn_key=(run,))


@functools.lru_cache(maxsize=4)
def _shared_limit(scenario: Scenario) -> Limit:
    """The limit of a scenario whose runs all share it (:func:`limit_shared_by_runs`).

    Computed once per process from any run's draws (run 0 of seed 0), with read-only
    arrays: a campaign of a static target computes one beam search, not one per run.
    """
    limit = run_limit(scenario, target_world_draws(scenario, run_seed(0, 0)))
    for value in vars(limit).values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return limit


def _run_limit(scenario: Scenario, seed: int, run: int) -> Limit:
    if limit_shared_by_runs(scenario):
        return _shared_limit(scenario)
    return run_limit(scenario, target_world_draws(scenario, run_seed(seed, run)))


def run_one(
    scenario: Scenario, cases: Sequence[tuple[str, str]], seed: int, run: int
) -> dict[str, NDArray[Any]]:
    """Fly every case of run ``run`` on the same draws; the campaign's unit of work.

    Parameters
    ----------
    scenario : Scenario
    cases : sequence of (strategy, filter)
    seed : int
        Root seed of the campaign.
    run : int
        Run index ``r`` (its seed is :func:`run_seed`).

    Returns
    -------
    dict of ndarray
        :data:`RUN_VARIABLES`, each with a leading case axis, e.g. ``truth (C, K+1, 4)``
        (``(C, T, K+1, 4)`` with T > 1 targets: :func:`~.records.empty_record`).

    Raises
    ------
    RunError
        When a simulation raises; the message names the run and the case.
    """
    rec = empty_record(scenario, len(cases))
    multi = scenario.n_targets > 1
    limit = None
    if scenario.planner.limit_width > 0:
        # One limit per run: every case flies the same truth (one per campaign when
        # every run has the same truth and prior, limit_shared_by_runs).
        try:
            limit = _run_limit(scenario, seed, run)
        except Exception as exc:
            raise RunError(f"run {run}, planning limit: {type(exc).__name__}: {exc}") from exc
        rec["limit_pcrlb"][:] = limit.target_pcrlb if multi else limit.pcrlb
        rec["limit_observer"][:] = limit.observer
        rec["limit_min_range"][...] = limit.min_range_km
    for c, (strategy, filt) in enumerate(cases):
        try:
            res = simulate(scenario, strategy, filt, run_seed(seed, run), limit=limit)
        except Exception as exc:  # a failure anywhere in one run: name it, keep the cause
            raise RunError(
                f"run {run}, case {strategy}/{filt}: {type(exc).__name__}: {exc}"
            ) from exc
        for t, track in enumerate(res.targets):
            at = (c, t) if multi else (c,)
            rec["truth"][at] = track.truth
            rec["estimate"][at] = track.estimate
            rec["estimate_std"][at] = np.sqrt(np.diagonal(track.covariance, axis1=-2, axis2=-1))
            rec["estimate_cov_xy"][at] = track.covariance[:, 0, 1]
            rec["bearings"][at] = track.bearings
            rec["information"][(*at, slice(1, None))] = track.information
            rec["nees"][at] = track.nees
            rec["pcrlb_run"][at] = track.pcrlb
            # Per-axis bound of this run's path and prior (the filter's: P0 or bearing_range).
            rec["pcrlb_axis_run"][at] = track.pcrlb_axis
        rec["observer"][c] = res.observer
        rec["course"][c] = res.course
        rec["action"][c, 1:] = res.action
        rec["threat_cost"][c, 1:] = res.threat_cost
        times = np.asarray(res.plan_time_s, dtype=float)
        rec["plan_time_s"][c, : times.size] = times
    return rec
