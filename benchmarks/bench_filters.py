"""Filter throughput: our batched CKF/UKF/EKF/GS-CKF/PF against FilterPy's and Stone
Soup's CKF and Stone Soup's particle filter.

Same inputs for everyone: one Monte Carlo set of ``RUNS`` runs of ``STEPS``
predict+update steps on the paper's geometry (target at (100, 100) km moving
−0.01 km/s in x, observer 0.1 km/s from the origin, course 0° then 60°,
σ = 0.5°, q = 1e-11 km²/s³, x̂₀ ~ N(x₀, P₀) with 10 km / 0.01 km/s std).
Ours update all runs in one call per step; the peers loop over runs (they do
not batch). A loop's cost per run-step does not depend on how many runs it
loops over, so the slow peers loop over the first ``PEER_RUNS`` of the same
runs. Each timing is the median of ``REPEATS`` repeats after one warm-up, all
in this one process, side by side.

The last column checks that everyone computed the same thing: the largest
difference of the final means from our CKF on the same runs (the GS-CKF and the
particle filters are other filters: there it shows how far their estimates are).

The particle filters hold ``PF_PARTICLES`` particles per run; ours runs
``PF_RUNS`` runs batched as ``(runs, particles, 4)`` (``RUNS`` of them would need
gigabytes), Stone Soup's loops over ``PEER_RUNS["stonesoup_pf"]`` of the same runs.
Both resample (systematic) when the effective sample size falls below half the
particles; ours also regularises (Gaussian kernel), Stone Soup's is its plain SIR.
"""

from __future__ import annotations

import datetime
import time
import warnings

import filterpy
import numpy as np
import stonesoup
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import CubatureKalmanFilter as FpCKF
from filterpy.kalman import spherical_radial_sigmas
from stonesoup.models.measurement.nonlinear import Cartesian2DToBearing
from stonesoup.models.transition.linear import LinearGaussianTimeInvariantTransitionModel
from stonesoup.predictor.kalman import CubatureKalmanPredictor
from stonesoup.predictor.particle import ParticlePredictor
from stonesoup.resampler.particle import ESSResampler, SystematicResampler
from stonesoup.types.angle import Bearing
from stonesoup.types.array import StateVector, StateVectors
from stonesoup.types.detection import Detection
from stonesoup.types.hypothesis import SingleHypothesis
from stonesoup.types.state import GaussianState, ParticleState
from stonesoup.updater.kalman import CubatureKalmanUpdater
from stonesoup.updater.particle import ParticleUpdater

from bearingsonly.filters import make_filter
from bearingsonly.filters.pf import _normals, _words
from bearingsonly.models import BearingSensor, ConstantVelocity, observer_step
from bearingsonly.units import wrap_angle
from benchmarks import interleaved_ratios, markdown_table, median_times

__all__ = ["main"]

RUNS = 1000
STEPS = 50
REPEATS = 5
PEER_RUNS = {"filterpy": 100, "stonesoup": 10, "stonesoup_pf": 2}
DT, Q, SIGMA = 10.0, 1e-11, np.deg2rad(0.5)
GOAL_US = 1.4
COMPONENTS = 8
PF_PARTICLES = 10_000
PF_RUNS = 20
GOAL_PF_US = 100.0
GOAL_PF_VS_STONESOUP = 50.0


