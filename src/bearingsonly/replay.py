"""Interactive replay of a campaign's runs, one panel of ``report.html``.

:func:`replay_section` turns a campaign's results (the ``results.nc`` layout of
:mod:`bearingsonly.montecarlo`) into an HTML fragment: a ``<canvas>`` map with a time
slider, play/pause, speed, run and case selectors, pan/zoom and live readouts, the
campaign's runs embedded once as compact JSON, and the plain JavaScript that draws them
(``assets/replay.js``, ``assets/replay.css``, inlined). The page needs no network and no
server: it works from a mailed file.

What the map draws at step ``k`` of one run of one case: the threats (keep-out discs, the
d_lim cut-off circles, the potential (20)-(22) as a faint background), the observer's
path up to ``k`` and the next leg it commanded at ``k``, the true target and its path,
the estimate with its 2σ error ellipse and its path, the measured bearing line of step
``k``, and, optionally, the other cases' observer paths on the same run (same truth and
noise). Below it, a time chart of this run's position error against the campaign's RMSE
and PCRLB (all runs), with a cursor at ``k``.

Embedded data (``<script type="application/json" id="bo-replay-data">``)
---------------------------------------------------------------------------
Every per-step quantity is a *channel* of shape ``(cases, runs, steps)`` (``cases`` is 1
when every case holds the same values, as the truth does: the cases of a run share the
world's draws). A channel is stored as integers ``q = round(f(v) × quanta)``, with
``f(v) = v`` or ``log v`` (positive quantities that span decades: a relative
resolution), differenced along the steps (``q[0], q[1] − q[0], ...``: smooth paths give
small numbers), zigzag-mapped to unsigned (``2d`` for ``d ≥ 0``, ``−2d − 1`` below), laid
out as four byte planes (all lowest bytes first: the high planes are nearly all zero),
compressed with zlib and base64-encoded. Non-finite values (the bearing of step 0), and
values beyond what ``q`` holds (``|q| ≥ 2³⁰``: 107,374 km at the positions' resolution,
e.g. a diverged estimate), are 0 in ``q`` and flagged in a separate zlib-compressed byte
mask, so that no value stops a report. The browser inflates them
with its built-in ``DecompressionStream`` (Chromium 80, Firefox 113, Safari 16.4 and
later); :func:`decode_channel` is the reference decoder. Resolution (:data:`CHANNELS`):
0.1 m for positions, 1e-4 rad for the course and the ellipse's orientation, 1e-5 rad for
the bearing (1 m across at 100 km), 0.01 % for the PCRLB and the ellipse's axes.

Decisions (not fixed by the issue)
----------------------------------
* Plain JavaScript on the canvas 2D API, no library: the drawing is a few paths, arcs and
  one ellipse per frame, which needs no framework; the script stays small (about 23 kB)
  and there is nothing to vendor, keep up to date or license. Decompression uses the
  browser's own ``DecompressionStream`` rather than an embedded inflate implementation.
* Runs embedded: the first ``n`` runs (the run index is also the seed index, and run 0 is
  the one the static figures draw), ``n = min(runs, MAX_RUNS)``, or the largest ``n``
  whose encoded payload fits :data:`MAX_BYTES` (at least 1). The panel says which runs
  it holds.
* The 2σ ellipse is the position covariance's ``k = 2`` contour,
  ``{p : (p − x̂)ᵀ P⁻¹ (p − x̂) = 4}`` (:func:`error_ellipse`). Results written before
  ``estimate_cov_xy`` existed have no cross term: the ellipse is then axis-aligned from
  ``estimate_std`` alone, and the panel says so.
* Planned paths: ``results.nc`` stores the flown course and action of every leg but no
  planned path, so the replay draws the next leg each strategy commanded (the position of
  step ``k + 1``) and says that the data holds no plan.
* Readouts: range ``‖x_k − s_k‖``, position error ``‖x̂_k − x_k‖``, this run's position
  PCRLB ``sqrt(tr [J_k⁻¹]_pos)`` (``pcrlb_run``), the distance from the observer to the
  nearest threat centre (as ``min_threat_distance_km`` of the summary) and its clearance
  to that threat's keep-out circle.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import math
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike, NDArray

from bearingsonly import plots
from bearingsonly.config import Scenario
from bearingsonly.threats import ThreatField, potential_grid

__all__ = [
    "CHANNELS",
    "MAX_BYTES",
    "MAX_RUNS",
    "REPLAY_FORMAT",
    "REQUIRED_VARIABLES",
    "ChannelSpec",
    "decode_channel",
    "encode_channel",
    "error_ellipse",
    "replay_payload",
    "replay_section",
    "runs_text",
]

#: Version tag of the embedded data layout (module notes).
REPLAY_FORMAT = "bearingsonly-replay/1"

#: At most this many runs are embedded (the first ones).
MAX_RUNS = 100

#: Budget (bytes of JSON text) of the embedded data; fewer runs are embedded beyond it.
#: 4 MB leaves room for the report's figures under a 5 MB page.
MAX_BYTES = 4_000_000

#: Variables of ``results.nc`` the replay reads (``estimate_cov_xy`` is optional).
REQUIRED_VARIABLES: tuple[str, ...] = (
    "observer", "truth", "estimate", "estimate_std", "bearings", "course", "pcrlb_run",
    "rmse", "pcrlb", "time_s", "strategy", "filter",
)

# Grid of the potential background (cells per axis of the threats' d_lim box).
_POTENTIAL_CELLS = 256
# Margin of the initial view around the paths and keep-out discs (share of the extent).
_MARGIN = 0.06


@dataclass(frozen=True)
class ChannelSpec:
    """One embedded per-step quantity.

    Attributes
    ----------
    name : str
        Key in the payload's ``channels``.
    quanta : int
        Integer steps per unit of ``f(v)``: values are stored as ``round(f(v) × quanta)``.
    log : bool
        ``f = log`` (a relative resolution of ``1 / quanta``) instead of the identity.
    unit : str
    description : str
    """

    name: str
    quanta: int
    log: bool
    unit: str
    description: str


#: The channels, in payload order (module notes: resolution).
CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec("observer_x", 10_000, False, "km", "observer position x (east)"),
    ChannelSpec("observer_y", 10_000, False, "km", "observer position y (north)"),
    ChannelSpec("truth_x", 10_000, False, "km", "true target position x"),
    ChannelSpec("truth_y", 10_000, False, "km", "true target position y"),
    ChannelSpec("estimate_x", 10_000, False, "km", "filter mean x"),
    ChannelSpec("estimate_y", 10_000, False, "km", "filter mean y"),
    ChannelSpec("ellipse_a", 10_000, True, "km", "2σ ellipse, semi-major axis"),
    ChannelSpec("ellipse_b", 10_000, True, "km", "2σ ellipse, semi-minor axis"),
    ChannelSpec("ellipse_angle", 10_000, False, "rad",
                "2σ ellipse major axis, counter-clockwise from east"),
    ChannelSpec("bearing", 100_000, False, "rad",
                "measured bearing, clockwise from north; missing at step 0"),
    ChannelSpec("course", 10_000, False, "rad",
                "course of the leg ending at the step, counter-clockwise from east"),
    ChannelSpec("pcrlb", 10_000, True, "km", "this run's position PCRLB sqrt(tr [J^-1]_pos)"),
)

# Floor of log-stored values (km): a degenerate ellipse axis of exactly 0 stays finite.
_LOG_FLOOR = 1e-9


# --------------------------------------------------------------------------- encoding


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def encode_channel(values: ArrayLike, quanta: int, log: bool = False) -> dict[str, Any]:
    """Encode an array as the payload's channel format (module notes).

    Parameters
    ----------
    values : array_like, shape (C, R, K+1)
        Values in the channel's unit; non-finite entries, and those beyond the int32
        range at this resolution, are flagged as missing.
    quanta : int
        Integer steps per unit of ``f(v)``.
    log : bool
        Store ``log v`` (``v`` floored at 1e-9) instead of ``v``.

    Returns
    -------
    dict
        ``{"shape", "quanta", "log", "data"}`` and, when some value is missing,
        ``"missing"`` (base64 of the zlib-compressed uint8 mask, 1 = missing).
    """
    v = np.asarray(values, dtype=float)
    bad = ~np.isfinite(v)
    f = np.where(bad, 1.0 if log else 0.0, v)
    if log:
        f = np.log(np.maximum(f, _LOG_FLOOR))
    q = np.rint(f * quanta)
    # Differences of values below 2**30 in magnitude fit int32, their zigzag uint32; a
    # value beyond (a diverged estimate) is missing rather than wrapped.
    far = np.abs(q) >= 2.0**30
    if far.any():
        bad = bad | far
        q = np.where(far, 0.0, q)
    d = np.diff(q.astype(np.int64), axis=-1, prepend=0)
    zigzag = ((d << 1) ^ (d >> 63)).astype("<u4")
    planes = zigzag.view(np.uint8).reshape(-1, 4).T  # plane b holds byte b of every value
    out: dict[str, Any] = {
        "shape": list(v.shape),
        "quanta": int(quanta),
        "log": bool(log),
        "data": _b64(zlib.compress(planes.tobytes(), 9)),
    }
    if bad.any():
        out["missing"] = _b64(zlib.compress(bad.astype(np.uint8).tobytes(), 9))
    return out


def decode_channel(channel: Mapping[str, Any]) -> NDArray[np.float64]:
    """Decode a channel of the payload (the reference for ``replay.js``).

    Parameters
    ----------
    channel : mapping
        As returned by :func:`encode_channel`.

    Returns
    -------
    ndarray, shape ``channel["shape"]``
        Values in the channel's unit, NaN where missing.
    """
    shape = tuple(channel["shape"])
    planes = np.frombuffer(zlib.decompress(base64.b64decode(channel["data"])), np.uint8)
    zigzag = planes.reshape(4, -1).T.copy().view("<u4").ravel().astype(np.int64)
    d = (zigzag >> 1) ^ -(zigzag & 1)
    q = np.cumsum(d.reshape(shape), axis=-1)
    v = q / float(channel["quanta"])
    if channel.get("log"):
        v = np.exp(v)
    if "missing" in channel:
        mask = np.frombuffer(zlib.decompress(base64.b64decode(channel["missing"])), np.uint8)
        v[mask.reshape(shape).astype(bool)] = np.nan
    return v


# --------------------------------------------------------------------------- geometry


def error_ellipse(
    var_x: ArrayLike, var_y: ArrayLike, cov_xy: ArrayLike, k: float = 2.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Semi-axes and orientation of the ``k``-σ contour of 2-D Gaussians.

    The contour ``{p : pᵀ P⁻¹ p = k²}`` of ``P = [[var_x, cov_xy], [cov_xy, var_y]]`` is the
    ellipse with semi-axes ``k sqrt(λ₁)``, ``k sqrt(λ₂)`` (eigenvalues ``λ₁ ≥ λ₂``) whose
    major axis makes the angle ``½ atan2(2 cov_xy, var_x − var_y)`` with the x axis.

    Parameters
    ----------
    var_x, var_y, cov_xy : array_like, shape (...)
        Covariance entries (km²).
    k : float
        Number of standard deviations.

    Returns
    -------
    a, b : ndarray, shape (...)
        Semi-major and semi-minor axes (km), ``a ≥ b ≥ 0``.
    angle : ndarray, shape (...)
        Major axis direction (rad, counter-clockwise from east, in (−π/2, π/2]).
    """
    vx, vy, c = (np.asarray(a, dtype=float) for a in (var_x, var_y, cov_xy))
    mean = 0.5 * (vx + vy)
    half = np.hypot(0.5 * (vx - vy), c)
    # Rounding can push the small eigenvalue of a near-singular P a hair below zero.
    lam1, lam2 = mean + half, np.maximum(mean - half, 0.0)
    return k * np.sqrt(lam1), k * np.sqrt(lam2), 0.5 * np.arctan2(2.0 * c, vx - vy)


