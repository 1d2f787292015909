"""Will a campaign fit? Memory and disk estimated from runs × steps × cases, up front.

A scenario with ``duration_s = 1e12`` is valid TOML and valid physics, but one run of
it would allocate terabytes; a campaign of a million long runs would fill the disk
after hours. :func:`check_resources` refuses both in one line before anything is
written, from an estimate that needs no simulation.

The estimate (bytes; ``K + 1`` steps, ``C`` cases, ``R`` runs, ``W`` local workers):

* one run of one case in a worker: :data:`RUN_BYTES_PER_STEP` per step (the truth,
  filter, bound and reward arrays of :func:`bearingsonly.simulate`, measured at 774
  B/step for a moving target with ``tracemalloc``, rounded up) plus the run's record
  (:func:`record_bytes`, 188 B/step for one case) plus :data:`PLANNER_BYTES` for the
  planner's trees and grids (22 MiB measured with the default planner);
* the parent process: the records in flight (``2 W``), the block of
  :data:`~bearingsonly.montecarlo.records.BLOCK` runs it stacks into ``results.nc``
  (twice: the records and the stacked slab), the summary's per-step sums and every
  planning time (``R × C × K`` at most);
* disk: one run file and one ``results.nc`` slab per run, i.e. twice the records of
  the runs, less the run files already there (``resume``).

Memory is compared with what the machine has available now (``MemAvailable`` of
``/proc/meminfo``, or the physical memory where that file does not exist); disk with
the free space of the file system that will hold the out directory. On a Dask
cluster the runs use the workers' memory, which this process cannot see: there only
the parent's share and the disk are checked.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bearingsonly.config import Scenario
from bearingsonly.montecarlo.errors import CampaignError
from bearingsonly.montecarlo.records import BLOCK, LIMIT_VARIABLES, RUN_VARIABLES, dim_sizes

__all__ = [
    "BASE_PROCESS_BYTES",
    "PLANNER_BYTES",
    "RUN_BYTES_PER_STEP",
    "Footprint",
    "available_disk",
    "available_memory",
    "check_resources",
    "estimate_footprint",
    "record_bytes",
    "solver_bytes",
    "starting_workers",
]

#: Working arrays of one run of one case, per step (774 B measured, see module notes).
RUN_BYTES_PER_STEP = 1024

#: Planner nodes beyond which :func:`solver_bytes` stops counting (2⁶⁰ ≈ 10¹⁸ nodes of
#: hundreds of bytes each: far beyond any memory).
_ENOUGH_NODES = 2**60
#: The planner's trees, grids and samples (22 MiB measured with the default planner).
PLANNER_BYTES = 64 * 2**20

#: An interpreter with numpy, scipy and numba loaded (~150 MiB resident, measured).
BASE_PROCESS_BYTES = 256 * 2**20


def starting_workers(workers: int, runs: int, existing_runs: int = 0) -> int:
    """Local workers a campaign starts: one per run left to do at most (and at least 1;
    with one run left it flies serially)."""
    return min(workers, max(runs - existing_runs, 1))


def solver_bytes(scenario: Scenario) -> tuple[int, str]:
    """Working memory (bytes) of one run's planner and filter beyond the fixed allowance,
    and the key that sizes it (the largest of the tree, the samples and the chain).

    The MDP's tree holds, per node, its values over the ``grid_points`` cells (the
    value and the expected value, float64), its children and position: an exact tree
    (``lattice_km = 0``) has ``Σ_t A^t`` nodes, a merged one at most the lattice cells
    the horizon reaches times the distinct courses, per level (about twice the 35,158
    nodes of the paper's 12-step tree on a 0.75 km lattice); each target's quantization
    holds ``samples`` trajectories of ``H + 1`` states (three arrays) and its chain, the
    ``(H, N, N)`` transitions and the joint counts that build them. The particle filter
    holds ``particles × n`` float64 in about six arrays (the cloud, its propagation,
    its resampling, weights). Counted whatever the strategies and filter, so that no
    case of the scenario can run out of memory unannounced.
    """
    p, f = scenario.planner, scenario.filter
    A, H, N = scenario.observer.actions, scenario.horizon_steps, p.grid_points
    n = 2 if scenario.is_static else 4
    leg = scenario.observer.speed_km_s * scenario.dt_s
    # Distinct courses: multiples of the action spacing (or the lattice's bins).
    acts = np.sort(scenario.actions_rad())
    spacing = float(np.min(np.diff(acts))) if A > 1 else 2.0 * np.pi
    bins = math.ceil(2.0 * np.pi / spacing - 1e-9)
    if p.lattice_deg > 0:
        bins = min(bins, math.ceil(360.0 / p.lattice_deg))
    nodes, level = 0, 1
    for t in range(H + 1):
        # The exact tree's A**t, capped as it grows: an uncapped power of a long
        # horizon is an integer of thousands of digits.
        level = 1 if t == 0 else min(level * A, _ENOUGH_NODES)
        count = level
        if p.lattice_km > 0:
            radius = t * leg / p.lattice_km + 1.0
            cells = math.pi * radius * radius  # float: inf for a 1e-300 km cell
            if cells < count:
                count = min(count, math.ceil(cells) * bins)
        nodes += count
        if nodes > _ENOUGH_NODES:
            break  # far beyond any memory: stop counting
    tree = nodes * (2 * N * 8 + A * 8 + 3 * 8)
    # Per target: its samples (three arrays of M trajectories of H + 1 states) and its
    # chain (the transitions and the joint counts that build them, (H, N, N) each).
    targets = len(scenario.target_list)
    samples = targets * 3 * p.samples * (H + 1) * n * 8
    chain = targets * 2 * H * N * N * 8
    particles = 6 * f.particles * n * 8
    if tree + samples + chain < particles:
        return particles, "filter.particles"
    if samples >= max(tree, chain):
        return tree + samples + chain, "planner.samples"
    key = "planner.grid_points" if chain > tree else "planner.horizon_s"
    return tree + samples + chain, key


@dataclass(frozen=True)
class Footprint:
    """Estimated needs of a campaign (bytes).

    Attributes
    ----------
    run_memory : int
        One worker flying one run (all its cases, one after another).
    memory : int
        The whole campaign on this machine: the parent plus the local workers.
    disk : int
        Run files and ``results.nc`` still to be written.
    """

    run_memory: int
    memory: int
    disk: int


def record_bytes(scenario: Scenario, n_cases: int = 1) -> int:
    """Bytes of the record of one run: :data:`RUN_VARIABLES` of ``n_cases`` cases and
    the run's planning limit (:data:`LIMIT_VARIABLES`, once per run).

    Examples
    --------
    >>> from bearingsonly.scenarios import resolve_scenario
    >>> s = resolve_scenario("scenario4")    # 180 steps of 10 s: 181 states, 180 decisions
    >>> # 188 B per state and one plan time per decision per case; the limit's bound and
    >>> # path (24 B per state) and closest range (8 B) per run.
    >>> record_bytes(s) == 181 * 188 + 180 * 8 + 181 * 24 + 8
    True
    """
    sizes = dim_sizes(scenario)

    def nbytes(variables: Mapping[str, Any]) -> int:
        T = scenario.n_targets
        return sum(math.prod(sizes[d] for d in var.dims_for(T)) * np.dtype(var.dtype).itemsize
                   for var in variables.values())

    return n_cases * nbytes(RUN_VARIABLES) + nbytes(LIMIT_VARIABLES)


def estimate_footprint(
    scenario: Scenario,
    runs: int,
    n_cases: int,
    workers: int = 1,
    *,
    existing_runs: int = 0,
    local: bool = True,
) -> Footprint:
    """The memory and disk a campaign needs (module notes).

    Parameters
    ----------
    scenario : Scenario
    runs : int
        Runs R of the campaign.
    n_cases : int
        Cases C.
    workers : int
        Local worker processes W (1: the runs fly in this process).
    existing_runs : int
        Run files already in the out directory (``resume``); they take no new disk.
    local : bool
        False on a Dask cluster: the runs' memory is the cluster's, not counted here.

    Returns
    -------
    Footprint
    """
    steps = scenario.steps + 1
    record = record_bytes(scenario, n_cases)
    run = (BASE_PROCESS_BYTES + max(PLANNER_BYTES, solver_bytes(scenario)[0])
           + steps * RUN_BYTES_PER_STEP + record)
    in_flight = 2 * max(workers, 1) * record
    block = 2 * min(runs, BLOCK) * record
    summary = n_cases * steps * 6 * 8 + runs * n_cases * scenario.steps * 8
    parent = BASE_PROCESS_BYTES + in_flight + block + summary
    if local:
        # Serial: the run flies in the parent, whose interpreter is already counted; a
        # pool adds W processes of their own.
        memory = parent + run - BASE_PROCESS_BYTES if workers <= 1 else parent + workers * run
    else:
        memory = parent
    disk = max(runs - existing_runs, 0) * record + runs * record + n_cases * steps * 6 * 8
    return Footprint(run_memory=run, memory=memory, disk=disk)


def available_memory() -> int:
    """Bytes of memory available to a new allocation now (``MemAvailable``)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def available_disk(path: str | os.PathLike[str]) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


def _size(n: float) -> str:
    """``1.5 GiB``-style rendering of a byte count."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return (f"{n:.0f} {unit}" if unit == "B"
                    else f"{n:.1f} {unit}" if n < 1e6 else f"{n:.3g} {unit}")
        n /= 1024
    raise AssertionError("unreachable")


def _count(n: int) -> str:
    """``1,234,567``-style, or ``3e+302`` past 10¹⁵ (a 1e-300 s step has 300 digits)."""
    return f"{n:,}" if n < 10**15 else f"{n:.3g}"


def check_run_fits(scenario: Scenario, memory: int | None = None) -> None:
    """Raise unless one run of one case of ``scenario`` fits in memory.

    What ``bearingsonly validate`` checks: it depends on the scenario alone.

    Raises
    ------
    CampaignError
        ``key = "duration_s"``, or ``"planner.horizon_s"`` / ``"planner.samples"`` /
        ``"planner.grid_points"`` / ``"filter.particles"`` when the planner's tree, its
        samples, its chain or the particle cloud is what does not fit
        (:func:`solver_bytes`).
    """
    need = estimate_footprint(scenario, 1, 1).run_memory
    have = available_memory() if memory is None else memory
    solver, key = solver_bytes(scenario)
    if need > have and solver > PLANNER_BYTES and BASE_PROCESS_BYTES + solver > have // 2:
        # The planner's tree or the particle cloud, not the steps, is what does not fit.
        what = {"planner.horizon_s": "the planner's tree, samples and chain",
                "planner.samples": "the planner's samples, tree and chain",
                "planner.grid_points": "the planner's chain, tree and samples"}.get(
                    key, "the particle filter's cloud")
        raise CampaignError(
            key,
            f"one run needs about {_size(need)} of memory ({what}: about {_size(solver)}), "
            f"more than the {_size(have)} available",
        )
    if need > have:
        per_step = RUN_BYTES_PER_STEP + record_bytes(scenario) / (scenario.steps + 1)
        most = max(int((have - BASE_PROCESS_BYTES - PLANNER_BYTES) / per_step) - 1, 0)
        raise CampaignError(
            "duration_s",
            f"one run of {_count(scenario.steps)} steps needs about {_size(need)} of memory, "
            f"more than the {_size(have)} available; at most about {most:,} steps "
            f"(duration_s <= {most * scenario.dt_s:.6g}) fit",
        )


def check_resources(
    scenario: Scenario,
    runs: int,
    n_cases: int,
    workers: int,
    out: str | os.PathLike[str],
    *,
    existing_runs: int = 0,
    local: bool = True,
    memory: int | None = None,
    disk: int | None = None,
) -> Footprint:
    """Refuse a campaign whose arrays or files would not fit, before anything is written.

    Parameters
    ----------
    scenario, runs, n_cases, workers, existing_runs, local
        As :func:`estimate_footprint`.
    out : path-like
        The campaign directory (it need not exist yet).
    memory, disk : int, optional
        Available bytes; default :func:`available_memory`, :func:`available_disk`.

    Returns
    -------
    Footprint
        The estimate, when it fits.

    Raises
    ------
    CampaignError
        ``key = "duration_s"`` when one run alone does not fit in memory, ``"runs"``
        when the campaign does not, ``"out"`` when its files would not fit on disk.
    """
    have_memory = available_memory() if memory is None else memory
    if local:
        check_run_fits(scenario, have_memory)
    need = estimate_footprint(
        scenario, runs, n_cases, workers, existing_runs=existing_runs, local=local
    )
    what = f"{runs:,} runs × {n_cases} cases × {scenario.steps + 1:,} steps"
    if need.memory > have_memory:
        hint = " (or fewer --workers)" if local and workers > 1 else ""
        raise CampaignError(
            "runs",
            f"the campaign ({what}) needs about {_size(need.memory)} of memory, more than "
            f"the {_size(have_memory)} available; use fewer runs or cases{hint}",
        )
    have_disk = available_disk(out) if disk is None else disk
    if need.disk > have_disk:
        raise CampaignError(
            "out",
            f"the campaign's files ({what}) need about {_size(need.disk)} of disk, more than "
            f"the {_size(have_disk)} free for {out}; use fewer runs or cases, or another --out",
        )
    return need
