"""Regularised particle filter: resampling kernel, weights, wrapping, determinism,
batching, consistency (NEES) and agreement with Stone Soup's particle filter."""

import datetime
import warnings

import numpy as np
import pytest

from bearingsonly.filters import ParticleFilter, make_filter
from bearingsonly.filters.pf import (
    ParticleCloud,
    effective_sample_size,
    kernel_bandwidth,
    particle_moments,
    systematic_resample,
)
from bearingsonly.metrics import nees_band
from bearingsonly.models import BearingSensor, ConstantVelocity, StaticTarget, observer_step

DT = 10.0
SIGMA = np.deg2rad(0.5)


def scene(K, runs, x0, q, *, rng, turn_deg=120.0):
    """Truth (runs, K+1, 4), observer (K+1, 2): east K/2 steps, then ``turn_deg``."""
    motion, sensor = ConstantVelocity(DT, q), BearingSensor(SIGMA)
    truth = np.empty((runs, K + 1, 4))
    truth[:, 0] = x0
    for k in range(K):
        truth[:, k + 1] = motion.propagate(truth[:, k], rng=rng)
    obs = np.zeros((K + 1, 2))
    for k in range(K):
        obs[k + 1] = observer_step(obs[k], 0.0 if k < K // 2 else np.deg2rad(turn_deg), 0.1, DT)
    return motion, sensor, truth, obs, sensor.measure(truth, obs, rng=rng)


def run(f, state, z, obs, rng, resampled=None):
    """Steps 1..K; ``resampled`` (a list), if given, receives each step's flags."""
    means, covs = [], []
    for k in range(1, z.shape[-1]):
        state = f.time_update(state, rng=rng)
        state = f.measurement_update(state, z[..., k], obs[k], rng=rng)
        if resampled is not None:
            resampled.append(state.resampled)
        m, c = f.moments(state)
        means.append(m)
        covs.append(c)
    return state, np.stack(means, axis=-2), np.stack(covs, axis=-3)


def test_systematic_resampling_by_hand():
    # c = [0.1, 0.3, 0.6, 1.0], u = 0.5: positions (0.5 + i)/4 = .125, .375, .625, .875
    # fall in intervals 1, 2, 3, 3. Row 2 (uniform weights) keeps every particle.
    w = np.array([[0.1, 0.2, 0.3, 0.4], [0.25] * 4, [0.0, 0.0, 1.0, 0.0]])
    idx = systematic_resample(w, np.array([0.5, 0.999, 0.0]))
    np.testing.assert_array_equal(idx, [[1, 2, 3, 3], [0, 1, 2, 3], [2, 2, 2, 2]])
    # Batched over rows equals row by row (the offsets trick of the module notes).
    rng = np.random.default_rng(3)
    W = rng.dirichlet(np.ones(50), size=40)
    u = rng.random(40)
    batched = systematic_resample(W, u)
    for r in range(40):
        np.testing.assert_array_equal(batched[r], systematic_resample(W[r:r + 1], u[r:r + 1])[0])
        # The number of copies of particle i is floor or ceil of N w_i (systematic).
        copies = np.bincount(batched[r], minlength=50)
        assert np.all(np.abs(copies - 50 * W[r]) < 1.0 + 1e-9)


def test_ess_and_bandwidth_and_moments():
    assert effective_sample_size(np.full(8, 0.125)) == pytest.approx(8.0)
    assert effective_sample_size(np.eye(4)[1]) == pytest.approx(1.0)
    # Silverman's rule for a Gaussian kernel, (4 / (N (n + 2)))^(1/(n+4)).
    assert kernel_bandwidth(10_000, 4) == pytest.approx((4 / 60_000) ** 0.125, rel=1e-15)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(3, 500, 4)) * [1.0, 2.0, 0.01, 0.02]
    w = rng.dirichlet(np.ones(500), size=3)
    mean, cov = particle_moments(x, w)
    for b in range(3):  # numpy's weighted mean and (biased) covariance
        np.testing.assert_allclose(mean[b], np.average(x[b], axis=0, weights=w[b]), rtol=1e-12)
        np.testing.assert_allclose(cov[b], np.cov(x[b].T, aweights=w[b], bias=True),
                                   rtol=1e-10, atol=1e-18)


