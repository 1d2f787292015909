"""The campaign directory: its file names, manifest, lock and run files.

Every file is written atomically (:mod:`bearingsonly.atomic`), so a campaign killed at
any moment leaves only whole files and loses only its unfinished runs.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import re
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bearingsonly.atomic import atomic_write, stale_temporaries
from bearingsonly.config import Scenario
from bearingsonly.montecarlo.errors import CampaignError
from bearingsonly.montecarlo.hashing import scenario_hash
from bearingsonly.montecarlo.records import LIMIT_VARIABLES, RUN_VARIABLES

__all__ = ["RunStore", "check_out_dir", "count_run_files", "locked", "manifest"]

_FORMAT = "bearingsonly-campaign/1"
_MANIFEST = "manifest.json"
_SCENARIO = "scenario.toml"
_RESULTS = "results.nc"
_SUMMARY = "summary.json"
_RUNS = "runs"
_LOCK = ".lock"
_RUN_FILE = re.compile(r"^run_(\d{6,})\.npz$")


def manifest(scenario: Scenario, seed: int, cases: Sequence[tuple[str, str]]) -> dict[str, Any]:
    return {
        "format": _FORMAT,
        "scenario": scenario.name,
        "scenario_sha256": scenario_hash(scenario),
        "seed": seed,
        "cases": [list(c) for c in cases],
        "steps": scenario.steps,
    }


def _has_run_files(runs_dir: Path) -> bool:
    if not runs_dir.is_dir():
        return False
    return any(_RUN_FILE.match(p.name) for p in runs_dir.iterdir())


def count_run_files(out: str | Path) -> int:
    """Run files in the campaign directory ``out`` (named like one; not validated)."""
    runs_dir = Path(out) / _RUNS
    if not runs_dir.is_dir():
        return 0
    return sum(1 for p in runs_dir.iterdir() if _RUN_FILE.match(p.name))


def check_out_dir(
    out: str | Path,
    scenario: Scenario,
    seed: int,
    cases: Sequence[tuple[str, str]],
    resume: bool,
) -> Path:
    """Check that a campaign may write into ``out`` (see the module's decisions).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    CampaignError
        ``key = "out"`` when ``out`` is not a directory or already holds a campaign
        (without ``resume``); ``key = "resume"`` when its manifest does not match.
    """
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise CampaignError("out", f"{d} exists and is not a directory")
    manifest_path = d / _MANIFEST
    held = [
        name
        for name, present in (
            (_MANIFEST, manifest_path.exists()),
            (f"{_RUNS}/", _has_run_files(d / _RUNS)),
            (_RESULTS, (d / _RESULTS).exists()),
            (_SUMMARY, (d / _SUMMARY).exists()),
        )
        if present
    ]
    if not held:
        return d
    if not resume:
        raise CampaignError(
            "out",
            f"{d} already holds a campaign ({', '.join(held)}); pass --resume to continue "
            "it, or choose another --out",
        )
    if not manifest_path.exists():
        raise CampaignError(
            "resume", f"{d} holds {', '.join(held)} but no {_MANIFEST}: cannot check it"
        )
    try:
        old = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CampaignError("resume", f"cannot read {manifest_path}: {exc}") from None
    new = manifest(scenario, seed, cases)
    for key, what in (
        ("format", "file format"),
        ("scenario_sha256", "scenario"),
        ("seed", "seed"),
        ("cases", "cases"),
    ):
        if old.get(key) != new[key]:
            shown = {"scenario_sha256": f"{old.get('scenario')!r} with other values"}
            was = shown.get(key, repr(old.get(key)))
            raise CampaignError(
                "resume", f"{d} holds a campaign with another {what} (it has {was})"
            )
    return d


class RunStore:
    """The ``runs/`` directory: one ``.npz`` per finished run, written atomically."""

    def __init__(self, directory: Path, cases: Sequence[tuple[str, str]]) -> None:
        self.dir = directory
        self.cases = np.array([f"{s}/{f}" for s, f in cases])

    def path(self, run: int) -> Path:
        return self.dir / f"run_{run:06d}.npz"

    def save(self, run: int, record: Mapping[str, NDArray[Any]]) -> None:
        arrays = {**record, "run": np.int64(run), "cases": self.cases}
        atomic_write(self.path(run), lambda fh: np.savez(fh, **arrays))

    def load(self, run: int) -> dict[str, NDArray[Any]]:
        with np.load(self.path(run), allow_pickle=False) as npz:
            return {name: npz[name] for name in (*RUN_VARIABLES, *LIMIT_VARIABLES)}

    def _valid(self, run: int) -> bool:
        """Whether run ``run``'s file is complete: every array reads back (its CRC holds),
        for this campaign's run and cases. A damaged file counts as unfinished, and is
        computed again."""
        try:
            with np.load(self.path(run), allow_pickle=False) as npz:
                if not ({*RUN_VARIABLES, *LIMIT_VARIABLES} <= set(npz.files)
                        and int(npz["run"]) == run
                        and np.array_equal(npz["cases"], self.cases)):
                    return False
                for name in npz.files:  # reading checks every member's CRC
                    npz[name]
                return True
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return False

    def finished(self, runs: int) -> list[int]:
        """Indices ``< runs`` with a valid run file; stale temporary files are removed."""
        for p in stale_temporaries(self.dir, "run_*"):  # left by a killed campaign
            p.unlink(missing_ok=True)
        found = []
        for p in self.dir.iterdir():
            m = _RUN_FILE.match(p.name)
            if m and int(m.group(1)) < runs and self._valid(int(m.group(1))):
                found.append(int(m.group(1)))
        return sorted(found)


@contextlib.contextmanager
def locked(directory: Path) -> Iterator[None]:
    fh = (directory / _LOCK).open("a")
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CampaignError(
                "out", f"another campaign is running in {directory} right now"
            ) from None
        yield
    finally:
        fh.close()  # closing releases the lock (as does the death of the process)
