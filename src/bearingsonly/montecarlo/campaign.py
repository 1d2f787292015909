"""``run_campaign``: check the arguments, then run, store, assemble and summarise."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bearingsonly.atomic import atomic_write_text, stale_temporaries
from bearingsonly.config import Scenario
from bearingsonly.filters import FILTERS
from bearingsonly.montecarlo import executors
from bearingsonly.montecarlo.errors import CampaignError
from bearingsonly.montecarlo.hashing import scenario_toml
from bearingsonly.montecarlo.netcdf import assemble, load_results
from bearingsonly.montecarlo.resources import check_resources, starting_workers
from bearingsonly.montecarlo.store import (
    _MANIFEST,
    _RESULTS,
    _RUNS,
    _SCENARIO,
    _SUMMARY,
    RunStore,
    check_out_dir,
    count_run_files,
    locked,
    manifest,
)
from bearingsonly.planning.strategies import STRATEGIES

__all__ = [
    "DEFAULT_CASES",
    "CampaignResult",
    "check_cases",
    "default_out_dir",
    "run_campaign",
]

#: The default cases of :func:`run_campaign`: the paper's strategy comparison (figure 13).
#: ``bearingsonly run`` without ``--strategies``/``--filters`` flies every real strategy
#: with the CKF instead.
DEFAULT_CASES: tuple[tuple[str, str], ...] = (("mdp", "ckf"), ("random", "ckf"), ("fixed", "ckf"))


def check_cases(cases: Iterable[tuple[str, str]]) -> tuple[tuple[str, str], ...]:
    """Validated cases: known strategy and filter names, at least one, no repeats.

    Raises
    ------
    CampaignError
        ``key`` is ``"strategies"``, ``"filters"`` or ``"cases"``.
    """
    out: list[tuple[str, str]] = []
    for case in cases:
        strategy, filt = case
        if strategy not in STRATEGIES:
            raise CampaignError(
                "strategies",
                f"unknown strategy {strategy!r}; choose from {', '.join(STRATEGIES)}",
            )
        if filt not in FILTERS:
            raise CampaignError(
                "filters", f"unknown filter {filt!r}; choose from {', '.join(FILTERS)}"
            )
        if (strategy, filt) in out:
            raise CampaignError("cases", f"case {strategy}/{filt} is given twice")
        out.append((str(strategy), str(filt)))
    if not out:
        raise CampaignError("cases", "at least one (strategy, filter) case is needed")
    return tuple(out)


def _check_int(key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise CampaignError(key, f"must be an integer (got {value!r})")
    if value < minimum:
        raise CampaignError(key, f"must be >= {minimum} (got {value})")
    return int(value)


def default_out_dir(scenario: Scenario) -> Path:
    """``results/<scenario name>`` (relative to the working directory)."""
    return Path("results") / scenario.name


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` did and where it put it.

    Attributes
    ----------
    out : Path
        The campaign directory.
    summary : dict
        The content of ``summary.json`` (:func:`~bearingsonly.montecarlo.summary.summarize`).
    computed : int
        Runs computed by this call.
    reused : int
        Runs taken from existing run files (``resume``).
    """

    out: Path
    summary: dict[str, Any]
    computed: int
    reused: int

    @property
    def results_path(self) -> Path:
        return self.out / _RESULTS

    @property
    def summary_path(self) -> Path:
        return self.out / _SUMMARY

    @property
    def scenario_path(self) -> Path:
        return self.out / _SCENARIO

    def dataset(self) -> Any:
        """``results.nc`` opened with xarray (lazily; close it when done)."""
        return load_results(self.out)


