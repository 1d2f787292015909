"""Planning latency of the default and the paper's planner, breakdown, memory; a whole run.

Paper settings (section 7, ``[planner] preset = "paper"``): horizon T = 120 s
(12 steps of 10 s) on a 0.75 km merging lattice, the cost-to-go terminal value,
N = 32 grid points, 7 actions over ±60°, M = 2000 samples. Default: a 4-step
exact tree with the closing terminal value, re-planned every step. Both on the
scenario 4 geometry at its first decision (target 141 km away). Each plan gets a fresh rng, so the
quantization is redrawn every time, as in a run. Numba kernels and the cached
standard-normal grid and tree are warmed up first (a run pays them once).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
import tracemalloc

import numpy as np
from threadpoolctl import threadpool_limits

from bearingsonly.config import parse_scenario
from bearingsonly.planning.mdp import _leg_rewards, plan
from bearingsonly.scenarios import resolve_scenario
from bearingsonly.simulation import planning_problem, simulate
from benchmarks import markdown_table, median_time, strategy_table

PLANS = 25


def _plans(problem, mean, cov, xy, course, remaining_s, repeats):
    plan(mean, cov, xy, course, problem, remaining_s=remaining_s, rng=np.random.default_rng(0))
    walls, parts, nodes = [], [], 0
    for i in range(repeats):
        start = time.perf_counter()
        p = plan(mean, cov, xy, course, problem, remaining_s=remaining_s,
                 rng=np.random.default_rng(i + 1))
        walls.append(time.perf_counter() - start)
        parts.append(p.timings)
        nodes = sum(level.size for level in p.levels)
    breakdown = {k: statistics.median(t[k] for t in parts) for k in parts[0]}
    return statistics.median(walls), breakdown, nodes, p


def _merging_loss(problem, mean, cov, xy, course, remaining_s, seeds=(1, 2, 3, 4, 5)) -> str:
    """What merging costs the root decision at 5 steps: the exact tree's value of the
    merged plan's choice, against the exact optimum, plan by plan on the same seed."""
    merged_p = dataclasses.replace(problem, horizon=5)
    exact_p = dataclasses.replace(merged_p, lattice_km=0.0)
    ranks, shares, relative = [], [], []
    for seed in seeds:
        exact = plan(mean, cov, xy, course, exact_p, remaining_s=remaining_s,
                     rng=np.random.default_rng(seed)).root_values
        merged = plan(mean, cov, xy, course, merged_p, remaining_s=remaining_s,
                      rng=np.random.default_rng(seed)).root_values
        finite = exact[np.isfinite(exact)]
        choice = int(np.argmax(merged))
        # Rank 1 = the exact optimum; the loss as a share of the spread of the values.
        ranks.append(int(np.sum(finite > exact[choice])) + 1)
        spread = finite.max() - finite.min()
        shares.append((exact.max() - exact[choice]) / spread if spread > 0 else 0.0)
        relative.append((exact.max() - exact[choice]) / abs(exact.max()))
    n = int(np.isfinite(exact).sum())
    return (
        f"Value lost by merging ({problem.lattice_km:g} km lattice) at 5 steps, each plan "
        f"pair on the same quantization seed ({len(seeds)} seeds): the merged plan's root "
        f"choice ranks {', '.join(map(str, ranks))} of the {n} actions by the exact tree's "
        f"values (1 = the exact optimum); it loses "
        f"{', '.join(f'{100 * s:.0f}' for s in shares)} % of the spread between the best and "
        f"the worst action, which is {max(relative):.1e} of the best value at most: at this "
        "start (141 km from the target) the actions' values nearly tie, and the merge "
        "noise decides."
    )


def _information_alone(p) -> float:
    """Median time of the information term alone over the plan's tree (unfused kernel)."""
    levels, grids = p.levels, p.quantization.grids

    def run():
        for t, level in enumerate(levels[:-1]):
            _leg_rewards(level, grids[t], p.problem)

    return median_time(run, 5)[0]


