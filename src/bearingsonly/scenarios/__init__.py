"""Built-in scenarios: the TOML files packaged beside this module, found by name.

A built-in scenario's name is its file name without ``.toml`` (``scenario4`` is
``scenario4.toml``). :func:`resolve_scenario` is what the command line uses for its
``SCENARIO`` argument: a path to a TOML file, or the name of a built-in.

Decisions
---------
* An argument is read as a path when that path exists or ends in ``.toml``
  (so a mistyped file name gives "file not found", not "unknown scenario"); any
  other argument must be a built-in name.
* The built-ins are listed in natural order (``scenario4`` < ``scenario4b`` <
  ``scenario5`` < ``scenario10``).
* :func:`list_scenarios` reads only the ``name`` and ``description`` keys (it does not
  validate the files, so one broken file cannot hide the others); the files are
  validated when they are used.
"""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from bearingsonly.config import Scenario, ScenarioError, load_scenario, parse_scenario

__all__ = ["builtin_names", "list_scenarios", "resolve_scenario", "scenario_path"]

_SUFFIX = ".toml"


def _natural_key(name: str) -> list[int | str]:
    """``"scenario10"`` -> ``["scenario", 10, ""]`` so that numbers sort by value."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def _files() -> dict[str, Traversable]:
    """Built-in name -> packaged file."""
    root = resources.files(__name__)
    found = {
        entry.name[: -len(_SUFFIX)]: entry
        for entry in root.iterdir()
        if entry.name.endswith(_SUFFIX) and entry.is_file()
    }
    return {name: found[name] for name in sorted(found, key=_natural_key)}


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, in natural order."""
    return list(_files())


def list_scenarios() -> list[tuple[str, str]]:
    """The built-in scenarios as ``(name, description)`` pairs, in natural order.

    The description is the file's ``description`` key ("" when absent or when the
    file is not valid TOML).
    """
    out = []
    for name, entry in _files().items():
        try:
            description = tomllib.loads(entry.read_text(encoding="utf-8")).get("description", "")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError):
            description = ""
        out.append((name, " ".join(str(description).split())))
    return out


def _unknown(name: str) -> ScenarioError:
    names = ", ".join(builtin_names()) or "(none)"
    return ScenarioError(
        f"unknown scenario {name!r}: not a file, and not a built-in scenario "
        f"(built-ins: {names})"
    )


def scenario_path(name: str) -> Path:
    """The packaged TOML file of the built-in scenario ``name``.

    Raises
    ------
    ScenarioError
        For an unknown name; the message lists the built-ins.
    """
    entry = _files().get(name)
    if entry is None:
        raise _unknown(name)
    # The package is installed as files (setuptools package-data), so the entry is a path.
    return Path(str(entry))


def resolve_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario from a TOML path or a built-in name (see module notes).

    Parameters
    ----------
    name_or_path : str or Path
        ``"scenario4"``, or ``"my_runs/trap.toml"``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line: file not found, invalid file (with the dotted key), or an unknown
        built-in name (listing the built-ins).
    """
    text = str(name_or_path)
    path = Path(text)
    if isinstance(name_or_path, Path) or path.exists() or text.endswith(_SUFFIX):
        return load_scenario(path)
    entry = _files().get(text)
    if entry is None:
        raise _unknown(text)
    try:
        data = tomllib.loads(entry.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML: {exc}", source=f"{text}{_SUFFIX}") from None
    return parse_scenario(data, source=f"{text}{_SUFFIX}")
