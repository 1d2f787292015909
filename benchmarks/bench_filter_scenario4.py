"""The filter issue's goal on scenario 4: the filters at the bound under the MDP planner.

Scenario 4 as ``make run`` flies it (the built-in file: the default planner, a 4-step
exact tree re-planned every step with the closing terminal value), ``mdp`` with each
filter of :data:`FILTERS` as one case (each filter drives its own planner, so each case
has its own observer paths and bound), ``RUNS`` runs (seed 0), through
:func:`bearingsonly.montecarlo.run_campaign` (the numbers ``bearingsonly run`` gives):

* the final position RMSE over the RMS final PCRLB (goal ≤ 1.1 with the best filter);
* the run-averaged NEES at every step of the last 10 min against the two-sided 95 %
  χ² band of that window (:func:`bearingsonly.metrics.nees_band` with ``steps`` the
  window's steps: a consistent filter stays inside it at every step with probability
  at least 0.95; goal: inside it). The pointwise band of one step is reported too: a
  consistent filter leaves it, by construction, at about one step in twenty, and
  :func:`consistent_reference` measures how often an exactly consistent filter stays
  inside either band at every step of the window.

The planning limit is off (``[planner] limit_width = 0``): it is a reference for the
planners, and a beam search per run. ``BENCH_FILTER_S4_RUNS`` (default 100) and
``BENCH_FILTER_S4_OUT`` (keep the campaign there) are for a quicker look.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bearingsonly.metrics import nees_band, position_rmse, rms_bound
from bearingsonly.models.target import ConstantVelocity
from bearingsonly.montecarlo import load_results, run_campaign
from bearingsonly.scenarios import resolve_scenario
from benchmarks import markdown_table

__all__ = ["main"]

WORKERS = 2
FILTERS = ("ckf", "gsckf", "pf")
GOAL = 1.1
#: Simulated campaigns of :func:`consistent_reference`.
REFERENCE_CAMPAIGNS = 400


def consistent_reference(
    runs: int, steps: int, campaigns: int = REFERENCE_CAMPAIGNS, seed: int = 0
) -> tuple[float, float, float]:
    """How a filter that is exactly consistent fares against the two bands.

    ``campaigns`` simulated campaigns of ``runs`` runs of a linear Kalman filter (the
    constant-velocity model of the built-ins, dt = 10 s, q = 1e-8 km²/s³, position
    fixes of σ = 0.05 km, the scenario's 4 states), whose NEES is exactly χ²(4) at
    every step and, as in a tracking run, correlated from step to step. Over the last
    ``steps`` of 180 steps, the run-averaged NEES against :func:`nees_band`.

    Returns
    -------
    all_inside : float
        Fraction of the campaigns inside the pointwise band at every one of the
        ``steps``.
    mean_inside : float
        Mean fraction of the steps inside the pointwise band.
    window_inside : float
        Fraction of the campaigns inside the window's band (``nees_band(…, steps)``)
        at every one of the ``steps`` (at least 0.95 by construction, up to the
        simulation's error).
    """
    rng = np.random.default_rng(seed)
    sigma, K = 0.05, 180
    motion = ConstantVelocity(dt=10.0, q=1e-8)
    F, Q, Lq = motion.F, motion.Q, motion.noise_factor
    I2 = np.eye(2)
    H = np.hstack([I2, np.zeros((2, 2))])
    P = np.diag([1.0, 1.0, 1e-4, 1e-4])
    L0 = np.linalg.cholesky(P)
    gains, infos = [], []
    for _ in range(K):  # the covariance recursion is the same in every run
        P = F @ P @ F.T + Q
        G = P @ H.T @ np.linalg.inv(H @ P @ H.T + sigma**2 * I2)
        P = (np.eye(4) - G @ H) @ P
        gains.append(G)
        infos.append(np.linalg.inv(P))
    lo, hi = nees_band(runs, 4)
    wlo, whi = nees_band(runs, 4, steps=steps)
    all_inside, mean_inside, window_inside = [], [], []
    for _ in range(campaigns):
        e = rng.standard_normal((runs, 4)) @ L0.T  # estimation error, x - x̂
        nees = np.empty(K)
        for k in range(K):
            e = e @ F.T + rng.standard_normal((runs, 4)) @ Lq.T
            v = sigma * rng.standard_normal((runs, 2))
            e = e - (e @ H.T + v) @ gains[k].T
            nees[k] = np.einsum("ri,ij,rj->r", e, infos[k], e).mean()
        window = nees[-steps:]
        inside = (window > lo) & (window < hi)
        all_inside.append(bool(inside.all()))
        mean_inside.append(float(inside.mean()))
        window_inside.append(bool(((window > wlo) & (window < whi)).all()))
    return float(np.mean(all_inside)), float(np.mean(mean_inside)), float(np.mean(window_inside))


def _measure(root: Path, runs: int) -> str:
    scenario = resolve_scenario("scenario4").with_overrides({"planner.limit_width": 0})
    start = time.perf_counter()
    result = run_campaign(scenario, runs=runs, seed=0, cases=[("mdp", f) for f in FILTERS],
                          workers=WORKERS, out=root, resume=True)
    wall = time.perf_counter() - start
    reused = (f"; {result.reused} runs reused from `{root}`, computed earlier"
              if result.reused else "")
    with load_results(root) as ds:
        data = {k: np.asarray(ds[k].values) for k in
                ("truth", "estimate", "pcrlb_run", "nees", "time_s")}
    rmse = position_rmse(data["truth"], data["estimate"], axis=1)  # (case, step)
    bound = rms_bound(data["pcrlb_run"], axis=1)
    ratio = rmse[:, -1] / bound[:, -1]
    last = data["time_s"] >= data["time_s"][-1] - 600.0
    lo, hi = nees_band(runs, 4)
    n_last = int(np.count_nonzero(last))
    wlo, whi = nees_band(runs, 4, steps=n_last)
    ref_all, ref_mean, ref_window = consistent_reference(runs, n_last)
    rows, inside_all, in_window = [], [], []
    for c, f in enumerate(FILTERS):
        nees = np.mean(data["nees"][c], axis=0)[last]
        inside = float(np.mean((nees > lo) & (nees < hi)))
        inside_all.append(inside)
        in_window.append(bool(np.all((nees > wlo) & (nees < whi))))
        rows.append([
            f"mdp × {f}", f"{rmse[c, -1]:.4f}", f"{bound[c, -1]:.4f}", f"**{ratio[c]:.2f}**",
            f"{np.mean(nees):.2f}", f"{nees.min():.2f} – {nees.max():.2f}",
            "yes" if in_window[-1] else "no", f"{100 * inside:.0f} %",
        ])
    # The filter judged: among those within the RMSE goal, one inside the window's
    # band, then the most steps inside the pointwise band (the lowest ratio if none is
    # within the RMSE goal).
    within = [c for c in range(len(FILTERS)) if ratio[c] <= GOAL]
    best = (max(within, key=lambda c: (in_window[c], inside_all[c], -ratio[c])) if within
            else int(np.argmin(ratio)))
    met = ratio[best] <= GOAL and in_window[best]
    head = ["case", "final RMSE (km)", "final PCRLB (km)", "RMSE / PCRLB",
            "NEES, last 10 min (mean)", "(range over steps)",
            f"inside the window's band [{wlo:.2f}, {whi:.2f}]",
            f"steps inside the pointwise band [{lo:.2f}, {hi:.2f}]"]
    return "\n".join([
        f"## Scenario 4, MDP (the built-in's default planner), {runs} runs (seed 0)",
        "",
        markdown_table(head, rows),
        "",
        f"95 % χ² bands of the run-averaged NEES ({runs} runs, n = 4): pointwise (one "
        f"step) [{lo:.2f}, {hi:.2f}]; over the {n_last} steps of the last 10 min jointly "
        f"(`nees_band(..., steps={n_last})`, Bonferroni) [{wlo:.2f}, {whi:.2f}]. Goal: "
        f"final RMSE / PCRLB ≤ {GOAL} with the best filter and its NEES inside the 95 % "
        f"band over the last 10 min, read as the window's band: {FILTERS[best]} at "
        f"{ratio[best]:.2f}, {'inside' if in_window[best] else 'not inside'} at every step "
        f"({100 * inside_all[best]:.0f} % of the steps inside the pointwise band): "
        f"**{'met' if met else 'NOT met'}**. Campaign wall time {wall:.0f} s "
        f"({WORKERS} workers{reused}).",
        "",
        "Why the window's band: a linear Kalman filter whose NEES is exactly χ²(4) at "
        "every step (a constant-velocity target, position fixes; `consistent_reference`) "
        f"keeps its {runs}-run mean NEES inside the pointwise band at all {n_last} steps "
        f"in only {100 * ref_all:.0f} % of {REFERENCE_CAMPAIGNS} simulated campaigns "
        f"(inside at {100 * ref_mean:.0f} % of the steps on average), and inside the "
        f"window's band in {100 * ref_window:.0f} %: judged pointwise at every step, the "
        "goal would fail an exactly consistent filter most of the time.",
        "",
    ])


def main() -> str:
    """Run (or resume) the campaign and return the markdown body."""
    runs = int(os.environ.get("BENCH_FILTER_S4_RUNS", "100"))
    keep = os.environ.get("BENCH_FILTER_S4_OUT")
    if keep:
        return _measure(Path(keep), runs)
    with tempfile.TemporaryDirectory(prefix="bearingsonly-s4-") as tmp:
        return _measure(Path(tmp) / "scenario4", runs)