def _peak_memory(problem, mean, cov, xy, course, remaining_s) -> float:
    tracemalloc.start()
    plan(mean, cov, xy, course, problem, remaining_s=remaining_s, rng=np.random.default_rng(99))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def main() -> str:
    # "On one core": single-threaded BLAS, as inside simulate() (numba kernels are
    # single-threaded anyway).
    with threadpool_limits(limits=1, user_api="blas"):
        return _main()


def _main() -> str:
    scenario = resolve_scenario("scenario4")
    spec = scenario.model_dump(exclude_unset=True)
    # Only the preset and the quantization sizes: explicit horizon keys would win over it.
    paper_scenario = parse_scenario({**spec, "planner": {
        "preset": "paper", "grid_points": 32, "samples": 2000}})
    default = planning_problem(scenario)
    problem = planning_problem(paper_scenario)
    mean = scenario.initial_target_state()
    cov = scenario.prior_cov()
    xy, course = scenario.observer_position(), scenario.observer_course()
    remaining = (scenario.steps - problem.horizon) * scenario.dt_s

    rows = []
    cases = [
        ("paper: merged 0.75 km, 12 steps, cost-to-go", problem, PLANS),
        ("default: exact tree, 4 steps, closing", default, PLANS),
        ("merged, 5 steps", dataclasses.replace(problem, horizon=5), PLANS),
        ("exact tree, 5 steps", dataclasses.replace(problem, horizon=5, lattice_km=0.0), 5),
    ]
    results = {}
    for label, prob, reps in cases:
        wall, parts, nodes, last = _plans(prob, mean, cov, xy, course, remaining, reps)
        mem = _peak_memory(prob, mean, cov, xy, course, remaining)
        results[label] = last
        info = _information_alone(last)
        rows.append([
            label, f"{wall * 1e3:.1f}", f"{parts['quantization'] * 1e3:.1f}",
            f"{parts['tree'] * 1e3:.1f}", f"{parts['threat'] * 1e3:.1f}",
            f"{parts['induction'] * 1e3:.1f}", f"{info * 1e3:.1f}",
            f"{parts['root'] * 1e3:.1f}", f"{nodes}", f"{mem:.0f}",
        ])
    table = markdown_table(
        ["plan", "median ms", "quantization", "tree", "threat term", "rewards + induction",
         "(information alone)", "root", "nodes", "peak MiB"],
        rows,
    )
    merge_note = _merging_loss(problem, mean, cov, xy, course, remaining)
    goal = float(rows[0][1])
    run_rows = []
    for label, sc in (("default", scenario), ("paper", paper_scenario)):
        totals = [float(simulate(sc, "mdp", "ckf", seed).plan_time_s.sum()) for seed in range(3)]
        run_rows.append([label, f"{statistics.median(totals):.2f}", f"{min(totals):.2f}",
                         f"{max(totals):.2f}"])
    whole = markdown_table(["planner", "planning s per 30-min run (median of 3)", "min", "max"],
                           run_rows)
    notes = [
        f"Median of {PLANS} plans (5 for the exact tree); the stage columns are medians "
        "(ms). The information term of the stage reward is computed inside the backward-"
        "induction kernel (fused, never stored): `rewards + induction` is that kernel; "
        "`(information alone)` times the unfused information kernel over the same tree "
        "(it includes the threat term too), to show the split. `root` recomputes Q at the "
        "root from the values.",
        f"Goal ≤ 50 ms per plan at H = 12, N = 32, 7 actions (the paper's planner) on one "
        f"core: measured {goal:.1f} ms "
        f"({'met' if goal <= 50 else f'{goal / 50:.1f}x over'}).",
        merge_note,
    ]
    notes.append(
        f"Goal: a whole 30-min run's planning ≤ 3 s; default planner measured "
        f"{run_rows[0][1]} s (median of 3 runs of scenario 4, mdp × ckf)."
    )
    latency = table + "\n\n" + whole + "\n\n" + "\n\n".join(notes) + "\n"
    return ("## Strategies against the planning limit\n\n" + strategy_table.main()
            + "\n## Plan latency\n\n" + latency)
