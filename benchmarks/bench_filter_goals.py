"""The filter issue's accuracy goals on the literature's filter benchmarks.

(Scenario 4 with the MDP planner is :mod:`benchmarks.bench_filter_scenario4`.)

* The two literature scenarios (``ristic2004``, ``ristic2004_far``) flown by the
  ``scripted`` strategy, 1,000 runs (seed 0): RMSE over the PCRLB at every step
  after the maneuver, over the first 500 runs and over all 1,000, and the diverged
  runs among the 1,000 (final position error above 10 × the run's own PCRLB, or
  not finite). The runs are those of a campaign (each run's truth, bearing noise
  and prior drawn from its seed exactly as ``simulate`` draws them, and the
  scripted observer path, the same for every run), but the filters run batched
  over the 1,000 runs, as ``(runs, particles, n)`` for the PF: a campaign runs them
  one by one, ~100x slower, which did not fit in a session on the shared machine.
  The PF's particles then come from one Generator for the batch instead of one
  stream per run (statistically the same filter). Then the first ``REF_RUNS`` runs
  once more with ``REF_PARTICLES`` particles: if that RMSE is where the
  10,000-particle filter's is, the gap to the bound is the bound's, not the
  filter's.
"""

from __future__ import annotations

import time

import numpy as np

from bearingsonly.bounds import pcrlb, position_bound
from bearingsonly.filters import make_filter
from bearingsonly.models import observer_step
from bearingsonly.montecarlo import run_seed
from bearingsonly.planning.scripted import scripted_course
from bearingsonly.scenarios import resolve_scenario
from bearingsonly.simulation import world_draws
from bearingsonly.units import wrap_angle
from benchmarks import markdown_table

__all__ = ["main"]

LIT_RUNS = 1000
LIT_GOAL_RUNS = 500
LIT_FILTERS = ("ckf", "ekf", "gsckf", "pf")
LIT_SCENARIOS = ("ristic2004", "ristic2004_far")
GOAL_LIT = 1.3
# A check that the particle filter's gap to the bound is not a particle shortage:
# the first REF_RUNS runs again, batched, with REF_PARTICLES particles.
REF_RUNS = 200
REF_PARTICLES = 50_000


def _literature_data(name: str, runs: int) -> tuple[object, dict[str, np.ndarray]]:
    """Truth, bearings, priors, observer path and per-run PCRLB of the campaign's runs."""
    scenario = resolve_scenario(name)
    K, legs = scenario.steps, scenario.observer_legs()
    obs = np.empty((K + 1, 2))
    obs[0] = scenario.observer_position()
    for k in range(K):
        obs[k + 1] = observer_step(obs[k], scripted_course(legs, k), scenario.observer.speed_km_s,
                                   scenario.dt_s)
    worlds = [world_draws(scenario, run_seed(0, r)) for r in range(runs)]
    sensor = scenario.sensor_model()
    truth = np.stack([w.truth for w in worlds])
    noise = np.stack([w.measurement_noise for w in worlds])
    z = wrap_angle(sensor.h(truth, obs) + sensor.sigma * noise)
    cov0 = np.stack([w.initial_cov for w in worlds])
    bound = position_bound(pcrlb(truth, np.broadcast_to(obs, (runs, K + 1, 2)),
                                 scenario.motion(), sensor, cov0))
    return scenario, {"truth": truth, "z": z, "obs": obs, "cov0": cov0, "bound": bound,
                      "mean0": np.stack([w.initial_estimate for w in worlds]),
                      "time_s": np.arange(K + 1) * scenario.dt_s}


def _batched_errors(scenario, data: dict[str, np.ndarray], name: str, runs: int,
                    **params: object) -> np.ndarray:
    """Position errors (runs, K+1) of filter ``name`` run batched over the first ``runs``."""
    f = make_filter(name, scenario.filter_motion(), scenario.sensor_model(),
                    {**scenario.filter_params(), **params})
    rng = np.random.default_rng(1)
    obs, z, truth = data["obs"], data["z"][:runs], data["truth"][:runs]
    state = f.initialise(data["mean0"][:runs], data["cov0"][:runs], observer_xy=obs[0], rng=rng)
    err = [np.hypot(*(data["mean0"][:runs, :2] - truth[:, 0, :2]).T)]
    for k in range(1, z.shape[1]):
        state = f.measurement_update(f.time_update(state, rng=rng), z[:, k], obs[k], rng=rng)
        m, _ = f.moments(state)
        err.append(np.hypot(*(m[:, :2] - truth[:, k, :2]).T))
    return np.stack(err, axis=1)