def make_scene(runs: int, steps: int, *, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Observer track ``(steps+1, 2)``, bearings ``(runs, steps+1)``, priors."""
    motion, sensor = ConstantVelocity(DT, Q), BearingSensor(SIGMA)
    x0 = np.array([100.0, 100.0, -0.01, 0.0])
    truth = np.empty((runs, steps + 1, 4))
    truth[:, 0] = x0
    for k in range(steps):
        truth[:, k + 1] = motion.propagate(truth[:, k], rng=rng)
    obs = np.zeros((steps + 1, 2))
    for k in range(steps):
        obs[k + 1] = observer_step(obs[k], 0.0 if k < steps // 2 else np.pi / 3, 0.1, DT)
    P0 = np.diag([100.0, 100.0, 1e-4, 1e-4])
    mean0 = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    return {"obs": obs, "z": sensor.measure(truth, obs, rng=rng), "mean0": mean0, "P0": P0}


def run_ours(
    name: str, scene: dict[str, np.ndarray], runs: int | None = None, **params: object
) -> np.ndarray:
    """The first ``runs`` runs (default all) at once, through the common filter
    interface; returns the final means ``(runs, 4)``."""
    f = make_filter(name, ConstantVelocity(DT, Q), BearingSensor(SIGMA), params)
    rng = np.random.default_rng(7)  # drawn from by the particle filter only
    mean = scene["mean0"][:runs]
    cov = np.broadcast_to(scene["P0"], (*mean.shape, 4))
    z, obs = scene["z"][: len(mean)], scene["obs"]
    state = f.initialise(mean, cov, observer_xy=obs[0], rng=rng)
    for k in range(1, z.shape[1]):
        state = f.time_update(state, rng=rng)
        state = f.measurement_update(state, z[:, k], obs[k], rng=rng)
    return f.moments(state)[0]


def run_stonesoup_pf(scene: dict[str, np.ndarray], runs: int) -> np.ndarray:
    """Stone Soup's particle filter (SIR, ESS resampler at N/2, systematic), loop over runs."""
    motion = ConstantVelocity(DT, Q)
    predictor = ParticlePredictor(
        LinearGaussianTimeInvariantTransitionModel(
            transition_matrix=motion.F, covariance_matrix=motion.Q, seed=1
        )
    )
    updater = ParticleUpdater(
        measurement_model=None,
        resampler=ESSResampler(threshold=PF_PARTICLES / 2, resampler=SystematicResampler()),
    )
    t0 = datetime.datetime(2024, 1, 1)
    steps = scene["z"].shape[1]
    models = [
        Cartesian2DToBearing(
            ndim_state=4,
            mapping=(1, 0),
            noise_covar=np.array([[SIGMA**2]]),
            translation_offset=StateVector([s[1], s[0]]),
        )
        for s in scene["obs"]
    ]
    times = [t0 + datetime.timedelta(seconds=DT * k) for k in range(steps)]
    rng = np.random.default_rng(7)
    L = np.linalg.cholesky(scene["P0"])
    out = np.empty((runs, 4))
    for r in range(runs):
        pts = scene["mean0"][r] + rng.standard_normal((PF_PARTICLES, 4)) @ L.T
        state = ParticleState(
            state_vector=StateVectors(pts.T),
            weight=np.full(PF_PARTICLES, 1.0 / PF_PARTICLES),
            timestamp=t0,
        )
        for k in range(1, steps):
            prediction = predictor.predict(state, timestamp=times[k])
            detection = Detection(
                StateVector([Bearing(scene["z"][r, k])]),
                timestamp=times[k],
                measurement_model=models[k],
            )
            state = updater.update(SingleHypothesis(prediction, detection))
        w = np.exp(np.asarray(state.log_weight, dtype=float))
        out[r] = np.asarray(state.state_vector, dtype=float) @ (w / w.sum())
    return out


def run_filterpy_ckf(scene: dict[str, np.ndarray], runs: int, *, regenerate: bool) -> np.ndarray:
    """FilterPy's CKF, one filter per run in a loop.

    ``regenerate`` applies the workaround for FilterPy PR #189 (its update
    reuses the points propagated in predict, which miss Q): regenerate them
    from the predicted covariance before each update.
    """
    F = ConstantVelocity(DT, Q).F

    def hx(x, s):
        return np.array([np.arctan2(x[0] - s[0], x[1] - s[1])])

    def fx(x, dt):
        return F @ x

    def residual(a, b):
        return wrap_angle(np.subtract(a, b))

    Qf = Q_continuous_white_noise(
        dim=2, dt=DT, spectral_density=Q, block_size=2, order_by_dim=False
    )
    out = np.empty((runs, 4))
    for r in range(runs):
        f = FpCKF(dim_x=4, dim_z=1, dt=DT, hx=hx, fx=fx, residual_z=residual)
        f.x, f.P, f.Q, f.R = (
            scene["mean0"][r].copy(),
            scene["P0"].copy(),
            Qf,
            np.array([[SIGMA**2]]),
        )
        for k in range(1, scene["z"].shape[1]):
            f.predict()
            if regenerate:
                f.sigmas_f = spherical_radial_sigmas(f.x, f.P)
            f.update(np.array([scene["z"][r, k]]), hx_args=(scene["obs"][k],))
        out[r] = np.ravel(f.x)
    return out


def run_stonesoup_ckf(scene: dict[str, np.ndarray], runs: int) -> np.ndarray:
    """Stone Soup's CKF with its standard ``Cartesian2DToBearing`` (``Bearing`` objects)."""
    motion = ConstantVelocity(DT, Q)
    # Our state order [x, y, vx, vy] (a sigma-point filter depends on the order
    # through the Cholesky factor, so the same order is needed to compare).
    predictor = CubatureKalmanPredictor(
        LinearGaussianTimeInvariantTransitionModel(
            transition_matrix=motion.F, covariance_matrix=motion.Q
        )
    )
    t0 = datetime.datetime(2024, 1, 1)
    steps = scene["z"].shape[1]
    models = [
        Cartesian2DToBearing(
            ndim_state=4,
            mapping=(1, 0),
            noise_covar=np.array([[SIGMA**2]]),
            translation_offset=StateVector([s[1], s[0]]),
        )
        for s in scene["obs"]
    ]
    updaters = [CubatureKalmanUpdater(m) for m in models]
    times = [t0 + datetime.timedelta(seconds=DT * k) for k in range(steps)]
    out = np.empty((runs, 4))
    for r in range(runs):
        state = GaussianState(StateVector(scene["mean0"][r]), scene["P0"].copy(), timestamp=t0)
        for k in range(1, steps):
            prediction = predictor.predict(state, timestamp=times[k])
            detection = Detection(
                StateVector([Bearing(scene["z"][r, k])]),
                timestamp=times[k],
                measurement_model=models[k],
            )
            state = updaters[k].update(SingleHypothesis(prediction, detection))
        out[r] = np.array(state.state_vector, dtype=float).ravel()
    return out


def normal_costs(size: int = 2_000_000) -> dict[str, float]:
    """CPU ns per draw, this process: a uniform (``rng.random``), a 64-bit word through
    the bit generator (``random_raw``) and as the PF's loops step PCG64 themselves,
    numpy's ``standard_normal`` and the PF's compiled ziggurat
    (:mod:`bearingsonly.filters.pf`)."""
    rng = np.random.default_rng(0)
    _normals(rng, 10)  # compiled
    _words(rng, 10)
    out = {}
    for name, fn in (("uniform", lambda: rng.random(size)),
                     ("word", lambda: rng.bit_generator.random_raw(size)),
                     ("PF word", lambda: _words(rng, size)),
                     ("numpy standard_normal", lambda: rng.standard_normal(size)),
                     ("PF ziggurat", lambda: _normals(rng, size))):
        _, cpu, _ = median_times(fn, REPEATS)
        out[name] = cpu / size * 1e9
    return out


def pf_phases(scene: dict[str, np.ndarray]) -> tuple[float, float]:
    """CPU µs per run-step of our PF's time update and measurement update, apart.

    The run of :func:`run_ours` (``PF_RUNS`` runs, ``PF_PARTICLES`` particles), each
    call timed with the process clock; median over ``REPEATS`` repeats of the sums.
    """
    f = make_filter("pf", ConstantVelocity(DT, Q), BearingSensor(SIGMA),
                    {"particles": PF_PARTICLES})
    z, obs = scene["z"][:PF_RUNS], scene["obs"]
    mean = scene["mean0"][:PF_RUNS]
    cov = np.broadcast_to(scene["P0"], (*mean.shape, 4))
    predict, update = [], []
    for _ in range(REPEATS + 1):  # the first is the warm-up
        rng = np.random.default_rng(7)
        state = f.initialise(mean, cov, observer_xy=obs[0], rng=rng)
        tp = tu = 0.0
        for k in range(1, z.shape[1]):
            t0 = time.process_time()
            state = f.time_update(state, rng=rng)
            t1 = time.process_time()
            state = f.measurement_update(state, z[:, k], obs[k], rng=rng)
            tp += t1 - t0
            tu += time.process_time() - t1
        predict.append(tp)
        update.append(tu)
    steps = PF_RUNS * (z.shape[1] - 1)
    return (float(np.median(predict[1:])) / steps * 1e6,
            float(np.median(update[1:])) / steps * 1e6)


def main() -> str:
    warnings.filterwarnings("ignore", module="stonesoup")
    scene = make_scene(RUNS, STEPS, rng=np.random.default_rng(2024))
    reference = run_ours("ckf", scene)

    fp_runs, ss_runs = PEER_RUNS["filterpy"], PEER_RUNS["stonesoup"]
    np.random.seed(7)  # noqa: NPY002  (Stone Soup's resampler draws from the global one)
    ss_pf_runs = PEER_RUNS["stonesoup_pf"]
    cases = [  # (label, runs, callable returning the final means)
        *(
            (f"ours {name.upper()} (batched)", RUNS, lambda name=name: run_ours(name, scene))
            for name in ("ckf", "ukf", "ekf")
        ),
        (
            f"ours GS-CKF, {COMPONENTS} components (batched)",
            RUNS,
            lambda: run_ours("gsckf", scene, components=COMPONENTS),
        ),
        (
            f"ours PF, {PF_PARTICLES} particles (batched)",
            PF_RUNS,
            lambda: run_ours("pf", scene, PF_RUNS, particles=PF_PARTICLES),
        ),
        (
            f"Stone Soup PF, {PF_PARTICLES} particles (loop)",
            ss_pf_runs,
            lambda: run_stonesoup_pf(scene, ss_pf_runs),
        ),
        (
            "FilterPy CKF (as shipped, loop)",
            fp_runs,
            lambda: run_filterpy_ckf(scene, fp_runs, regenerate=False),
        ),
        (
            "FilterPy CKF (+ PR #189 workaround, loop)",
            fp_runs,
            lambda: run_filterpy_ckf(scene, fp_runs, regenerate=True),
        ),
        (
            "Stone Soup CKF (Bearing objects, loop)",
            ss_runs,
            lambda: run_stonesoup_ckf(scene, ss_runs),
        ),
    ]
    # (label, runs, wall s, CPU s, final means)
    rows = [(label, runs, *median_times(fn, REPEATS)) for label, runs, fn in cases]

    def per_run_step(seconds: float, runs: int) -> float:
        return seconds / (runs * STEPS) * 1e6

    by = {label: per_run_step(wall, runs) for label, runs, wall, _, _ in rows}
    by_cpu = {label: per_run_step(cpu, runs) for label, runs, _, cpu, _ in rows}
    ours_ckf_us = by["ours CKF (batched)"]
    ours_ckf_cpu = by_cpu["ours CKF (batched)"]
    fp_us = by["FilterPy CKF (as shipped, loop)"]
    gs_label = f"ours GS-CKF, {COMPONENTS} components (batched)"
    pf_label = f"ours PF, {PF_PARTICLES} particles (batched)"
    sspf_label = f"Stone Soup PF, {PF_PARTICLES} particles (loop)"
    gs_x = by[gs_label] / ours_ckf_us
    gs_x_cpu = by_cpu[gs_label] / ours_ckf_cpu
    # The goal's ratio again from interleaved pairs (CKF, GS-CKF, CKF, GS-CKF, ...):
    # both see the same load, which the rows above, minutes apart, do not.
    gs_pair, gs_pair_cpu = interleaved_ratios(
        lambda: run_ours("ckf", scene), lambda: run_ours("gsckf", scene, components=COMPONENTS),
        REPEATS)
    pf_us, pf_cpu = by[pf_label], by_cpu[pf_label]
    pf_vs_ss, pf_vs_ss_cpu = by[sspf_label] / pf_us, by_cpu[sspf_label] / pf_cpu
    table = []
    for label, runs, wall, cpu, final in rows:
        us = per_run_step(wall, runs)
        diff = np.abs(final[:, :2] - reference[: len(final), :2]).max()
        table.append(
            [
                label,
                runs,
                f"{us:.2f}",
                f"{per_run_step(cpu, runs):.2f}",
                f"{us / ours_ckf_us:.1f}x",
                f"{fp_us / us:.1f}x",
                f"{diff:.1e}",
            ]
        )
    headers = [
        "filter",
        "runs",
        "µs per run-step (wall)",
        "(CPU)",
        "vs ours CKF",
        "speed-up vs FilterPy CKF",
        "max Δ final position vs ours CKF (km)",
    ]
    goal = "met" if ours_ckf_us <= GOAL_US else "NOT met"
    draws = normal_costs()
    pf_predict, pf_update = pf_phases(scene)
    floor_us = 4 * draws["PF ziggurat"] * PF_PARTICLES / 1e3

    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    notes = [
        "",
        "Goals of the filter issue, from the rows above (wall; CPU in brackets):",
        "",
        f"* GS-CKF ≤ components × the CKF's cost per run-step: **{gs_pair:.1f}x the CKF "
        f"({gs_pair_cpu:.1f}x CPU) with {COMPONENTS} components, median of {REPEATS} "
        f"interleaved pairs, {verdict(gs_pair <= COMPONENTS)}** (the rows above, timed "
        f"minutes apart: {gs_x:.1f}x, {gs_x_cpu:.1f}x CPU).",
        f"* PF with {PF_PARTICLES} particles ≤ {GOAL_PF_US:g} µs per run-step, batched: "
        f"**{pf_us:.0f} µs ({pf_cpu:.0f} µs CPU), {verdict(pf_us <= GOAL_PF_US)}**.",
        f"* PF ≥ {GOAL_PF_VS_STONESOUP:g}x faster than Stone Soup's on the same data: "
        f"**{pf_vs_ss:.0f}x ({pf_vs_ss_cpu:.0f}x CPU), "
        f"{verdict(pf_vs_ss >= GOAL_PF_VS_STONESOUP)}**.",
        "",
        "Why the PF is where it is (CPU ns per draw, measured in this run): a uniform "
        f"from the Generator {draws['uniform']:.1f}, a 64-bit word through its bit "
        f"generator {draws['word']:.1f} and as the PF's loops step PCG64 themselves "
        f"{draws['PF word']:.1f}, numpy's standard_normal "
        f"{draws['numpy standard_normal']:.1f}, the PF's compiled ziggurat (two normals "
        f"per word on its fast path) {draws['PF ziggurat']:.1f}. Q is full rank, so a "
        f"particle-step takes 4 normals: {floor_us:.0f} µs per run-step of "
        f"{PF_PARTICLES} particles for the normals alone, "
        f"{2 * draws['PF word'] * PF_PARTICLES / 1e3:.0f} µs for their bare words, "
        f"against the goal's {GOAL_PF_US:g} µs for everything "
        f"({GOAL_PF_US * 1e3 / PF_PARTICLES:.0f} ns per particle-step). The rest "
        "(propagation, arctan2 and weights, resampling, moments) is compiled too, the "
        "weights vectorised. Timed apart in this run (CPU, the same 20 runs): the time "
        f"update (propagation and its normals) {pf_predict:.0f} µs per run-step, the "
        f"measurement update (one arctan2 and one exp per particle, the weights, "
        f"resampling and regularisation when due) {pf_update:.0f} µs"
        + (f": the measurement update alone is above the goal's {GOAL_PF_US:g} µs, so "
           "fewer normals (a Rao-Blackwellised PF sampling only the positions, 2 "
           "normals instead of 4) would not reach it either"
           if pf_update > GOAL_PF_US else "")
        + ". The PF runs on one core: its normals come from one stream in a fixed "
        "order, and a second thread for the weights measured slower with this "
        "machine's second core busy (pf module notes); with both cores free, a thread "
        "per core would at best halve these figures.",
        "",
        f"Goal: our batched CKF ≤ {GOAL_US} µs per run-step (100x FilterPy's CKF at the "
        f"~140 µs per step measured earlier on this machine): **{ours_ckf_us:.2f} µs wall "
        f"({ours_ckf_cpu:.2f} µs CPU), {goal}**; measured side by side in this run, "
        f"**{fp_us / ours_ckf_us:.0f}x FilterPy's CKF** (the goal's 100x: "
        f"{verdict(fp_us / ours_ckf_us >= 100)}; the ratio holds when the machine's speed "
        "changes, which the absolute figure does not). Wall times grow with the load "
        "average above (other work on the 2 cores); CPU time does not count time spent "
        "descheduled.",
        "",
        f"{STEPS} predict+update steps per run; median of {REPEATS} repeats after one warm-up.",
        f"filterpy {filterpy.__version__}, stonesoup {stonesoup.__version__}.",
        f"Peers loop over the first {PEER_RUNS['filterpy']} (FilterPy) and "
        f"{PEER_RUNS['stonesoup']} (Stone Soup) of the same {RUNS} runs: a loop's cost per "
        "run-step does not depend on the number of runs. Our PF runs the first "
        f"{PF_RUNS} runs batched, Stone Soup's PF the first {ss_pf_runs} in a loop.",
        "Differences: our UKF and EKF are different filters (expected). FilterPy's CKF as "
        "shipped is a different filter too (PR #189: stale points in update); with the "
        "workaround it is ours to round-off. Stone Soup's CKF with Bearing objects mixes a "
        "circular mean into linear moments (origin-dependent, see tests/test_crosscheck.py); "
        "fed plain-float bearings it agrees with ours to 8e-11 km on this scene.",
    ]
    return markdown_table(headers, table) + "\n" + "\n".join(notes) + "\n"


if __name__ == "__main__":
    print(main())
