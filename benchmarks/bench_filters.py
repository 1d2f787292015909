"""Filter throughput: our batched CKF/UKF/EKF against FilterPy's and Stone Soup's CKF.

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
difference of the final means from our CKF on the same runs.
"""

from __future__ import annotations

import datetime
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
from stonesoup.types.angle import Bearing
from stonesoup.types.array import StateVector
from stonesoup.types.detection import Detection
from stonesoup.types.hypothesis import SingleHypothesis
from stonesoup.types.state import GaussianState
from stonesoup.updater.kalman import CubatureKalmanUpdater

from bearingsonly.filters import make_filter
from bearingsonly.models import BearingSensor, ConstantVelocity, observer_step
from bearingsonly.units import wrap_angle
from benchmarks import markdown_table, median_times

__all__ = ["main"]

RUNS = 1000
STEPS = 50
REPEATS = 5
PEER_RUNS = {"filterpy": 100, "stonesoup": 10}
DT, Q, SIGMA = 10.0, 1e-11, np.deg2rad(0.5)
GOAL_US = 1.4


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


def run_ours(name: str, scene: dict[str, np.ndarray]) -> np.ndarray:
    """All runs at once; returns the final means ``(runs, 4)``."""
    f = make_filter(name, ConstantVelocity(DT, Q), BearingSensor(SIGMA))
    mean = scene["mean0"]
    cov = np.broadcast_to(scene["P0"], (*mean.shape, 4))
    for k in range(1, scene["z"].shape[1]):
        mean, cov = f.predict(mean, cov)
        mean, cov = f.update(mean, cov, scene["z"][:, k], scene["obs"][k])
    return mean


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


def main() -> str:
    warnings.filterwarnings("ignore", module="stonesoup")
    scene = make_scene(RUNS, STEPS, rng=np.random.default_rng(2024))
    reference = run_ours("ckf", scene)

    fp_runs, ss_runs = PEER_RUNS["filterpy"], PEER_RUNS["stonesoup"]
    cases = [  # (label, runs, callable returning the final means)
        *(
            (f"ours {name.upper()} (batched)", RUNS, lambda name=name: run_ours(name, scene))
            for name in ("ckf", "ukf", "ekf")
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

    ours_ckf_us = per_run_step(rows[0][2], RUNS)
    ours_ckf_cpu = per_run_step(rows[0][3], RUNS)
    fp_us = per_run_step(rows[3][2], PEER_RUNS["filterpy"])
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
    notes = [
        "",
        f"Goal: our batched CKF ≤ {GOAL_US} µs per run-step (100x FilterPy's CKF at the "
        f"~140 µs per step measured earlier on this machine): **{ours_ckf_us:.2f} µs wall "
        f"({ours_ckf_cpu:.2f} µs CPU), {goal}**. Wall times grow with the load average above "
        "(other work on the 2 cores); CPU time does not count time spent descheduled.",
        "",
        f"{STEPS} predict+update steps per run; median of {REPEATS} repeats after one warm-up.",
        f"filterpy {filterpy.__version__}, stonesoup {stonesoup.__version__}.",
        f"Peers loop over the first {PEER_RUNS['filterpy']} (FilterPy) and "
        f"{PEER_RUNS['stonesoup']} (Stone Soup) of the same {RUNS} runs: a loop's cost per "
        "run-step does not depend on the number of runs.",
        "Differences: our UKF and EKF are different filters (expected). FilterPy's CKF as "
        "shipped is a different filter too (PR #189: stale points in update); with the "
        "workaround it is ours to round-off. Stone Soup's CKF with Bearing objects mixes a "
        "circular mean into linear moments (origin-dependent, see tests/test_crosscheck.py); "
        "fed plain-float bearings it agrees with ours to 8e-11 km on this scene.",
    ]
    return markdown_table(headers, table) + "\n" + "\n".join(notes) + "\n"


if __name__ == "__main__":
    print(main())