def test_weights_wrap_at_pi():
    # Measured bearing just west of due south (π − 0.002). A particle just east of
    # due south (bearing −π + 0.002, 0.004 rad away once wrapped) must outweigh one
    # at π − 0.05 (0.048 rad away), by exactly the Gaussian likelihood ratio.
    f = ParticleFilter(StaticTarget(), BearingSensor(0.01), particles=2,
                       resampling_threshold=0.0)
    r = 10.0
    pts = np.array([[r * np.sin(-np.pi + 0.002), r * np.cos(-np.pi + 0.002)],
                    [r * np.sin(np.pi - 0.05), r * np.cos(np.pi - 0.05)]])
    state = ParticleCloud(pts, np.array([0.5, 0.5]), np.array(False))
    post = f.measurement_update(state, np.pi - 0.002, np.zeros(2))
    ratio = np.exp(-0.5 * (0.004**2 - 0.048**2) / 0.01**2)
    assert post.weights[0] / post.weights[1] == pytest.approx(ratio, rel=1e-9)


def test_same_seed_same_bits_and_batched_equals_per_run():
    # Determinism: the same seed gives the same bits; another seed does not.
    rng = np.random.default_rng(0)
    x0 = np.array([10.0, 15.0, -0.005, -0.002])
    P0 = np.diag([1.0, 1.0, 0.002**2, 0.002**2])
    motion, sensor, _, obs, z = scene(20, 3, x0, 1e-9, rng=rng)
    f = ParticleFilter(motion, sensor, particles=300)
    m0 = np.broadcast_to(x0, (3, 4))
    flags = []
    a = run(f, f.initialise(m0, P0, rng=np.random.default_rng(7)), z, obs,
            np.random.default_rng(8), flags)
    b = run(f, f.initialise(m0, P0, rng=np.random.default_rng(7)), z, obs,
            np.random.default_rng(8))
    c = run(f, f.initialise(m0, P0, rng=np.random.default_rng(7)), z, obs,
            np.random.default_rng(9))
    assert np.any(flags)  # the draws of resampling are exercised too
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    # Batched equals per-run where no draw depends on the batch: with resampling
    # off, the process noise of a batch is drawn in run order (C order), the same
    # numbers as the runs one after the other from one generator.
    f = ParticleFilter(motion, sensor, particles=300, resampling_threshold=0.0)
    init = f.initialise(np.broadcast_to(x0, (3, 4)), P0, rng=np.random.default_rng(1))
    rng = np.random.default_rng(2)
    states = [ParticleCloud(init.particles[r], init.weights[r], init.resampled[r])
              for r in range(3)]
    state = init
    for k in range(1, 21):
        state = f.measurement_update(f.time_update(state, rng=rng), z[:, k], obs[k])
    rng = np.random.default_rng(2)
    for k in range(1, 21):
        states = [f.time_update(s, rng=rng) for s in states]
        states = [f.measurement_update(s, z[r, k], obs[k]) for r, s in enumerate(states)]
    for r in range(3):
        np.testing.assert_array_equal(state.particles[r], states[r].particles)
        np.testing.assert_allclose(state.weights[r], states[r].weights, rtol=1e-13)


def test_needs_a_generator():
    f = ParticleFilter(ConstantVelocity(DT, 1e-9), BearingSensor(SIGMA), particles=10)
    with pytest.raises(ValueError, match="draws random numbers"):
        f.initialise(np.zeros(4) + 5.0, np.eye(4))


