"""The ``bearingsonly`` command line.

Commands::

    bearingsonly run SCENARIO [--runs N] [--seed S] [--strategies mdp,random,fixed]
                     [--filters ckf,gsckf,pf] [--workers W] [--scheduler ADDRESS] [--out DIR]
                     [--resume] [--no-report]
    bearingsonly scenarios
    bearingsonly validate FILE
    bearingsonly reproduce [--runs 100] [--out DIR] [--workers W] [--seed S] [--sweep-runs N]
    bearingsonly report RESULTS_DIR

``SCENARIO`` is a TOML path or a built-in name (``bearingsonly scenarios`` lists them).
``validate`` checks the values and that one run of the scenario fits in memory (the
limits of :mod:`bearingsonly.montecarlo.resources`); ``run`` checks the whole
campaign's memory and disk the same way. ``run`` shows a progress bar on standard
error when it is a terminal and prints one summary table on standard output at the
end; its files are described in :mod:`bearingsonly.montecarlo`. After the campaign
it writes the HTML report (:func:`bearingsonly.report.write_report`) unless
``--no-report`` is given. ``report`` writes that report again (figures, tables,
replay) from a finished campaign's files, running nothing, and prints its path.

Exit status: 0 on success; 2 for bad input (a missing or invalid scenario, a bad
option value, an unknown strategy or filter, an out directory that already holds a
campaign without ``--resume``, an unreachable scheduler, a campaign whose arrays or
files would not fit in memory or on disk, a ``report`` directory that is not a
readable finished campaign), reported in one line on standard error before anything
is written; 1 when a run fails (the finished runs are
kept: continue with ``--resume``); 130 when interrupted (Ctrl-C) and 143 when
terminated (SIGTERM): both stop the worker processes first and keep the finished runs;
141 when the reader of standard output closed it (``bearingsonly scenarios | head -1``).

Decision: ``--workers`` and ``--scheduler`` exclude each other (with a cluster its
workers run the campaign), rather than one silently ignoring the other.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from bearingsonly.config import ScenarioError
from bearingsonly.filters import FILTERS
from bearingsonly.montecarlo import (
    CampaignError,
    RunError,
    check_cases,
    check_out_dir,
    check_resources,
    default_out_dir,
    run_campaign,
)
from bearingsonly.montecarlo.resources import check_run_fits, starting_workers
from bearingsonly.montecarlo.store import count_run_files
from bearingsonly.planning.strategies import REFERENCE_STRATEGIES, STRATEGIES
from bearingsonly.scenarios import list_scenarios, resolve_scenario

__all__ = ["format_summary", "main"]

_PROG = "bearingsonly"

# CampaignError keys that are command-line options (the others are scenario keys).
_OPTIONS = frozenset(
    {"runs", "seed", "workers", "scheduler", "out", "resume", "strategies", "filters", "cases"}
)


class _UsageError(Exception):
    """A command-line mistake: one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) raised instead of exiting."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see {self.prog} --help)")


def _fail(message: str, status: int = 2) -> int:
    print(f"{_PROG}: error: {' '.join(message.split())}", file=sys.stderr)
    return status


def _int(option: str, text: str | None, minimum: int) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise _UsageError(f"{option}: must be an integer (got {text!r})") from None
    if value < minimum:
        raise _UsageError(f"{option}: must be >= {minimum} (got {value})")
    return value


def _directory(option: str, text: str) -> Path:
    # Path("") is the current directory: a blank name would write (or rewrite) there.
    if not text.strip():
        raise _UsageError(f"{option}: must name a directory (got {text!r})")
    return Path(text)


def _out(text: str | None) -> Path | None:
    return None if text is None else _directory("--out", text)


def _names(option: str, text: str, registry: Mapping[str, Any], what: str) -> list[str]:
    names = [part.strip() for part in text.split(",")]
    if not any(names) or not all(names):
        raise _UsageError(f"{option}: give a comma-separated list of names (got {text!r})")
    for name in names:
        if name not in registry:
            raise _UsageError(
                f"{option}: unknown {what} {name!r}; choose from {', '.join(registry)}"
            )
    if len(set(names)) != len(names):
        raise _UsageError(f"{option}: a name is listed twice (got {text!r})")
    return names