def _extent(points: Sequence[NDArray[np.float64]]) -> list[float]:
    xy = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in points])
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = _MARGIN * max(float(np.max(hi - lo)), 1.0)
    return [float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad)]


def _keepout_points(field: ThreatField) -> NDArray[np.float64]:
    # Centre and the four extreme points of each keep-out circle, so the discs fit.
    r = field.keepout[:, None, None]
    offsets = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=float)
    return (field.centres[:, None, :] + r * offsets[None]).reshape(-1, 2)


def _potential(field: ThreatField) -> dict[str, Any] | None:
    """The potential (20)-(22) over the threats' d_lim box, as a grey level raster.

    Level ``t = (1 + log2(V d_lim)) / 4`` clipped to [0, 1] (``d_lim`` the largest cut-off):
    1/4 just inside a cut-off circle, 1 from ``V = 8 / d_lim`` up (d_lim/8 from an
    isolated threat), 0 where ``V = 0``; stored as uint8 ``round(255 t)``, row 0 at the
    top (largest y), zlib-compressed.
    """
    if field.n_threats == 0:
        return None
    lo = field.centres - field.d_lim[:, None]
    hi = field.centres + field.d_lim[:, None]
    xlim = (float(lo[:, 0].min()), float(hi[:, 0].max()))
    ylim = (float(lo[:, 1].min()), float(hi[:, 1].max()))
    n = _POTENTIAL_CELLS
    # Cell centres: the raster's pixel (i, j) covers one n-th of the box.
    hx, hy = (xlim[1] - xlim[0]) / (2 * n), (ylim[1] - ylim[0]) / (2 * n)
    _, _, V = potential_grid(field, (xlim[0] + hx, xlim[1] - hx), (ylim[0] + hy, ylim[1] - hy),
                             n=n)
    d_lim = float(np.max(field.d_lim))
    with np.errstate(divide="ignore"):
        t = np.where(V > 0.0, (1.0 + np.log2(np.maximum(V, 1e-300) * d_lim)) / 4.0, 0.0)
    level = np.rint(255.0 * np.clip(t, 0.0, 1.0)).astype(np.uint8)[::-1]  # row 0 = top
    return {
        "extent": [xlim[0], xlim[1], ylim[0], ylim[1]],
        "nx": n,
        "ny": n,
        "data": _b64(zlib.compress(level.tobytes(), 9)),
    }