@pytest.mark.slow
def test_nees_in_its_chi2_band_on_a_long_baseline():
    # A well-observed case: target 18 km away, observer 0.1 km/s east for 5 min then
    # course 120° for 5 min, matched q = 1e-9 km²/s³, x̂₀ ~ N(x₀, P₀) per run. For a
    # consistent filter the run-averaged NEES over R runs is χ²(4R)/R; its 95 % band
    # for R = 100 is [3.47, 4.57] (metrics.nees_band). The PF's time-averaged NEES
    # over the last 20 steps must lie in it (measured 4.19 with 2,000 particles; the
    # same filter without its kernel, plain SIR, collapses: 4,500).
    runs, K = 100, 60
    rng = np.random.default_rng(0)
    x0 = np.array([10.0, 15.0, -0.005, -0.002])
    P0 = np.diag([1.0, 1.0, 0.002**2, 0.002**2])
    motion, sensor, truth, obs, z = scene(K, runs, x0, 1e-9, rng=rng)
    mean0 = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    f = make_filter("pf", motion, sensor, {"particles": 2000})
    frng = np.random.default_rng(1)
    _, means, covs = run(f, f.initialise(mean0, P0, rng=frng), z, obs, frng)
    err = means - truth[:, 1:]
    nees = np.einsum("rki,rki->rk", err, np.linalg.solve(covs, err[..., None])[..., 0])
    lo, hi = nees_band(runs, 4)
    anees = nees.mean(axis=0)[-20:].mean()
    assert lo < anees < hi, (anees, lo, hi)


# --- Stone Soup ---------------------------------------------------------------------


def stone_soup_pf(x0, P0, z, obs, motion, particles, seed):
    """Stone Soup's SIR particle filter (ESS resampler at N/2, systematic), one run."""
    from stonesoup.models.measurement.nonlinear import Cartesian2DToBearing
    from stonesoup.models.transition.linear import LinearGaussianTimeInvariantTransitionModel
    from stonesoup.predictor.particle import ParticlePredictor
    from stonesoup.resampler.particle import ESSResampler, SystematicResampler
    from stonesoup.types.angle import Bearing
    from stonesoup.types.array import StateVector, StateVectors
    from stonesoup.types.detection import Detection
    from stonesoup.types.hypothesis import SingleHypothesis
    from stonesoup.types.state import ParticleState
    from stonesoup.updater.particle import ParticleUpdater

    # Stone Soup's resampler draws from numpy's global generator: seeded for a fixed run.
    np.random.seed(seed)  # noqa: NPY002
    rng = np.random.default_rng(seed)
    tm = LinearGaussianTimeInvariantTransitionModel(
        transition_matrix=motion.F, covariance_matrix=motion.Q, seed=seed)
    predictor = ParticlePredictor(tm)
    updater = ParticleUpdater(measurement_model=None, resampler=ESSResampler(
        threshold=particles / 2, resampler=SystematicResampler()))
    t0 = datetime.datetime(2024, 1, 1)
    pts = x0 + rng.standard_normal((particles, 4)) @ np.linalg.cholesky(P0).T
    state = ParticleState(state_vector=StateVectors(pts.T),
                          weight=np.full(particles, 1 / particles), timestamp=t0)
    out = []
    for k in range(1, z.shape[-1]):
        t = t0 + datetime.timedelta(seconds=DT * k)
        # mapping (y, x) and offset (y_s, x_s): atan2(x − x_s, y − y_s), eq. (2).
        model = Cartesian2DToBearing(ndim_state=4, mapping=(1, 0),
                                     noise_covar=np.array([[SIGMA**2]]),
                                     translation_offset=StateVector([obs[k, 1], obs[k, 0]]))
        prediction = predictor.predict(state, timestamp=t)
        detection = Detection(StateVector([Bearing(z[k])]), timestamp=t,
                              measurement_model=model)
        state = updater.update(SingleHypothesis(prediction, detection))
        w = np.exp(np.asarray(state.log_weight, dtype=float))
        out.append(np.asarray(state.state_vector, dtype=float).T.T @ w / w.sum())
    return np.array(out)