def run_campaign(
    scenario: Scenario,
    *,
    runs: int,
    seed: int = 0,
    cases: Sequence[tuple[str, str]] = DEFAULT_CASES,
    workers: int | None = None,
    scheduler: str | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> CampaignResult:
    """Run a Monte Carlo campaign (module notes) and write its results.

    Parameters
    ----------
    scenario : Scenario
    runs : int
        Monte Carlo runs R >= 1 (every case flies each run).
    seed : int
        Root seed >= 0; run ``r`` uses :func:`~bearingsonly.montecarlo.runs.run_seed`.
    cases : sequence of (strategy, filter)
        Names from ``STRATEGIES`` and ``FILTERS``.
    workers : int, optional
        Local worker processes (default: the CPUs this process may use); 1 runs here.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``"tcp://host:8786"``); then the
        cluster's workers run the campaign and ``workers`` must be None.
    out : str or Path, optional
        Campaign directory (default :func:`default_out_dir`).
    resume : bool
        Continue the campaign in ``out`` (see the module's decisions).
    progress : callable, optional
        ``progress(done, total)``, called once at the start and after every run.

    Returns
    -------
    CampaignResult

    Raises
    ------
    CampaignError
        Bad arguments, an unusable ``out``, or a campaign whose arrays or files would
        not fit in memory or on disk
        (:func:`~bearingsonly.montecarlo.resources.check_resources`); nothing has been
        written (but for ``out`` itself and its lock file when another campaign took
        ``out`` between the first check and the lock).
    RunError
        A run failed; the runs finished before it are saved.

    Examples
    --------
    >>> import tempfile
    >>> from bearingsonly import parse_scenario
    >>> s = parse_scenario({
    ...     "name": "tiny", "duration_s": 100.0, "dt_s": 10.0,
    ...     "target": {"motion": "static", "position_km": [10.0, 15.0]},
    ...     "observer": {"position_km": [0.0, 0.0]},
    ... })
    >>> res = run_campaign(s, runs=2, cases=[("fixed", "ckf"), ("random", "ekf")],
    ...                    workers=1, out=tempfile.mkdtemp())
    >>> res.computed, [c["strategy"] for c in res.summary["cases"]]
    (2, ['fixed', 'random'])
    >>> with res.dataset() as ds:
    ...     dict(ds.sizes)["run"], ds["truth"].dims
    (2, ('case', 'run', 'step', 'state'))
    """
    cases = check_cases(cases)
    runs = _check_int("runs", runs, 1)
    seed = _check_int("seed", seed, 0)
    if scheduler is not None and workers is not None:
        raise CampaignError("workers", "not used with --scheduler (the cluster's workers run)")
    if workers is None and scheduler is None:
        workers = len(os.sched_getaffinity(0))
    elif workers is not None:
        workers = _check_int("workers", workers, 1)
    out = Path(out) if out is not None else default_out_dir(scenario)
    check_out_dir(out, scenario, seed, cases, resume)
    existing = count_run_files(out) if resume else 0
    check_resources(
        scenario, runs, len(cases),
        1 if workers is None else starting_workers(workers, runs, existing), out,
        existing_runs=existing, local=scheduler is None,
    )
    client = executors.connect(scheduler) if scheduler is not None else None  # before any write
    try:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # a file on the path, a read-only file system, no permission
            raise CampaignError("out", f"cannot create {out}: {exc.strerror or exc}") from exc
        with locked(out):
            check_out_dir(out, scenario, seed, cases, resume)  # again, now that we hold it
            for name in (_MANIFEST, _SCENARIO, _RESULTS, _SUMMARY):
                for stale in stale_temporaries(out, name):  # left by a killed campaign
                    stale.unlink(missing_ok=True)
            runs_dir = out / _RUNS
            runs_dir.mkdir(exist_ok=True)
            if not (out / _MANIFEST).exists():
                atomic_write_text(out / _MANIFEST,
                                  json.dumps(manifest(scenario, seed, cases), indent=2) + "\n")
            atomic_write_text(out / _SCENARIO, scenario_toml(scenario))
            store = RunStore(runs_dir, cases)
            done = set(store.finished(runs))
            todo = [r for r in range(runs) if r not in done]
            if progress is not None:
                progress(len(done), runs)
            task: executors.Task = (scenario, cases, seed)
            if client is not None:
                results = executors.dask(task, todo, client)
            elif workers == 1 or len(todo) <= 1:
                results = executors.serial(task, todo)
            else:
                results = executors.pool(task, todo, starting_workers(workers, len(todo)))
            finished = len(done)
            with contextlib.closing(results):
                for r, record in results:
                    store.save(r, record)
                    finished += 1
                    if progress is not None:
                        progress(finished, runs)
            summary = assemble(out, scenario, seed, cases, runs, store)
            atomic_write_text(
                out / _SUMMARY, json.dumps(summary, indent=2, allow_nan=False) + "\n"
            )
    finally:
        if client is not None:
            client.close()
    return CampaignResult(out=out, summary=summary, computed=len(todo), reused=len(done))