# --------------------------------------------------------------------------- payload


def _names(ds: xr.Dataset, coord: str) -> list[str]:
    return [str(v) for v in np.atleast_1d(ds[coord].values)]


def _sig(values: ArrayLike, digits: int = 4) -> list[float | None]:
    """Rounded to ``digits`` significant digits for JSON; NaN and inf become null."""
    out: list[float | None] = []
    for v in np.asarray(values, dtype=float).ravel():
        out.append(float(f"{v:.{digits}g}") if math.isfinite(v) else None)
    return out


def _channels(ds: xr.Dataset, n: int) -> dict[str, NDArray[np.float64]]:
    """The channel values of runs ``0 .. n-1``, each (C, n, K+1)."""
    sel = ds.isel(run=slice(0, n))

    def get(name: str, *extra: str) -> NDArray[np.float64]:
        return np.asarray(sel[name].transpose("case", "run", "step", *extra).values, float)

    obs, truth = get("observer", "xy"), get("truth", "state")
    est, std = get("estimate", "state"), get("estimate_std", "state")
    cov = get("estimate_cov_xy") if "estimate_cov_xy" in ds else np.zeros(obs.shape[:-1])
    a, b, angle = error_ellipse(std[..., 0] ** 2, std[..., 1] ** 2, cov)
    return {
        "observer_x": obs[..., 0], "observer_y": obs[..., 1],
        "truth_x": truth[..., 0], "truth_y": truth[..., 1],
        "estimate_x": est[..., 0], "estimate_y": est[..., 1],
        "ellipse_a": a, "ellipse_b": b, "ellipse_angle": angle,
        "bearing": get("bearings"), "course": get("course"), "pcrlb": get("pcrlb_run"),
    }


