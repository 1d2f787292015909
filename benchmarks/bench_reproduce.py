"""Wall time of ``bearingsonly reproduce --runs 100``, with the share of every stage.

Runs :func:`bearingsonly.reproduce.reproduce` exactly as the command line does (every
built-in of :data:`~bearingsonly.reproduce.SCENARIOS` with its cases, the three-target
sum campaign and the ε sweep, the campaign engine's default workers = every CPU this
process may use) into a temporary directory, then reads the stage timings it
recorded (``timings.json``). The goal of the issue is at most 10 minutes on this 2-core
machine.

Environment (for a quicker look, not for the recorded result; the report states the
values used): ``BENCH_REPRODUCE_RUNS`` (default 100), ``BENCH_REPRODUCE_SCENARIOS``
(comma-separated names, default all of them) and ``BENCH_REPRODUCE_OUT`` (keep the output
there instead of a temporary directory that is removed afterwards),
``BENCH_REPRODUCE_FROM`` (render the ``timings.json`` of a reproduction kept earlier
instead of running one). Then, in this process, the cost per run of every case and of
each scenario's planning limit (:func:`case_costs`): where the time goes.

``BENCH_REPRODUCE_AGAINST=<git revision>`` adds the same cost table measured side by side
with that revision (:func:`side_by_side`): its source checked out in a temporary git
worktree, the two measured in child processes in turn (``BENCH_REPRODUCE_ROUNDS`` rounds,
default 2), since this machine's speed drifts by tens of percent within an hour and only
interleaved measurements compare two versions of the code.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from bearingsonly.reproduce import SCENARIOS, cases_for, reproduce
from benchmarks import markdown_table

__all__ = ["main"]

GOAL_S = 600.0


#: Warm runs per case of the cost table (after one warm-up run that compiles).
COST_RUNS = 3


def case_costs(runs: int = COST_RUNS, campaign_runs: int = 100
               ) -> tuple[list[list[str]], dict[str, float]]:
    """Seconds of one core per run of every case of the reproduction, and of the limit.

    Each scenario's planning limit (:func:`bearingsonly.simulation.run_limit`; for a
    scenario whose runs share it, one limit per worker process of a campaign of
    ``campaign_runs`` runs, as the campaign engine computes it) and
    every case (:func:`bearingsonly.simulation.simulate`) on the first ``runs`` seeds
    of the reproduction, in this process (one core), after a warm-up run; the mean per
    run. The three-target sum campaign and the ε sweep fly the same planners.

    Returns the table's rows and the seconds per run summed over the scenarios by
    kind: ``"mdp"`` (every mdp case), ``"limit"``, ``"greedy"`` and ``"other"``.
    """
    from bearingsonly.montecarlo import run_seed
    from bearingsonly.scenarios import resolve_scenario
    from bearingsonly.simulation import (
        limit_shared_by_runs,
        run_limit,
        simulate,
        target_world_draws,
    )

    rows = []
    kinds = {"mdp": 0.0, "limit": 0.0, "greedy": 0.0, "other": 0.0}
    for name in SCENARIOS:
        scenario = resolve_scenario(name)
        warm = run_seed(0, runs)
        run_limit(scenario, target_world_draws(scenario, warm))
        t0 = time.perf_counter()
        if limit_shared_by_runs(scenario):
            # A campaign computes it once per worker process (montecarlo.runs caches it).
            limits = [run_limit(scenario, target_world_draws(scenario, run_seed(0, 0)))] * runs
            workers = min(len(os.sched_getaffinity(0)), campaign_runs)
            costs = {"limit": (time.perf_counter() - t0) * workers / campaign_runs}
        else:
            limits = [run_limit(scenario, target_world_draws(scenario, run_seed(0, r)))
                      for r in range(runs)]
            costs = {"limit": (time.perf_counter() - t0) / runs}
        for strategy, filt in cases_for(name):
            simulate(scenario, strategy, filt, warm, limit=limits[0])
            t0 = time.perf_counter()
            for r in range(runs):
                simulate(scenario, strategy, filt, run_seed(0, r), limit=limits[r])
            costs[f"{strategy} × {filt}"] = (time.perf_counter() - t0) / runs
        total = sum(costs.values())
        for key, value in costs.items():
            kind = key.split(" ")[0]
            kinds[kind if kind in kinds else "other"] += value
        rows.append([name, f"{total:.2f}", *(f"{k} {v:.2f}" for k, v in
                                            sorted(costs.items(), key=lambda kv: -kv[1])[:4])])
    return rows, kinds


#: Child process of :func:`side_by_side`: the cost table's sums by kind, as JSON.
_COSTS_CHILD = (
    "import json, sys; from benchmarks.bench_reproduce import case_costs; "
    "print(json.dumps(case_costs(int(sys.argv[1]))[1]))"
)


def side_by_side(revision: str, rounds: int = 2, runs: int = 2) -> str:
    """Markdown: :func:`case_costs` of ``revision`` and of this tree, interleaved.

    ``revision`` is checked out in a temporary ``git worktree``; each round measures it
    and then this tree, each in a fresh child process (``PYTHONPATH`` puts the source
    tree first, the benchmarks of this tree after it), ``runs`` warm runs per case.
    The table gives every round's seconds per run by kind and the ratio of the medians.
    """
    repo = Path(__file__).resolve().parent.parent
    rev = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", revision],
                         check=True, capture_output=True, text=True).stdout.strip()
    tree = Path(tempfile.mkdtemp(prefix="bench_against_"))
    subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(tree), rev],
                   check=True, capture_output=True)
    try:
        sums: dict[str, list[dict[str, float]]] = {rev: [], "this tree": []}
        for _ in range(rounds):
            for label, src in ((rev, tree / "src"), ("this tree", repo / "src")):
                env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{repo}"}
                out = subprocess.run([sys.executable, "-c", _COSTS_CHILD, str(runs)],
                                     check=True, capture_output=True, text=True, env=env)
                kinds = json.loads(out.stdout.strip().splitlines()[-1])
                sums[label].append({**kinds, "total": sum(kinds.values())})
    finally:
        subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)],
                       check=False, capture_output=True)
        shutil.rmtree(tree, ignore_errors=True)
    rows = []
    for kind in sums[rev][0]:
        old = [r[kind] for r in sums[rev]]
        new = [r[kind] for r in sums["this tree"]]
        rows.append([kind, " / ".join(f"{v:.2f}" for v in old),
                     " / ".join(f"{v:.2f}" for v in new),
                     f"{statistics.median(new) / statistics.median(old):.3f}"])
    return "\n".join([
        "", f"## Side by side with {rev}", "",
        f"Seconds of one core per run by kind ({runs} warm runs per case), {rounds} rounds, "
        f"each measuring {rev} and then this tree in fresh processes:", "",
        markdown_table(["kind", f"{rev} (each round)", "this tree (each round)",
                        "ratio of medians"], rows), "",
    ])


def _against() -> str:
    revision = os.environ.get("BENCH_REPRODUCE_AGAINST")
    if not revision:
        return ""
    return side_by_side(revision, int(os.environ.get("BENCH_REPRODUCE_ROUNDS", "2")))


def main() -> str:
    """Run the reproduction once (or read one); return the markdown body of the report."""
    done = os.environ.get("BENCH_REPRODUCE_FROM")
    if done:
        timings = json.loads((Path(done) / "timings.json").read_text(encoding="utf-8"))
        return (f"Read from `{done}/timings.json` (a reproduction run by this benchmark "
                "earlier, not re-run).\n\n" + render(timings) + _cost_section(timings["runs"])
                + _against())
    runs = int(os.environ.get("BENCH_REPRODUCE_RUNS", "100"))
    names = os.environ.get("BENCH_REPRODUCE_SCENARIOS")
    scenarios = tuple(names.split(",")) if names else SCENARIOS
    keep = os.environ.get("BENCH_REPRODUCE_OUT")
    out = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="bench_reproduce_"))
    try:
        reproduce(runs=runs, out=out, seed=0, scenarios=scenarios, resume=False)
        timings = json.loads((out / "timings.json").read_text(encoding="utf-8"))
    finally:
        if not keep:
            shutil.rmtree(out, ignore_errors=True)
    return render(timings) + _cost_section(runs) + _against()


def _cost_section(runs: int) -> str:
    """Markdown of :func:`case_costs`, against the goal's budget per run of ``runs``."""
    from bearingsonly.scenarios import resolve_scenario

    rows, kinds = case_costs(campaign_runs=runs)
    width = resolve_scenario(SCENARIOS[0]).planner.limit_width
    total = sum(kinds.values())
    cpus = len(os.sched_getaffinity(0))
    budget = GOAL_S * cpus / runs
    shares = ", ".join(f"{k} {100 * v / total:.0f} %" for k, v in kinds.items())
    return "\n".join([
        "",
        "## Where the time goes",
        "",
        f"Seconds of one core per run (mean of {COST_RUNS} warm runs, this process alone), "
        "the scenario's total (the planning limit and every case) and its four largest "
        "parts:",
        "",
        markdown_table(["scenario", "total s / run", "1st", "2nd", "3rd", "4th"], rows),
        "",
        f"Summed over the scenarios: {total:.1f} s of one core per run ({shares}); the "
        "three-target sum campaign and the ε sweep add their mdp and greedy cases. The "
        f"goal leaves {budget:.1f} s per run ({GOAL_S:.0f} s × {cpus} cores / {runs} runs). "
        "The MDP re-plans at every step (180 plans in a 30-min run) and every run "
        f"computes its planning limit (a beam search of width {width} with "
        "rollouts, and the narrower beams of its ladder). Profiled on scenario 4, about "
        "60 % of an MDP run is compiled kernels and random draws and 40 % Python calls on "
        "small arrays, so planning a case's runs in lockstep, batched across runs, would "
        "remove at most the second part. The measured levers that would close more of the "
        "gap change the planner (40 paired runs): re-planning every 2 steps halves the "
        "MDP's cost but lowered its objective 1.8 % on scenario 4 and 0.5 % on scenario 1; "
        "1,000 quantization samples instead of 2,000 lowered it 0.3 % on scenario 1; a "
        "3-step tree instead of 4 (100 paired runs, 2026-12-22) costs 0.62 × the time of "
        "an MDP run of scenario 4 (side by side) but lowered the objective median 1.0 % "
        "on scenario 1 (below greedy's), 2.2 % on scenario 3, 2.7 % on scenario 4 and "
        "2.2 % on scenario 4b (0.0 % on scenario 2); re-planning every 3 steps beyond "
        "60 km of the estimate costs 0.73 × the time on scenario 4 at −0.1 % of its "
        "objective but stranded every run of scenario 6 in its wall of threats "
        "(docs/design.rst). None is taken, since the objective is what the MDP is held to. "
        "Changes that keep every value bit for bit took what they could (2026-12-22: the "
        "MDP's threat term per tree node, the quantization's nearest-point search, one "
        "run's bearing checks): this table's total, measured twice interleaved with the "
        "previous code, went from 20.0 and 20.6 to 19.0 and 20.0 s per run, the mdp "
        "cases' part from 9.9 and 10.1 to 9.1 and 9.1 s (0.90 ×); the goal needs 0.6 ×.",
        "",
    ])


