"""TOML presets with a schema check: every wrong key or value gets one clear line naming it.

A schema is a dict from key to a `Field` (a typed value with optional bounds and choices) or to a
nested schema dict (a TOML table). Keys the schema does not name are errors, so a typo is caught.

A preset may hold only what differs from another: a top-level `based_on = "name"` (a preset of
the same kind: the file `name.toml` beside it, else the shipped one) or `based_on = "file.toml"`
(relative to its folder) lays its keys over that preset's, tables merged key by key, before the
check. Bases may be based on others in turn, but not in a loop.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PRESETS_DIR = Path(__file__).resolve().parent.parent / "presets"
BASED_ON = "based_on"  # top-level key: the preset this one differs from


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


def load_preset(
    path: str | Path, schema: dict[str, Any], kind: str | None = None, file_keys: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Read a TOML file (over its `based_on` preset, if it names one) and check it against
    `schema`; returns the values with defaults filled in. `kind` (e.g. "qp") is the shipped folder
    a base's name is also looked up in. A top-level key in `file_keys` whose value is a relative
    .toml path is taken relative to the folder of the file that sets it (returned as a full path),
    so a base's paths still work from a preset elsewhere."""
    path = Path(path)
    return check_preset(_layered(path, kind, (), file_keys), schema, str(path))


def load_named(
    kind: str, name_or_path: str | Path, schema: dict[str, Any], file_keys: tuple[str, ...] = ()
) -> dict[str, Any]:
    """The preset presets/<kind>/<name>.toml, or the .toml file given, read and checked (`load_preset`)."""
    return load_preset(preset_path(kind, name_or_path), schema, kind, file_keys)


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` laid over `base`: nested tables merged key by key, any other value replaced."""
    out = dict(base)
    for key, value in over.items():
        nested = isinstance(value, dict) and isinstance(base.get(key), dict)
        out[key] = merged(base[key], value) if nested else value
    return out


def _layered(
    path: Path, kind: str | None, seen: tuple[Path, ...], file_keys: tuple[str, ...]
) -> dict[str, Any]:
    """The table of the file at `path` laid over its `based_on` chain (unchecked)."""
    data = _read(path)
    for key in file_keys:
        value = data.get(key)
        if isinstance(value, str) and value.endswith(".toml") and not Path(value).is_absolute():
            data[key] = str(path.resolve().parent / value)
    base = data.pop(BASED_ON, None)
    if base is None:
        return data
    if not isinstance(base, str) or not base.strip():
        raise PresetError(f"{path}: '{BASED_ON}' must be a preset name or a .toml file, got {base!r}")
    base_path = _base_path(path, base, kind)
    seen = (*seen, path.resolve())
    if base_path.resolve() in seen:
        raise PresetError(f"{path}: '{BASED_ON}' = {base!r} leads back to {base_path}: a loop of presets")
    return merged(_layered(base_path, kind, seen, file_keys), data)


def _base_path(path: Path, base: str, kind: str | None) -> Path:
    """The file a `based_on` value names: a .toml path (relative to `path`'s folder), or a name
    beside `path`, else in the shipped presets of `kind`."""
    if base.endswith(".toml"):
        candidates = [Path(base) if Path(base).is_absolute() else path.parent / base]
    else:
        candidates = [path.parent / f"{base}.toml"] + ([PRESETS_DIR / kind / f"{base}.toml"] if kind else [])
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise PresetError(
            f"{path}: '{BASED_ON}' = {base!r}: no such preset ({' or '.join(str(c) for c in candidates)})"
        )
    return found


def _read(path: Path) -> dict[str, Any]:
    """The TOML table of the file at `path`; PresetError naming the file when it cannot be read."""
    try:
        text = path.read_text(encoding="utf-8")
        return tomllib.loads(text)
    except FileNotFoundError:
        raise PresetError(f"{path}: preset file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise PresetError(f"{path}: cannot read the preset ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise PresetError(f"{path}: not valid TOML ({err}{_quoted_line(text, str(err))})") from None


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