# --------------------------------------------------------------------------- table


_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("final_rmse_km", "final RMSE", "km"),
    ("final_error_p95_km", "p95 err", "km"),
    ("final_error_max_km", "max err", "km"),
    ("mean_rmse_km", "mean RMSE", "km"),
    ("final_pcrlb_km", "final PCRLB", "km"),
    ("planning_efficiency", "PCRLB/limit", ""),
    ("objective_median", "objective (23)", ""),
    ("min_range_median_km", "min range", "km"),
    ("diverged_runs", "diverged", ""),
    ("threat_cost", "threat cost", ""),
    ("min_threat_distance_km", "min threat dist", "km"),
    ("keepout_violations", "keep-out viol.", ""),
    ("goal_reached_runs", "goal reached", ""),
    ("goal_miss_max_km", "goal miss max", "km"),
    ("standoff_violations", "stand-off viol.", ""),
    ("nees_mean", "NEES", ""),
    ("plan_time_ms_median", "plan time", "ms"),
)

_MISSION_KEYS = frozenset({"goal_reached_runs", "goal_miss_max_km", "standoff_violations"})


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"


def _strategy_label(name: str) -> str:
    """``oracle`` knows the truth: it is the planning limit flown, not a strategy."""
    return "oracle (limit)" if name in REFERENCE_STRATEGIES else name


def format_summary(summary: Mapping[str, Any]) -> str:
    """The summary table printed by ``bearingsonly run`` (one row per case)."""
    # The mission's columns only where a case has them (a scenario with a [mission]).
    columns = [col for col in _COLUMNS
               if col[0] not in _MISSION_KEYS or any(col[0] in c for c in summary["cases"])]
    head = ["strategy", "filter", *(f"{t} [{u}]" if u else t for _, t, u in columns)]
    rows = [
        [_strategy_label(str(c["strategy"])), str(c["filter"]),
         *(_cell(c.get(k)) for k, _, _ in columns)]
        for c in summary["cases"]
    ]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(cells: Sequence[str]) -> str:
        left = [cells[i].ljust(widths[i]) for i in range(2)]
        right = [cells[i].rjust(widths[i]) for i in range(2, len(cells))]
        return "  ".join(left + right).rstrip()

    title = f"{summary['scenario']}: {summary['runs']} runs, seed {summary['seed']}"
    if summary.get("limit_final_pcrlb_km") is not None:
        title += (
            f"; planning limit (knows the truth): final PCRLB "
            f"{_cell(summary['limit_final_pcrlb_km'])} km, closest range "
            f"{_cell(summary['limit_min_range_km'])} km"
        )
    return "\n".join([title, line(head), *(line(r) for r in rows)])


# --------------------------------------------------------------------------- commands


def _cmd_run(args: argparse.Namespace) -> int:
    try:
        scenario = resolve_scenario(args.scenario)
        runs = _int("--runs", args.runs, 1)
        seed = _int("--seed", args.seed, 0)
        workers = _int("--workers", args.workers, 1)
        if workers is not None and args.scheduler is not None:
            raise _UsageError("--workers: not used with --scheduler (the cluster's workers run)")
        strategies = _names("--strategies", args.strategies, STRATEGIES, "strategy")
        filters = _names("--filters",
                         scenario.filter.name if args.filters is None else args.filters,
                         FILTERS, "filter")
        cases = check_cases((s, f) for s in strategies for f in filters)
        out = _out(args.out) or default_out_dir(scenario)
        check_out_dir(out, scenario, seed, cases, args.resume)
        local = args.scheduler is None
        existing = count_run_files(out) if args.resume else 0
        check_resources(
            scenario, runs, len(cases),
            starting_workers(workers or len(os.sched_getaffinity(0)), runs, existing)
            if local else 1, out, existing_runs=existing, local=local,
        )
    except ScenarioError as exc:
        return _fail(str(exc))
    except CampaignError as exc:
        return _fail(_campaign_message(exc, args.scenario))

    from tqdm import tqdm

    bar = tqdm(
        total=runs, unit="run", desc=scenario.name, file=sys.stderr,
        disable=not sys.stderr.isatty(), dynamic_ncols=True,
    )

    def progress(done: int, total: int) -> None:
        bar.update(done - bar.n)

    try:
        with bar:
            result = run_campaign(
                scenario, runs=runs, seed=seed, cases=cases, workers=workers,
                scheduler=args.scheduler, out=out, resume=args.resume, progress=progress,
            )
    except CampaignError as exc:
        return _fail(_campaign_message(exc, args.scenario))
    except RunError as exc:
        return _fail(f"{exc}; the finished runs are kept in {out} (continue with --resume)", 1)
    except KeyboardInterrupt as exc:
        _fail(f"{_stop_word(exc)}; the finished runs are kept in {out} (continue with --resume)")
        return _stop_status(exc)
    print(
        f"{_PROG}: {result.computed} runs computed, {result.reused} resumed; results in {out}",
        file=sys.stderr,
    )
    if not args.no_report:
        _report(out)
    print(format_summary(result.summary))
    return 0


