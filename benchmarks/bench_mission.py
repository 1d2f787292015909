"""The final waypoint's goals: every strategy arrives in time, clear; the MDP's price.

Issue 10 asks, on the built-in with a final waypoint (``scenario4_goal``), that

* every run of every strategy is inside the goal radius by the deadline, with 0
  keep-out violations;
* the MDP's final RMSE with the goal is within 2 × its RMSE without it, on the same
  scenario (paired seeds: the same truth, noise and initial estimate per run).

One campaign of every strategy on ``scenario4_goal`` (the planning limit flown,
``oracle``, included), then ``mdp`` and the limit on the same scenario without the
goal (``[mission]`` keeps only the stand-off) with the same seed, and, to show how the
price of the goal depends on where it lies, ``mdp`` and the limit flown with the goal
moved toward the target's end position (``GOAL_SWEEP``, fewer runs). Stand-off
violations are counted on the truth.

Environment (for a quicker look; the report states the values used):
``BENCH_MISSION_RUNS`` (default 100), ``BENCH_MISSION_SWEEP_RUNS`` (default 30; 0 =
no sweep), ``BENCH_MISSION_OUT`` (keep the campaigns there instead of a temporary
directory that is removed afterwards; an existing campaign there is resumed).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from bearingsonly.montecarlo import load_results, run_campaign
from bearingsonly.reproduce import STRATEGY_CASES
from bearingsonly.scenarios import resolve_scenario
from benchmarks import machine_info, markdown_table

__all__ = ["main"]

SCENARIO = "scenario4_goal"
SEED = 0
RMSE_FACTOR = 2.0

#: Goals (km) on a line north-west of the target's end (about (82, 100)), from the
#: built-in's first placement (60, 115), 27 km away, to 2.8 km; the built-in's goal,
#: (78, 103), is 5 km away.
GOAL_SWEEP: tuple[tuple[float, float], ...] = (
    (60.0, 115.0), (70.0, 112.0), (75.0, 105.0), (80.0, 102.0))

_NO_GOAL = {"mission.goal_km": None, "mission.arrive_by_s": None,
            "mission.goal_radius_km": None}


def _campaign(scenario, cases, runs, out: Path, tag: str) -> tuple[dict, float, str]:
    load = machine_info()["load"]
    t0 = time.perf_counter()
    result = run_campaign(scenario, runs=runs, seed=SEED, cases=cases, out=out / tag,
                          resume=(out / tag).exists())
    if result.reused:
        # A campaign resumed from an earlier one (e.g. a reproduction's): the wall time
        # here is only the part this invocation computed.
        load += f"; {result.reused} of its runs reused from `{out / tag}`"
    return result.summary, time.perf_counter() - t0, load


def _final_errors(out: Path) -> np.ndarray:
    """Final position errors ``(C, R)`` (km) of a campaign directory."""
    ds = load_results(out)
    d = np.asarray(ds["estimate"].values)[..., -1, :2] - np.asarray(ds["truth"].values)[
        ..., -1, :2]
    return np.hypot(d[..., 0], d[..., 1])


def _rms_final_bound(out: Path, case: int, runs: int) -> float:
    """RMS over the first ``runs`` runs of case ``case``'s final position PCRLB (km)."""
    ds = load_results(out)
    final = np.asarray(ds["pcrlb_run"].values)[case, :runs, -1]
    return float(np.sqrt(np.mean(final**2)))


def main() -> str:
    runs = int(os.environ.get("BENCH_MISSION_RUNS", "100"))
    sweep_runs = int(os.environ.get("BENCH_MISSION_SWEEP_RUNS", "30"))
    keep = os.environ.get("BENCH_MISSION_OUT")
    out = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="bench_mission_"))
    try:
        return _main(runs, sweep_runs, out)
    finally:
        if not keep:
            shutil.rmtree(out, ignore_errors=True)


def _row_goal(c: dict, runs: int) -> list[object]:
    return [
        "limit flown (oracle)" if c["strategy"] == "oracle" else c["strategy"],
        f"{c['goal_reached_runs']}/{runs}", f"{c['goal_miss_max_km']:.3f}",
        c["keepout_violations"], c["standoff_violations"], f"{c['final_rmse_km']:.4f}",
        f"{c['final_pcrlb_km']:.4f}", f"{c['min_range_median_km']:.2f}",
    ]


