"""The record of one run: the per-run variables, their dims, dtypes and units.

A record is what :func:`bearingsonly.montecarlo.runs.run_one` returns, what a run file
holds and what ``results.nc`` stacks along its ``run`` dimension: every variable of
:data:`RUN_VARIABLES` with a leading case axis.

Several targets. A scenario with T > 1 targets adds a ``target`` dimension (size T)
right after ``(case, run)`` to every per-target variable (``per_target``: the truth,
the estimate and its spread, the bearings, the information (19), NEES, the bounds;
and ``limit_pcrlb``), and after ``case`` to the per-step statistics (``rmse``,
``pcrlb``, ...). A single-target scenario keeps the layout it always had, without a
``target`` dimension, so every file written before and every reader of it stay valid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bearingsonly.config import Scenario

__all__ = [
    "BLOCK",
    "LIMIT_VARIABLES",
    "RUN_VARIABLES",
    "STATE_LABELS",
    "STEP_VARIABLES",
    "TIMING_SUMMARY_KEYS",
    "TIMING_VARIABLES",
    "XY_LABELS",
    "dim_sizes",
    "empty_record",
    "target_axis",
]

#: Wall-clock results: the only ones that differ between two executions of a campaign.
TIMING_VARIABLES: tuple[str, ...] = ("plan_time_s",)
TIMING_SUMMARY_KEYS: tuple[str, ...] = ("plan_time_ms_median", "planning_s_per_run")

STATE_LABELS = ("x", "y", "vx", "vy")
XY_LABELS = ("x", "y")

#: Runs read or written at a time when streaming records (``results.nc``, summaries).
BLOCK = 64


@dataclass(frozen=True)
class _Var:
    dims: tuple[str, ...]  # after (case, run)
    dtype: str
    long_name: str
    units: str
    per_target: bool = False  # a ``target`` dim before ``dims`` when T > 1

    def dims_for(self, n_targets: int) -> tuple[str, ...]:
        """``dims`` of a scenario with ``n_targets`` targets (``target`` first when > 1)."""
        return ("target", *self.dims) if self.per_target and n_targets > 1 else self.dims


#: Per-run variables: dims after ``(case, run)``, dtype, description, units.
RUN_VARIABLES: dict[str, _Var] = {
    "truth": _Var(("step", "state"), "f8", "true target state", "km, km/s", per_target=True),
    "estimate": _Var(("step", "state"), "f8", "filter mean", "km, km/s", per_target=True),
    "estimate_std": _Var(
        ("step", "state"), "f8", "filter standard deviation sqrt(diag P), 0 where no state",
        "km, km/s", per_target=True),
    # With estimate_std it gives the position covariance, hence the oriented error
    # ellipse of the report's replay (a bearing-only posterior is long and thin).
    "estimate_cov_xy": _Var(
        ("step",), "f8", "filter position covariance P_xy (x-y cross term)", "km2",
        per_target=True),
    "observer": _Var(("step", "xy"), "f8", "observer position", "km"),
    "bearings": _Var(
        ("step",), "f8", "measured bearing, clockwise from north; NaN at step 0", "rad",
        per_target=True),
    "course": _Var(
        ("step",), "f8", "course of the leg ending at the step, counter-clockwise from east",
        "rad",
    ),
    "action": _Var(("step",), "i4", "action index of the leg ending at the step; -1 at 0", "1"),
    "information": _Var(
        ("step",), "f8", "information term of the reward (19), or the log-det gain with reward "
        "logdet, of the leg ending at the step; NaN at 0", "reward",
        per_target=True),
    "threat_cost": _Var(
        ("step",), "f8", "threat cost eps*int V of the leg ending at the step; NaN at 0",
        "reward",
    ),
    "nees": _Var(("step",), "f8", "normalised estimation error squared", "1", per_target=True),
    "pcrlb_run": _Var(("step",), "f8", "position PCRLB sqrt(tr [J^-1]_pos) of the run", "km",
                      per_target=True),
    "pcrlb_axis_run": _Var(
        ("step", "xy"), "f8", "per-axis PCRLB sqrt([J^-1]_xx), sqrt([J^-1]_yy) of the run", "km",
        per_target=True),
    "plan_time_s": _Var(
        ("decision",), "f8", "wall time of each planning call (NaN padded)", "s"
    ),
}

#: Per-run variables of the planning limit (one per run, no case axis): dims after
#: ``(run,)``. NaN when the campaign computes no limit (``[planner] limit_width = 0``).
LIMIT_VARIABLES: dict[str, _Var] = {
    "limit_pcrlb": _Var(
        ("step",), "f8", "position PCRLB of the planning limit's trajectory (true target)", "km",
        per_target=True),
    "limit_observer": _Var(("step", "xy"), "f8", "observer path of the planning limit", "km"),
    "limit_min_range": _Var(
        (), "f8", "closest range of a bearing on the planning limit's trajectory", "km"
    ),
}

STEP_VARIABLES: dict[str, tuple[str, str]] = {
    "rmse": ("position RMSE (33) over the runs", "km"),
    "rmse_x": ("x RMSE over the runs", "km"),
    "rmse_y": ("y RMSE over the runs", "km"),
    "pcrlb": ("position PCRLB, root mean square over the runs of pcrlb_run", "km"),
    "pcrlb_x": ("x PCRLB, root mean square over the runs", "km"),
    "pcrlb_y": ("y PCRLB, root mean square over the runs", "km"),
}



def dim_sizes(scenario: Scenario) -> dict[str, int]:
    """Sizes of the record's dims; ``target`` only with several targets."""
    K = scenario.steps
    sizes = {"step": K + 1, "state": 4, "xy": 2, "decision": K}
    if scenario.n_targets > 1:
        sizes["target"] = scenario.n_targets
    return sizes


def empty_record(scenario: Scenario, n_cases: int) -> dict[str, NDArray[Any]]:
    """A run's record of ``n_cases`` cases, filled with NaN (``-1`` for ints).

    Shapes are ``(n_cases, *var.dims_for(T))`` for :data:`RUN_VARIABLES`, e.g.
    ``truth (C, K+1, 4)`` with one target and ``(C, T, K+1, 4)`` with T > 1.
    """
    sizes = dim_sizes(scenario)
    T = scenario.n_targets
    out = {}
    for name, var in RUN_VARIABLES.items():
        shape = (n_cases, *(sizes[d] for d in var.dims_for(T)))
        fill = -1 if var.dtype.startswith("i") else np.nan
        out[name] = np.full(shape, fill, dtype=var.dtype)
    for name, var in LIMIT_VARIABLES.items():
        out[name] = np.full(tuple(sizes[d] for d in var.dims_for(T)), np.nan, dtype=var.dtype)
    return out


def target_axis(rec: Mapping[str, NDArray[Any]], name: str, n_targets: int,
                lead: int = 1) -> NDArray[Any]:
    """Record variable ``name`` with a target axis after its ``lead`` leading axes.

    With one target (the single-target layout, no ``target`` dim) a length-1 axis is
    inserted; with several it is already there. ``lead`` is 1 for a run's record
    (the case axis) and 0 for the limit variables.
    """
    a = np.asarray(rec[name])
    var = RUN_VARIABLES.get(name) or LIMIT_VARIABLES[name]
    if var.per_target and n_targets == 1:
        return np.expand_dims(a, lead)
    return a