def render(timings: dict) -> str:
    """Markdown body from a ``timings.json`` of :func:`bearingsonly.reproduce.reproduce`."""
    total = float(timings["total_s"])
    stages = timings["stages"]
    by_kind: dict[str, float] = defaultdict(float)
    for s in stages:
        by_kind[s["stage"]] += float(s["wall_s"])
    names = list(dict.fromkeys(s["scenario"] for s in stages if s["stage"] == "campaign"))
    # The reproduction adds stages of its own (the three-target sum campaign, the ε sweep).
    full = timings["runs"] == 100 and set(SCENARIOS) <= set(names)
    # A resumed reproduction reuses finished runs: its time is not the goal's.
    reused = sum(int(s.get("reused_runs", 0)) for s in stages if s["stage"] == "campaign")
    if not full:
        verdict = "not judged: this is not the full reproduction (every built-in, 100 runs)"
    elif reused:
        verdict = (f"not judged: a resumed reproduction ({reused} runs reused from an "
                   "earlier one, not computed)")
    else:
        verdict = "met" if total <= GOAL_S else f"NOT met ({total / GOAL_S:.1f}x over)"
    lines = [
        f"`bearingsonly reproduce --runs {timings['runs']}` (seed {timings['seed']}, workers "
        f"{timings['workers'] or 'default: every CPU'}, scenarios {', '.join(names)}): "
        f"**{total:.1f} s = {total / 60:.1f} min**; goal ≤ {GOAL_S / 60:.0f} min: "
        f"**{verdict}**.",
        "",
        "## Share of each kind of stage",
        "",
        markdown_table(
            ["stage", "wall time (s)", "share (%)"],
            [(k, f"{v:.1f}", f"{100 * v / total:.1f}") for k, v in by_kind.items()]
            + [
                (
                    "other (loading, writing timings)",
                    f"{total - sum(by_kind.values()):.1f}",
                    f"{100 * (total - sum(by_kind.values())) / total:.1f}",
                )
            ],
        ),
        "",
        "## Every stage",
        "",
        markdown_table(
            ["stage", "scenario", "cases", "wall time (s)", "share (%)"],
            [
                (
                    s["stage"],
                    s["scenario"],
                    len(cases_for(s["scenario"]))
                    if s["stage"] == "campaign" and s["scenario"] in SCENARIOS else "",
                    f"{float(s['wall_s']):.1f}",
                    f"{100 * float(s['wall_s']) / total:.1f}",
                )
                for s in stages
            ],
        ),
        "",
        "A campaign stage is every (strategy, filter) case of the scenario over all runs "
        "(`bearingsonly.montecarlo.run_campaign`); figures draws and writes the PNGs; "
        "report writes the HTML page.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    from benchmarks import write_report

    print(write_report("reproduce", main()))
