"""Wall time of ``bearingsonly reproduce --runs 100``, with the share of every stage.

Runs :func:`bearingsonly.reproduce.reproduce` exactly as the command line does (all seven
scenarios, scenario 4 with its five cases, the campaign engine's default workers = every
CPU this process may use) into a temporary directory, then reads the stage timings it
recorded (``timings.json``). The goal of the issue is at most 10 minutes on this 2-core
machine.

Environment (for a quicker look, not for the recorded result; the report states the
values used): ``BENCH_REPRODUCE_RUNS`` (default 100), ``BENCH_REPRODUCE_SCENARIOS``
(comma-separated names, default all seven) and ``BENCH_REPRODUCE_OUT`` (keep the output
there instead of a temporary directory that is removed afterwards).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

from bearingsonly.reproduce import SCENARIOS, cases_for, reproduce
from benchmarks import markdown_table

__all__ = ["main"]

GOAL_S = 600.0


def main() -> str:
    """Run the reproduction once; return the markdown body of the report."""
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
    return render(timings)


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
    verdict = ("met" if total <= GOAL_S else f"NOT met ({total / GOAL_S:.1f}x over)") if full \
        else "not judged: this is not the full reproduction (every built-in, 100 runs)"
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