def _main(runs: int, sweep_runs: int, out: Path) -> str:
    scenario = resolve_scenario(SCENARIO)
    goal, radius = scenario.goal(), scenario.goal_radius_km()
    lines = [
        f"`{SCENARIO}`: goal ({goal[0]:g}, {goal[1]:g}) km, radius {radius:g} km, by "
        f"{scenario.arrive_by_s():g} s; stand-off {scenario.standoff_km():g} km. "
        f"{runs} runs per case, seed {SEED}, paired (every case of a run sees the same "
        "draws), the campaign engine's default workers.",
        "",
    ]
    summary, wall, load = _campaign(scenario, list(STRATEGY_CASES), runs, out, "goal")
    lines += [
        f"### Every strategy (wall {wall:.0f} s, load average at the start {load})", "",
        markdown_table(
            ["strategy × ckf", "inside goal radius by deadline", "max miss km",
             "keep-out viol.", "stand-off viol. (truth, run-steps)", "final RMSE km",
             "final PCRLB km", "closest range km (median)"],
            [_row_goal(c, runs) for c in summary["cases"]],
        ),
        "",
    ]
    arrived = all(c["goal_reached_runs"] == runs for c in summary["cases"])
    clear = all(c["keepout_violations"] == 0 for c in summary["cases"])
    lines.append(
        f"Goal 'every run of every strategy inside the goal radius by the deadline, 0 "
        f"keep-out violations' ({runs} runs): **{'met' if arrived and clear else 'NOT met'}**."
    )
    lines.append("")

    # The same scenario without the goal (the stand-off stays), paired seeds.
    base = scenario.with_overrides(_NO_GOAL)
    free, wall, load = _campaign(base, [("mdp", "ckf"), ("oracle", "ckf")], runs, out,
                                 "no_goal")
    with_goal = _final_errors(out / "goal")
    without = _final_errors(out / "no_goal")
    names = [s for s, _ in STRATEGY_CASES]
    rows, verdict = [], None
    for strategy, k_goal, k_free in (("mdp", names.index("mdp"), 0),
                                     ("limit flown (oracle)", names.index("oracle"), 1)):
        a = float(np.sqrt(np.mean(with_goal[k_goal] ** 2)))
        b = float(np.sqrt(np.mean(without[k_free] ** 2)))
        pa = summary["cases"][k_goal]["final_pcrlb_km"]
        pb = free["cases"][k_free]["final_pcrlb_km"]
        rows.append([strategy, f"{a:.4f}", f"{b:.4f}", f"{a / b:.2f}", f"{pa:.4f}", f"{pb:.4f}",
                     f"{pa / pb:.2f}"])
        if strategy == "mdp":
            verdict = a <= RMSE_FACTOR * b
    lines += [
        f"### The price of the goal (without it: wall {wall:.0f} s, load at the start {load})",
        "",
        markdown_table(
            ["case", "final RMSE with goal km", "without goal km", "ratio",
             "final PCRLB with goal km", "without km", "PCRLB ratio"], rows),
        "",
        f"Goal 'mdp's final RMSE with the goal within {RMSE_FACTOR:g} × without it' "
        f"({runs} paired runs): **{'met' if verdict else 'NOT met'}**. The limit row is "
        "the same trade made knowing the truth: its ratio is the price the geometry "
        "sets, whatever the planner.",
        "",
    ]

    if sweep_runs > 0:
        rows = []
        n = min(sweep_runs, runs)
        b = float(np.sqrt(np.mean(without[0, :n] ** 2)))
        # The limit's final bound without the goal, over the same runs (per-run bounds
        # combined as every RMSE's bound is, metrics.rms_bound).
        b_lim = _rms_final_bound(out / "no_goal", 1, n)
        end = scenario.initial_target_state()[:2] + scenario.initial_target_state()[2:] * (
            scenario.duration_s)
        goals = sorted({(float(goal[0]), float(goal[1])), *GOAL_SWEEP},
                       key=lambda g: -float(np.hypot(*(np.array(g) - end))))
        for g in goals:
            if g == (float(goal[0]), float(goal[1])):
                errs = with_goal[names.index("mdp"), :n]
                a_lim = _rms_final_bound(out / "goal", names.index("oracle"), n)
                reached = "(above)"
            else:
                tag = f"goal_{g[0]:g}_{g[1]:g}"
                s = scenario.with_overrides({"mission.goal_km": list(g)})
                res, _, _ = _campaign(s, [("mdp", "ckf"), ("oracle", "ckf")], n, out, tag)
                errs = _final_errors(out / tag)[0]
                a_lim = _rms_final_bound(out / tag, 1, n)
                reached = ", ".join(f"{c['goal_reached_runs']}/{n}" for c in res["cases"])
            a = float(np.sqrt(np.mean(errs**2)))
            rows.append([f"({g[0]:g}, {g[1]:g})", f"{np.hypot(*(np.array(g) - end)):.1f}",
                         reached, f"{a:.4f}", f"{a / b:.2f}", f"{a_lim:.4f}",
                         f"{a_lim / b_lim:.2f}"])
        lines += [
            f"### Where the goal lies (mdp and the limit flown, the first {n} runs, paired)",
            "",
            f"The target ends near ({end[0]:.0f}, {end[1]:.0f}) km (nominal). Ratios: over "
            f"the same runs without the goal (mdp's final RMSE {b:.4f} km; the limit "
            f"flown's final PCRLB {b_lim:.4f} km). Arrived: mdp, then the limit flown.", "",
            markdown_table(["goal km", "goal to target end km", "arrived",
                            "mdp final RMSE km", "mdp ratio", "limit final PCRLB km",
                            "limit ratio"], rows),
            "",
        ]
    lines.append(f"Load average at the end: {machine_info()['load']}.")
    return "\n".join(lines)
