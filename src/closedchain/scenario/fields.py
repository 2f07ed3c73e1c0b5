"""A reference of every scenario field, generated from the schema (so that it cannot go stale).

``docs/scenarios.md`` is :func:`fields_markdown`; ``closedchain fields [PREFIX]`` prints :func:`field_rows`.
"""

from __future__ import annotations

import types
import typing
from typing import Literal, NamedTuple

from annotated_types import Ge, Gt, Le, Lt
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from .schema import Scenario


class FieldRow(NamedTuple):
    """One scenario field: its key (lists as ``[i]``), type, default, allowed values and description."""

    key: str
    type: str
    default: str
    allowed: str
    description: str


def models_in(annotation) -> list[type[BaseModel]]:
    """The schema models a field's annotation holds (itself, or inside a list, union or Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in models_in(arg)]


def _type_name(annotation) -> str:
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _type_name(typing.get_args(annotation)[0])
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(annotation) if a is not type(None))
    if origin in (list, tuple, dict):
        inner = ", ".join(_type_name(a) for a in typing.get_args(annotation) if a is not Ellipsis)
        return f"{origin.__name__}[{inner}]"
    if isinstance(annotation, type):
        return {"float": "number", "int": "integer", "bool": "true/false", "str": "text"}.get(annotation.__name__,
                                                                                          annotation.__name__)
    return str(annotation)


def _bounds(info: FieldInfo, annotation) -> str:
    marks = list(info.metadata)
    for arg in typing.get_args(annotation):
        if typing.get_origin(arg) is typing.Annotated:
            marks += [m for a in typing.get_args(arg)[1:] for m in getattr(a, "metadata", [a])]
    if typing.get_origin(annotation) is typing.Annotated:
        marks += [m for a in typing.get_args(annotation)[1:] for m in getattr(a, "metadata", [a])]
    parts = []
    for m in marks:
        for cls, sign, attr in ((Gt, ">", "gt"), (Ge, ">=", "ge"), (Lt, "<", "lt"), (Le, "<=", "le")):
            if isinstance(m, cls):
                parts.append(f"{sign} {getattr(m, attr):g}")
        if getattr(m, "allow_inf_nan", None) is False:
            parts.append("finite")
    return ", ".join(dict.fromkeys(parts))


def _default(info: FieldInfo) -> str:
    if info.default is PydanticUndefined:
        return "(required)" if info.default_factory is None else repr(info.default_factory())
    return "-" if info.default is None else repr(info.default)


def _root(kind: str) -> type[BaseModel]:
    if kind == "spatial":
        from ..spatial.scenario import SpatialScenario

        return SpatialScenario
    if kind != "planar":
        raise ValueError(f"kind must be planar or spatial (got {kind!r})")
    return Scenario


def field_rows(prefix: str = "", kind: str = "planar") -> list[FieldRow]:
    """Every field of the scenario schema of ``kind`` (planar, spatial), depth first; only those whose key starts
    with ``prefix``."""
    rows: list[FieldRow] = []

    def walk(model: type[BaseModel], base: str) -> None:
        for name, info in model.model_fields.items():
            key = f"{base}.{name}" if base else name
            annotation = info.annotation
            nested = models_in(annotation)
            if nested and typing.get_origin(annotation) is not dict:
                list_like = typing.get_origin(annotation) is list
                for sub in nested:
                    walk(sub, f"{key}[i]" if list_like else key)
                continue
            rows.append(FieldRow(key, _type_name(annotation), _default(info), _bounds(info, annotation),
                                 (info.description or "").replace("\n", " ")))

    walk(_root(kind), "")
    merged: dict[str, FieldRow] = {}
    for row in rows:  # the members of a union (the two grasp types) share some keys: one row says both
        first = merged.get(row.key)
        if first is None:
            merged[row.key] = row
        elif row.type != first.type:
            merged[row.key] = first._replace(type=f"{first.type} or {row.type}")
        elif row.description not in first.description:
            merged[row.key] = first._replace(description=f"{first.description}; or {row.description}",
                                             default=first.default if first.default == row.default
                                             else f"{first.default} or {row.default}")
    return [r for r in merged.values() if r.key.startswith(prefix)]


def fields_markdown() -> str:
    """docs/scenarios.md: the reference of every scenario field."""
    lines = [
        "# Scenario fields",
        "",
        "Every field of a scenario file, generated from the schema (`closedchain fields [PREFIX]` prints the same).",
        "Keys are as `--set` takes them; `[i]` is a list item, counted from 0. Units are in the descriptions.",
        "",
        "| key | type | default | allowed | description |",
        "|---|---|---|---|---|",
    ]
    for r in field_rows():
        cells = (r.key, r.type, r.default, r.allowed, r.description)
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    lines += [
        "",
        "## Spatial scenarios (`kind = \"spatial\"`)",
        "",
        "Arms in space welded to a box (docs/spatial.md); `closedchain fields --spatial [PREFIX]` prints the same.",
        "",
        "| key | type | default | allowed | description |",
        "|---|---|---|---|---|",
    ]
    for r in field_rows(kind="spatial"):
        cells = (r.key, r.type, r.default, r.allowed, r.description)
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"
