"""Tests of the scenario schema and loader (bearingsonly.config)."""

from __future__ import annotations

import copy
import math
import pickle
import tomllib
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from bearingsonly.config import (
    MIN_SEPARATION_KM,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from bearingsonly.models import BearingSensor, ConstantVelocity, StaticTarget

# Every key, none at its default value (so that a key silently ignored would show).
FULL_TOML = """\
name = "scenario4"
description = "Moving target, several threats"
duration_s = 1800.0
dt_s = 10.0

[target]
motion = "constant_velocity"
position_km = [100.0, 100.0]
velocity_km_s = [-0.01, 0.002]
q_km2_s3 = 2e-11

[observer]
position_km = [1.0, -2.0]
speed_km_s = 0.12
course_deg = 30.0
max_turn_deg = 45.0
actions = 5

[sensor]
sigma_deg = 0.75

[filter]
position_std_km = 8.0
velocity_std_km_s = 0.02
q_km2_s3 = 1e-5
init = "bearing_range"

[reward]
epsilon = 0.002
d_lim_km = 25.0
angle_unit = "rad"
substeps = 6
range_floor_km = 0.5
name = "logdet"

[planner]
horizon_s = 150.0
terminal = "none"
replan_every_s = 30.0
grid_points = 16
samples = 500
lattice_km = 0.5
lattice_deg = 2.0
cone_deg = 20.0
cone_km = [2.0, 10.0]

[mission]
goal_km = [100.0, -2.0]
arrive_by_s = 1200.0
goal_radius_km = 1.5
standoff_km = 2.0

[[threats]]
position_km = [40.0, 30.0]
keepout_km = 3.0

[[threats]]
position_km = [60.0, 80.0]
keepout_km = 0.0
d_lim_km = 12.0
"""

MINIMAL_TOML = """\
name = "minimal"
duration_s = 1800.0
dt_s = 10.0
[target]
motion = "constant_velocity"
position_km = [100.0, 100.0]
[observer]
position_km = [0.0, 0.0]
"""


def full_dict() -> dict[str, Any]:
    return tomllib.loads(FULL_TOML)


def minimal_dict() -> dict[str, Any]:
    return tomllib.loads(MINIMAL_TOML)


@pytest.fixture
def full() -> Scenario:
    return parse_scenario(full_dict())


# --------------------------------------------------------------------------- reading


def test_full_file_every_value_read(tmp_path):
    path = tmp_path / "scenario4.toml"
    path.write_text(FULL_TOML)
    s = load_scenario(path)
    # Expected values: copied from FULL_TOML above.
    assert s.name == "scenario4"
    assert s.description == "Moving target, several threats"
    assert (s.duration_s, s.dt_s) == (1800.0, 10.0)
    t = s.target
    assert (t.motion, t.position_km, t.velocity_km_s, t.q_km2_s3) == (
        "constant_velocity", (100.0, 100.0), (-0.01, 0.002), 2e-11,
    )
    o = s.observer
    assert (o.position_km, o.speed_km_s, o.course_deg, o.max_turn_deg, o.actions) == (
        (1.0, -2.0), 0.12, 30.0, 45.0, 5,
    )
    assert s.sensor.sigma_deg == 0.75
    f = s.filter
    assert (f.position_std_km, f.velocity_std_km_s, f.q_km2_s3, f.init) == (
        8.0, 0.02, 1e-5, "bearing_range",
    )
    r = s.reward
    assert (r.epsilon, r.d_lim_km, r.angle_unit, r.substeps) == (0.002, 25.0, "rad", 6)
    assert (r.range_floor_km, r.name) == (0.5, "logdet")
    p = s.planner
    assert (p.horizon_s, p.terminal, p.replan_every_s, p.grid_points, p.samples) == (
        150.0, "none", 30.0, 16, 500,
    )
    assert (p.lattice_km, p.lattice_deg, p.cone_deg, p.cone_km) == (0.5, 2.0, 20.0, (2.0, 10.0))
    assert len(s.threats) == 2
    assert (s.threats[0].position_km, s.threats[0].keepout_km, s.threats[0].d_lim_km) == (
        (40.0, 30.0), 3.0, None,
    )
    assert (s.threats[1].position_km, s.threats[1].keepout_km, s.threats[1].d_lim_km) == (
        (60.0, 80.0), 0.0, 12.0,
    )
    m = s.mission
    assert (m.goal_km, m.arrive_by_s, m.goal_radius_km, m.standoff_km) == (
        (100.0, -2.0), 1200.0, 1.5, 2.0)
    assert (s.arrive_by_s(), s.goal_radius_km(), s.standoff_km(), s.limit_floor_km()) == (
        1200.0, 1.5, 2.0, 2.0)
    assert s.goal().tolist() == [100.0, -2.0]


def test_mission_defaults_and_stand_off_alone():
    d = minimal_dict()
    assert parse_scenario(d).mission is None and parse_scenario(d).goal() is None
    # A goal alone: the deadline is the mission's end, the radius one leg (0.1 × 10 km).
    d["mission"] = {"goal_km": [50.0, 50.0]}
    s = parse_scenario(d)
    assert (s.arrive_by_s(), s.goal_radius_km(), s.standoff_km()) == (1800.0, 1.0, 0.0)
    assert s.limit_floor_km() == s.planner.limit_floor_km == 1.0
    # A stand-off alone: no goal, and the planning limit's floor becomes it.
    d["mission"] = {"standoff_km": 3.0}
    s = parse_scenario(d)
    assert s.goal() is None and s.limit_floor_km() == 3.0
    assert s.planning_mission().has_goal is False


def _lists(x: Any) -> Any:
    """Tuples -> lists, recursively (TOML arrays are lists, the model keeps tuples)."""
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_lists(v) for v in x]
    return x


