"""Every strategy in every built-in scenario, against the planning limit (part of
``bench_planning``).

For each built-in scenario a campaign of ``BENCH_STRATEGY_RUNS`` runs (default 100)
flies the cases of :data:`bearingsonly.reproduce.STRATEGY_CASES` (mdp, greedy, dopt,
perpendicular, random, fixed and the limit flown, all × CKF) on paired seeds, and
the table gives, per scenario and strategy, the final RMSE, the p95 and maximum
final error, the median objective (23), the planning efficiency (final PCRLB over
the limit's), the closest range, the diverged runs, the median plan time and the
planning time of a whole run. ``BENCH_STRATEGY_FROM=DIR`` reads the campaigns of an
existing ``bearingsonly reproduce --out DIR`` instead of running them (the same
summaries, no recomputation); ``BENCH_STRATEGY_NOTE`` adds a sentence on their
provenance to the table's head.

A second table says which differences the runs can resolve: per scenario, ``mdp``
against the best baseline (lowest final RMSE among the real strategies), the ratios of
the final RMSE, the p95 final error and the median objective with 95 % paired
bootstrap intervals (runs resampled together, 4,000 resamples, seed 0).

A third, when an ε sweep is at hand (``BENCH_SWEEP_FROM=DIR``, the ``out`` of
:func:`bearingsonly.reproduce.epsilon_sweep`; by default the ``sweep/`` of
``BENCH_STRATEGY_FROM``), gives mdp's and greedy's exposure and final RMSE at every ε
and judges the goal that mdp's curve lies below greedy's (:func:`below_curve`).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from bearingsonly.reproduce import SCENARIOS, STRATEGY_CASES, tradeoff_point
from benchmarks import markdown_table

#: The strategies mdp is held against (the real baselines).
BASELINES = ("greedy", "dopt", "perpendicular", "random", "fixed")
RESAMPLES = 4000


def _per_run(out: Path) -> dict[str, dict[str, np.ndarray]]:
    """Per (strategy × ckf) case: final errors ``(R,)`` or ``(T, R)`` and objectives ``(R,)``."""
    from bearingsonly.montecarlo import load_results

    with load_results(out) as ds:
        strategies = [str(v) for v in ds["strategy"].values]
        filters = [str(v) for v in ds["filter"].values]
        truth = np.asarray(ds["truth"].isel(step=-1).values)  # (C, R, [T,] 4)
        est = np.asarray(ds["estimate"].isel(step=-1).values)
        info = np.asarray(ds["information"].values)[..., 1:]  # (C, R, [T,] K)
        threat = np.asarray(ds["threat_cost"].values)[..., 1:]  # (C, R, K)
        weights = (np.asarray(ds["target_weight"].values) if "target_weight" in ds
                   else np.ones(1))
    err = np.hypot(est[..., 0] - truth[..., 0], est[..., 1] - truth[..., 1])  # (C, R[, T])
    if info.ndim == 4:  # several targets: (C, R, T, K), the weighted sum (23)
        info = np.einsum("crtk,t->crk", info, weights)
    objective = np.nansum(info - threat, axis=-1)
    out_cases: dict[str, dict[str, np.ndarray]] = {}
    for c, (s, f) in enumerate(zip(strategies, filters, strict=True)):
        if f == "ckf":
            e = err[c][None] if err.ndim == 2 else err[c].T  # (T, R), T = 1 for one target
            out_cases[s] = {"error": e, "objective": objective[c]}
    return out_cases


def _summaries(root: Path | None, runs: int) -> tuple[dict[str, dict], dict[str, dict]]:
    out: dict[str, dict] = {}
    per_run: dict[str, dict] = {}
    if root is not None:
        for name in SCENARIOS:
            path = root / name / "summary.json"
            if path.is_file():
                out[name] = json.loads(path.read_text())
                if (root / name / "results.nc").is_file():
                    per_run[name] = _per_run(root / name)
        return out, per_run
    from bearingsonly.montecarlo import run_campaign
    from bearingsonly.scenarios import resolve_scenario

    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            result = run_campaign(resolve_scenario(name), runs=runs, seed=0,
                                  cases=STRATEGY_CASES, workers=2, out=Path(tmp) / name)
            out[name] = result.summary
            per_run[name] = _per_run(Path(tmp) / name)
    return out, per_run


def _rmse(e: np.ndarray) -> np.ndarray:
    """Final RMSE over the runs (last axis) of ``e (T, ..., R)``; the worst target's."""
    return np.sqrt(np.mean(e * e, axis=-1)).max(axis=0)


