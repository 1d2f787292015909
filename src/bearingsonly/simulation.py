"""One closed-loop run: truth, bearings, filter and strategy, step by step.

The simulation owns the truth; the strategy sees only the filter belief and
the observer state: the planner's model is kept apart from the world.

Randomness (docs/design.rst, "Seeds"). A run's seed (an ``int`` or a
:class:`numpy.random.SeedSequence`) has three independent streams, derived
without mutating the seed sequence (children ``0, 1, 2`` of it):

* the *world* stream draws, up front, the initial-estimate perturbation, the
  process noise of every step and a standard-normal measurement noise ``e_k``
  for every step, so every (strategy, filter) case run with the same seed sees
  the same truth, the same initial estimate and the same noise
  (the bearing is ``h(x_k, s_k) + σ e_k`` for whatever observer path ``s`` it flies);
* the *planner* stream feeds the strategy (quantization samples, random turns);
* the *filter* stream feeds a filter that draws (the particle filter's particles,
  process noise, resampling and kernel). It is a separate child so that the world
  and planner streams, and every result of the deterministic filters, are the
  same with or without it.

Several targets (``[[targets]]``). Each target has its own world and filter stream:
target 0 uses the children ``0`` and ``2`` above, target ``t >= 1`` the grandchildren
``(0, t)`` and ``(2, t)`` (independent of every other stream). So target 0 of a
multi-target run draws exactly the numbers of the single-target run of its
``[target]`` with the same seed (truth, initial estimate, bearing noise, particle
draws), and its estimate is the same bits whenever the observer flies the same path
(the ``fixed``, ``scripted`` and ``random`` strategies with the same decisions; a
planner that looks at all targets flies another path). Each target gets one bearing
per step, with its own noise, and its own filter; nothing of one target's filter
enters another's.

The filter, reward and planning problem of a scenario are built by
:mod:`bearingsonly.assembly`; :func:`reward_model` and :func:`planning_problem` are
re-exported here, where earlier code imports them from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from bearingsonly.assembly import planning_problem, reward_model, scenario_filter
from bearingsonly.bounds import pcrlb, position_bound
from bearingsonly.config import Scenario
from bearingsonly.filters.gaussian import safe_cholesky
from bearingsonly.models.observer import observer_step
from bearingsonly.planning.limit import Limit, planning_limit, planning_limit_targets
from bearingsonly.planning.mdp import PlanningProblem
from bearingsonly.planning.strategies import DecisionContext, make_strategy, with_targets
from bearingsonly.units import wrap_angle

__all__ = [
    "RunResult",
    "TargetTrack",
    "WorldDraws",
    "draw_world",
    "limit_shared_by_runs",
    "planning_problem",
    "reward_model",
    "run_limit",
    "simulate",
    "target_world_draws",
    "world_draws",
]


@dataclass(frozen=True)
class TargetTrack:
    """One target's share of a run (``K`` steps; states padded to 4).

    Attributes
    ----------
    name : str
    weight : float
        The target's ``weight`` key.
    truth, estimate : ndarray, shape (K+1, 4)
        True state and filter mean (km, km/s).
    covariance : ndarray, shape (K+1, 4, 4)
    bearings : ndarray, shape (K+1,)
        Measured bearings of this target (rad); NaN at step 0.
    information : ndarray, shape (K,)
        Information term (19) of each leg along this target's true path.
    pcrlb : ndarray, shape (K+1,)
        This target's position bound (km) on the run's observer path.
    pcrlb_axis : ndarray, shape (K+1, 2)
        Its per-axis bounds (km).
    nees : ndarray, shape (K+1,)
        NaN where the filter's covariance is singular (a collapsed particle cloud).
    """

    name: str
    weight: float
    truth: NDArray[np.float64]
    estimate: NDArray[np.float64]
    covariance: NDArray[np.float64]
    bearings: NDArray[np.float64]
    information: NDArray[np.float64]
    pcrlb: NDArray[np.float64]
    pcrlb_axis: NDArray[np.float64]
    nees: NDArray[np.float64]

    @property
    def position_error(self) -> NDArray[np.float64]:
        """``‖x̂_k − x_k‖`` of the position (km), shape (K+1,)."""
        d = self.estimate[:, :2] - self.truth[:, :2]
        return np.hypot(d[:, 0], d[:, 1])


@dataclass(frozen=True)
class RunResult:
    """Everything one run produced. ``K`` = number of steps; states padded to 4.

    Attributes
    ----------
    scenario, strategy, filter : str
    time_s : ndarray, shape (K+1,)
    truth : ndarray, shape (K+1, 4)
        True ``[x, y, vx, vy]`` (km, km/s); zero velocity for a static target.
    estimate : ndarray, shape (K+1, 4)
        Filter mean (zero velocity entries for a 2-state static filter).
    covariance : ndarray, shape (K+1, 4, 4)
        Filter covariance (zero rows/columns beyond the filter's state).
    observer : ndarray, shape (K+1, 2)
        Observer positions (km).
    bearings : ndarray, shape (K+1,)
        Measured bearings (rad); NaN at step 0 (no measurement).
    course : ndarray, shape (K+1,)
        Course (rad) flown on the leg ending at each step; ``course[0]`` is the initial one.
    action : ndarray of int, shape (K,)
        Action index chosen at each decision.
    information : ndarray, shape (K,)
        Information term (19) of each leg along the true target path.
    threat_cost : ndarray, shape (K,)
        Threat term ``ε ∫ V dτ`` of each leg.
    pcrlb : ndarray, shape (K+1,)
        Position bound ``sqrt(tr [J_k⁻¹]_pos)`` (km) on this run's observer path, from
        the run's own prior (``P0``, or the bearing-range prior).
    nees : ndarray, shape (K+1,)
        Normalised estimation error squared of the filter state.
    plan_time_s : ndarray, shape (P,)
        Wall time of each planning call (s).
    pcrlb_axis : ndarray, shape (K+1, 2)
        Per-axis bounds ``sqrt([J_k⁻¹]_xx)``, ``sqrt([J_k⁻¹]_yy)`` (km) of the same
        recursion as ``pcrlb``: ``hypot(*pcrlb_axis[k]) == pcrlb[k]``. Carried here so
        that no consumer recomputes the bound (and gets the prior wrong).
    targets : tuple of TargetTrack, length T
        Every target's track, in scenario order. The per-target attributes above
        (``truth``, ``estimate``, ``covariance``, ``bearings``, ``information``,
        ``pcrlb``, ``nees``, ``pcrlb_axis``) are those of ``targets[0]``.
    """

    scenario: str
    strategy: str
    filter: str
    time_s: NDArray[np.float64]
    truth: NDArray[np.float64]
    estimate: NDArray[np.float64]
    covariance: NDArray[np.float64]
    observer: NDArray[np.float64]
    bearings: NDArray[np.float64]
    course: NDArray[np.float64]
    action: NDArray[np.int64]
    information: NDArray[np.float64]
    threat_cost: NDArray[np.float64]
    pcrlb: NDArray[np.float64]
    nees: NDArray[np.float64]
    plan_time_s: NDArray[np.float64]
    pcrlb_axis: NDArray[np.float64]
    targets: tuple[TargetTrack, ...] = ()

    @property
    def position_error(self) -> NDArray[np.float64]:
        """``‖x̂_k − x_k‖`` of the (first) target's position (km), shape (K+1,)."""
        d = self.estimate[:, :2] - self.truth[:, :2]
        return np.hypot(d[:, 0], d[:, 1])


@dataclass(frozen=True)
class WorldDraws:
    """Pre-drawn randomness of the world for one run (see module notes).

    Attributes
    ----------
    truth : ndarray, shape (K+1, 4)
    initial_estimate : ndarray, shape (n,)
    initial_cov : ndarray, shape (n, n)
        The filter's prior covariance (``P0``, or the bearing-range one).
    measurement_noise : ndarray, shape (K+1,)
        Standard normal; entry 0 is used only by the bearing-range initialisation.
    """

    truth: NDArray[np.float64]
    initial_estimate: NDArray[np.float64]
    initial_cov: NDArray[np.float64]
    measurement_noise: NDArray[np.float64]


def _streams(
    seed: int | np.random.SeedSequence,
) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    # Children built explicitly, not with .spawn(), which would mutate `ss` and
    # make a second simulate() with the same object draw different numbers.
    world, planner, filt = (
        np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, i)) for i in (0, 1, 2)
    )
    return (np.random.default_rng(world), np.random.default_rng(planner),
            np.random.default_rng(filt))