def _literature(name: str) -> str:
    start = time.perf_counter()
    scenario, data = _literature_data(name, LIT_RUNS)
    legs = scenario.observer_legs()
    # The observer turns at the starts of legs 2.. (one step each for a gradual turn);
    # the maneuver is over once the last leg has begun: "after the maneuver" is every
    # step after that one (the goal's times).
    turn_first, turn_last = legs[0][1], scenario.steps - legs[-1][1]
    after = np.arange(turn_last + 1, scenario.steps + 1)
    minutes = data["time_s"] / 60.0
    show = [turn_last, turn_last + 1, turn_last + 2, turn_last + 4, turn_last + 9,
            scenario.steps]

    def ratio(err: np.ndarray, runs: int) -> np.ndarray:
        return np.sqrt(np.mean(err[:runs] ** 2, axis=0)) / np.sqrt(
            np.mean(data["bound"][:runs] ** 2, axis=0))

    rows, ok = [], []
    for f in LIT_FILTERS:
        err = _batched_errors(scenario, data, f, LIT_RUNS)
        r_goal, r_all = ratio(err, LIT_GOAL_RUNS), ratio(err, LIT_RUNS)
        diverged = int(np.sum(~(err[:, -1] <= 10.0 * data["bound"][:, -1])))
        worst = int(after[np.argmax(r_goal[after])])
        rows.append([
            f, *(f"{r_goal[k]:.2f}" for k in show),
            f"**{r_goal[after].max():.2f}** ({minutes[worst]:.0f} min)",
            f"{r_goal[after[1:]].max():.2f}",
            f"{r_all[after].max():.2f}", f"{np.sqrt(np.mean(err[:, -1] ** 2)):.3f}",
            f"**{diverged}**",
        ])
        if f in ("gsckf", "pf") and r_goal[after].max() <= GOAL_LIT and diverged == 0:
            ok.append(f)
        if f == "pf":
            pf_ref_runs = ratio(err, REF_RUNS)
    ref = ratio(_batched_errors(scenario, data, "pf", REF_RUNS, particles=REF_PARTICLES),
                REF_RUNS)
    bound = np.sqrt(np.mean(data["bound"] ** 2, axis=0))
    particles = int(scenario.filter_params().get("particles", 10_000))
    head = ["filter", *(f"{minutes[k]:.0f} min" for k in show),
            f"max after the maneuver ({LIT_GOAL_RUNS} runs)",
            f"max from {minutes[after[1]]:.0f} min",
            f"max ({LIT_RUNS} runs)",
            f"final RMSE (km, {LIT_RUNS})", f"diverged / {LIT_RUNS}"]
    wall = time.perf_counter() - start
    return "\n".join([
        f"## {name}, scripted legs, {LIT_RUNS} runs (seed 0), filters batched",
        "",
        f"{scenario.description}",
        "",
        f"RMSE / PCRLB over the first {LIT_GOAL_RUNS} runs (the observer turns at "
        f"{minutes[turn_first]:.0f}–{minutes[turn_last]:.0f} min and is on its last leg "
        f"from {minutes[turn_last]:.0f} min; \"after the maneuver\" is "
        f"{minutes[after[0]]:.0f}–{minutes[-1]:.0f} min. PCRLB (RMS over the runs) "
        f"{bound[turn_first]:.3f} km at {minutes[turn_first]:.0f} min, "
        f"{bound[after[0]]:.3f} km at {minutes[after[0]]:.0f} min, {bound[-1]:.3f} km at "
        "the end):",
        "",
        markdown_table(head, rows),
        "",
        f"Goal: ≤ {GOAL_LIT} at every time after the maneuver with gsckf or pf, and 0 "
        f"diverged runs in {LIT_RUNS}: "
        + (f"met by {', '.join(ok)}" if ok else "**NOT met**")
        + f". Wall time {wall:.0f} s.",
        "",
        f"Reference: a PF with {REF_PARTICLES} particles on the first {REF_RUNS} runs peaks "
        f"at RMSE / PCRLB {ref[after].max():.2f} after the maneuver "
        f"({', '.join(f'{minutes[k]:.0f} min {ref[k]:.2f}' for k in show)}), against "
        f"{pf_ref_runs[after].max():.2f} for the {particles:,}-particle PF on the same runs "
        f"({', '.join(f'{minutes[k]:.0f} min {pf_ref_runs[k]:.2f}' for k in show)}): where "
        f"{REF_PARTICLES / particles:g} times the particles do not lower the ratio, the gap "
        "is the bound's "
        "(not attainable there), not the filter's.",
        "",
    ])


def main() -> str:
    """The report: both literature scenarios."""
    return "\n".join(_literature(n) for n in LIT_SCENARIOS)


if __name__ == "__main__":
    print(main())