def _p95(e: np.ndarray) -> np.ndarray:
    """p95 final error over the runs of ``e (T, ..., R)`` of the worst target: the one
    with the largest RMSE in that sample, as ``summary.json``'s ``final_error_p95_km``
    (the largest per-target p95 can be another target's)."""
    worst = np.sqrt(np.mean(e * e, axis=-1)).argmax(axis=0)  # (...)
    p95 = np.percentile(e, 95, axis=-1)  # (T, ...)
    return np.take_along_axis(p95, worst[None], axis=0)[0]


def comparison_rows(per_run: dict[str, dict]) -> list[list[str]]:
    """mdp against the best baseline per scenario, with paired bootstrap intervals."""
    rng = np.random.default_rng(0)
    rows = []
    for name, cases in per_run.items():
        if "mdp" not in cases:
            continue
        base = [b for b in BASELINES if b in cases]
        best = min(base, key=lambda b: float(_rmse(cases[b]["error"])))
        m, b = cases["mdp"], cases[best]
        R = m["objective"].shape[-1]
        idx = rng.integers(0, R, (RESAMPLES, R))
        cells = [name, best]
        for stat in (_rmse, _p95):
            em, eb = m["error"], b["error"]
            point = float(stat(em) / stat(eb))
            ratios = stat(em[..., idx]) / stat(eb[..., idx])  # resamples on the second-last axis
            lo, hi = np.percentile(ratios, [2.5, 97.5])
            cells.append(f"{point:.3f} ({lo:.2f}–{hi:.2f})")
        om, ob = m["objective"], b["objective"]
        point = float(np.median(om) / np.median(ob))
        ratios = np.median(om[idx], axis=-1) / np.median(ob[idx], axis=-1)
        lo, hi = np.percentile(ratios, [2.5, 97.5])
        cells.append(f"{point:.3f} ({lo:.2f}–{hi:.2f})")
        # The median of the paired differences, not the ratio of the medians: which
        # strategy collects more on the same draws, run by run.
        diff = om - ob
        cells.append(f"{(diff > 0).sum()}/{R}, {100 * np.median(diff / np.abs(ob)):+.2f} %")
        rows.append(cells)
    return rows


def below_curve(point: tuple[float, float], curve: list[tuple[float, float]]) -> bool:
    """Whether ``(exposure, rmse)`` lies on or below the piecewise-linear ``curve``.

    ``curve`` is the other strategy's ``(exposure, rmse)`` points; beyond its
    exposure range it continues flat from its end points, so a point of lower
    exposure than all of them must also be at most as high as the least-exposed one.
    """
    xs, ys = zip(*sorted(curve), strict=True)
    return point[1] <= float(np.interp(point[0], xs, ys))