@pytest.mark.slow
def test_rmse_matches_stone_soup_particle_filter():
    # Independent implementation: Stone Soup's SIR filter and ours with the same
    # resampling rule (ESS < N/2, systematic) and no kernel, 5,000 particles each, on
    # the same 20 runs of 30 steps, each seeded. Their RMSEs over the runs must agree
    # within the Monte Carlo error of an RMSE over 20 runs, se = RMSE sd(e²) /
    # (2 mean(e²) sqrt(R)), combined for the two: asserted within 2 se at each of
    # the last 10 steps (measured: within 1.6 se. Both SIR filters impoverish on
    # this case, without a kernel, and differ run by run by 0.3-0.8 posterior sd at
    # 5,000 particles, as two seeds of ours do; the product's PF is regularised).
    warnings.filterwarnings("ignore", module="stonesoup")
    runs, K, N = 20, 30, 5000
    rng = np.random.default_rng(11)
    x0 = np.array([10.0, 15.0, -0.005, -0.002])
    P0 = np.diag([1.0, 1.0, 0.002**2, 0.002**2])
    motion, sensor, truth, obs, z = scene(K, runs, x0, 1e-9, rng=rng)
    mean0 = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    f = ParticleFilter(motion, sensor, particles=N, resampling_threshold=0.5,
                       regularisation=0.0)
    frng = np.random.default_rng(12)
    _, ours, _ = run(f, f.initialise(mean0, P0, rng=frng), z, obs, frng)
    theirs = np.stack([stone_soup_pf(mean0[r], P0, z[r], obs, motion, N, 100 + r)
                       for r in range(runs)])
    err_o = np.hypot(*(ours[..., :2] - truth[:, 1:, :2]).transpose(2, 0, 1))
    err_t = np.hypot(*(theirs[..., :2] - truth[:, 1:, :2]).transpose(2, 0, 1))
    def rmse_and_se(e):
        e2 = e**2
        rmse = np.sqrt(e2.mean(axis=0))
        return rmse, rmse * e2.std(axis=0) / (2 * e2.mean(axis=0) * np.sqrt(e.shape[0]))

    rmse_o, se_o = rmse_and_se(err_o)
    rmse_t, se_t = rmse_and_se(err_t)
    z_score = np.abs(rmse_o - rmse_t) / np.hypot(se_o, se_t)
    assert np.all(z_score[-10:] < 2.0), z_score[-10:]


@pytest.mark.slow
def test_same_bits_on_one_and_two_workers(tmp_path):
    # The PF draws from its run's own stream (a child of the run seed), so a campaign
    # gives the same bits serially and in a pool of 2 processes.
    from bearingsonly.montecarlo import TIMING_VARIABLES, load_results, run_campaign
    from bearingsonly.scenarios import resolve_scenario

    s = resolve_scenario("ristic2004").with_overrides(
        {"filter.particles": 300, "duration_s": 600.0,
         "observer.legs": [{"course_deg": -50.0, "duration_s": 300.0},
                           {"course_deg": 70.0, "duration_s": 300.0}]})
    cases = [("scripted", "pf"), ("scripted", "gsckf")]
    for w in (1, 2):
        run_campaign(s, runs=4, seed=3, cases=cases, workers=w, out=tmp_path / f"w{w}")
    with load_results(tmp_path / "w1") as a, load_results(tmp_path / "w2") as b:
        for name in a.data_vars:
            if name not in TIMING_VARIABLES:
                np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
        assert a["estimate"].isel(case=0).std("run").max() > 0  # the runs do differ


