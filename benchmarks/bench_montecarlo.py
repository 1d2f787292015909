"""Campaign throughput on 1 and 2 local workers and on Dask; peak memory of 10,000 runs.

Throughput: ``RUNS`` runs (default 100) of the default scenario (``scenario4``) with
the cases ``mdp, random, fixed × ckf``, run by :func:`bearingsonly.montecarlo.run_campaign`

* in this process (``workers=1``),
* on a local pool of 2 worker processes (pool start-up included), and
* on a Dask ``LocalCluster`` of 2 worker processes × 1 thread on loopback (cluster
  start-up excluded: ``--scheduler`` targets a cluster that is already running),

each timed from the call to the written ``summary.json`` (results assembly included).
The three campaigns must give the same arrays bit for bit (planning times excepted);
the table says whether they did. Goals (issue): scaling ≥ 1.8× from 1 to 2 workers,
Dask within 10 % of the local pool.

Memory: ``MEMORY_RUNS`` runs (default 10,000) of a cheap case (``fixed × ckf`` on
``scenario4`` with its keep-out radii removed, so the fixed strategy needs no safety
lookahead, and without the planning limit, ``[planner] limit_width = 0``; 181 steps,
so every run stores what a real one does), run by the real command line
(``python -m bearingsonly run ... --workers 2 --no-report``) in a child process, whose
memory and that of its workers are sampled every 0.25 s (RSS, and PSS, which shares
the pages the forked workers have in common instead of counting them in every
process).
Goal: well under 1 GB.

``BENCH_MONTECARLO_RUNS`` and ``BENCH_MONTECARLO_MEMORY_RUNS`` override the run counts
(for a quick look; the report states the counts used; a memory count of 0 skips that
part).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

from bearingsonly.config import parse_scenario
from bearingsonly.montecarlo import TIMING_VARIABLES, load_results, run_campaign, scenario_toml
from bearingsonly.scenarios import resolve_scenario
from benchmarks import markdown_table

__all__ = ["main"]

SCENARIO = "scenario4"
CASES = (("mdp", "ckf"), ("random", "ckf"), ("fixed", "ckf"))
RUNS = int(os.environ.get("BENCH_MONTECARLO_RUNS", "100"))
MEMORY_RUNS = int(os.environ.get("BENCH_MONTECARLO_MEMORY_RUNS", "10000"))
SAMPLE_S = 0.25


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


def _same_arrays(a: Path, b: Path) -> bool:
    with load_results(a) as da, load_results(b) as db:
        return all(
            _equal(da[n].values, db[n].values) for n in da.variables if n not in TIMING_VARIABLES
        )


def _throughput(runs: int) -> str:
    from distributed import LocalCluster

    scenario = resolve_scenario(SCENARIO)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows, walls, outs = [], {}, {}
        configs = [("local, 1 worker", {"workers": 1}), ("local, 2 workers", {"workers": 2})]
        for label, kwargs in configs:
            t0 = time.perf_counter()
            res = run_campaign(scenario, runs=runs, cases=CASES, out=root / label, **kwargs)
            walls[label], outs[label] = time.perf_counter() - t0, res.out
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None,
        ) as cluster:
            label = "Dask LocalCluster, 2 workers"
            t0 = time.perf_counter()
            res = run_campaign(
                scenario, runs=runs, cases=CASES, scheduler=cluster.scheduler_address,
                out=root / "dask",
            )
            walls[label], outs[label] = time.perf_counter() - t0, res.out
        base = walls["local, 1 worker"]
        pool = walls["local, 2 workers"]
        ref = outs["local, 1 worker"]
        for label, wall in walls.items():
            rows.append([
                label, runs, f"{wall:.1f}", f"{runs / wall:.3f}", f"{base / wall:.2f}x",
                f"{wall / pool:.3f}", "yes" if _same_arrays(ref, outs[label]) else "NO",
            ])
        summary = json.loads((ref / "summary.json").read_text())
    per_case = [
        [c["strategy"], c["filter"], f"{c['final_rmse_km']:.4g}",
         f"{c['plan_time_ms_median']:.3g}" if c["plan_time_ms_median"] is not None else "-"]
        for c in summary["cases"]
    ]
    return "\n\n".join([
        f"## Throughput: {SCENARIO}, {', '.join(f'{s}×{f}' for s, f in CASES)}",
        markdown_table(
            ["executor", "runs", "wall (s)", "runs/s", "speed-up vs 1 worker",
             "time vs 2-worker pool", "arrays identical to 1 worker"],
            rows,
        ),
        "A run flies all three cases. Goals: speed-up ≥ 1.8x on 2 workers; Dask time within "
        "10 % of the pool (ratio ≤ 1.10).",
        markdown_table(["strategy", "filter", "final RMSE (km)", "median plan time (ms)"],
                       per_case),
    ])


def _memory(runs: int) -> str:
    base = resolve_scenario(SCENARIO).to_dict()
    for threat in base.get("threats", []):
        threat.pop("keepout_km", None)
    # Nor the planning limit: every run would search its trajectory (about a second),
    # and this measures what a campaign stores, not what it computes.
    planner = {**base.get("planner", {}), "limit_width": 0}
    cheap = parse_scenario({**base, "name": f"{SCENARIO}-cheap", "planner": planner})
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        toml = root / "cheap.toml"
        toml.write_text(scenario_toml(cheap))
        out = root / "out"
        cmd = [sys.executable, "-m", "bearingsonly", "run", str(toml), "--runs", str(runs),
               "--strategies", "fixed", "--filters", "ckf", "--workers", "2", "--out",
               str(out), "--no-report"]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        parent = psutil.Process(proc.pid)
        peak_parent = peak_rss = peak_pss = 0
        while proc.poll() is None:
            rss = pss = 0
            try:
                procs = [parent, *parent.children(recursive=True)]
            except psutil.NoSuchProcess:
                break
            for p in procs:
                try:
                    info = p.memory_full_info()
                except psutil.NoSuchProcess:
                    continue
                rss, pss = rss + info.rss, pss + info.pss
                if p.pid == parent.pid:
                    peak_parent = max(peak_parent, info.rss)
            peak_rss, peak_pss = max(peak_rss, rss), max(peak_pss, pss)
            time.sleep(SAMPLE_S)
        _, stderr = proc.communicate()
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"campaign failed ({proc.returncode}): {stderr.decode()[-500:]}")
        results = (out / "results.nc").stat().st_size
        run_files = sum(p.stat().st_size for p in (out / "runs").iterdir())
    mib = 1024 * 1024
    rows = [
        ["campaign process, peak RSS", f"{peak_parent / mib:.0f}"],
        ["campaign + forkserver + 2 workers, peak of summed PSS", f"{peak_pss / mib:.0f}"],
        ["campaign + forkserver + 2 workers, peak of summed RSS (shared pages counted "
         "in every process)", f"{peak_rss / mib:.0f}"],
        ["results.nc on disk", f"{results / mib:.0f}"],
        ["runs/*.npz on disk", f"{run_files / mib:.0f}"],
    ]
    return "\n\n".join([
        f"## Memory: {runs} runs of fixed×ckf ({cheap.steps + 1} steps, keep-out radii removed)",
        markdown_table(["what", "MiB"], rows),
        f"Wall time {wall:.0f} s ({runs / wall:.1f} runs/s, 2 workers). Goal: well under 1 GB.",
    ])


def main() -> str:
    """Run both measurements; return the markdown body of the report."""
    memory = (_memory(MEMORY_RUNS) if MEMORY_RUNS > 0 else
              "## Memory\n\nNot measured in this run (`BENCH_MONTECARLO_MEMORY_RUNS=0`).")
    return "\n\n".join([_throughput(RUNS), memory])


if __name__ == "__main__":
    from benchmarks import machine_info, write_report

    load = machine_info()["load"]
    print(write_report("montecarlo", main(), load_at_start=load))