def _target_seed(seed: int | np.random.SeedSequence, stream: int, target: int
                 ) -> np.random.SeedSequence:
    """Seed of ``stream`` (0 world, 2 filter) of target ``target`` (module notes)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    key = (*ss.spawn_key, stream) if target == 0 else (*ss.spawn_key, stream, target)
    return np.random.SeedSequence(ss.entropy, spawn_key=key)


def world_draws(scenario: Scenario, seed: int | np.random.SeedSequence) -> WorldDraws:
    """The world draws :func:`simulate` makes for ``seed`` (same numbers, no flight).

    With several targets, those of the first; :func:`target_world_draws` gives all.
    """
    return draw_world(scenario.target_scenario(0), _streams(seed)[0])


def target_world_draws(
    scenario: Scenario, seed: int | np.random.SeedSequence
) -> tuple[WorldDraws, ...]:
    """Every target's world draws for ``seed``, length T; entry 0 is :func:`world_draws`."""
    return tuple(
        draw_world(scenario.target_scenario(t), np.random.default_rng(_target_seed(seed, 0, t)))
        for t in range(scenario.n_targets)
    )


def draw_world(scenario: Scenario, rng: np.random.Generator) -> WorldDraws:
    """Draw the truth, initial estimate and measurement noise of one run."""
    K = scenario.steps
    motion = scenario.motion()
    n = scenario.filter_motion().ndim
    x0 = scenario.initial_target_state()
    P0 = scenario.prior_cov()
    initial = x0[:n] + safe_cholesky(P0) @ rng.standard_normal(n)
    truth = np.empty((K + 1, 4))
    truth[0] = x0
    if scenario.is_static:
        truth[1:] = x0
    else:
        w = rng.standard_normal((K, 4)) @ motion.noise_factor.T
        for k in range(K):
            truth[k + 1] = motion.F @ truth[k] + w[k]
    noise = rng.standard_normal(K + 1)
    cov = P0
    if scenario.filter.init == "bearing_range":
        initial, cov = _bearing_range_prior(scenario, x0, initial, P0, noise[0], rng)
    return WorldDraws(truth=truth, initial_estimate=initial, initial_cov=cov,
                      measurement_noise=noise)


