"""Monte Carlo campaigns: seeded, parallel (local processes or Dask), resumable.

A campaign flies a scenario for every requested (strategy, filter) *case* over R runs
and writes, under its out directory::

    manifest.json        what the campaign is (scenario hash, seed, cases): --resume checks it
    scenario.toml        the scenario, as TOML that load_scenario reads back to the same values
    runs/run_000042.npz  every case's arrays of run 42, written the moment the run finishes
    results.nc           the assembled xarray Dataset (netCDF), see below
    summary.json         one entry of metrics per case (:func:`summarize`)

Modules, one concept each (the names below are re-exported here, so
``from bearingsonly.montecarlo import run_campaign`` is the way to use them):

* :mod:`~bearingsonly.montecarlo.records`: the per-run record layout (:data:`RUN_VARIABLES`).
* :mod:`~bearingsonly.montecarlo.runs`: the seed of a run and its execution (:func:`run_one`).
* :mod:`~bearingsonly.montecarlo.hashing`: the scenario's hash and TOML text.
* :mod:`~bearingsonly.montecarlo.store`: the directory, manifest, lock and run files.
* :mod:`~bearingsonly.montecarlo.executors`: serial, process pool, Dask.
* :mod:`~bearingsonly.montecarlo.warmup`: the pool's workers start with the compiled kernels loaded.
* :mod:`~bearingsonly.montecarlo.summary`: ``summary.json`` (:func:`summarize`).
* :mod:`~bearingsonly.montecarlo.netcdf`: ``results.nc`` (:func:`load_results`).
* :mod:`~bearingsonly.montecarlo.resources`: will it fit (memory and disk, up front)?
* :mod:`~bearingsonly.montecarlo.campaign`: :func:`run_campaign`, tying them together.

Seeds (docs/design.rst, "Seeds"). Run ``r`` uses ``SeedSequence(seed, spawn_key=(r,))``,
which is ``SeedSequence(seed).spawn(R)[r]`` for every R, and every case of the run gets it, so the
cases of a run see the same truth, measurement noise and initial estimate
(:mod:`bearingsonly.simulation`). A run does not depend on which process computes it or
on the number of runs: the arrays and the summary are identical, bit for bit, serially,
in a local process pool and on Dask (on one machine and numpy build), and a campaign can
be extended by resuming it with a larger ``runs``. Only the wall-clock planning times
(:data:`TIMING_VARIABLES`, :data:`TIMING_SUMMARY_KEYS`) differ between executions.

Execution. One task is one run index (all its cases). ``workers == 1`` runs in this
process; more use a :class:`~concurrent.futures.ProcessPoolExecutor` ("forkserver"
processes with one BLAS/OpenMP thread each, at most ``2 × workers`` runs in flight);
``scheduler`` runs on an existing Dask distributed cluster (``client.submit`` per run,
same window). The parent writes each finished run at once (write to a temporary file in
``runs/``, then :func:`os.replace`), so a campaign killed at any moment loses only its
unfinished runs. A dead local worker breaks the pool: it is rebuilt and the unfinished
runs are submitted again (up to :data:`MAX_POOL_FAILURES` breaks in a row without a
finished run); a dead Dask worker's runs are rescheduled by the scheduler itself.

Results layout (``results.nc``; dims ``case, run, step, state, xy, decision, threat``)::

    case (case) "mdp/ckf" labels; strategy, filter (case) coordinates
    run (run), step (step), time_s (step) [s], state = x, y, vx, vy; xy = x, y
    truth, estimate, estimate_std (case, run, step, state)   km, km/s
    estimate_cov_xy (case, run, step)                        km², position covariance P_xy
    observer (case, run, step, xy)                           km
    bearings, course (case, run, step)                       rad; bearings NaN at step 0
    action (case, run, step)                                 int, -1 at step 0
    information, threat_cost (case, run, step)               per leg ending at the step
    nees, pcrlb_run (case, run, step); pcrlb_axis_run (case, run, step, xy)
    plan_time_s (case, run, decision)                        s, NaN padded
    rmse, rmse_x, rmse_y, pcrlb, pcrlb_x, pcrlb_y (case, step)   km
    threat_centre (threat, xy), threat_keepout, threat_d_lim (threat)   km
    limit_pcrlb (run, step), limit_observer (run, step, xy), limit_min_range (run)
                                  the run's planning limit (km; with limit_width > 0)

Attributes name the scenario, its hash, the seed, the run count, the reward's unit
system and the planner's terminal reward.

Several targets (T > 1) add a ``target`` dimension after ``(case, run)`` to the
per-target variables (truth, estimate, estimate_std, estimate_cov_xy, bearings,
information, nees, pcrlb_run, pcrlb_axis_run; ``limit_pcrlb (run, target, step)``) and
after ``case`` to the per-step statistics, with ``target (target)`` names and
``target_weight (target)``; a single-target file keeps the layout above, without a
``target`` dimension (:mod:`~bearingsonly.montecarlo.records`).

Decisions (not fixed by the paper)
----------------------------------
* File format. ``results.nc`` is netCDF-4 (HDF5), written through the ``netCDF4``
  library: every dimension and variable is created first, then each block of runs is
  written into its slab (``var[:, r0:r1] = block``), so memory does not grow with the
  number of runs. xarray opens it with its ``netcdf4`` engine (:func:`load_results`).
  Storage is contiguous and uncompressed: zlib (level 1, shuffle, one chunk per case
  and block) made a 10,000-run file 36 % smaller but its write ~7 times slower, and
  the process's peak memory went from ~190 to ~510 MiB. Labels are netCDF-4 strings;
  ints are ``int32`` (``action``, ``run``, ``step`` and integer attributes; a seed of
  2**31 or more is stored as its digits); ``threat`` is unlimited, so a scenario
  without threats has a zero-length ``threat`` dimension.
* Starting a campaign in a directory that already holds one (a manifest, run files,
  results) without ``resume`` is an error, never an overwrite. ``resume`` requires the
  manifest to match (same scenario, seed and cases; the number of runs may differ) and
  computes only the runs without a valid run file; it also works on a fresh directory.
  A lock file (``.lock``, :func:`fcntl.flock`) refuses a second campaign in the same
  directory at the same time.
* Unreadable run files (impossible with atomic writes short of disk damage) count as
  unfinished and are computed again; so do run files that lack a variable of
  :data:`RUN_VARIABLES` (written before ``estimate_cov_xy`` was added, for instance).
* Metric definitions are those of :mod:`bearingsonly.metrics`; the summary is computed
  by streaming the runs in index order, so it is the same bits whatever the execution.
"""