def _campaign_message(exc: CampaignError, scenario: str) -> str:
    """``--runs: ...`` for an option; ``<scenario>: duration_s: ...`` for a scenario key."""
    if exc.key in _OPTIONS:
        return f"--{exc.key}: {exc.reason}"
    return f"{scenario}: {exc.key}: {exc.reason}"


def _report(out: Path) -> None:
    from bearingsonly.report import write_report  # here: matplotlib loads in ~1 s

    path = write_report(out)
    print(f"{_PROG}: report: {path}", file=sys.stderr)


def _cmd_scenarios(args: argparse.Namespace) -> int:
    items = list_scenarios()
    width = max([0, *(len(name) for name, _ in items)])
    for name, description in items:
        print(f"{name.ljust(width)}  {description}".rstrip())
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    try:
        scenario = resolve_scenario(args.file)
        check_run_fits(scenario)
    except ScenarioError as exc:
        return _fail(str(exc))
    except CampaignError as exc:  # valid values, but one run would not fit in memory
        return _fail(f"{args.file}: {exc.key}: {exc.reason}")
    print(f"{args.file}: ok")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    runs = _int("--runs", args.runs, 1)
    seed = _int("--seed", args.seed, 0)
    workers = _int("--workers", args.workers, 1)
    sweep_runs = _int("--sweep-runs", args.sweep_runs, 0)
    out = _out(args.out)
    from bearingsonly.reproduce import reproduce  # here: it loads the report's matplotlib

    kwargs: dict[str, Any] = {"runs": runs, "workers": workers, "seed": seed,
                              "sweep_runs": sweep_runs}
    if out is not None:
        kwargs["out"] = out
    try:
        path = reproduce(**kwargs)
    except ScenarioError as exc:
        return _fail(str(exc))
    except CampaignError as exc:
        return _fail(_campaign_message(exc, "scenario"))
    except RunError as exc:
        return _fail(str(exc), 1)
    except KeyboardInterrupt as exc:
        _fail(_stop_word(exc))
        return _stop_status(exc)
    print(path)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from bearingsonly.report import CampaignDirError, write_report

    d = _directory("RESULTS_DIR", args.results_dir)
    try:
        path = write_report(d)
    except CampaignDirError as exc:
        return _fail(str(exc))
    except OSError as exc:  # e.g. report.html is a directory, or the disk is read-only
        return _fail(f"{d}: cannot write the report: {exc.strerror or exc}")
    except (ValueError, TypeError, AttributeError, KeyError) as exc:
        # A summary.json edited or damaged inside its structure (a number that is a
        # string, a case that is not a table): the report cannot be drawn from it.
        return _fail(f"{d}: summary.json is not a campaign summary this version can "
                     f"report ({type(exc).__name__}: {exc})")
    print(path)
    return 0


# --------------------------------------------------------------------------- parser


