"""Loading scenarios: built-in names or TOML files, ``extends``, ``--set`` overrides, clear errors."""

from __future__ import annotations

import copy
import difflib
import functools
import os
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .schema import Scenario


class ScenarioError(ValueError):
    """A scenario that cannot be used: the message names the field and what is allowed."""


KINDS = ("planar", "spatial")
"""The kinds of scenario: planar arms (the paper's; no ``kind`` key) and arms in space (``kind = "spatial"``)."""


@functools.lru_cache(maxsize=None)
def _builtin_kinds() -> dict[str, str]:
    folder = resources.files("closedchain") / "scenarios"
    out = {}
    for p in folder.iterdir():
        if p.name.endswith(".toml"):
            out[p.name[: -len(".toml")]] = str(tomllib.loads(p.read_text(encoding="utf-8")).get("kind", "planar"))
    return out


def builtin_names(kind: str = "planar") -> list[str]:
    """Names of the built-in scenarios of ``kind`` (planar, spatial, or all), sorted."""
    if kind not in (*KINDS, "all"):
        raise ValueError(f"builtin_names: kind must be one of {', '.join(KINDS)} or all (got {kind!r})")
    return sorted(n for n, k in _builtin_kinds().items() if kind in ("all", k))


def _builtin_text(name: str) -> str:
    return (resources.files("closedchain") / "scenarios" / f"{name}.toml").read_text()


MAX_EXTENDS = 16
"""The longest chain of ``extends`` a scenario may have [-]."""


