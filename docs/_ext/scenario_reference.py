"""Sphinx extension: the scenario-file reference, generated from the pydantic schema.

At ``builder-inited`` it writes ``_generated/scenario_keys.rst``: one table per TOML
section with every key's type, unit, default, constraint and description, all read
from :mod:`bearingsonly.config` (field annotations, their ``annotated_types``
constraints, ``Literal`` choices, defaults and attribute docstrings). A key added to
the schema appears here on the next build; one without a docstring fails the build.
"""

from __future__ import annotations

import types
import typing
from pathlib import Path
from typing import Any

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from bearingsonly import config

# Key-name suffix -> unit (the schema carries units in its key names).
_UNITS = (
    ("_km2_s3", "km²/s³"),
    ("_km_s", "km/s"),
    ("_km", "km"),
    ("_s", "s"),
    ("_deg", "degrees"),
)

_SECTIONS: tuple[tuple[str, type[BaseModel], str], ...] = (
    ("", config.Scenario, "Top level"),
    ("target", config.TargetConfig, "[target] and each of [[targets]]"),
    ("observer", config.ObserverConfig, "[observer]"),
    ("sensor", config.SensorConfig, "[sensor]"),
    ("filter", config.FilterConfig, "[filter]"),
    ("reward", config.RewardConfig, "[reward]"),
    ("planner", config.PlannerConfig, "[planner]"),
    ("threats", config.ThreatConfig, "[[threats]]"),
    ("mission", config.MissionConfig, "[mission]"),
)


def unit(name: str) -> str:
    for suffix, text in _UNITS:
        if name.endswith(suffix):
            return text
    return "—"


def _constraints(metadata: list[Any]) -> list[str]:
    out = []
    for m in metadata:
        if isinstance(m, at.Gt):
            out.append(f"> {m.gt:g}")
        elif isinstance(m, at.Ge):
            out.append(f">= {m.ge:g}")
        elif isinstance(m, at.Lt):
            out.append(f"< {m.lt:g}")
        elif isinstance(m, at.Le):
            out.append(f"<= {m.le:g}")
        elif getattr(m, "pattern", None):
            out.append(f"matches ``{m.pattern}``")
    return out


def _kind(annotation: Any, metadata: list[Any]) -> tuple[str, list[str]]:
    """(type text, constraints) of an annotation, looking through Optional/Annotated."""
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _kind(args[0], metadata)
    if origin is typing.Annotated:
        base, *extra = typing.get_args(annotation)
        inner: list[Any] = []
        for e in extra:
            inner.extend(e.metadata if isinstance(e, FieldInfo) else [e])
        return _kind(base, [*metadata, *inner])
    if origin is typing.Literal:
        return "string", ["one of " + ", ".join(f'``"{a}"``' for a in typing.get_args(annotation))]
    if origin is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return "array of tables", []
        return f"array of {len(args)} numbers", ["finite"]
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "table", []
    names = {float: "number", int: "integer", str: "string"}
    text = names.get(annotation, getattr(annotation, "__name__", str(annotation)))
    cons = _constraints(metadata)
    if annotation is float:
        cons.append("finite")
    return text, cons


def _literal(value: Any) -> str:
    if isinstance(value, tuple):
        return "``[" + ", ".join(f"{v!r}" for v in value) + "]``" if value else "``[]``"
    if isinstance(value, str):
        return f'``"{value}"``'
    return f"``{value!r}``"


def _default(field: FieldInfo, preset_key: str | None = None) -> str:
    if preset_key is not None and preset_key in config.PLANNER_PRESETS["default"]:
        # A preset key: the value the default preset gives, and the paper preset's.
        return (_literal(config.PLANNER_PRESETS["default"][preset_key]) + " (paper preset: "
                + _literal(config.PLANNER_PRESETS["paper"].get(preset_key, field.default))
                + ")")
    if field.is_required():
        return "**required**"
    if field.default_factory is not None:
        return "(table defaults)"
    value = field.default
    if value is None:
        return "(see description)"
    if value is PydanticUndefined:
        return "—"
    return _literal(value)


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def rows(model: type[BaseModel], prefix: str) -> list[tuple[str, ...]]:
    out = []
    for name, field in model.model_fields.items():
        if not field.description:
            raise ValueError(f"{model.__name__}.{name} has no docstring (its description)")
        kind, cons = _kind(field.annotation, list(field.metadata))
        key = f"{prefix}.{name}" if prefix else name
        key = key.replace("threats.", "threats[i].")
        preset_key = name if model is config.PlannerConfig else None
        out.append((f"``{key}``", kind, unit(name), _default(field, preset_key),
                    ", ".join(cons) or "—", _cell(field.description)))
    return out


def render() -> str:
    lines = []
    for prefix, model, title in _SECTIONS:
        lines += [title, "~" * len(title), ""]
        doc = (model.__doc__ or "").strip().split("\n")[0]
        if prefix:
            lines += [_cell(doc), ""]
        lines += [
            ".. list-table::",
            "   :header-rows: 1",
            "   :widths: 18 10 8 12 14 38",
            "",
            "   * - key",
            "     - type",
            "     - unit",
            "     - default",
            "     - constraint",
            "     - meaning",
        ]
        for row in rows(model, prefix):
            lines.append(f"   * - {row[0]}")
            lines += [f"     - {cell}" for cell in row[1:]]
        lines.append("")
    return "\n".join(lines)


def _write(app: Any) -> None:
    target = Path(app.srcdir) / "_generated" / "scenario_keys.rst"
    target.parent.mkdir(exist_ok=True)
    text = render()
    if not target.exists() or target.read_text(encoding="utf-8") != text:
        target.write_text(text, encoding="utf-8")


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", _write)
    return {"parallel_read_safe": True, "version": "1"}
