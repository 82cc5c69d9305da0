"""TOML presets with a schema check: every wrong key or value gets one clear line naming it.

A schema is a dict from key to a `Field` (a typed value with optional bounds and choices) or to a
nested schema dict (a TOML table). Keys the schema does not name are errors, so a typo is caught.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PRESETS_DIR = Path(__file__).resolve().parent.parent / "presets"


class PresetError(ValueError):
    """A preset file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Field:
    """One value: its type, optional [low, high] bounds, allowed choices, whether it may be omitted.

    `kind` is one of bool, int, float, str, list (with `item` the element kind) or dict (free-form
    table whose values are `item`s, e.g. a bone map).
    """

    kind: type
    low: float | None = None
    high: float | None = None
    choices: tuple[Any, ...] | None = None
    required: bool = True
    item: type | None = None
    default: Any = None


def preset_path(kind: str, name_or_path: str | Path) -> Path:
    """presets/<kind>/<name>.toml for a preset name, or the given path when it names a .toml file."""
    path = Path(name_or_path)
    return path if path.suffix == ".toml" else PRESETS_DIR / kind / f"{name_or_path}.toml"


def load_preset(path: str | Path, schema: dict[str, Any]) -> dict[str, Any]:
    """Read a TOML file and check it against `schema`; returns the values with defaults filled in."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise PresetError(f"{path}: preset file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise PresetError(f"{path}: cannot read the preset ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise PresetError(f"{path}: not valid TOML ({err}{_quoted_line(text, str(err))})") from None
    return check_preset(data, schema, str(path))


def _quoted_line(text: str, error: str) -> str:
    """': <the line>' of the line a TOML error message points at, so the message shows the key."""
    found = re.search(r"at line (\d+)", error)
    lines = text.splitlines()
    if found is None or not 0 < int(found[1]) <= len(lines):
        return ""
    return f": {lines[int(found[1]) - 1].strip()[:80]!r}"


def check_preset(data: dict[str, Any], schema: dict[str, Any], where: str) -> dict[str, Any]:
    """Check a parsed table against `schema`; `where` prefixes messages (file name)."""
    return _check_table(data, schema, where, "")


def _check_table(data: dict[str, Any], schema: dict[str, Any], where: str, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in data:
        if key not in schema:
            known = ", ".join(sorted(schema))
            raise PresetError(f"{where}: unknown key '{prefix}{key}' (known keys: {known})")
    for key, spec in schema.items():
        name = f"{prefix}{key}"
        if isinstance(spec, dict):
            value = data.get(key, {})
            if not isinstance(value, dict):
                raise PresetError(f"{where}: '{name}' must be a table")
            out[key] = _check_table(value, spec, where, f"{name}.")
            continue
        if key not in data:
            if spec.required:
                raise PresetError(f"{where}: missing key '{name}'")
            out[key] = spec.default
            continue
        out[key] = _check_value(data[key], spec, where, name)
    return out


def _check_value(value: Any, spec: Field, where: str, name: str) -> Any:
    if spec.kind is list:
        if not isinstance(value, list):
            raise PresetError(f"{where}: '{name}' must be a list, got {type(value).__name__}")
        return [_check_scalar(v, spec.item or str, spec, where, f"{name}[{i}]") for i, v in enumerate(value)]
    if spec.kind is dict:
        if not isinstance(value, dict):
            raise PresetError(f"{where}: '{name}' must be a table, got {type(value).__name__}")
        return {k: _check_scalar(v, spec.item or str, spec, where, f"{name}.{k}") for k, v in value.items()}
    return _check_scalar(value, spec.kind, spec, where, name)


def _check_scalar(value: Any, kind: type, spec: Field, where: str, name: str) -> Any:
    ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok:
        raise PresetError(f"{where}: '{name}' must be {kind.__name__}, got {type(value).__name__} {value!r}")
    if kind is float and not math.isfinite(value):
        raise PresetError(f"{where}: '{name}' = {value!r} is not a finite number")
    if spec.choices is not None and value not in spec.choices:
        raise PresetError(f"{where}: '{name}' = {value!r} is not one of {list(spec.choices)}")
    if (spec.low is not None and value < spec.low) or (spec.high is not None and value > spec.high):
        raise PresetError(f"{where}: '{name}' = {value!r} is out of range [{spec.low}, {spec.high}]")
    return value
