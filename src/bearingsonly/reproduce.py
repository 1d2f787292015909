"""``bearingsonly reproduce``: the paper's section 7, every scenario, figure and report.

:func:`reproduce` runs, through the campaign engine (:mod:`bearingsonly.montecarlo`),

* every built-in scenario (:data:`SCENARIOS`) with every real strategy (:data:`STRATEGY_CASES`:
  ``mdp``, ``greedy``, ``dopt``, ``perpendicular``, ``random``, ``fixed``) and the
  reference ``oracle`` (the planning limit flown), all with the CKF, so that every
  scenario has its strategy comparison (paper figures 13-14) and its distance to the
  limit; in scenario 4 also the filter comparison (``mdp`` with ``ukf`` and ``ekf``,
  figure 15), each filter driving its own planner;
* the accuracy/threat-exposure trade-off: scenario 4 with ``mdp`` and ``greedy`` at
  every ε of :data:`SWEEP_EPSILONS` (:func:`epsilon_sweep`, ``sweep_runs`` runs each);
* beyond the paper, ``three_targets`` (three targets among threats, ``[reward] targets
  = "worst"``) and a second campaign of it with the other criterion
  (:data:`TARGETS_SUM_CASES`, into ``out/three_targets_sum/``): the index's sum/worst
  trade-off figure per target;

then writes each scenario's figures and ``report.html`` (:func:`bearingsonly.report.
write_report`) into ``out/<scenario>/`` and the index ``out/report.html`` with the
cross-scenario figures (3, 7, 11, 12) and scenario 4's comparisons (13, 14, 15).

The wall time of every stage is recorded in ``out/timings.json``::

    {"runs": 100, "seed": 0, "workers": null, "total_s": 512.3,
     "stages": [{"stage": "campaign", "scenario": "scenario1", "wall_s": 40.2}, ...]}

with the stages ``campaign``, ``figures`` and ``report`` per scenario and ``figures``
and ``report`` of the index (scenario ``"index"``).

Decisions (not fixed by the issue)
----------------------------------
* Every scenario's campaign uses the same root ``seed``; the scenarios are different
  worlds, so sharing the seed couples nothing, and each one alone can be rerun with
  ``bearingsonly run <scenario> --seed <seed>`` to the same numbers.
* A reproduction resumes by default: rerun into the same ``out`` (after an interruption,
  or with more runs), each campaign computes only its missing runs. The campaign engine
  accepts this only when the scenario, seed and cases are unchanged, and then the runs
  it reuses are bit for bit the ones it would compute (docs/design.rst, "Seeds"), so resuming never
  mixes results of different inputs. The campaign stages of ``timings.json`` record
  ``computed_runs`` and ``reused_runs``.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from bearingsonly import report
from bearingsonly.atomic import atomic_write_text

__all__ = [
    "SCENARIO4_CASES",
    "SCENARIOS",
    "STRATEGY_CASES",
    "SWEEP_EPSILONS",
    "TARGETS_SUM_CASES",
    "cases_for",
    "epsilon_sweep",
    "reproduce",
    "tradeoff_point",
]

#: The paper's seven scenarios and, beyond the paper, three targets among threats and
#: scenario 4 with a final waypoint and a stand-off (``scenario4_goal``), by built-in name.
SCENARIOS: tuple[str, ...] = (
    "scenario1",
    "scenario2",
    "scenario3",
    "scenario4",
    "scenario4b",
    "scenario5",
    "scenario6",
    "three_targets",
    "scenario4_goal",
)

#: The three-target scenario's second campaign: the planners with ``[reward] targets =
#: "sum"`` (the scenario itself flies ``"worst"``), for the sum/worst trade-off figure.
TARGETS_SUM_CASES: tuple[tuple[str, str], ...] = (("mdp", "ckf"), ("greedy", "ckf"),
                                                 ("dopt", "ckf"))

#: Every scenario's cases: the real strategies and the planning limit flown, with the CKF.
STRATEGY_CASES: tuple[tuple[str, str], ...] = (
    ("mdp", "ckf"),
    ("greedy", "ckf"),
    ("dopt", "ckf"),
    ("perpendicular", "ckf"),
    ("random", "ckf"),
    ("fixed", "ckf"),
    ("oracle", "ckf"),
)

#: Scenario 4's cases: the strategy comparison and the filter comparison (figure 15),
#: ``mdp × ckf`` shared by both.
SCENARIO4_CASES: tuple[tuple[str, str], ...] = (
    *STRATEGY_CASES,
    ("mdp", "ukf"),
    ("mdp", "ekf"),
)

#: Threat weights ε of (23) swept for the trade-off figure (scenario 4). ε = 0.001 is
#: the paper's; with km, s and degrees the threat term matters against the closing
#: terminal value (~300 per km closed) only from ε ~ 10 on.
SWEEP_EPSILONS: tuple[float, ...] = (0.001, 1.0, 10.0, 100.0, 1000.0)


def cases_for(name: str) -> tuple[tuple[str, str], ...]:
    """The (strategy, filter) cases :func:`reproduce` runs in scenario ``name``."""
    return SCENARIO4_CASES if name == "scenario4" else STRATEGY_CASES


def epsilon_sweep(
    out: str | Path,
    runs: int,
    seed: int = 0,
    workers: int | None = None,
    *,
    scenario: str = "scenario4",
    strategies: tuple[str, ...] = ("mdp", "greedy"),
    epsilons: tuple[float, ...] = SWEEP_EPSILONS,
    resume: bool = True,
) -> dict[str, list[tuple[float, float, float]]]:
    """Campaigns of ``scenario`` at every ε; the points of :func:`plots.plot_tradeoff`.

    Each ε gets its own campaign in ``out/eps_<ε>/`` (no planning limit: it does
    not depend on ε). Returns, per strategy, ``(ε, exposure, final RMSE)`` with the
    exposure ``∫ V dτ`` = the mean threat cost over ε (km⁻¹ s).
    """
    from bearingsonly.config import parse_scenario
    from bearingsonly.montecarlo import run_campaign
    from bearingsonly.scenarios import resolve_scenario

    base = resolve_scenario(scenario).model_dump(exclude_unset=True)
    points: dict[str, list[tuple[float, float, float]]] = {s: [] for s in strategies}
    for eps in epsilons:
        spec = {**base, "name": f"{scenario}_eps{eps:g}",
                "reward": {**base.get("reward", {}), "epsilon": eps},
                "planner": {**base.get("planner", {}), "limit_width": 0}}
        result = run_campaign(
            parse_scenario(spec), runs=runs, seed=seed, cases=[(s, "ckf") for s in strategies],
            workers=workers, out=Path(out) / f"eps_{eps:g}", resume=resume,
        )
        for case in result.summary["cases"]:
            points[case["strategy"]].append(tradeoff_point(case, eps))
    return points


def tradeoff_point(case: dict[str, Any], eps: float) -> tuple[float, float, float]:
    """``(ε, exposure, final RMSE)`` of one ``summary.json`` case of a sweep campaign.

    The exposure ``∫ V dτ`` is the case's mean threat cost over ε (km⁻¹ s; 0 when the
    case met no threat).
    """
    return eps, (case["threat_cost"] or 0.0) / eps, case["final_rmse_km"]


def reproduce(
    runs: int = 100,
    out: str | Path = Path("results/reproduce"),
    workers: int | None = None,
    seed: int = 0,
    scenarios: Iterable[str] | None = None,
    *,
    resume: bool = True,
    verbose: bool = True,
    sweep_runs: int | None = None,
) -> Path:
    """Run every scenario, write every figure, report and the index (module notes).

    Parameters
    ----------
    runs : int
        Monte Carlo runs per case (paper: 100).
    out : str or Path
        Output directory; scenario ``s`` goes to ``out/s/``.
    workers : int, optional
        Worker processes of the campaign engine (its default when None). Results do
        not depend on it (seeds per run, docs/design.rst "Seeds").
    seed : int
        Root seed of every campaign.
    scenarios : iterable of str, optional
        Built-in scenario names (default :data:`SCENARIOS`, all nine).
    resume : bool
        Continue the campaigns already in ``out`` (module notes); False makes an
        existing campaign directory an error.
    verbose : bool
        Print one line per stage to standard error.
    sweep_runs : int, optional
        Runs per ε of the trade-off sweep (default ``max(2, runs // 10)``; 0 skips it).

    Returns
    -------
    Path
        ``out/report.html``.
    """
    # Imported here: the engine and the scenario registry are heavier than this module
    # and are only needed once a reproduction actually runs.
    from bearingsonly.montecarlo import run_campaign
    from bearingsonly.scenarios import resolve_scenario

    names = list(SCENARIOS if scenarios is None else scenarios)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    stages: list[dict[str, Any]] = []
    start = time.perf_counter()

    def stage(kind: str, scenario: str, t0: float, **extra: Any) -> None:
        wall = time.perf_counter() - t0
        stages.append({"stage": kind, "scenario": scenario, "wall_s": round(wall, 3), **extra})
        if verbose:
            print(f"{scenario}: {kind} {wall:.1f} s", file=sys.stderr, flush=True)

    # Resolve every name before the first (long) campaign: a typo fails at once.
    resolved = [(name, resolve_scenario(name)) for name in names]
    dirs = []
    for name, scenario in resolved:
        d = root / name
        t0 = time.perf_counter()
        result = run_campaign(
            scenario, runs=runs, seed=seed, cases=cases_for(name), workers=workers, out=d,
            resume=resume,
        )
        stage("campaign", name, t0, computed_runs=result.computed, reused_runs=result.reused)
        t0 = time.perf_counter()
        campaign = report.load_campaign(d)
        figures = report.make_figures(d, campaign)
        stage("figures", name, t0)
        t0 = time.perf_counter()
        report.render_report(d, figures, campaign)
        stage("report", name, t0)
        dirs.append(d)

    targets = []
    if "three_targets" in names:
        three = dict(resolved)["three_targets"]
        t0 = time.perf_counter()
        other = "sum" if three.reward.targets == "worst" else "worst"
        result = run_campaign(
            three.with_overrides({"name": f"three_targets_{other}",
                                  "reward.targets": other, "planner.limit_width": 0}),
            runs=runs, seed=seed, cases=TARGETS_SUM_CASES, workers=workers,
            out=root / f"three_targets_{other}", resume=resume,
        )
        stage("campaign", f"three_targets_{other}", t0, computed_runs=result.computed,
              reused_runs=result.reused)
        targets = [report.load_campaign(root / "three_targets").summary, result.summary]
    sweep = None
    n_sweep = max(2, runs // 10) if sweep_runs is None else sweep_runs
    if n_sweep > 0 and "scenario4" in names:
        t0 = time.perf_counter()
        sweep = epsilon_sweep(root / "sweep", n_sweep, seed, workers, resume=resume)
        stage("campaign", "epsilon_sweep", t0, runs=n_sweep)
    t0 = time.perf_counter()
    campaigns = [report.load_campaign(d) for d in dirs]
    index_figures = report.make_index_figures(root, campaigns, sweep=sweep, targets=targets,
                                              sweep_runs=n_sweep)
    stage("figures", "index", t0)
    t0 = time.perf_counter()
    timings = {"runs": runs, "seed": seed, "workers": workers, "stages": stages}
    timings["total_s"] = round(time.perf_counter() - start, 3)
    path = report.write_index(
        root, dirs, figures=index_figures, timings=timings, campaigns=campaigns
    )
    stage("report", "index", t0)
    timings["total_s"] = round(time.perf_counter() - start, 3)
    atomic_write_text(root / "timings.json", json.dumps(timings, indent=2) + "\n")
    return path
