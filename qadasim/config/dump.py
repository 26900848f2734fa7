"""Scenes written as TOML (what ``load_scene`` reads back into an equal scene).

The standard library reads TOML but does not write it; a scene's data is plain (tables, arrays of
tables, strings, numbers, booleans, arrays of those), so a small writer suffices. None is left out
(an optional key or table absent is the same as unset).
"""
from __future__ import annotations

import json
import math
from typing import Any

from .scene import Scene

__all__ = ["dumps", "scene_toml"]


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "-_" for c in k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)      # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):                           # inside an array: an inline table
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"TOML: cannot write a {type(v).__name__}")


def _is_tables(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and bool(v) and all(isinstance(x, dict) for x in v)


def _table(d: dict, path: list[str], out: list[str]) -> None:
    plain = [(k, v) for k, v in d.items() if v is not None and not isinstance(v, dict) and not _is_tables(v)]
    for k, v in plain:
        out.append(f"{_key(k)} = {_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            out += ["", "[" + ".".join(map(_key, path + [k])) + "]"]
            _table(v, path + [k], out)
        elif _is_tables(v):
            for item in v:
                out += ["", "[[" + ".".join(map(_key, path + [k])) + "]]"]
                _table(item, path + [k], out)


def dumps(data: dict[str, Any], header: str = "") -> str:
    """``data`` (JSON-like: tables, arrays of tables, scalars) as TOML text, after ``header``
    lines written as comments."""
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    _table(data, [], out)
    return "\n".join(out).lstrip("\n") + "\n"


def scene_toml(scene: Scene, header: str = "") -> str:
    """The resolved ``scene`` as a scene file (file paths absolute, as resolved); a calibration's
    ``derived`` keys written as given values (the file states them)."""
    d = scene.model_dump(mode="json")
    cal = d.get("calibration")
    if isinstance(cal, dict):
        cal.pop("derived", None)
    return dumps(d, header)