def _parser() -> _Parser:
    parser = _Parser(
        prog=_PROG,
        description="Observer maneuver planning for bearing-only tracking: Monte Carlo "
        "campaigns, scenarios and reports.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    run = sub.add_parser("run", help="run a Monte Carlo campaign of a scenario")
    run.add_argument("scenario", metavar="SCENARIO", help="TOML file or built-in name")
    run.add_argument("--runs", default="100", metavar="N", help="Monte Carlo runs (100)")
    run.add_argument("--seed", default="0", metavar="S", help="root seed (0)")
    run.add_argument("--strategies", default="mdp,greedy,dopt,perpendicular,random,fixed",
                     metavar="LIST",
                     help=f"comma-separated, from {', '.join(STRATEGIES)} "
                          "(mdp,greedy,dopt,perpendicular,random,fixed; oracle flies the "
                          "planning limit, which knows the truth; scripted the scenario's "
                          "[observer] legs)")
    run.add_argument("--filters", default=None, metavar="LIST",
                     help=f"comma-separated, from {', '.join(FILTERS)} "
                     "(default: the scenario's [filter] name, ckf unless it says otherwise)")
    run.add_argument("--workers", default=None, metavar="W",
                     help="local worker processes (default: the CPU count)")
    run.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="run on a Dask distributed scheduler, e.g. tcp://host:8786")
    run.add_argument("--out", default=None, metavar="DIR",
                     help="campaign directory (default: results/<scenario name>/)")
    run.add_argument("--resume", action="store_true",
                     help="continue the campaign in --out, computing only missing runs")
    run.add_argument("--no-report", action="store_true", help="do not write report.html")
    run.set_defaults(handler=_cmd_run)

    scen = sub.add_parser("scenarios", help="list the built-in scenarios")
    scen.set_defaults(handler=_cmd_scenarios)

    val = sub.add_parser("validate", help="check a scenario file")
    val.add_argument("file", metavar="FILE")
    val.set_defaults(handler=_cmd_validate)

    rep = sub.add_parser("reproduce", help="run every built-in scenario and write the reports")
    rep.add_argument("--runs", default="100", metavar="N", help="runs per case (100)")
    rep.add_argument("--out", default=None, metavar="DIR", help="output directory")
    rep.add_argument("--workers", default=None, metavar="W", help="local worker processes")
    rep.add_argument("--seed", default="0", metavar="S", help="root seed (0)")
    rep.add_argument("--sweep-runs", default=None, metavar="N",
                     help="runs per epsilon of the trade-off sweep (runs // 10, at least 2; "
                          "0 skips it)")
    rep.set_defaults(handler=_cmd_reproduce)

    rpt = sub.add_parser("report", help="write report.html of a finished campaign again, "
                         "from its files (runs nothing)")
    rpt.add_argument("results_dir", metavar="RESULTS_DIR",
                     help="campaign directory with results.nc, summary.json, scenario.toml")
    rpt.set_defaults(handler=_cmd_report)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that it takes the same way out."""


def _stop_word(exc: KeyboardInterrupt) -> str:
    return "terminated" if isinstance(exc, _Terminated) else "interrupted"


def _stop_status(exc: KeyboardInterrupt) -> int:
    return 128 + signal.SIGTERM if isinstance(exc, _Terminated) else 130


def _raise_terminated(signum: int, frame: object) -> None:
    raise _Terminated


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Any:
    """SIGTERM stops a campaign as Ctrl-C does: the executors' clean-up terminates the
    worker processes (otherwise they outlive the command line and keep computing)."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (see module notes)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
        handler: Callable[[argparse.Namespace], int] = args.handler
        with _sigterm_as_interrupt():
            return handler(args)
    except _UsageError as exc:
        return _fail(str(exc))
    except KeyboardInterrupt as exc:
        # Ctrl-C or SIGTERM outside a campaign (loading, the checks, a report): nothing
        # is half-written (every file is written atomically), so one line, no traceback.
        _fail(_stop_word(exc))
        return _stop_status(exc)
    except BrokenPipeError:
        return _closed_stdout()


def _closed_stdout() -> int:
    """The reader of standard output went away (``bearingsonly scenarios | head -1``):
    stop quietly with the status of a process killed by SIGPIPE, as Unix tools do. Output
    still buffered would fail again at the interpreter's exit, so it goes to /dev/null."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (captured)
        pass
    finally:
        os.close(devnull)
    return 128 + signal.SIGPIPE
