"""Tests of the command line and of the built-in scenario registry.

Campaigns here are tiny (20 steps, fixed/random strategies, a few runs). The SIGKILL
test runs the real command in a child process, kills its whole process group with
SIGKILL mid-campaign, resumes, and compares with an uninterrupted campaign bit for bit
(wall-clock planning times excepted).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bearingsonly import cli, reproduce
from bearingsonly.config import ScenarioError, load_scenario, parse_scenario
from bearingsonly.montecarlo import (
    TIMING_SUMMARY_KEYS,
    TIMING_VARIABLES,
    load_results,
    run_campaign,
    scenario_toml,
)
from bearingsonly.scenarios import (
    _natural_key,
    builtin_names,
    list_scenarios,
    resolve_scenario,
    scenario_path,
)

SHORT = {
    "name": "short",
    "description": "short test scenario",
    "duration_s": 200.0,
    "dt_s": 10.0,
    "target": {
        "motion": "constant_velocity",
        "position_km": [30.0, 30.0],
        "velocity_km_s": [-0.01, 0.0],
    },
    "observer": {"position_km": [0.0, 0.0]},
    "threats": [{"position_km": [10.0, 8.0]}],
}


@pytest.fixture
def toml(tmp_path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(scenario_toml(parse_scenario(SHORT)))
    return path


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# --------------------------------------------------------------------------- bad input


def _bad_scenario(tmp_path: Path) -> Path:
    path = tmp_path / "bad.toml"
    text = scenario_toml(parse_scenario(SHORT))
    data = text.replace("[observer]", "[observer]\nspeed_km_s = -1.0")
    path.write_text(data)
    return path


def _bad_mission(tmp_path: Path, mission: str) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(scenario_toml(parse_scenario(SHORT)) + "\n[mission]\n" + mission + "\n")
    return path


def _goal_in_standoff(tmp_path: Path) -> Path:
    path = tmp_path / "goal.toml"
    path.write_text(
        'name = "goal"\nduration_s = 400.0\ndt_s = 10.0\n'
        '[target]\nmotion = "static"\nposition_km = [10.0, 0.0]\n'
        "[observer]\nposition_km = [0.0, 0.0]\n"
        "[mission]\ngoal_km = [10.5, 0.0]\ngoal_radius_km = 1.0\nstandoff_km = 2.0\n")
    return path


@pytest.mark.parametrize(
    ("make_args", "message"),
    [
        (lambda t, g: ["run", t / "missing.toml"], "missing.toml: file not found"),
        # 200 s at 0.1 km/s reach 20 km; the goal is 42.4 km away (radius one leg, 1 km).
        (lambda t, g: ["run", _bad_mission(t, "goal_km = [30.0, 30.0]")],
         "mission.toml: mission.arrive_by_s: 200 s is shorter than the straight-line time"),
        # A static target at (10, 0); every point of the goal disc (radius 1 km round
        # (10.5, 0)) lies within 1.5 km of it, inside the 2 km stand-off, though the goal
        # is reachable in time: no step can arrive outside the stand-off.
        (lambda t, g: ["run", _goal_in_standoff(t)],
         "goal.toml: mission.goal_km: the goal radius lies within the stand-off of the "
         "target at every step the observer could arrive by the deadline (farthest goal "
         "point 1.5 km < 2 km)"),
        (lambda t, g: ["run", _bad_mission(t, "standoff_km = 50.0")],
         "mission.toml: mission.standoff_km: the observer starts within the stand-off"),
        (lambda t, g: ["run", _bad_scenario(t)],
         "bad.toml: observer.speed_km_s: must be > 0 (got -1.0)"),
        (lambda t, g: ["run", "scenario99"], "unknown scenario 'scenario99'"),
        (lambda t, g: ["run", g, "--runs", "-3"], "--runs: must be >= 1 (got -3)"),
        (lambda t, g: ["run", g, "--runs", "many"], "--runs: must be an integer (got 'many')"),
        (lambda t, g: ["run", g, "--strategies", "mdp,zigzag"],
         "--strategies: unknown strategy 'zigzag'; choose from mdp, greedy, dopt, perpendicular, "
         "random, fixed, oracle"),
        (lambda t, g: ["run", g, "--filters", "rpf"],
         "--filters: unknown filter 'rpf'; choose from ckf, ukf, ekf, gsckf, pf"),
        (lambda t, g: ["run", g, "--strategies", "fixed,,random"], "--strategies: give a"),
        (lambda t, g: ["run", g, "--workers", "0"], "--workers: must be >= 1 (got 0)"),
        (lambda t, g: ["run", g, "--seed", "-1"], "--seed: must be >= 0 (got -1)"),
        (lambda t, g: ["run", g, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
         "--workers: not used with --scheduler"),
        # Path("") is the current directory: the campaign was written there.
        (lambda t, g: ["reproduce", "--out", ""], "--out: must name a directory"),
        # The same for report: a blank RESULTS_DIR rewrote the report of the current
        # directory's campaign.
        (lambda t, g: ["report", ""], "RESULTS_DIR: must name a directory (got '')"),
        (lambda t, g: ["report", " "], "RESULTS_DIR: must name a directory (got ' ')"),
        (lambda t, g: ["run", g, "--colour"], "unrecognized arguments: --colour"),
        (lambda t, g: [], "the following arguments are required: COMMAND"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    capsys, tmp_path, toml, make_args, message
):
    out = tmp_path / "out"
    args = make_args(tmp_path, toml)
    if args and args[0] == "run":
        args += ["--out", out]
    code, stdout, stderr = _run(capsys, *args)
    assert code == 2
    assert stdout == ""
    assert stderr.count("\n") == 1 and stderr.startswith("bearingsonly: error: ")
    assert message in stderr
    assert not out.exists()


def test_malformed_scheduler_address_is_one_line_in_a_fresh_process(tmp_path, toml):
    # In its own interpreter, so that what prints at exit is seen: a Dask client built
    # on "garbage" (no port) failed in its destructor, a traceback after the error line.
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "bearingsonly", "run", str(toml), "--scheduler", "garbage",
         "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("bearingsonly: error: --scheduler: malformed address "
                                  "'garbage': ")
    assert not out.exists()


def test_existing_campaign_needs_resume(capsys, tmp_path, toml):
    out = tmp_path / "c"
    base = ["run", toml, "--runs", "2", "--strategies", "fixed", "--workers", "1",
            "--out", out, "--no-report"]
    assert _run(capsys, *base)[0] == 0
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    code, stdout, stderr = _run(capsys, *base)
    assert code == 2 and stdout == ""
    assert "--out:" in stderr and "pass --resume" in stderr and stderr.count("\n") == 1
    code, _, stderr = _run(capsys, *base, "--seed", "4", "--resume")
    assert code == 2 and "--resume:" in stderr and "another seed" in stderr
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == stamp
    code, _, stderr = _run(capsys, *base, "--resume")
    assert code == 0 and "0 runs computed, 2 resumed" in stderr


# --------------------------------------------------------------------------- run


def test_run_writes_results_and_prints_one_table(capsys, tmp_path, toml):
    out = tmp_path / "c"
    code, stdout, stderr = _run(
        capsys, "run", toml, "--runs", "3", "--seed", "5", "--strategies", "fixed,random",
        "--filters", "ckf,ekf", "--workers", "1", "--out", out, "--no-report",
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    cases = [(c["strategy"], c["filter"]) for c in summary["cases"]]
    # Strategies outer, filters inner.
    assert cases == [("fixed", "ckf"), ("fixed", "ekf"), ("random", "ckf"), ("random", "ekf")]
    assert (summary["runs"], summary["seed"]) == (3, 5)
    lines = stdout.splitlines()
    assert lines[0].startswith("short: 3 runs, seed 5; planning limit (knows the truth): ")
    assert len(lines) == 2 + 4  # title, header, one row per case
    assert lines[2].split()[:2] == ["fixed", "ckf"]
    assert f"{summary['cases'][0]['final_rmse_km']:.4g}" in lines[2]
    assert "3 runs computed, 0 resumed" in stderr
    assert load_scenario(out / "scenario.toml").model_dump() == parse_scenario(SHORT).model_dump()
    with load_results(out) as ds:
        assert ds.sizes["case"] == 4 and ds.sizes["run"] == 3


def test_default_out_dir_is_results_scenario_name(capsys, tmp_path, toml, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, _ = _run(capsys, "run", toml, "--runs", "1", "--strategies", "fixed",
                      "--workers", "1", "--no-report")
    assert code == 0
    assert (tmp_path / "results" / "short" / "results.nc").exists()


def test_run_writes_the_report(capsys, tmp_path, toml):
    out = tmp_path / "c"
    code, _, stderr = _run(capsys, "run", toml, "--runs", "2", "--strategies", "fixed",
                           "--workers", "1", "--out", out)
    assert code == 0
    assert (out / "report.html").exists()
    assert "report:" in stderr


def _finished(runs: Path) -> list[Path]:
    if not runs.is_dir():
        return []
    return sorted(p for p in runs.iterdir() if p.name.startswith("run_") and p.suffix == ".npz")


@pytest.mark.slow
def test_sigkill_mid_campaign_then_resume_is_bit_identical(capsys, tmp_path, toml):
    runs = 40
    out = tmp_path / "killed"
    argv = ["run", str(toml), "--runs", str(runs), "--strategies", "fixed,random",
            "--filters", "ckf", "--out", str(out), "--no-report"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "bearingsonly", *argv, "--workers", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60.0
        while len(_finished(out / "runs")) < 3:
            assert proc.poll() is None, "the campaign ended before it could be killed"
            assert time.monotonic() < deadline, "no run finished within 60 s"
            time.sleep(0.002)
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI and any child: no chance to clean up
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = _finished(out / "runs")
    assert 3 <= len(done) < runs, "the kill did not land mid-campaign"
    assert not (out / "results.nc").exists()
    stamp = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in done}

    code, _, stderr = _run(capsys, *argv, "--workers", "2", "--resume")
    assert code == 0
    assert f"{runs - len(done)} runs computed, {len(done)} resumed" in stderr
    assert {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in done} == stamp
    assert not list(out.rglob("*.tmp"))

    ref = run_campaign(
        load_scenario(toml), runs=runs, seed=0, cases=[("fixed", "ckf"), ("random", "ckf")],
        workers=1, out=tmp_path / "ref",
    )
    with load_results(out) as a, load_results(ref.out) as b:
        for name in a.variables:
            if name not in TIMING_VARIABLES:
                np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    got = json.loads((out / "summary.json").read_text())
    for summary in (got, ref.summary):
        for case in summary["cases"]:
            for key in TIMING_SUMMARY_KEYS:
                case.pop(key)
    assert got == ref.summary


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _signal_mid_campaign(toml: Path, out: Path, sig: int) -> tuple[int, str, bool]:
    """Start a 2-worker campaign in its own session, send ``sig`` to the command line
    alone (not its group) once 2 runs are done; its exit status, its stderr, and whether
    any process of its group is still alive 10 s after it ended."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "bearingsonly", "run", str(toml), "--runs", "200",
         "--strategies", "fixed,random", "--filters", "ckf", "--out", str(out),
         "--no-report", "--workers", "2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True, text=True,
    )
    try:
        deadline = time.monotonic() + 60.0
        while len(_finished(out / "runs")) < 2:
            assert proc.poll() is None, "the campaign ended before the signal"
            assert time.monotonic() < deadline, "no run finished within 60 s"
            time.sleep(0.01)
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=60)
        deadline = time.monotonic() + 10.0
        while _group_alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        alive = _group_alive(proc.pid)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return proc.returncode, stderr, alive