def _other_targets(ds: xr.Dataset, n: int) -> dict[str, NDArray[np.float64]]:
    """Channels ``truth<t>_x, _y``, ``estimate<t>_x, _y`` of targets ``t = 1 .. T-1``
    (each (C, n, K+1)); empty for a single-target file. The first target's are the
    ordinary channels, with its ellipse, bearing and bound."""
    if "target" not in ds.dims:
        return {}
    sel = ds.isel(run=slice(0, n))
    out = {}
    for t in range(1, int(ds.sizes["target"])):
        for name in ("truth", "estimate"):
            v = np.asarray(sel[name].isel(target=t).transpose("case", "run", "step", "state")
                           .values, float)
            out[f"{name}{t}_x"], out[f"{name}{t}_y"] = v[..., 0], v[..., 1]
    return out


def _encode_all(values: Mapping[str, NDArray[np.float64]]) -> dict[str, Any]:
    out = {}
    specs = {spec.name: spec for spec in CHANNELS}
    # Other targets' positions (several targets) are encoded as the first target's.
    extra = [dataclasses.replace(specs[re.sub(r"\d+(?=_[xy]$)", "", name)], name=name)
             for name in values if name not in specs]
    for spec in (*CHANNELS, *extra):
        v = values[spec.name]
        # One copy when every case holds the same values (the truth: shared draws).
        if v.shape[0] > 1 and np.array_equal(v, np.broadcast_to(v[:1], v.shape),
                                              equal_nan=True):
            v = v[:1]
        out[spec.name] = encode_channel(v, spec.quanta, spec.log)
    return out