from __future__ import annotations

from bearingsonly.montecarlo.campaign import (
    DEFAULT_CASES,
    CampaignResult,
    check_cases,
    default_out_dir,
    run_campaign,
)
from bearingsonly.montecarlo.errors import CampaignError, RunError
from bearingsonly.montecarlo.executors import MAX_POOL_FAILURES
from bearingsonly.montecarlo.hashing import scenario_hash, scenario_toml
from bearingsonly.montecarlo.netcdf import load_results
from bearingsonly.montecarlo.records import (
    RUN_VARIABLES,
    STATE_LABELS,
    TIMING_SUMMARY_KEYS,
    TIMING_VARIABLES,
    XY_LABELS,
)
from bearingsonly.montecarlo.resources import Footprint, check_resources, estimate_footprint
from bearingsonly.montecarlo.runs import run_one, run_seed
from bearingsonly.montecarlo.store import check_out_dir
from bearingsonly.montecarlo.summary import summarize

__all__ = [
    "DEFAULT_CASES",
    "MAX_POOL_FAILURES",
    "RUN_VARIABLES",
    "STATE_LABELS",
    "TIMING_SUMMARY_KEYS",
    "TIMING_VARIABLES",
    "XY_LABELS",
    "CampaignError",
    "CampaignResult",
    "Footprint",
    "RunError",
    "check_cases",
    "check_out_dir",
    "check_resources",
    "default_out_dir",
    "estimate_footprint",
    "load_results",
    "run_campaign",
    "run_one",
    "run_seed",
    "scenario_hash",
    "scenario_toml",
    "summarize",
]