# Range draws tried before ``[filter] range_min_km`` is declared out of reach.
_RANGE_REDRAWS = 1000


def _bearing_range_prior(
    scenario: Scenario,
    x0: NDArray[np.float64],
    gaussian: NDArray[np.float64],
    P0: NDArray[np.float64],
    e0: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Initialise from a bearing at step 0 and a range prior (docs/design.rst, "Initial estimate").

    The usual practice in bearings-only tracking: the position prior lies along
    the measured bearing ``z0 = θ(x0) + σ e0`` at a range drawn from
    ``N(r0, σ_r²)`` (``r0`` the nominal range, ``σ_r = filter.position_std_km``),
    with the polar covariance mapped to Cartesian by the Jacobian of
    ``(θ, r) -> s + r (sin θ, cos θ)``. Velocities keep the Gaussian prior.
    The range draw comes after every other draw of the run, so the other
    streams are those of the Gaussian initialisation. A draw at or below
    ``[filter] range_min_km`` is drawn again, as the literature's benchmarks do
    (0.6 km in Ristic et al. 2004's); with the default 0 that rejects only the
    non-positive draws, so the prior range is always positive. A kept draw below
    ``σ_r / 1000`` is raised to it.

    Raises
    ------
    ValueError
        If 1,000 draws in a row fall at or below ``range_min_km``.
    """
    sensor = scenario.sensor_model()
    s = scenario.observer_position()
    z0 = float(sensor.h(x0, s)) + sensor.sigma * e0
    sigma_r = scenario.filter.position_std_km
    r0 = float(np.hypot(*(x0[:2] - s)))
    r = r0 + sigma_r * rng.standard_normal()
    for _ in range(_RANGE_REDRAWS):  # [filter] range_min_km: redraw ranges at or below it
        if r > scenario.filter.range_min_km:
            break
        r = r0 + sigma_r * rng.standard_normal()
    else:
        raise ValueError(
            f"filter.range_min_km = {scenario.filter.range_min_km} km: no range draw above it "
            f"in {_RANGE_REDRAWS} (true range {r0:.3g} km, range std {sigma_r:.3g} km)")
    r = max(r, sigma_r * 1e-3)
    sz, cz = np.sin(z0), np.cos(z0)
    mean = gaussian.copy()
    mean[:2] = s + r * np.array([sz, cz])
    J = np.array([[r * cz, sz], [-r * sz, cz]])
    cov = P0.copy()
    cov[:2, :2] = J @ np.diag([sensor.sigma**2, sigma_r**2]) @ J.T
    cov[:2, 2:] = 0.0
    cov[2:, :2] = 0.0
    return mean, cov


def limit_shared_by_runs(scenario: Scenario) -> bool:
    """Whether every run of ``scenario`` has the same planning limit.

    The limit depends on a run only through its truth and the prior of its bound
    (:func:`run_limit`). Both are the same in every run when every target is static
    (the truth is the initial state at every step) and the filter starts from the
    Gaussian prior ``P0`` (``[filter] init = "gaussian"``; the bearing-range prior
    depends on the run's first bearing and range draw).
    """
    return scenario.filter.init == "gaussian" and all(
        scenario.target_scenario(t).is_static for t in range(scenario.n_targets))


def run_limit(
    scenario: Scenario, world: WorldDraws | Sequence[WorldDraws], *, width: int | None = None
) -> Limit:
    """The planning limit (:mod:`bearingsonly.planning.limit`) of one run's truth.

    Floor ``[planner] limit_floor_km``, width ``[planner] limit_width`` (or
    ``width``), the prior of the run's bound (``world.initial_cov``). ``world`` is
    one target's draws, or every target's (:func:`target_world_draws`); with several,
    :func:`~bearingsonly.planning.limit.planning_limit_targets` under ``[reward]
    targets`` (minimise the worst target's final bound, or the weighted sum).
    With a ``[mission]`` the floor is its ``standoff_km`` where there is one, and
    its goal constrains the limit as every strategy.
    """
    p = scenario.planner
    if not isinstance(world, WorldDraws):
        if len(world) > 1:
            views = [scenario.target_scenario(t) for t in range(len(world))]
            return planning_limit_targets(
                [w.truth for w in world], scenario.observer_position(),
                scenario.observer_course(), [w.initial_cov for w in world],
                [v.motion() for v in views], scenario.sensor_model(), scenario.actions_rad(),
                scenario.observer.speed_km_s, scenario.dt_s, scenario.threat_field(),
                weights=scenario.target_weights(), criterion=scenario.reward.targets,
                floor_km=scenario.limit_floor_km(),
                width=p.limit_width if width is None else width,
                mission=scenario.planning_mission(),
            )
        world = world[0]
    return planning_limit(
        world.truth, scenario.observer_position(), scenario.observer_course(),
        world.initial_cov, scenario.motion(), scenario.sensor_model(), scenario.actions_rad(),
        scenario.observer.speed_km_s, scenario.dt_s, scenario.threat_field(),
        floor_km=scenario.limit_floor_km(), width=p.limit_width if width is None else width,
        mission=scenario.planning_mission(),
    )


def _pad(mean: NDArray[np.float64], cov: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    n = mean.shape[-1]
    m4 = np.zeros(4)
    c4 = np.zeros((4, 4))
    m4[:n] = mean
    c4[:n, :n] = cov
    return m4, c4


def simulate(
    scenario: Scenario,
    strategy: str = "mdp",
    filter: str | None = None,
    seed: int | np.random.SeedSequence = 0,
    *,
    problem: PlanningProblem | None = None,
    limit: Limit | None = None,
) -> RunResult:
    """Fly one closed-loop run of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    strategy : str
        A key of :data:`bearingsonly.planning.strategies.STRATEGIES`; ``"oracle"``
        flies the run's planning limit (it alone sees the truth), ``"scripted"`` the
        scenario's ``[observer] legs``.
    filter : {"ckf", "ukf", "ekf", "gsckf", "pf"}, optional
        The filter that tracks the target and feeds the strategy, configured by the
        scenario's ``[filter]`` keys; default the scenario's ``[filter] name``.
    seed : int or numpy.random.SeedSequence
        Same seed, same numbers (module notes).
    problem : PlanningProblem, optional
        Planner settings; default :func:`planning_problem` of the scenario.
    limit : Limit, optional
        The run's planning limit for ``"oracle"`` (computed by :func:`run_limit`
        when omitted).

    Returns
    -------
    RunResult

    Examples
    --------
    >>> import bearingsonly as bo
    >>> s = bo.parse_scenario({
    ...     "name": "tiny", "duration_s": 200.0, "dt_s": 10.0,
    ...     "target": {"motion": "static", "position_km": [10.0, 15.0]},
    ...     "observer": {"position_km": [0.0, 0.0]},
    ... })
    >>> run = bo.simulate(s, strategy="fixed", filter="ckf", seed=0)
    >>> run.truth.shape, run.pcrlb_axis.shape
    ((21, 4), (21, 2))
    >>> bool(run.pcrlb[-1] < run.pcrlb[0])  # the bearings shrink the bound
    True
    >>> bool(abs(run.pcrlb[-1] - float(np.hypot(*run.pcrlb_axis[-1]))) < 1e-12)
    True
    """
    # A run is a long sequence of tiny matrix operations: threaded BLAS only adds
    # contention (measured 2-3x slower plans on a loaded 2-core machine). Parallelism
    # comes from running runs side by side (bearingsonly.montecarlo).
    with threadpool_limits(limits=1, user_api="blas"):
        return _simulate(scenario, strategy, scenario.filter.name if filter is None else filter,
                         seed, problem, limit)


def _simulate(
    scenario: Scenario,
    strategy: str,
    filter: str,
    seed: int | np.random.SeedSequence,
    problem: PlanningProblem | None,
    limit: Limit | None = None,
) -> RunResult:
    _, planner_rng, _ = _streams(seed)
    T = scenario.n_targets
    views = [scenario.target_scenario(t) for t in range(T)]
    worlds = target_world_draws(scenario, seed)
    filter_rngs = [np.random.default_rng(_target_seed(seed, 2, t)) for t in range(T)]
    problem = planning_problem(scenario) if problem is None else problem
    sensor = scenario.sensor_model()
    filts = [scenario_filter(view, filter) for view in views]
    options: dict[str, object] = {}
    if strategy == "oracle":
        options["actions"] = (run_limit(scenario, worlds) if limit is None else limit).actions
    policy = make_strategy(strategy, problem, scenario.replan_steps, scenario.observer_legs(),
                           **options)
    K, dt, speed = scenario.steps, scenario.dt_s, scenario.observer.speed_km_s
    dims = [view.filter_motion().ndim for view in views]
    weights = scenario.target_weights()

    observer = np.empty((K + 1, 2))
    course = np.empty(K + 1)
    bearings = np.full((T, K + 1), np.nan)
    estimate = np.zeros((T, K + 1, 4))
    covariance = np.zeros((T, K + 1, 4, 4))
    action = np.empty(K, dtype=np.int64)
    nees = np.empty((T, K + 1))
    plan_times: list[float] = []

    observer[0] = scenario.observer_position()
    course[0] = scenario.observer_course()
    mission = problem.mission
    reached = False
    beliefs = [
        f.initialise(w.initial_estimate, w.initial_cov, observer_xy=observer[0], rng=r)
        for f, w, r in zip(filts, worlds, filter_rngs, strict=True)
    ]
    for k in range(K + 1):
        moments = []
        for t in range(T):
            filt, rng, truth = filts[t], filter_rngs[t], worlds[t].truth
            if k > 0:
                beliefs[t] = filt.time_update(beliefs[t], rng=rng)
                noise = sensor.sigma * worlds[t].measurement_noise[k]
                z = wrap_angle(sensor.h(truth[k], observer[k]) + noise)
                bearings[t, k] = z
                beliefs[t] = filt.measurement_update(beliefs[t], z, observer[k], rng=rng)
            mean, cov = filt.moments(beliefs[t])
            moments.append((mean, cov))
            estimate[t, k], covariance[t, k] = _pad(mean, cov)
            err = mean - truth[k, : dims[t]]
            try:
                nees[t, k] = err @ np.linalg.solve(cov, err)
            except np.linalg.LinAlgError:
                # A collapsed particle cloud (a few particles, no resampling): the NEES
                # is undefined, not a reason to lose the run.
                nees[t, k] = np.nan
        if k == K:
            break
        mean, cov = moments[0]
        # The observer's own record of the waypoint (no truth in it).
        reached = reached or bool(mission is not None and mission.arrived(observer[k]))
        ctx = DecisionContext(k, observer[k], float(course[k]), mean, cov, K - k, reached)
        if T > 1:
            ctx = with_targets(ctx, moments, weights, scenario.reward.targets)
        decision = policy.decide(ctx, rng=planner_rng)
        if decision.plan_time_s is not None:
            plan_times.append(decision.plan_time_s)
        action[k] = decision.action
        course[k + 1] = (
            wrap_angle(course[k] + problem.actions[decision.action])
            if decision.course is None
            else wrap_angle(decision.course)
        )
        observer[k + 1] = observer_step(observer[k], course[k + 1], speed, dt)

    rewards = reward_model(scenario)
    names = scenario.target_names()
    tracks = []
    threat = np.zeros(K)
    for t in range(T):
        truth = worlds[t].truth
        legs = rewards.stage(observer[:-1], course[1:], speed, dt, truth[:-1, :2],
                             truth[:-1, 2:])
        threat = np.broadcast_to(legs.threat, (K,)).copy()
        # The bound's prior is the filter's (P0, or the bearing-range prior).
        bound = pcrlb(truth[:, : dims[t]], observer, views[t].motion(), sensor,
                      worlds[t].initial_cov)
        tracks.append(TargetTrack(
            name=names[t],
            weight=float(weights[t]),
            truth=truth,
            estimate=estimate[t],
            covariance=covariance[t],
            bearings=bearings[t],
            information=np.broadcast_to(legs.information, (K,)).copy(),
            pcrlb=position_bound(bound),
            pcrlb_axis=np.sqrt(np.diagonal(bound, axis1=-2, axis2=-1)[:, :2]),
            nees=nees[t],
        ))
    first = tracks[0]
    return RunResult(
        scenario=scenario.name,
        strategy=strategy,
        filter=filter,
        time_s=np.arange(K + 1) * dt,
        truth=first.truth,
        estimate=first.estimate,
        covariance=first.covariance,
        observer=observer,
        bearings=first.bearings,
        course=course,
        action=action,
        information=first.information,
        threat_cost=threat,
        pcrlb=first.pcrlb,
        nees=first.nees,
        plan_time_s=np.asarray(plan_times),
        pcrlb_axis=first.pcrlb_axis,
        targets=tuple(tracks),
    )