def runs_text(runs: Sequence[int], total: int) -> str:
    """``"runs 0–99 of 100 (all)"``: which runs a replay holds, for the page."""
    runs = list(runs)
    if runs == list(range(runs[0], runs[-1] + 1)) and len(runs) > 1:
        which = f"runs {runs[0]}–{runs[-1]}"
    elif len(runs) == 1:
        which = f"run {runs[0]}"
    else:
        which = "runs " + ", ".join(str(r) for r in runs)
    return f"{which} of {total}" + (" (all)" if len(runs) == total else "")


def replay_payload(
    ds: xr.Dataset,
    scenario: Scenario,
    max_runs: int = MAX_RUNS,
    max_bytes: int = MAX_BYTES,
) -> dict[str, Any]:
    """The replay's embedded data of a campaign (module notes).

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results (``results.nc`` layout) with :data:`REQUIRED_VARIABLES`.
    scenario : Scenario
        For the threats (positions, keep-out radii, cut-offs) and the time step.
    max_runs : int
        At most this many runs (the first ones) are embedded.
    max_bytes : int
        Budget of the JSON text; fewer runs are embedded when it is exceeded.

    Returns
    -------
    dict
        JSON-ready: ``format``, ``scenario``, ``steps``, ``dt_s``, ``time_s``, ``cases``
        (label, strategy, filter, colour), ``runs`` (embedded run indices), ``runs_total``,
        ``threats``, ``goal`` (the ``[mission]`` waypoint ``x``, ``y``, ``radius`` km and
        ``arrive_by_s``, or null), ``extent`` (initial view, km), ``potential`` (or null),
        ``correlation`` (whether the ellipses use ``estimate_cov_xy``), ``targets``
        (names; with several, the first target has every channel and targets
        ``t >= 1`` their positions ``truth<t>_x`` ... ``estimate<t>_y``), ``plans``
        (false: no planned paths stored), ``series`` (``rmse``, ``pcrlb`` per case over
        all runs, km) and ``channels`` (:data:`CHANNELS`).
    """
    total = int(ds.sizes["run"])
    n = max(1, min(total, max_runs))
    best = _payload(ds, scenario, n)
    if n == 1 or len(_json(best)) <= max_bytes:
        return best
    # The largest n that fits, by bisection (the size grows with n): lo fits or is 1.
    lo, hi = 1, n
    best = _payload(ds, scenario, 1)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        trial = _payload(ds, scenario, mid)
        if len(_json(trial)) <= max_bytes:
            lo, best = mid, trial
        else:
            hi = mid
    return best