def _parse_toml(text: str, origin: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{origin}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{origin}: not a scenario: its arrays or tables are nested too deeply") from None


def _read_scenario_file(path: Path, origin: str) -> str:
    """The text of a scenario file, or a clear ScenarioError (unreadable, not UTF-8)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"scenario file {origin!r}: cannot be read ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"scenario file {origin!r}: is not UTF-8 text (byte {exc.start}); TOML files are "
                            "UTF-8") from None


def _merge(base: dict[str, Any], over: dict[str, Any], replaced: list[str] | None = None,
           prefix: str = "") -> dict[str, Any]:
    """Deep merge: tables merge key by key, every other value (lists included) replaces.

    ``replaced`` collects the keys of lists that ``over`` replaced as a whole (for error messages).
    """
    out = copy.deepcopy(base)
    for key, value in over.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value, replaced, path)
        else:
            if replaced is not None and isinstance(value, list) and isinstance(out.get(key), list):
                replaced.append(path)
            out[key] = copy.deepcopy(value)
    return out


_REPLACED = "__replaced_lists__"  # where raw_scenario notes, for validate's messages, the lists extends replaced
_ORIGINS = "__origins__"  # where raw_scenario notes which file of an extends chain set each value
COMMAND_LINE = "the command line"
"""The origin of a value given with --set (or varied by a sweep)."""


def _leaf_locations(value: Any, where: str = "") -> list[str]:
    """Locations (as error messages write them: ``arms[0].links[1].mass``) of the values in a scenario dict."""
    if isinstance(value, dict):
        return [loc for k, v in value.items() for loc in _leaf_locations(v, f"{where}.{k}" if where else str(k))]
    if isinstance(value, list) and any(isinstance(v, dict | list) for v in value):
        return [loc for i, v in enumerate(value) for loc in _leaf_locations(v, f"{where}[{i}]")]
    return [where]


def _under(loc: str, path: str) -> bool:
    return loc == path or loc.startswith((path + ".", path + "["))


def _origin_of(loc: str, origins: dict[str, str]) -> str | None:
    """The origin noted for ``loc`` or for the nearest value that holds it (a list for its items)."""
    while loc:
        if loc in origins:
            return origins[loc]
        cut = max(loc.rfind("."), loc.rfind("["))
        loc = loc[:cut] if cut > 0 else ""
    return None


FILE_FIELDS = (("controller", "nn", "weights"), ("controller", "ilc", "feedforward"),
               ("controller", "adaptive", "initial"))
"""Fields that name files; in a scenario file a relative path is relative to that file's folder."""


def _resolve_file_paths(data: dict[str, Any], folder: Path) -> None:
    """Make the relative file paths of a scenario file's own fields relative to where the file is."""
    if data.get("kind") == "spatial":
        from ..spatial.scenario import resolve_urdf_paths

        resolve_urdf_paths(data, folder)
    for keys in FILE_FIELDS:
        node: Any = data
        for k in keys[:-1]:
            node = node.get(k) if isinstance(node, dict) else None
        if isinstance(node, dict) and isinstance(node.get(keys[-1]), str):
            value = Path(node[keys[-1]])
            if not value.is_absolute():
                node[keys[-1]] = str(folder / value)


def raw_scenario(name_or_path: str | Path, _seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """The scenario as a plain dict after resolving ``extends`` (no validation yet)."""
    key = str(name_or_path)
    if key in _seen:
        raise ScenarioError(f"extends: circular chain {' -> '.join((*_seen, key))}")
    if len(_seen) >= MAX_EXTENDS:
        raise ScenarioError(f"extends: the chain {_seen[0]} -> ... is longer than {MAX_EXTENDS} files")
    path = Path(key)
    try:
        is_file = path.is_file()
        looks_like_file = path.suffix == ".toml" or path.exists()
    except OSError as exc:  # e.g. a name too long for the file system
        raise ScenarioError(f"scenario {key[:80]!r}: not a usable file name ({exc.strerror or exc})") from None
    if looks_like_file:
        if not is_file:
            raise ScenarioError(f"scenario file {key!r} does not exist")
        data = _parse_toml(_read_scenario_file(path, key), key)
        _resolve_file_paths(data, path.parent)
    elif key in builtin_names("all"):
        data = _parse_toml(_builtin_text(key), f"built-in scenario {key!r}")
    else:
        raise ScenarioError(
            f"unknown scenario {key!r}: give a .toml file or one of the built-ins: {', '.join(builtin_names('all'))}"
        )
    parent = data.pop("extends", None)
    own = {loc: key for loc in _leaf_locations(data)}
    if parent is not None:
        if not isinstance(parent, str):
            raise ScenarioError(f"{key}: extends must be a scenario name or file (a string)")
        if looks_like_file and not Path(parent).is_absolute() and parent not in builtin_names("all"):
            parent = os.path.normpath(path.parent / parent)  # a file is relative to the file that names it
        parent_data = raw_scenario(parent, (*_seen, key))
        notes = list(parent_data.pop(_REPLACED, []))
        found: list[str] = []
        data = _merge(parent_data, data, found)
        notes += [(p, key, str(parent)) for p in found]
        if notes:
            data[_REPLACED] = notes
        inherited = {loc: origin for loc, origin in parent_data.pop(_ORIGINS, {}).items()
                     if not any(_under(loc, p) for p in found)}
        own = {**inherited, **own}
    data[_ORIGINS] = own
    return data


_INDEX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]$")


def _split_key(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for piece in key.split("."):
        m = _INDEX.match(piece)
        if m:
            parts.extend([m.group(1), int(m.group(2))])
        elif piece.isdigit():
            parts.append(int(piece))
        elif piece:
            parts.append(piece)
        else:
            raise ScenarioError(f"--set {key!r}: empty part in the key")
    return parts


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``key=value`` overrides (dotted keys, list items as ``arms[1]`` or ``arms.1``; values in TOML syntax)."""
    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value, e.g. controller.est_scale=0.5")
        key, _, text = item.partition("=")
        parts = _split_key(key.strip())
        origins = out.get(_ORIGINS)
        if isinstance(origins, dict):
            where = _location(tuple(parts))
            for loc in [loc for loc in origins if _under(loc, where)]:
                del origins[loc]
            origins[where] = COMMAND_LINE
        node: Any = out
        for depth, part in enumerate(parts[:-1]):
            nxt = parts[depth + 1]
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise ScenarioError(f"--set {key}: index {part} out of range")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise ScenarioError(f"--set {key}: {part!r} is not a table")
                node = node.setdefault(part, [] if isinstance(nxt, int) else {})
        last = parts[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise ScenarioError(f"--set {key}: index {last} out of range")
            node[last] = _parse_value(text.strip())
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {key}: cannot set {last!r} inside a non-table")
            node[last] = _parse_value(text.strip())
    return out


# pydantic names the member of a union that it tried (``float``, ``list[float]``, ``rolling_palm``) in an error's
# location; those are not keys a user wrote
_UNION_TAG = re.compile(r"^(float|int|bool|str|list\[.*\]|tuple\[.*\]|function-.*|constrained-.*|rolling_palm|weld)$")


def _location(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _UNION_TAG.match(str(part)):
            continue
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def _fields_at(loc: tuple[Any, ...], root: type = Scenario) -> list[str]:
    """The field names a scenario (of schema ``root``) allows at the table that holds ``loc``'s last key."""
    from .fields import models_in

    current = [root]
    for part in loc[:-1]:
        if isinstance(part, int) or _UNION_TAG.match(str(part)):
            continue
        current = [m for model in current if part in model.model_fields
                   for m in models_in(model.model_fields[part].annotation)]
    return sorted({name for model in current for name in model.model_fields})


def _message(err: dict, root: type = Scenario) -> str:
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "string_pattern_mismatch":  # the scenario name, which becomes a folder name
        return ("allowed are letters, digits and _ . + -, starting with a letter or digit, so that it names a folder "
                f"inside results/ (got {err.get('input')!r})")
    if err["type"] == "extra_forbidden":
        allowed = _fields_at(tuple(err["loc"]), root)
        close = difflib.get_close_matches(str(err["loc"][-1]), allowed, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        return f"unknown field; {hint}allowed here: {', '.join(allowed)}"
    if "input" in err and err["type"] not in ("missing",) and not isinstance(err["input"], dict | list):
        return f"{msg} (got {err['input']!r})"
    return msg


def format_validation_error(exc: ValidationError, origin: str, origins: dict[str, str] | None = None,
                            named: str = "", root: type = Scenario) -> str:
    """One line per bad field; a value that came from another file of an extends chain (or from --set) says where."""
    lines = [f"invalid scenario {origin}:"]
    seen: dict[str, list[str]] = {}
    for err in exc.errors():
        where = _location(err["loc"])
        msg = _message(err, root)
        source = _origin_of(where, origins or {})
        if source is not None and source != named and err["type"] != "missing":
            msg += f" [from {source}]" if source == COMMAND_LINE else f" [from {source}, via extends]"
        if err["type"] == "union_tag_invalid":  # a discriminated union: the bad value is the discriminator field
            ctx = err.get("ctx", {})
            where += "." + str(ctx.get("discriminator", "type")).strip("'")
            msg = f"allowed are {ctx.get('expected_tags', '')} (got {ctx.get('tag', '')!r})"
        if msg not in seen.setdefault(where, []):
            seen[where].append(msg)
    for where, msgs in seen.items():
        # a union field (a number or a list) reports each member's complaint; one line says both
        lines.append(f"  {where}: " + "; or ".join(msgs))
    return "\n".join(lines)


def validate(data: dict[str, Any], origin: str = "") -> Scenario:
    """Validate a scenario dict; raise :class:`ScenarioError` naming every bad field.

    If a bad field lies in a list that an ``extends`` chain replaced as a whole, the message says so and how to
    change one item instead.
    """
    data = dict(data)
    notes = data.pop(_REPLACED, [])
    origins = data.pop(_ORIGINS, {})
    root: type = Scenario
    if "kind" in data and data["kind"] not in ("planar", None):
        from ..spatial.scenario import SpatialScenario

        root = SpatialScenario
    elif data.get("kind") == "planar":
        data.pop("kind")
    try:
        return root.model_validate(data)
    except ValidationError as exc:
        text = format_validation_error(exc, origin or data.get("name", "scenario"), origins, origin, root)
        bad = {_location(err["loc"]) for err in exc.errors()}
        for path, child, parent in notes:
            if any(loc == path or loc.startswith((path + ".", path + "[")) for loc in bad):
                text += (f"\n  note: {child} extends {parent}, and its `{path}` replaced {parent}'s whole list (extends "
                         "merges tables key by key but replaces lists); give every item in full, or change one item "
                         f"with --set, e.g. --set \"{path}[0].<field>=<value>\" (see `closedchain show {parent}`)")
        raise ScenarioError(text) from None


def load_scenario(name_or_path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load a built-in scenario by name or a TOML file, apply ``key=value`` overrides, and validate."""
    data = apply_overrides(raw_scenario(name_or_path), list(overrides))
    return validate(data, str(name_or_path))
