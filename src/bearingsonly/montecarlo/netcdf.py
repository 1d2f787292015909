"""``results.nc``: the campaign's run files assembled into one netCDF-4 file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bearingsonly._version import __version__
from bearingsonly.assembly import reward_model
from bearingsonly.atomic import atomic_path
from bearingsonly.config import Scenario
from bearingsonly.montecarlo.hashing import scenario_hash
from bearingsonly.montecarlo.records import (
    BLOCK,
    LIMIT_VARIABLES,
    RUN_VARIABLES,
    STATE_LABELS,
    STEP_VARIABLES,
    XY_LABELS,
    dim_sizes,
)
from bearingsonly.montecarlo.store import _RESULTS, RunStore
from bearingsonly.montecarlo.summary import Accumulator, mission_terms

__all__ = ["assemble", "load_results"]


def _nc_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """Attributes as stored: Python ints as int32, the type earlier (netCDF-3) files had."""
    return {k: np.int32(v) if type(v) is int else v for k, v in attrs.items()}


def _nc_var(
    nc: Any, name: str, dims: tuple[str, ...], dtype: Any, attrs: Mapping[str, Any],
    data: Any = None,
) -> Any:
    # fill_value=False: no prefill pass, every element is written exactly once.
    var = nc.createVariable(name, dtype, dims, fill_value=False)
    var.setncatts(_nc_attrs(attrs))
    if data is not None:
        var[...] = np.asarray(data, dtype=object if dtype is str else dtype)
    return var


def _dataset_attrs(scenario: Scenario, seed: int, runs: int) -> dict[str, Any]:
    reward = reward_model(scenario)
    return {
        "title": f"bearingsonly Monte Carlo campaign: {scenario.name}",
        "scenario": scenario.name,
        "scenario_description": scenario.description,
        "scenario_sha256": scenario_hash(scenario),
        # int32 attributes cannot hold every seed; a larger one is stored as its digits.
        "seed": seed if seed < 2**31 else str(seed),
        "runs": runs,
        "steps": scenario.steps,
        "dt_s": scenario.dt_s,
        "duration_s": scenario.duration_s,
        # With several targets: every target's motion, comma-separated.
        "target_motion": ",".join(t.motion for t in scenario.target_list),
        "sigma_deg": scenario.sensor.sigma_deg,
        "observer_speed_km_s": scenario.observer.speed_km_s,
        "reward_name": scenario.reward.name,
        "reward_unit_system": reward.unit_system,
        "reward_angle_unit": scenario.reward.angle_unit,
        "reward_epsilon": scenario.reward.epsilon,
        "reward_d_lim_km": scenario.reward.d_lim_km,
        "planner_terminal": scenario.planner.terminal,
        "planner_horizon_s": scenario.planner.horizon_s,
        "planner_replan_every_s": scenario.planner.replan_every_s,
        "planner_lattice_km": scenario.planner.lattice_km,
        "limit_floor_km": scenario.limit_floor_km(),
        "limit_width": scenario.planner.limit_width,
        "bearingsonly_version": __version__,
        # Several targets only: a single-target file keeps the attributes it always had.
        **({"targets": scenario.n_targets, "reward_targets": scenario.reward.targets}
           if scenario.n_targets > 1 else {}),
    }


def assemble(
    out: Path, scenario: Scenario, seed: int, cases: Sequence[tuple[str, str]], runs: int,
    store: RunStore,
) -> dict[str, Any]:
    """Stream the run files into ``results.nc`` and return the summary."""
    import netCDF4  # here: 0.2 s to import, and the worker processes never write

    sizes = dim_sizes(scenario)
    field = scenario.threat_field()
    C, K1 = len(cases), sizes["step"]
    T = scenario.n_targets
    coords = "strategy filter time_s"
    step_dims = ("case", "target", "step") if T > 1 else ("case", "step")
    acc = Accumulator(C, scenario.steps, field, n_targets=T, names=scenario.target_names(),
                      weights=scenario.target_weights(), criterion=scenario.reward.targets,
                      **mission_terms(scenario))
    # The library does not fsync; atomic_path does, before the rename.
    with (
        atomic_path(out / _RESULTS) as tmp,
        netCDF4.Dataset(tmp, "w", format="NETCDF4") as nc,
    ):
        nc.setncatts(_nc_attrs(_dataset_attrs(scenario, seed, runs)))
        for name, size in {"case": C, "run": runs, **sizes}.items():
            nc.createDimension(name, size)
        nc.createDimension("threat", None)  # unlimited: it may be empty
        _nc_var(nc, "case", ("case",), str, {"long_name": "case"},
                [f"{s}/{f}" for s, f in cases])
        _nc_var(nc, "strategy", ("case",), str, {"long_name": "maneuver strategy"},
                [s for s, _ in cases])
        _nc_var(nc, "filter", ("case",), str, {"long_name": "filter"},
                [f for _, f in cases])
        _nc_var(nc, "state", ("state",), str, {}, STATE_LABELS)
        _nc_var(nc, "xy", ("xy",), str, {}, XY_LABELS)
        _nc_var(nc, "run", ("run",), "i4", {"long_name": "Monte Carlo run"},
                np.arange(runs))
        _nc_var(nc, "step", ("step",), "i4", {"long_name": "measurement step"},
                np.arange(K1))
        _nc_var(nc, "time_s", ("step",), "f8", {"long_name": "time", "units": "s"},
                np.arange(K1) * scenario.dt_s)
        if T > 1:
            _nc_var(nc, "target", ("target",), str, {"long_name": "target name"},
                    list(scenario.target_names()))
            _nc_var(nc, "target_weight", ("target",), "f8",
                    {"long_name": "target weight of the multi-target criterion", "units": "1"},
                    scenario.target_weights())
        run_vars = {
            name: _nc_var(nc, name, ("case", "run", *v.dims_for(T)), v.dtype,
                          {"long_name": v.long_name, "units": v.units,
                           "coordinates": coords})
            for name, v in RUN_VARIABLES.items()
        }
        limit_vars = {
            name: _nc_var(nc, name, ("run", *v.dims_for(T)), v.dtype,
                          {"long_name": v.long_name, "units": v.units})
            for name, v in LIMIT_VARIABLES.items()
        }
        step_vars = {
            name: _nc_var(nc, name, step_dims, "f8",
                          {"long_name": text, "units": units, "coordinates": coords})
            for name, (text, units) in STEP_VARIABLES.items()
        }
        _nc_var(nc, "threat_centre", ("threat", "xy"), "f8",
                {"long_name": "threat position", "units": "km"}, field.centres)
        _nc_var(nc, "threat_keepout", ("threat",), "f8",
                {"long_name": "hard keep-out radius (0 = none)", "units": "km"},
                field.keepout)
        _nc_var(nc, "threat_d_lim", ("threat",), "f8",
                {"long_name": "cut-off distance d_lim of (20)-(22)", "units": "km"},
                field.d_lim)
        for r0 in range(0, runs, BLOCK):
            r1 = min(r0 + BLOCK, runs)
            block = [store.load(r) for r in range(r0, r1)]
            for rec in block:
                acc.add(rec)
            for name, var in run_vars.items():
                var[:, r0:r1] = np.stack([rec[name] for rec in block], axis=1)
            for name, var in limit_vars.items():
                var[r0:r1] = np.stack([rec[name] for rec in block], axis=0)
        for name, values in acc.per_step().items():
            step_vars[name][...] = values
    return acc.summary(scenario.name, seed, cases)


def load_results(out: str | Path) -> Any:
    """Open a campaign's ``results.nc`` as an :class:`xarray.Dataset`."""
    import xarray as xr

    return xr.open_dataset(Path(out) / _RESULTS, engine="netcdf4")