def _goal(scenario: Scenario) -> dict[str, float] | None:
    """The final waypoint (km) with its radius and deadline, or None without one."""
    goal = scenario.goal()
    if goal is None:
        return None
    return {"x": float(goal[0]), "y": float(goal[1]), "radius": scenario.goal_radius_km(),
            "arrive_by_s": scenario.arrive_by_s()}


def _payload(ds: xr.Dataset, scenario: Scenario, n: int) -> dict[str, Any]:
    """The payload of :func:`replay_payload` holding runs ``0 .. n-1``."""
    strategies, filters = _names(ds, "strategy"), _names(ds, "filter")
    field = scenario.threat_field()
    targets = plots.target_names(ds)
    values = {**_channels(plots.target_view(ds, 0), n), **_other_targets(ds, n)}
    points = [np.stack([values[f"{w}_x"], values[f"{w}_y"]], axis=-1)
              for w in ("observer", "truth", *(f"truth{t}" for t in range(1, len(targets))))]
    ds = plots.target_view(ds, 0)
    return {
        "format": REPLAY_FORMAT,
        "scenario": scenario.name,
        "steps": int(ds.sizes["step"]) - 1,
        "dt_s": float(scenario.dt_s),
        "time_s": _sig(ds["time_s"].values, 9),
        "cases": [
            {"label": f"{s} × {f}", "strategy": s, "filter": f,
             "colour": plots.STRATEGY_COLOURS.get(s, "#393b79")}
            for s, f in zip(strategies, filters, strict=True)
        ],
        "runs": list(range(n)),
        "runs_total": int(ds.sizes["run"]),
        "threats": [
            {"x": float(c[0]), "y": float(c[1]), "keepout": float(r), "d_lim": float(d)}
            for c, r, d in zip(field.centres, field.keepout, field.d_lim, strict=True)
        ],
        "goal": _goal(scenario),
        "extent": _extent([*points, _keepout_points(field)]),
        "potential": _potential(field),
        "correlation": "estimate_cov_xy" in ds,
        # Several targets: their names; targets 1.. are the channels truth<t>, estimate<t>.
        "targets": targets,
        "plans": False,
        "series": {
            name: [_sig(ds[name].isel(case=c).values) for c in range(len(strategies))]
            for name in ("rmse", "pcrlb")
        },
        "channels": _encode_all(values),
    }


def _json(payload: Mapping[str, Any]) -> str:
    # "<" escaped so that no string in the data can close the <script> element.
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


# --------------------------------------------------------------------------- html


def _asset(name: str) -> str:
    return resources.files("bearingsonly").joinpath("assets", name).read_text(encoding="utf-8")


_READOUTS = (
    ("time", "time"),
    ("range", "range to target"),
    ("error", "position error"),
    ("pcrlb", "PCRLB (this run)"),
    ("ellipse", "2σ ellipse semi-axes"),
    ("threat", "nearest threat"),
    ("course", "course"),
    ("bearing", "measured bearing"),
)

_LEGEND = (
    ("observer", "observer (this case) and its path; dotted: the next leg it commanded"),
    ("others", "other cases' observers on the same run (dashed: a second filter, dotted: a third)"),
    ("truth", "true target and its path"),
    ("estimate", "estimate, its path (dashed) and 2σ error ellipse"),
    ("bearing", "measured bearing line"),
    ("threat", "threat: keep-out disc, d_lim cut-off circle (dotted), potential V (shade)"),
    ("goal", "final waypoint: its radius and a star, filled once this run's observer arrived "
             "by the deadline"),
)


def _size(n: int) -> str:
    return f"{n / 1e6:.2f} MB" if n >= 100_000 else f"{n / 1e3:.0f} kB"