def test_round_trip_through_dict(full):
    # Two ways to the same scenario: the file, and its own dump fed back.
    assert parse_scenario(full.to_dict()) == full
    # The dump is the file's content, value for value.
    assert _lists(full.to_dict()) == full_dict()


def test_dump_matches_file_keys(full):
    # to_dict lists exactly the keys that were given (defaults are left out).
    dumped = full.to_dict()
    given = full_dict()
    assert set(dumped) == set(given)
    for section in ("target", "observer", "sensor", "filter", "reward", "planner"):
        assert set(dumped[section]) == set(given[section])
    assert [set(t) for t in dumped["threats"]] == [set(t) for t in given["threats"]]


def test_minimal_file_gets_design_defaults(tmp_path):
    path = tmp_path / "minimal.toml"
    path.write_text(MINIMAL_TOML)
    s = load_scenario(path)
    # Expected: the documented defaults (docs/scenarios.rst, generated from the schema).
    assert s.description == ""
    assert s.target.velocity_km_s == (0.0, 0.0)
    assert s.target.q_km2_s3 == 1e-11
    o = s.observer
    assert (o.speed_km_s, o.course_deg, o.max_turn_deg, o.actions) == (0.1, 45.0, 60.0, 7)
    assert s.sensor.sigma_deg == 0.5
    f = s.filter
    assert (f.position_std_km, f.velocity_std_km_s, f.q_km2_s3, f.init) == (
        10.0, 0.01, None, "gaussian",
    )
    r = s.reward
    assert (r.epsilon, r.d_lim_km, r.angle_unit, r.substeps) == (0.001, 20.0, "deg", 4)
    assert (r.range_floor_km, r.name) == (1.0, "information")
    p = s.planner
    # The default planner: 4 steps of dt_s = 10 s, re-planned every step, closing value,
    # exact tree (docs/design.rst, "Planning horizon and node merging").
    assert (p.preset, p.horizon_s, p.terminal, p.replan_every_s, p.grid_points,
            p.samples) == ("default", 40.0, "closing", 10.0, 32, 2000)
    assert (p.lattice_km, p.lattice_deg) == (0.0, 1.0)
    # Cone 15° within 3-6 km of the estimate (docs/design.rst, "approach cone": the
    # paper preset's 30° cost the MDP 12-19 % of its objective on 30 paired short
    # approaches, no cone let a run diverge there, 3-20 km cost 3.3 % on scenario 1).
    assert (p.cone_deg, p.cone_km, p.limit_floor_km, p.limit_width) == (
        15.0, (3.0, 6.0), 1.0, 4)
    assert s.threats == ()


def test_planner_presets():
    # The paper's planner is one key away; explicit keys win over either preset.
    paper = parse_scenario({**minimal_dict(), "planner": {"preset": "paper"}}).planner
    assert (paper.horizon_s, paper.replan_every_s, paper.terminal, paper.lattice_km) == (
        120.0, 120.0, "cost_to_go", 0.75)
    assert (paper.cone_deg, paper.cone_km) == (30.0, (3.0, 20.0))
    mixed = parse_scenario({**minimal_dict(), "planner": {"preset": "paper",
                                                          "terminal": "closing"}}).planner
    assert (mixed.horizon_s, mixed.terminal) == (120.0, "closing")
    # The default horizon is counted in steps: dt_s = 30 s gives 120 s, every 30 s.
    coarse = parse_scenario({**minimal_dict(), "dt_s": 30.0})
    assert (coarse.horizon_steps, coarse.replan_steps) == (4, 1)


def test_static_minimal_and_integers_for_floats():
    d = minimal_dict()
    d["target"] = {"motion": "static", "position_km": [50, 60]}  # TOML integers
    d["duration_s"] = 600
    s = parse_scenario(d)
    assert s.is_static
    assert s.target.position_km == (50.0, 60.0)
    assert isinstance(s.duration_s, float)
    assert s.steps == 60  # 600 / 10