def test_sigterm_stops_the_workers_and_keeps_finished_runs(tmp_path, toml):
    # The command line must stop its worker processes itself, which would otherwise
    # outlive it and keep computing.
    out = tmp_path / "terminated"
    code, stderr, alive = _signal_mid_campaign(toml, out, signal.SIGTERM)
    assert code == 128 + signal.SIGTERM
    assert "terminated; the finished runs are kept" in stderr
    assert not alive, "worker processes outlived the command line"
    assert 2 <= len(_finished(out / "runs")) < 200
    assert not (out / "results.nc").exists()


@pytest.mark.parametrize(("stop", "word", "status"), [
    (KeyboardInterrupt, "interrupted", 130),
    (cli._Terminated, "terminated", 128 + signal.SIGTERM),
])
def test_a_stop_before_the_campaign_prints_one_line(capsys, tmp_path, toml, monkeypatch,
                                                    stop, word, status):
    # Found by a review: Ctrl-C or SIGTERM during the resource check (before the
    # campaign's own handler) printed a traceback.
    def stopped(*args, **kwargs):
        raise stop

    monkeypatch.setattr(cli, "check_resources", stopped)
    code, stdout, stderr = _run(capsys, "run", toml, "--runs", "2", "--out", tmp_path / "o")
    assert (code, stdout, stderr) == (status, "", f"bearingsonly: error: {word}\n")
    assert not (tmp_path / "o").exists()