def replay_section(
    ds: xr.Dataset,
    scenario: Scenario,
    *,
    max_runs: int = MAX_RUNS,
    max_bytes: int = MAX_BYTES,
) -> str:
    """The replay panel: markup, embedded data, CSS and JavaScript (module notes).

    Parameters
    ----------
    ds : xarray.Dataset
        Campaign results (``results.nc`` layout).
    scenario : Scenario
    max_runs, max_bytes : int
        Limits of the embedded data (:func:`replay_payload`).

    Returns
    -------
    str
        An HTML fragment with ``id="bo-replay"``; the JavaScript exposes the drawn state
        as ``data-*`` attributes of that element (``data-ready``, ``data-case``,
        ``data-run``, ``data-step``, ``data-time-s``, ``data-observer-x`` ... in km).
    """
    payload = replay_payload(ds, scenario, max_runs=max_runs, max_bytes=max_bytes)
    data = _json(payload)
    runs = payload["runs"]
    notes = [
        f"Embedded: {runs_text(runs, payload['runs_total'])}, {len(payload['cases'])} "
        f"case{'s' if len(payload['cases']) != 1 else ''}, {payload['steps']} steps "
        f"({_size(len(data))} of data; positions to 0.1 m).",
        "The map shows the run up to the current step; the chart below it this run's "
        "position error against the RMSE and PCRLB over all "
        f"{payload['runs_total']} runs.",
        "The results hold no planned paths (only the course flown on each leg): the dotted "
        "segment is the next leg the strategy commanded at this step.",
    ]
    if not payload["correlation"]:
        notes.append("These results have no position covariance cross term "
                     "(estimate_cov_xy): the ellipses are axis-aligned from the standard "
                     "deviations alone.")
    readouts = "".join(
        f'<dt>{html.escape(t)}</dt><dd data-readout="{k}">–</dd>' for k, t in _READOUTS
    )
    hidden = set()  # legend entries of what this campaign has not
    if len(payload["cases"]) < 2:
        hidden.add("others")
    if not payload["threats"]:
        hidden.add("threat")
    if payload["goal"] is None:
        hidden.add("goal")
    legend = "".join(
        f'<li><span class="bo-key bo-key-{k}" data-key="{k}"></span>{html.escape(t)}</li>'
        for k, t in _LEGEND if k not in hidden
    )
    steps = payload["steps"]
    return (
        f'<section id="bo-replay" class="bo-replay" data-ready="0" tabindex="-1">'
        f"<style>{_asset('replay.css')}</style>"
        + "".join(f'<p class="note">{html.escape(t)}</p>' for t in notes)
        + '<div class="bo-controls">'
        '<button type="button" data-role="play" aria-label="play">▶ play</button>'
        '<label>speed <select data-role="speed">'
        + "".join(f'<option value="{v}"{" selected" if v == 10 else ""}>{v} steps/s</option>'
                  for v in (1, 2, 5, 10, 20, 50))
        + "</select></label>"
        f'<label class="bo-slider">step <input type="range" data-role="step" min="0" '
        f'max="{steps}" value="0" step="1"></label>'
        '<label>case <select data-role="case"></select></label>'
        '<label>run <select data-role="run"></select></label>'
        '<label><input type="checkbox" data-role="compare" checked> other cases</label>'
        '<button type="button" data-role="fit">fit view</button>'
        "</div>"
        '<div class="bo-stage"><canvas data-role="map" tabindex="0" '
        'aria-label="replay map: drag to pan, wheel to zoom, double-click to fit"></canvas>'
        f'<dl class="bo-readout">{readouts}</dl></div>'
        '<canvas data-role="chart" class="bo-chart" aria-label="position error over time">'
        "</canvas>"
        f'<ul class="bo-legend">{legend}</ul>'
        '<p class="bo-status" data-role="status">Loading the replay…</p>'
        "<noscript><p>The replay needs JavaScript.</p></noscript>"
        f'<script type="application/json" id="bo-replay-data">{data}</script>'
        f"<script>{_asset('replay.js')}</script>"
        "</section>"
    )