def test_ziggurat_normals():
    # The process noise's normals: a 256-layer ziggurat, two per 64-bit word of the
    # Generator (pf module notes). Reference: the standard normal itself, on 10⁶ draws
    # of a fixed seed. Kolmogorov–Smirnov p-value above 1e-3 (measured 0.83); mean and
    # variance within 5 standard errors (1/√n and √(2/n); measured 0.15 and 0.54);
    # the tail beyond R = 3.654 (drawn by its own method) and the mass of the band
    # [1, 3.654] (where most wedge draws land) within 5 binomial standard deviations
    # of 2Φ(−R) and 2(Φ(−1) − Φ(−R)).
    from scipy.stats import kstest, norm

    from bearingsonly.filters.pf import _ZIG_R, _normals

    n = 1_000_000
    x = _normals(np.random.default_rng(11), n)
    assert kstest(x, "norm").pvalue > 1e-3
    assert abs(x.mean()) < 5 / np.sqrt(n)
    assert abs(x.var() - 1.0) < 5 * np.sqrt(2 / n)
    for lo, hi in ((_ZIG_R, np.inf), (1.0, _ZIG_R)):
        p = 2 * (norm.sf(lo) - norm.sf(hi))
        count = np.count_nonzero((np.abs(x) > lo) & (np.abs(x) <= hi))
        assert abs(count - n * p) < 5 * np.sqrt(n * p * (1 - p))
    # Same seed, same bits; and only the Generator's own words are used: a
    # Generator in the same state gives the same numbers.
    g = np.random.default_rng(11)
    np.testing.assert_array_equal(_normals(g, 1000), x[:1000])
    h = np.random.default_rng(12)
    h.bit_generator.state = np.random.default_rng(11).bit_generator.state
    np.testing.assert_array_equal(_normals(h, 1000), x[:1000])


def test_inlined_pcg64_is_the_generators_stream():
    # For PCG64 the loops step a copy of the bit generator's state (pf module notes):
    # the numbers must be those of the same loops reading the bit generator's own
    # next_uint64 (the path of any other bit generator), and the Generator must be
    # left exactly where that path leaves it: its next words those random_raw gives
    # after as many words. An odd count (its last high half unused) and a count with
    # tail and wedge draws (10⁴ normals: ~150 misses) both.
    from bearingsonly.filters.pf import _ZIG_K, _ZIG_W, _fill_normals, _normals, _words

    a, b = np.random.default_rng(9), np.random.default_rng(9)
    np.testing.assert_array_equal(_words(a, 1000), b.bit_generator.random_raw(1000))
    assert a.bit_generator.state == b.bit_generator.state
    for size in (1, 7, 10_000):
        a, b = np.random.default_rng(5), np.random.default_rng(5)
        fast = _normals(a, size)
        slow = np.empty(size)
        _fill_normals(b, False, np.zeros(4, dtype=np.uint64), slow, _ZIG_K, _ZIG_W)
        np.testing.assert_array_equal(fast, slow)
        assert a.bit_generator.state == b.bit_generator.state
        np.testing.assert_array_equal(a.bit_generator.random_raw(3), b.bit_generator.random_raw(3))
    # Another bit generator takes the pointer path: the same seed, the same numbers.
    x = _normals(np.random.Generator(np.random.SFC64(3)), 5000)
    np.testing.assert_array_equal(x, _normals(np.random.Generator(np.random.SFC64(3)), 5000))
    assert abs(x.mean()) < 5 / np.sqrt(5000) and abs(x.var() - 1.0) < 5 * np.sqrt(2 / 5000)


def test_compiled_exp_matches_numpy():
    # The weights' exp (Cephes' Padé form in the pf module) against numpy's, for the
    # arguments it is used on (v <= 0): within 2 ulp where the result is normal
    # (measured 1), within one subnormal step below, 0 past −746.
    from bearingsonly.filters.pf import _exps

    rng = np.random.default_rng(4)
    v = -np.concatenate([rng.exponential(5.0, 100_000), rng.uniform(0.0, 750.0, 100_000),
                         [0.0, 1e-300, 1e-10, 708.0, 709.0, 740.0, 745.0, 745.2, 746.0, 1e5]])
    ref, got = np.exp(v), _exps(v)
    normal = ref >= np.finfo(float).tiny
    assert np.all(np.abs(got - ref)[normal] <= 2 * np.spacing(ref[normal]))
    assert np.all(np.abs(got - ref)[~normal] <= 5e-324)
    assert _exps(np.array([0.0]))[0] == 1.0