def test_sigkill_of_the_command_line_takes_its_workers_with_it(tmp_path, toml):
    # SIGKILL leaves the command line no chance to stop its workers, which are the
    # forkserver's children; they must notice and end (they finished their run and then
    # waited for ever, with the forkserver and the resource tracker).
    code, _, alive = _signal_mid_campaign(toml, tmp_path / "killed", signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert not alive, "worker processes outlived the command line's SIGKILL by 10 s"


# --------------------------------------------------------------------------- other commands


def test_scenarios_lists_builtins(capsys):
    code, stdout, _ = _run(capsys, "scenarios")
    assert code == 0
    lines = stdout.splitlines()
    assert [line.split()[0] for line in lines] == builtin_names()
    for line, (name, description) in zip(lines, list_scenarios(), strict=True):
        assert line.split(None, 1) == [name, description]


def test_validate(capsys, tmp_path, toml):
    assert _run(capsys, "validate", toml) == (0, f"{toml}: ok\n", "")
    bad = _bad_scenario(tmp_path)
    with pytest.raises(ScenarioError) as err:
        load_scenario(bad)
    # The one-line form of every command (it lacked the prefix).
    assert _run(capsys, "validate", bad) == (2, "", f"bearingsonly: error: {err.value}\n")
    code, _, stderr = _run(capsys, "validate", tmp_path / "none.toml")
    assert code == 2 and "file not found" in stderr
    # A goal inside a keep-out radius: the threat of SHORT at (10, 8), given 2 km.
    mission = _bad_mission(tmp_path, "goal_km = [10.5, 8.0]").read_text().replace(
        "[[threats]]", "[[threats]]\nkeepout_km = 2.0")
    (tmp_path / "mission.toml").write_text(mission)
    code, stdout, stderr = _run(capsys, "validate", tmp_path / "mission.toml")
    assert (code, stdout, stderr.count("\n")) == (2, "", 1)
    assert stderr.endswith("mission.toml: mission.goal_km: inside the keep-out radius of "
                           "threats[0] (distance 0.5 km <= 2 km)\n")
    # And a good mission validates.
    good = _bad_mission(tmp_path, "goal_km = [5.0, 5.0]\nstandoff_km = 1.0")
    assert _run(capsys, "validate", good) == (0, f"{good}: ok\n", "")


def test_reproduce_passes_its_options(capsys, tmp_path, monkeypatch):
    calls: list[dict] = []

    def fake(**kwargs):
        calls.append(kwargs)
        return tmp_path / "report.html"

    monkeypatch.setattr(reproduce, "reproduce", fake)
    code, stdout, _ = _run(capsys, "reproduce", "--runs", "7", "--workers", "2", "--seed", "3",
                           "--out", tmp_path / "r")
    assert code == 0
    assert calls == [{"runs": 7, "workers": 2, "seed": 3, "sweep_runs": None,
                      "out": tmp_path / "r"}]
    assert stdout == f"{tmp_path / 'report.html'}\n"
    code, _, stderr = _run(capsys, "reproduce", "--runs", "0")
    assert code == 2 and "--runs: must be >= 1 (got 0)" in stderr
    assert len(calls) == 1


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished 2-run campaign of the short scenario, without its report."""
    out = tmp_path_factory.mktemp("finished") / "c"
    run_campaign(parse_scenario(SHORT), runs=2, seed=0, cases=[("fixed", "ckf")], workers=1,
                 out=out)
    return out


def test_report_regenerates_from_the_files(capsys, tmp_path, finished):
    out = tmp_path / "c"
    shutil.copytree(finished, out)
    assert not (out / "report.html").exists()
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, stdout, stderr = _run(capsys, "report", out)
    assert (code, stdout, stderr) == (0, f"{out / 'report.html'}\n", "")
    page = (out / "report.html").read_text(encoding="utf-8")
    assert '<section id="bo-replay"' in page and "Embedded: runs 0–1 of 2 (all)" in page
    # The per-filter RMSE/bound ratio and NEES figures are in every report.
    assert {p.name for p in out.glob("fig_*.png")} == {
        "fig_trajectories.png", "fig_xy_error.png", "fig_fisher_information.png",
        "fig_bound_ratio.png", "fig_nees.png"}
    # Nothing was run again: every file of the campaign is as it was, byte for byte.
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert {k: after[k] for k in before} == before
    assert not list(out.glob(".*.tmp"))
    # A second time replaces the page (atomically) with the same content.
    assert _run(capsys, "report", out)[0] == 0
    assert (out / "report.html").read_text(encoding="utf-8") == page


def _edit_summary(d: Path, change) -> None:
    s = json.loads((d / "summary.json").read_text())
    change(s)
    (d / "summary.json").write_text(json.dumps(s))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda d: shutil.rmtree(d), "no such directory"),
        (lambda d: [p.unlink() for p in d.iterdir() if p.is_file()],
         "no results.nc, summary.json, scenario.toml (not a finished campaign)"),
        (lambda d: (d / "results.nc").unlink(), "no results.nc (not a finished campaign)"),
        (lambda d: _truncate(d / "results.nc"), "results.nc cannot be read"),
        (lambda d: (d / "results.nc").write_bytes(b"not netCDF"), "results.nc cannot be read"),
        (lambda d: (d / "summary.json").write_text("{"), "summary.json cannot be read"),
        (lambda d: (d / "summary.json").write_text("[]"), "summary.json is not a campaign"),
        (lambda d: (d / "summary.json").write_text('{"cases": 5}'),
         "summary.json is not a campaign"),
        (lambda d: (d / "scenario.toml").write_text("duration_s = -1\n"), "scenario.toml"),
        # Damaged inside its structure: a traceback before (AttributeError).
        (lambda d: _edit_summary(d, lambda s: s.update(cases=[1, 2])),
         "summary.json is not a campaign summary"),
    ],
)
def test_report_bad_input_exits_2_with_one_line(capsys, tmp_path, finished, damage, reason):
    out = tmp_path / "c"
    shutil.copytree(finished, out)
    damage(out)
    code, stdout, stderr = _run(capsys, "report", out)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1
    assert stderr.startswith(f"bearingsonly: error: {out}: ")
    assert reason in stderr
    assert not (out / "report.html").exists()


def test_report_needs_a_directory(capsys, tmp_path):
    code, _, stderr = _run(capsys, "report")
    assert code == 2 and "RESULTS_DIR" in stderr and stderr.count("\n") == 1
    f = tmp_path / "file"
    f.write_text("x")
    code, _, stderr = _run(capsys, "report", f)
    assert code == 2 and stderr == f"bearingsonly: error: {f}: not a directory\n"


def test_format_summary_shows_missing_values_as_dash():
    entry = {
        "strategy": "fixed", "filter": "ckf", "final_rmse_km": 1.23456, "mean_rmse_km": 2.0,
        "final_pcrlb_km": 0.5, "fisher_information": 3.0, "threat_cost": 0.0,
        "min_threat_distance_km": None, "keepout_violations": 0, "nees_mean": 4.0,
        "plan_time_ms_median": None,
    }
    text = cli.format_summary({"scenario": "s", "runs": 1, "seed": 0, "cases": [entry]})
    row = text.splitlines()[2].split()
    assert row[:3] == ["fixed", "ckf", "1.235"]
    assert row[7] == "-" and row[-1] == "-"


# --------------------------------------------------------------------------- registry


def test_registry_names_and_paths():
    assert "scenario4" in builtin_names()
    path = scenario_path("scenario4")
    assert path.name == "scenario4.toml" and path.is_file()
    assert resolve_scenario("scenario4").model_dump() == load_scenario(path).model_dump()
    assert resolve_scenario(str(path)).name == "scenario4"
    assert dict(list_scenarios())["scenario4"] == load_scenario(path).description


def test_registry_errors():
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope'.*scenario4"):
        resolve_scenario("nope")
    with pytest.raises(ScenarioError, match="unknown scenario"):
        scenario_path("nope")
    with pytest.raises(ScenarioError, match="file not found"):
        resolve_scenario("nope.toml")  # ends in .toml: read as a path


def test_natural_order():
    names = ["scenario10", "scenario4b", "scenario5", "scenario4", "scenario1"]
    assert sorted(names, key=_natural_key) == [
        "scenario1", "scenario4", "scenario4b", "scenario5", "scenario10"
    ]


def test_a_closed_stdout_stops_quietly_with_the_sigpipe_status():
    # `bearingsonly scenarios | head -1`: the reader closes the pipe. With unbuffered
    # output (PYTHONUNBUFFERED, as on the CI machine) the next print met the closed pipe
    # and the command printed a BrokenPipeError traceback. The read end is closed before
    # the interpreter starts, so the first print fails every time.
    read, write = os.pipe()
    os.close(read)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run([sys.executable, "-m", "bearingsonly", "scenarios"], stdout=write,
                          stderr=subprocess.PIPE, text=True, env=env, timeout=120, check=False)
    os.close(write)
    assert proc.returncode == 128 + signal.SIGPIPE
    assert proc.stderr == ""


def test_report_that_cannot_be_written_exits_2(capsys, tmp_path, finished):
    # report.html taken by a directory: IsADirectoryError at the atomic rename was a
    # traceback.
    out = tmp_path / "c"
    shutil.copytree(finished, out)
    (out / "report.html").unlink(missing_ok=True)
    (out / "report.html").mkdir()
    code, stdout, stderr = _run(capsys, "report", out)
    assert code == 2 and stdout == "" and stderr.count("\n") == 1
    assert stderr.startswith(f"bearingsonly: error: {out}: cannot write the report: ")
    assert not list(out.glob(".*.tmp"))


def test_out_that_cannot_be_created_exits_2_with_one_line(capsys, tmp_path, toml):
    # A file on the --out path: NotADirectoryError from mkdir was a traceback.
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "sub"
    code, _, stderr = _run(capsys, "run", toml, "--runs", "1", "--strategies", "fixed",
                           "--workers", "1", "--no-report", "--out", out)
    assert code == 2 and stderr.count("\n") == 1
    assert stderr.startswith(f"bearingsonly: error: --out: cannot create {out}: ")


def test_too_many_actions_is_one_line_naming_the_key(tmp_path, capsys):
    # observer.actions = 2**31 made `validate` allocate 16 GiB (OOM-killed); 10**12 a
    # traceback. The schema caps it at one turn per degree of ±180°.
    f = tmp_path / "many.toml"
    f.write_text('name = "many"\nduration_s = 60.0\ndt_s = 10.0\n[target]\n'
                 'motion = "static"\nposition_km = [10.0, 10.0]\n[observer]\n'
                 'position_km = [0.0, 0.0]\nactions = 2147483648\n')
    code, _, stderr = _run(capsys, "validate", f)
    assert code == 2 and stderr.count("\n") == 1
    assert "observer.actions" in stderr and "361" in stderr


def test_an_empty_filter_list_is_an_error_as_an_empty_strategy_list(capsys, toml):
    # --filters "" silently meant the scenario's filter, while --strategies "" was an error.
    for option in ("--filters", "--strategies"):
        code, _, stderr = _run(capsys, "run", toml, "--runs", "1", option, "")
        assert code == 2 and stderr.count("\n") == 1
        assert f"{option}: give a comma-separated list of names" in stderr
