"""Property tests (Hypothesis): statements that hold for every input, not one example.

* every Gaussian filter (CKF, UKF, EKF): a batched predict/update equals the same call
  run by run;
* every valid scenario: written as TOML (``scenario_toml``) and read back, it is the
  same scenario, key for key;
* every malformed scenario file: ``bearingsonly validate`` and ``bearingsonly run``
  answer in exactly one line on standard error with exit status 2, never a traceback,
  and ``run`` writes nothing.
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bearingsonly import cli
from bearingsonly.config import MIN_SEPARATION_KM, load_scenario, parse_scenario
from bearingsonly.filters import FILTERS, make_filter
from bearingsonly.models import BearingSensor, ConstantVelocity
from bearingsonly.montecarlo import scenario_toml

# --------------------------------------------------------------------------- filters


# The Gaussian filters (one mean and covariance per belief, ``predict``/``update``);
# the Gaussian-sum and particle filters carry other beliefs behind their interface.
GAUSSIAN_FILTERS = sorted(n for n, cls in FILTERS.items() if hasattr(cls, "predict"))


def test_the_gaussian_filters_are_the_sigma_point_and_extended_ones():
    assert GAUSSIAN_FILTERS == ["ckf", "ekf", "ukf"]


@settings(max_examples=40)
@given(
    name=st.sampled_from(GAUSSIAN_FILTERS),
    batch=st.integers(1, 6),
    draw_seed=st.integers(0, 2**32 - 1),
    position_std=st.floats(0.05, 30.0),
    q=st.sampled_from([0.0, 1e-12, 1e-9, 1e-6]),
    shared_observer=st.booleans(),
)
def test_batched_equals_per_run_for_every_filter(
    name, batch, draw_seed, position_std, q, shared_observer
):
    # update(batch)[b] == update(batch[b]), and the same for predict. rtol 1e-12: a
    # batched matrix product may sum in another (blocked) order; the differences
    # measured on the fixed example of test_ckf.py are <= 3e-16 relative.
    rng = np.random.default_rng(draw_seed)
    f = make_filter(name, ConstantVelocity(10.0, q), BearingSensor(np.deg2rad(0.5)))
    scale = np.array([position_std, position_std, 0.01, 0.01])
    mean = np.array([20.0, 30.0, 0.01, -0.01]) + rng.normal(size=(batch, 4)) * scale
    A = rng.normal(size=(batch, 4, 4)) * scale[:, None]
    cov = A @ np.swapaxes(A, -1, -2) + np.diag(1e-3 * scale**2)
    obs = rng.uniform(-3.0, 3.0, (batch, 2))
    z = rng.uniform(-np.pi, np.pi, batch)
    seen = obs[0] if shared_observer else obs
    mp, cp = f.predict(mean, cov)
    mu, cu = f.update(mean, cov, z, seen)
    for b in range(batch):
        mpb, cpb = f.predict(mean[b], cov[b])
        np.testing.assert_allclose(mp[b], mpb, rtol=1e-12, atol=0)
        np.testing.assert_allclose(cp[b], cpb, rtol=1e-12, atol=1e-15 * np.abs(cpb).max())
        mub, cub = f.update(mean[b], cov[b], z[b], seen if shared_observer else obs[b])
        np.testing.assert_allclose(mu[b], mub, rtol=1e-12, atol=1e-12 * np.abs(mub).max())
        np.testing.assert_allclose(cu[b], cub, rtol=1e-12, atol=1e-12 * np.abs(cub).max())


# --------------------------------------------------------------------------- scenarios

_coord = st.floats(-200.0, 200.0, allow_nan=False)
_pair = st.tuples(_coord, _coord).map(list)


@st.composite
def scenarios(draw: st.DrawFn) -> dict[str, Any]:
    """A valid scenario dict, every optional key present or absent at random."""
    # Steps that divide every preset's horizon and period (40, 10; 120, 120 s), so
    # that the planner defaults are whole steps whatever the draw.
    dt = draw(st.sampled_from([0.5, 1.0, 2.5, 5.0, 10.0]))
    moving = draw(st.booleans())
    target: dict[str, Any] = {
        "motion": "constant_velocity" if moving else "static",
        "position_km": draw(_pair),
    }
    observer: dict[str, Any] = {"position_km": draw(_pair)}
    gap = math.dist(target["position_km"], observer["position_km"])
    assume(gap >= 10 * MIN_SEPARATION_KM)
    data: dict[str, Any] = {
        # Not dots alone: a name is a directory under results/.
        "name": draw(st.from_regex(r"[A-Za-z0-9_.\-]{0,10}[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,9}",
                                   fullmatch=True)),
        "duration_s": dt * draw(st.integers(1, 200)),
        "dt_s": dt,
        "target": target,
        "observer": observer,
    }

    def maybe(section: dict[str, Any], key: str, values: st.SearchStrategy[Any]) -> None:
        if draw(st.booleans()):
            section[key] = draw(values)

    maybe(data, "description", st.text(max_size=40))
    if moving:
        maybe(target, "velocity_km_s", st.tuples(*[st.floats(-0.05, 0.05)] * 2).map(list))
        maybe(target, "q_km2_s3", st.floats(0.0, 1e-6))
    maybe(observer, "speed_km_s", st.floats(0.01, 0.5))
    maybe(observer, "course_deg", st.floats(-720.0, 720.0))
    maybe(observer, "max_turn_deg", st.floats(0.5, 180.0))
    maybe(observer, "actions", st.integers(1, 9))
    sections: dict[str, dict[str, Any]] = {}
    sensor = sections.setdefault("sensor", {})
    maybe(sensor, "sigma_deg", st.floats(0.01, 5.0))
    filt = sections.setdefault("filter", {})
    maybe(filt, "position_std_km", st.floats(0.1, 50.0))
    maybe(filt, "init", st.sampled_from(["gaussian", "bearing_range"]))
    if moving:
        maybe(filt, "velocity_std_km_s", st.floats(1e-4, 0.1))
        maybe(filt, "q_km2_s3", st.floats(0.0, 1e-6))
    reward = sections.setdefault("reward", {})
    maybe(reward, "epsilon", st.floats(0.0, 1.0))
    maybe(reward, "d_lim_km", st.floats(0.5, 100.0))
    maybe(reward, "angle_unit", st.sampled_from(["deg", "rad"]))
    maybe(reward, "substeps", st.integers(1, 8))
    planner = sections.setdefault("planner", {})
    maybe(planner, "preset", st.sampled_from(["default", "paper"]))
    if draw(st.booleans()):  # else the preset's defaults: whole steps of every dt above
        horizon = draw(st.integers(1, 20))
        planner["horizon_s"] = dt * horizon
        planner["replan_every_s"] = dt * draw(st.integers(1, horizon))
    maybe(planner, "terminal", st.sampled_from(["cost_to_go", "none"]))
    points = draw(st.integers(1, 64))
    if draw(st.booleans()):
        planner["grid_points"] = points
        planner["samples"] = draw(st.integers(points, 5000))
    maybe(planner, "lattice_km", st.floats(0.0, 5.0))
    maybe(planner, "lattice_deg", st.floats(0.0, 359.0))
    maybe(planner, "substeps", st.integers(1, 6))
    maybe(planner, "quantization", st.sampled_from(["affine", "clvq"]))
    for key, section in sections.items():
        if section or draw(st.booleans()):
            data[key] = section
    threats = []
    for _ in range(draw(st.integers(0, 3))):
        threat: dict[str, Any] = {"position_km": draw(_pair)}
        d = math.dist(threat["position_km"], observer["position_km"])
        assume(d >= 10 * MIN_SEPARATION_KM)
        if draw(st.booleans()):
            threat["keepout_km"] = draw(st.floats(0.0, 0.9 * d))
        maybe(threat, "d_lim_km", st.floats(0.5, 100.0))
        threats.append(threat)
    if threats or draw(st.booleans()):
        data["threats"] = threats
    return data


@settings(max_examples=150)
@given(data=scenarios())
def test_scenario_toml_round_trip(data):
    scenario = parse_scenario(data)
    text = scenario_toml(scenario)
    again = parse_scenario(tomllib.loads(text), source="round trip")
    assert again.model_dump() == scenario.model_dump()
    assert again.to_dict() == scenario.to_dict()  # the same keys given, no more
    # And through a file, as bearingsonly run writes and load_scenario reads it.
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.toml"
        path.write_text(text, encoding="utf-8")
        assert load_scenario(path).model_dump() == scenario.model_dump()


# --------------------------------------------------------------------------- bad files

_SECTIONS = ("target", "observer", "sensor", "filter", "reward", "planner")
_FLOAT_KEYS = {
    "": ["duration_s", "dt_s"],
    "observer": ["speed_km_s", "course_deg", "max_turn_deg"],
    "sensor": ["sigma_deg"],
    "reward": ["epsilon", "d_lim_km"],
    "planner": ["horizon_s", "lattice_km"],
}


@st.composite
def malformed_files(draw: st.DrawFn) -> bytes:
    """Bytes of a scenario file that no valid scenario has."""
    kind = draw(st.sampled_from(["bytes", "text", "unknown", "missing", "type", "nonfinite"]))
    if kind == "bytes":
        return draw(st.binary(max_size=300))
    if kind == "text":
        return draw(st.text(max_size=300)).encode("utf-8")
    data = draw(scenarios())
    if kind == "unknown":  # extra keys are refused everywhere
        section = draw(st.sampled_from(["", *_SECTIONS]))
        key = draw(st.from_regex(r"[a-z][a-z_]{0,12}", fullmatch=True))
        holder = data if not section else data.setdefault(section, {})
        assume(key not in holder and not (section == "" and key in (*_SECTIONS, "threats")))
        holder[key] = 1.0
    elif kind == "missing":  # a required key removed
        path = draw(st.sampled_from(
            [("name",), ("duration_s",), ("dt_s",), ("target",), ("observer",),
             ("target", "motion"), ("target", "position_km"), ("observer", "position_km")]
        ))
        holder = data
        for part in path[:-1]:
            holder = holder[part]
        del holder[path[-1]]
    else:  # a string, or NaN/inf, where a finite number is needed
        section = draw(st.sampled_from(sorted(_FLOAT_KEYS)))
        key = draw(st.sampled_from(_FLOAT_KEYS[section]))
        holder = data if not section else data.setdefault(section, {})
        bad = (draw(st.text(max_size=8)) if kind == "type"
               else draw(st.sampled_from([math.nan, math.inf, -math.inf])))
        holder[key] = bad
    return tomli_w.dumps(data).encode("utf-8")


def _cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


@settings(max_examples=150)
@given(content=malformed_files())
def test_malformed_scenario_files_give_one_line_and_exit_2(content):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bad.toml"
        path.write_bytes(content)
        out = Path(d) / "out"
        for argv in (["validate", str(path)],
                     ["run", str(path), "--runs", "1", "--out", str(out), "--no-report"]):
            code, stdout, stderr = _cli(*argv)
            assert code == 2, (argv[0], stderr)
            assert stdout == ""
            assert stderr.count("\n") == 1 and stderr.endswith("\n"), stderr
            assert "Traceback" not in stderr
            assert str(path) in stderr  # the line names the file
        assert not out.exists()