def test_compiled_arctan2_matches_numpy():
    # The likelihood's angle (Cephes' rational arctan in the pf module, branch-free)
    # against numpy's arctan2: within 4 ulp of the result (measured: 1.3), over magnitudes
    # 1e-13 to 1e13, every quadrant, small angles, and the axes.
    from bearingsonly.filters.pf import _angles

    rng = np.random.default_rng(3)
    n = 200_000
    y = rng.standard_normal(n) * np.exp(rng.uniform(-30, 30, n))
    x = rng.standard_normal(n) * np.exp(rng.uniform(-30, 30, n))
    y[:1000] = 1e-4 * x[:1000]
    edges = np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 1.0],
                      [-1.0, -1.0], [np.tan(np.pi / 8), 1.0]])
    y, x = np.concatenate([y, edges[:, 0]]), np.concatenate([x, edges[:, 1]])
    ref = np.arctan2(y, x)
    np.testing.assert_allclose(_angles(y, x), ref, rtol=4 * np.finfo(float).eps, atol=1e-300)


def test_noise_drawn_with_the_rank_of_q():
    # noise_factor: as many columns as the rank. A full-rank Q is its Cholesky factor;
    # the rank-2 Q of a discrete white-noise acceleration model (Q = Γ Γᵀ q, Γ of
    # shape (4, 2)) gets 2 columns with G Gᵀ = Q, and the particle filter's process
    # noise then lies in Q's column space (to round-off) with covariance Q (within
    # 3 % on 20,000 particles: the relative sampling sd of a variance is 1 %).
    from bearingsonly.filters.pf import noise_factor

    full = ConstantVelocity(DT, 1e-9).Q
    G, m = noise_factor(full)
    assert m == 4
    np.testing.assert_array_equal(G, np.linalg.cholesky(full))
    assert noise_factor(np.zeros((4, 4)))[1] == 0

    gamma = np.array([[DT**2 / 2, 0.0], [0.0, DT**2 / 2], [DT, 0.0], [0.0, DT]])
    q2 = 1e-9 * gamma @ gamma.T

    class Rank2(ConstantVelocity):
        @property
        def Q(self):
            return q2

    G, m = noise_factor(q2)
    assert m == 2 and not np.any(G[:, 2:])
    np.testing.assert_allclose(G @ G.T, q2, rtol=0, atol=1e-12 * q2.max())
    motion = Rank2(DT, 1e-9)
    f = ParticleFilter(motion, BearingSensor(SIGMA), particles=20_000)
    x = np.random.default_rng(0).normal(size=(20_000, 4))
    noise = f.time_update(ParticleCloud(x, np.full(20_000, 5e-5), np.array(False)),
                          rng=np.random.default_rng(1)).particles - x @ motion.F.T
    _, U = np.linalg.eigh(q2)
    off = noise @ U[:, :2]  # the null space of Q: eigenvalues 0
    assert np.max(np.abs(off)) < 1e-12 * np.max(np.abs(noise))
    np.testing.assert_allclose(np.cov(noise.T) / np.sqrt(np.outer(np.diag(q2), np.diag(q2))),
                               q2 / np.sqrt(np.outer(np.diag(q2), np.diag(q2))), atol=0.03)


def test_threshold_one_resamples_at_every_step():
    # Identical particles have identical likelihoods: the weights stay equal and the
    # effective sample size is N up to round-off (at N = 1000 it came out >= N, and a
    # bare "ess < N" did not resample although the threshold 1 documents every step).
    N = 1000
    f = ParticleFilter(ConstantVelocity(DT, 1e-11), BearingSensor(SIGMA), particles=N,
                       resampling_threshold=1.0, regularisation=0.0)
    x = np.array([10.0, 20.0, -0.01, 0.0])
    cloud = ParticleCloud(np.tile(x, (1, N, 1)), np.full((1, N), 1.0 / N), np.zeros(1, bool))
    out = f.measurement_update(cloud, np.array([0.3]), np.zeros(2),
                               rng=np.random.default_rng(0))
    assert out.resampled.all()