def sweep_section(root: Path) -> str:
    """The accuracy/exposure trade-off of :func:`bearingsonly.reproduce.epsilon_sweep`.

    Per ε: the mean exposure ``∫V dτ`` (threat cost / ε) and the final RMSE of mdp and
    greedy; whether mdp dominates greedy at that ε (both lower or equal); and whether
    mdp's point lies on or below greedy's curve (:func:`below_curve`).
    """
    points: dict[str, list[tuple[float, float, float]]] = {}
    runs = set()
    for d in sorted(root.glob("eps_*"), key=lambda d: float(d.name.removeprefix("eps_"))):
        summary = json.loads((d / "summary.json").read_text())
        runs.add(summary["runs"])
        eps = float(d.name.removeprefix("eps_"))
        for c in summary["cases"]:
            points.setdefault(c["strategy"], []).append(tradeoff_point(c, eps))
    if not {"mdp", "greedy"} <= set(points):
        return ""
    greedy = {e: (x, y) for e, x, y in points["greedy"]}
    curve = list(greedy.values())
    rows, below_all = [], True
    for eps, x, y in points["mdp"]:
        gx, gy = greedy[eps]
        below = below_curve((x, y), curve)
        below_all &= below
        rows.append([f"{eps:g}", f"{x:.3g}", f"{y:.4f}", f"{gx:.3g}", f"{gy:.4f}",
                     "yes" if x <= gx and y <= gy else "no", "yes" if below else "no"])
    table = markdown_table(
        ["ε", "mdp exposure ∫V dτ", "mdp final RMSE km", "greedy exposure", "greedy final RMSE km",
         "mdp dominates", "mdp on or below greedy's curve"], rows)
    n = ", ".join(str(r) for r in sorted(runs))
    return (f"### Accuracy against threat exposure as ε sweeps (scenario 4, {n} runs per point, "
            f"read from `{root}`)\n\n" + table + "\n\n"
            + f"Goal 'mdp's curve lies below greedy's': **{'met' if below_all else 'NOT met'}** "
            "(every mdp point on or below greedy's piecewise-linear curve of final RMSE "
            "against exposure).\n")


def _f(x: object, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def main() -> str:
    src = os.environ.get("BENCH_STRATEGY_FROM")
    runs = int(os.environ.get("BENCH_STRATEGY_RUNS", "100"))
    summaries, per_run = _summaries(Path(src) if src else None, runs)
    rows = []
    for name, s in summaries.items():
        for c in s["cases"]:
            if c["filter"] != "ckf":
                continue
            label = "limit flown (oracle)" if c["strategy"] == "oracle" else c["strategy"]
            rows.append([
                name, label, _f(c["final_rmse_km"], ".4f"), _f(c.get("final_error_p95_km"), ".4f"),
                _f(c.get("final_error_max_km"), ".4f"), _f(c.get("objective_median")),
                _f(c.get("planning_efficiency"), ".2f"), _f(c.get("min_range_median_km"), ".2f"),
                str(c.get("diverged_runs", "-")), str(c["keepout_violations"]),
                _f(c.get("plan_time_ms_median"), ".1f"), _f(c.get("planning_s_per_run"), ".2f"),
            ])
        rows.append([name, "**limit** (knows the truth)", "", "", "", "",
                     _f(s.get("limit_final_pcrlb_km"), ".4f") + " km", _f(
                         s.get("limit_min_range_km"), ".2f"), "", "", "", ""])
    table = markdown_table(
        ["scenario", "strategy × ckf", "final RMSE km", "p95 km", "max km", "objective (23)",
         "PCRLB / limit", "closest range km", "diverged", "keep-out viol.", "plan ms",
         "planning s / run"],
        rows,
    )
    counts = sorted({s["runs"] for s in summaries.values()})
    n = (str(counts[0]) if len(counts) == 1 else
         ", ".join(f"{name} {s['runs']}" for name, s in summaries.items()))
    head = (f"Runs per case: {n}; seed 0, paired (every case of a run sees the same draws). "
            + (f"Read from `{src}`." if src else "Campaigns run by this benchmark.")
            + (" " + os.environ["BENCH_STRATEGY_NOTE"] if os.environ.get("BENCH_STRATEGY_NOTE")
               else ""))
    compare = markdown_table(
        ["scenario", "best baseline", "final RMSE mdp / baseline", "p95 mdp / baseline",
         "objective median mdp / baseline",
         "runs with mdp's objective higher, median paired difference"],
        comparison_rows(per_run),
    )
    note = ("mdp against the best baseline (lowest final RMSE), ratio and 95 % paired "
            f"bootstrap interval ({RESAMPLES} resamples of the runs, the same runs for both): "
            "an interval that contains 1 is a difference these runs cannot resolve.")
    sweep = os.environ.get("BENCH_SWEEP_FROM") or (str(Path(src) / "sweep") if src else "")
    tradeoff = sweep_section(Path(sweep)) if sweep and Path(sweep).is_dir() else ""
    return (head + "\n\n" + table + "\n\n" + note + "\n\n" + compare + "\n"
            + ("\n" + tradeoff if tradeoff else ""))