# --------------------------------------------------------------------------- errors


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation that sets ``a.b`` (or ``threats[i].b``) in a scenario dict."""

    def apply(d: dict[str, Any]) -> None:
        node: Any = d
        *parents, last = path.split(".")
        for part in parents:
            if part.startswith("threats["):
                node = node["threats"][int(part[8:-1])]
            else:
                node = node.setdefault(part, {})
        if last.startswith("threats["):
            node["threats"][int(last[8:-1])] = value
        else:
            node[last] = value

    return apply


def _delete(path: str) -> Callable[[dict[str, Any]], None]:
    def apply(d: dict[str, Any]) -> None:
        node: Any = d
        parts = path.split(".")
        for part in parts[:-1]:
            node = node[part]
        del node[parts[-1]]

    return apply


BAD_INPUTS = [
    # (id, mutation of the full dict, key path that the message must name, reason fragment)
    ("unknown-top", _set("foo", 1), "foo", "unknown key"),
    ("unknown-section", _set("observer.foo", 1), "observer.foo", "unknown key"),
    ("unknown-threat", _set("threats[1].radius_km", 1.0), "threats[1].radius_km", "unknown"),
    ("typo-suggest", _set("observer.speed_km", 1.0), "observer.speed_km", "speed_km_s"),
    ("missing-name", _delete("name"), "name", "required"),
    ("missing-dt", _delete("dt_s"), "dt_s", "required"),
    ("missing-target", _delete("target"), "target", "required"),
    ("missing-motion", _delete("target.motion"), "target.motion", "required"),
    ("missing-obs-pos", _delete("observer.position_km"), "observer.position_km", "required"),
    ("missing-threat-pos", lambda d: d["threats"][0].pop("position_km"),
     "threats[0].position_km", "required"),
    ("type-str-float", _set("observer.speed_km_s", "0.1"), "observer.speed_km_s", "number"),
    ("type-bool-float", _set("sensor.sigma_deg", True), "sensor.sigma_deg", "number"),
    ("type-float-int", _set("observer.actions", 7.0), "observer.actions", "integer"),
    ("type-section", _set("observer", 5), "observer", "table"),
    ("type-threats", _set("threats", {"position_km": [1, 2]}), "threats", "array"),
    ("type-vector", _set("target.position_km", 5.0), "target.position_km", "array"),
    ("type-name", _set("name", 4), "name", "string"),
    ("bad-name", _set("name", "a b/c"), "name", "letters"),
    ("nan", _set("observer.speed_km_s", math.nan), "observer.speed_km_s", "finite"),
    ("inf", _set("duration_s", math.inf), "duration_s", "finite"),
    ("nan-in-vector", _set("target.position_km", [1.0, math.nan]),
     "target.position_km[1]", "finite"),
    ("dt<=0", _set("dt_s", 0.0), "dt_s", "> 0"),
    ("duration<=0", _set("duration_s", -5.0), "duration_s", "> 0"),
    ("speed<=0", _set("observer.speed_km_s", -1.0), "observer.speed_km_s",
     "must be > 0 (got -1.0)"),
    ("sigma<=0", _set("sensor.sigma_deg", 0.0), "sensor.sigma_deg", ">= 0.001"),
    ("turn<=0", _set("observer.max_turn_deg", 0.0), "observer.max_turn_deg", ">= 1e-06"),
    # 1e-306° validated, then overflowed the resource check (a traceback).
    ("turn-tiny", _set("observer.max_turn_deg", 1e-306), "observer.max_turn_deg",
     ">= 1e-06"),
    ("turn>180", _set("observer.max_turn_deg", 181.0), "observer.max_turn_deg", "<= 180"),
    ("actions<1", _set("observer.actions", 0), "observer.actions", ">= 1"),
    ("std<=0", _set("filter.position_std_km", 0.0), "filter.position_std_km", ">= 0.001"),
    ("vstd<=0", _set("filter.velocity_std_km_s", -0.1), "filter.velocity_std_km_s", ">= 1e-06"),
    ("epsilon<0", _set("reward.epsilon", -1e-3), "reward.epsilon", ">= 0"),
    ("d_lim<=0", _set("reward.d_lim_km", 0.0), "reward.d_lim_km", "> 0"),
    ("threat-d_lim<=0", _set("threats[1].d_lim_km", -1.0), "threats[1].d_lim_km", "> 0"),
    ("keepout<0", _set("threats[1].keepout_km", -1.0), "threats[1].keepout_km", ">= 0"),
    ("q<0", _set("target.q_km2_s3", -1e-11), "target.q_km2_s3", ">= 0"),
    ("filter-q<0", _set("filter.q_km2_s3", -1.0), "filter.q_km2_s3", ">= 0"),
    ("grid<1", _set("planner.grid_points", 0), "planner.grid_points", ">= 1"),
    ("samples<grid", _set("planner.samples", 15), "planner.samples", "grid_points"),
    ("substeps<1", _set("reward.substeps", 0), "reward.substeps", ">= 1"),
    ("lattice<0", _set("planner.lattice_km", -0.1), "planner.lattice_km", ">= 0"),
    ("lattice-deg>=360", _set("planner.lattice_deg", 360.0), "planner.lattice_deg", "< 360"),
    ("horizon<dt", _set("planner.horizon_s", 5.0), "planner.horizon_s", ">= dt_s"),
    ("horizon-fraction", _set("planner.horizon_s", 125.0), "planner.horizon_s", "whole number"),
    ("replan-fraction", _set("planner.replan_every_s", 15.0), "planner.replan_every_s",
     "whole number"),
    ("replan>horizon", _set("planner.replan_every_s", 160.0), "planner.replan_every_s",
     "<= planner.horizon_s"),
    ("duration-fraction", _set("duration_s", 1805.0), "duration_s", "whole number"),
    ("duration<dt", _set("duration_s", 5.0), "duration_s", ">= dt_s"),
    ("motion-name", _set("target.motion", "cv"), "target.motion", "constant_velocity"),
    ("terminal-name", _set("planner.terminal", "zero"), "planner.terminal", "cost_to_go"),
    ("angle-unit", _set("reward.angle_unit", "grad"), "reward.angle_unit", "'deg'"),
    ("init-name", _set("filter.init", "uniform"), "filter.init", "gaussian"),
    ("vector-long", _set("observer.position_km", [0.0, 0.0, 0.0]), "observer.position_km",
     "2 elements"),
    ("vector-short", _set("threats[0].position_km", [1.0]), "threats[0].position_km",
     "2 elements"),
    ("vector-element", _set("target.velocity_km_s", [0.0, "a"]), "target.velocity_km_s[1]",
     "number"),
    ("static-velocity",
     lambda d: d["target"].update(motion="static"), "target.velocity_km_s",
     'not allowed when target.motion = "static"'),
    ("static-q",
     lambda d: (d["target"].update(motion="static"), d["target"].pop("velocity_km_s")),
     "target.q_km2_s3", "static"),
    ("static-filter-vstd",
     lambda d: (d["target"].update(motion="static"), d["target"].pop("velocity_km_s"),
                d["target"].pop("q_km2_s3"), d["filter"].pop("q_km2_s3")),
     "filter.velocity_std_km_s", "static"),
    ("static-filter-q",
     lambda d: (d["target"].update(motion="static"), d["target"].pop("velocity_km_s"),
                d["target"].pop("q_km2_s3"), d["filter"].pop("velocity_std_km_s")),
     "filter.q_km2_s3", "static"),
    # Observer at (1, -2); threat 1 at distance hypot(3, 4) = 5 km from (4, 2).
    ("inside-keepout", _set("threats[1]", {"position_km": [4.0, 2.0], "keepout_km": 6.0}),
     "threats[1]", "observer starts inside the keep-out radius (distance 5 km < 6 km)"),
    ("on-keepout", _set("threats[1]", {"position_km": [4.0, 2.0], "keepout_km": 5.0}),
     "threats[1]", "keep-out"),
    ("on-threat-centre", _set("threats[0]", {"position_km": [1.0, -2.0]}),
     "threats[0]", "threat centre"),
    ("target-on-observer", _set("target.position_km", [1.0, -2.0 + 0.5e-3]),
     "target.position_km", "on the observer"),
    # [mission]. One leg is 0.12 km/s × 10 s = 1.2 km; threat 0 is (40, 30), 3 km.
    ("mission-unknown", _set("mission", {"goal": [1.0, 2.0]}), "mission.goal",
     "did you mean 'goal_km'"),
    ("goal-in-keepout", _set("mission", {"goal_km": [41.0, 30.0]}), "mission.goal_km",
     "inside the keep-out radius of threats[0] (distance 1 km <= 3 km)"),
    ("goal-vector", _set("mission", {"goal_km": [41.0]}), "mission.goal_km", "2 elements"),
    # Goal (100, -2): 99 km from the observer; radius one leg: (99 − 1.2) / 0.12 = 815 s.
    ("deadline<straight", _set("mission", {"goal_km": [100.0, -2.0], "arrive_by_s": 800.0}),
     "mission.arrive_by_s", "800 s is shorter than the straight-line time to the goal, 815 s"),
    # 820 s clears the straight line but not the planners' margins: + (1 landing + 2 slack)
    # legs = 3.6 km (the course, 30° off the goal, turns within a step): 845 s.
    ("deadline<margins", _set("mission", {"goal_km": [100.0, -2.0], "arrive_by_s": 820.0}),
     "mission.arrive_by_s", "shorter than the 845 s the planners need"),
    ("deadline>duration", _set("mission", {"goal_km": [100.0, -2.0], "arrive_by_s": 1900.0}),
     "mission.arrive_by_s", "must be <= duration_s = 1800"),
    ("deadline-fraction", _set("mission", {"goal_km": [100.0, -2.0], "arrive_by_s": 1205.0}),
     "mission.arrive_by_s", "whole number"),
    ("deadline<=0", _set("mission", {"goal_km": [100.0, -2.0], "arrive_by_s": 0.0}),
     "mission.arrive_by_s", "> 0"),
    ("deadline-without-goal", _set("mission", {"arrive_by_s": 1000.0}), "mission.arrive_by_s",
     "needs mission.goal_km"),
    ("radius-without-goal", _set("mission", {"goal_radius_km": 1.0}),
     "mission.goal_radius_km", "needs mission.goal_km"),
    ("radius<half-leg", _set("mission", {"goal_km": [100.0, -2.0], "goal_radius_km": 0.5}),
     "mission.goal_radius_km", "must be >= half a leg"),
    # The target is hypot(99, 102) = 142.1 km from the observer.
    ("standoff>range", _set("mission", {"standoff_km": 150.0}), "mission.standoff_km",
     "the observer starts within the stand-off of the target (distance 142.144 km <= 150 km)"),
    ("standoff<0", _set("mission", {"standoff_km": -1.0}), "mission.standoff_km", ">= 0"),
    # Found by a review: each of these was a traceback (or an escape from results/).
    ("name-dots", _set("name", ".."), "name", "not dots alone"),
    ("preset-list", _set("planner.preset", ["paper"]), "planner.preset", "one of"),
    ("preset-table", _set("planner.preset", {"a": 1}), "planner.preset", "one of"),
    ("duration-overflow", lambda d: d.update(duration_s=1e308, dt_s=0.5), "duration_s",
     "finite number of steps"),
    # Numerical ranges: each of these validated and then failed the run with exit 1
    # (1e-9°: 'Singular matrix' in the planning limit; 1e300 km: OverflowError).
    ("sigma-tiny", _set("sensor.sigma_deg", 1e-9), "sensor.sigma_deg",
     "must be >= 0.001 (got 1e-09)"),
    ("sigma>90", _set("sensor.sigma_deg", 91.0), "sensor.sigma_deg", "must be <= 90"),
    ("pos-std-tiny", _set("filter.position_std_km", 1e-300), "filter.position_std_km",
     "must be >= 0.001"),
    ("pos-std-huge", _set("filter.position_std_km", 1e300), "filter.position_std_km",
     "must be <= 100"),
    ("vel-std-tiny", _set("filter.velocity_std_km_s", 1e-300), "filter.velocity_std_km_s",
     "must be >= 1e-06"),
    ("vel-std-huge", _set("filter.velocity_std_km_s", 1e300), "filter.velocity_std_km_s",
     "must be <= 1 "),
    # Each validated and then failed the run (exit 1) or ran for hours: 1e308 km
    # overflowed the first range, α = 1e-300 gave n + λ = 0 (α = 100: the UKF diverged),
    # 100,000 GS-CKF components did not finish 30 steps in 5 min.
    ("position-huge", _set("target.position_km", [1e308, 0.0]), "target.position_km[0]",
     "must be <= 10000 (got 1e+308)"),
    ("observer-position-huge", _set("observer.position_km", [0.0, -2e4]),
     "observer.position_km[1]", "must be >= -10000"),
    ("velocity-huge", _set("target.velocity_km_s", [0.0, 1e300]), "target.velocity_km_s[1]",
     "must be <= 1 "),
    ("speed-huge", _set("observer.speed_km_s", 2.0), "observer.speed_km_s", "must be <= 1 "),
    ("alpha-tiny", _set("filter.alpha", 1e-300), "filter.alpha", "must be >= 0.0001"),
    ("alpha-huge", _set("filter.alpha", 100.0), "filter.alpha", "must be <= 1 "),
    ("components-huge", _set("filter.components", 100000), "filter.components",
     "must be <= 1000"),
    # Each validated and then ran for more than a minute without finishing a step
    # (10⁹ sub-steps, 10⁵ grid points) or overflowed in the planner (a 1e300 km floor).
    ("reward-substeps-huge", _set("reward.substeps", 10**9), "reward.substeps",
     "must be <= 64"),
    ("planner-substeps-huge", _set("planner.substeps", 10**9), "planner.substeps",
     "must be <= 64"),
    ("grid-points-huge", _set("planner.grid_points", 100000), "planner.grid_points",
     "must be <= 1024"),
    ("range-floor-huge", _set("reward.range_floor_km", 1e300), "reward.range_floor_km",
     "must be <= 30000 (got 1e+300)"),
    ("keepout-huge", lambda d: d["threats"][0].update(keepout_km=1e300),
     "threats[0].keepout_km", "must be <= 30000"),
    ("standoff-huge", _set("mission", {"standoff_km": 1e300}), "mission.standoff_km",
     "must be <= 30000"),
    ("cone-huge", _set("planner.cone_km", [0.0, 1e300]), "planner.cone_km[1]",
     "must be <= 30000"),
    # Found by a review of those bounds: each validated and then hung (a 1e12 s horizon
    # in the memory check, a 10⁵-wide limit beam), ran out of memory (a 10⁹-wide beam:
    # 224 GiB) or gave NaN (q = 1e306).
    ("horizon-huge", _set("planner.horizon_s", 1e12), "planner.horizon_s",
     "must be at most 1000 steps of dt_s = 10 s"),
    ("limit-width-huge", _set("planner.limit_width", 10**9), "planner.limit_width",
     "must be <= 1000"),
    ("range-min-huge", _set("filter.range_min_km", 1e300), "filter.range_min_km",
     "must be <= 30000"),
    ("q-huge", _set("target.q_km2_s3", 1e306), "target.q_km2_s3", "must be <= 1 "),
    ("filter-q-huge", _set("filter.q_km2_s3", 1e306), "filter.q_km2_s3", "must be <= 1 "),
    # Found by a review: the stand-off check ran before arrive_by_s was checked and
    # built one array element per step (OverflowError, MemoryError tracebacks).
    ("deadline-huge-standoff",
     _set("mission", {"goal_km": [100.0, -2.0], "arrive_by_s": 1e12, "standoff_km": 1.0}),
     "mission.arrive_by_s", "must be <= duration_s = 1800"),
]


@pytest.mark.parametrize(
    ("mutate", "key", "reason"),
    [pytest.param(m, k, r, id=i) for i, m, k, r in BAD_INPUTS],
)
def test_bad_input_names_the_key(mutate, key, reason):
    d = copy.deepcopy(full_dict())
    mutate(d)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, source="bad.toml")
    err = info.value
    msg = str(err)
    assert "\n" not in msg and "\r" not in msg
    assert msg.startswith(f"bad.toml: {key}: "), msg
    assert err.key == key
    assert reason in msg, msg
    assert "pydantic" not in msg and "Input should" not in msg, msg


def test_bad_input_table_is_not_vacuous():
    # Every mutation above must break a scenario that is otherwise valid.
    assert parse_scenario(full_dict()).name == "scenario4"


def test_just_outside_keepout_and_target_tolerance_are_accepted():
    # Property: the limits are where the docstring says (distance 5 km, keep-out 5 - 1e-9).
    d = full_dict()
    d["threats"][1] = {"position_km": [4.0, 2.0], "keepout_km": 5.0 - 1e-9}
    d["target"]["position_km"] = [1.0, -2.0 + 2 * MIN_SEPARATION_KM]
    del d["mission"]["standoff_km"]  # 2 km: the target 2 m away would break it
    s = parse_scenario(d)
    assert s.threats[1].keepout_km < 5.0


def test_several_errors_stay_on_one_line():
    d = full_dict()
    d["dt_s"] = -1.0
    d["observer"]["speed_km_s"] = "fast"
    d["sensor"]["sigma_deg"] = math.nan
    d["reward"]["epsilon"] = -1.0
    d["planner"]["grid_points"] = 0
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    msg = str(info.value)
    assert "\n" not in msg
    assert "dt_s" in msg and "observer.speed_km_s" in msg
    assert "more)" in msg  # five problems, three listed


def test_not_a_table():
    with pytest.raises(ScenarioError, match="must be a table"):
        parse_scenario([1, 2])  # type: ignore[arg-type]


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "nope.toml" in msg and "not found" in msg and "\n" not in msg


def test_directory_is_not_a_file(tmp_path):
    with pytest.raises(ScenarioError, match="directory"):
        load_scenario(tmp_path)


def test_toml_syntax_error_is_one_line_with_file_name(tmp_path):
    path = tmp_path / "scenario.toml"
    path.write_text('name = "x"\nduration_s = = 3\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert "scenario.toml" in msg and "invalid TOML" in msg
    assert "line 2" in msg  # the parser's position is kept


def test_not_utf8(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(path)


def test_validation_error_from_file_names_file_and_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(FULL_TOML.replace("speed_km_s = 0.12", "speed_km_s = -1.0"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: observer.speed_km_s: must be > 0 (got -1.0)"


def test_error_pickles_with_its_fields():
    err = ScenarioError("must be > 0 (got -1.0)", key="observer.speed_km_s", source="s.toml")
    back = pickle.loads(pickle.dumps(err))
    assert (back.reason, back.key, back.source, str(back)) == (
        err.reason, err.key, err.source, str(err),
    )


# --------------------------------------------------------------------------- frozen


def test_frozen(full):
    with pytest.raises(ValidationError):
        full.dt_s = 5.0  # type: ignore[misc]
    with pytest.raises(ValidationError):
        full.observer.speed_km_s = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        full.threats[0] = full.threats[1]  # type: ignore[index]
    assert isinstance(full.target.position_km, tuple)
    # Frozen with tuple fields: hashable, so a scenario can key a cache.
    assert hash(full) == hash(parse_scenario(full_dict()))


# --------------------------------------------------------------------------- derived


def test_actions_rad_seven_over_sixty():
    s = parse_scenario(minimal_dict())
    # Hand-computed: 7 points evenly over [-60, 60] deg are 20 deg apart.
    expected = np.deg2rad([-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0])
    np.testing.assert_allclose(s.actions_rad(), expected, rtol=0, atol=1e-15)  # rounding only
    assert s.actions_rad().shape == (7,)


@pytest.mark.parametrize(
    ("actions", "turn", "expected_deg"),
    [(1, 60.0, [0.0]), (2, 30.0, [-30.0, 30.0]), (3, 90.0, [-90.0, 0.0, 90.0])],
)
def test_actions_rad_small_sets(actions, turn, expected_deg):
    s = parse_scenario(minimal_dict()).with_overrides(
        observer__actions=actions, observer__max_turn_deg=turn
    )
    # Hand-computed linspace over ±turn (A = 1 is the straight course only).
    np.testing.assert_allclose(s.actions_rad(), np.deg2rad(expected_deg), atol=1e-15)


def test_step_counts(full):
    s = parse_scenario(minimal_dict())
    # 1800 s / 10 s = 180; the default planner looks 4 steps ahead, re-plans every step.
    assert (s.steps, s.horizon_steps, s.replan_steps) == (180, 4, 1)
    # FULL_TOML: horizon 150 s = 15 steps, re-plan 30 s = 3 steps.
    assert (full.horizon_steps, full.replan_steps) == (15, 3)
    every_step = s.with_overrides({"planner.replan_every_s": 10.0})
    assert every_step.replan_steps == 1


def test_whole_steps_tolerate_rounding():
    # 0.3 / 0.1 = 2.9999999999999996 in binary floating point: still 3 steps.
    d = minimal_dict()
    d.update(duration_s=0.3, dt_s=0.1)
    d["planner"] = {"horizon_s": 0.3, "replan_every_s": 0.1}
    s = parse_scenario(d)
    assert (s.steps, s.horizon_steps, s.replan_steps) == (3, 3, 1)


def test_motion_models(full):
    m = full.motion()
    assert isinstance(m, ConstantVelocity)
    assert (m.dt, m.q) == (10.0, 2e-11)  # from FULL_TOML
    fm = full.filter_motion()
    assert isinstance(fm, ConstantVelocity)
    assert (fm.dt, fm.q) == (10.0, 1e-5)  # the filter's own q
    s = parse_scenario(minimal_dict())
    assert s.filter_motion() == s.motion() == ConstantVelocity(dt=10.0, q=1e-11)  # default q
    static = s.with_overrides({"target.motion": "static"})
    assert isinstance(static.motion(), StaticTarget)
    assert isinstance(static.filter_motion(), StaticTarget)


def test_sensor_in_radians(full):
    s = parse_scenario(minimal_dict())
    sensor = s.sensor()
    assert isinstance(sensor, BearingSensor)
    # 0.5 deg = 0.5 * pi / 180 rad (analytic); rounding only.
    assert sensor.sigma == pytest.approx(0.5 * math.pi / 180.0, rel=1e-15)
    assert s.sensor.sigma_deg == 0.5  # the section is still the number from the file
    assert full.sensor_model() == full.sensor() == BearingSensor(sigma=math.radians(0.75))


def test_prior_cov_and_initial_state(full):
    s = parse_scenario(minimal_dict())
    # The documented defaults: std 10 km, 0.01 km/s -> diag(100, 100, 1e-4, 1e-4); exact up to
    # the rounding of 0.01**2.
    np.testing.assert_allclose(s.prior_cov(), np.diag([100.0, 100.0, 1e-4, 1e-4]), rtol=1e-15)
    assert s.prior_cov().shape == (s.filter_motion().ndim,) * 2
    np.testing.assert_array_equal(s.initial_target_state(), [100.0, 100.0, 0.0, 0.0])
    # FULL_TOML: std 8 km, 0.02 km/s; state from [target].
    np.testing.assert_allclose(full.prior_cov(), np.diag([64.0, 64.0, 4e-4, 4e-4]), rtol=1e-15)
    np.testing.assert_array_equal(full.initial_target_state(), [100.0, 100.0, -0.01, 0.002])
    static = s.with_overrides({"target.motion": "static"})
    np.testing.assert_array_equal(static.prior_cov(), np.diag([100.0, 100.0]))
    np.testing.assert_array_equal(static.initial_target_state(), [100.0, 100.0, 0.0, 0.0])


def test_observer_helpers(full):
    np.testing.assert_array_equal(full.observer_position(), [1.0, -2.0])
    assert full.observer_course() == pytest.approx(math.radians(30.0), rel=1e-15)
    # 270 deg counter-clockwise from east wraps to -90 deg (into (-pi, pi]).
    turned = full.with_overrides({"observer.course_deg": 270.0})
    assert turned.observer_course() == pytest.approx(-math.pi / 2, rel=1e-15)


def test_threat_field(full):
    field = full.threat_field()
    np.testing.assert_array_equal(field.centres, [[40.0, 30.0], [60.0, 80.0]])
    # Threat 0 inherits reward.d_lim_km = 25; threat 1 overrides it with 12 (FULL_TOML).
    np.testing.assert_array_equal(field.d_lim, [25.0, 12.0])
    np.testing.assert_array_equal(field.keepout, [3.0, 0.0])
    empty = parse_scenario(minimal_dict()).threat_field()
    assert empty.centres.shape == (0, 2) and empty.d_lim.shape == (0,)


# --------------------------------------------------------------------------- overrides


def test_with_overrides(full):
    s = full.with_overrides(
        {"threats[0].keepout_km": 1.0, "planner.terminal": "cost_to_go"},
        observer__speed_km_s=0.2,
    )
    assert s.observer.speed_km_s == 0.2
    assert s.threats[0].keepout_km == 1.0
    assert s.planner.terminal == "cost_to_go"
    assert s.observer.course_deg == full.observer.course_deg  # untouched keys survive
    assert full.observer.speed_km_s == 0.12  # the original is unchanged
    # None removes a key: back to its default.
    assert full.with_overrides({"filter.q_km2_s3": None}).filter_motion().q == 2e-11
    assert full.with_overrides(threats=[]).threats == ()
    # A section absent from the source is created.
    m = parse_scenario(minimal_dict()).with_overrides({"reward.epsilon": 0.0})
    assert m.reward.epsilon == 0.0


def test_with_overrides_validates(full):
    with pytest.raises(ScenarioError, match=r"observer\.speed_km_s: must be > 0"):
        full.with_overrides(observer__speed_km_s=0.0)
    with pytest.raises(ScenarioError, match="index out of range"):
        full.with_overrides({"threats[5].keepout_km": 1.0})
    with pytest.raises(ScenarioError, match="not a valid key path"):
        full.with_overrides({"observer..speed": 1.0})
    with pytest.raises(ScenarioError, match="unknown key"):
        full.with_overrides({"observer.sped_km_s": 1.0})


def test_ukf_kappa_is_checked_against_the_smallest_target_state():
    # One static (2 states) and one moving target (4): every target has its own UKF,
    # so kappa must be > -2. The check used 4 unless every target was static, and the
    # run then failed with n + lambda = -1.
    d = minimal_dict()
    del d["target"]
    d["targets"] = [{"motion": "static", "position_km": [10.0, 15.0]},
                    {"motion": "constant_velocity", "position_km": [20.0, 5.0],
                     "velocity_km_s": [-0.005, 0.0]}]
    d["filter"] = {"name": "ukf", "kappa": -3.0, "velocity_std_km_s": 0.01}
    with pytest.raises(ScenarioError, match=r"filter\.kappa: must be > -2"):
        parse_scenario(d)


def test_overriding_the_preset_or_the_step_fills_in_its_defaults_again():
    # with_overrides kept the keys the old preset and dt_s had filled in: a scenario
    # overridden to preset = "paper" flew the default planner (40 s, "closing", exact
    # tree), and dt_s = 5 kept a 40 s horizon (8 steps instead of the default 4).
    s = parse_scenario(minimal_dict())
    in_file = parse_scenario({**minimal_dict(), "planner": {"preset": "paper"}}).planner
    assert s.with_overrides({"planner.preset": "paper"}).planner == in_file
    assert s.with_overrides({"planner.preset": "paper"}).with_overrides(
        {"planner.preset": "default"}).planner == s.planner
    p = s.with_overrides({"dt_s": 5.0}).planner
    assert (p.horizon_s, p.replan_every_s) == (20.0, 5.0)
    # A key the file gives and no preset fills in stays.
    given = parse_scenario({**minimal_dict(), "planner": {"grid_points": 16}})
    assert given.with_overrides({"planner.preset": "paper"}).planner.grid_points == 16
