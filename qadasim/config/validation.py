"""One-line-per-problem messages from pydantic validation errors, naming the key the user wrote."""
from __future__ import annotations

import re

from pydantic import ValidationError

from ..errors import one_line

__all__ = ["format_error", "one_line", "error_key"]

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*")

#: discriminator tags that pydantic puts into error locations; they add noise, not information
_TAGS = ("lambertian", "table", "qada", "photodiode", "gaussian", "flat")


def error_key(loc) -> str:
    """A pydantic error location as the dotted key the user wrote (``leds[0].pattern.file``)."""
    key = ""
    for part in loc:
        if isinstance(part, int):
            key += f"[{part}]"
        elif part not in _TAGS:
            key += ("." if key else "") + str(part)
    return key


def format_error(err: ValidationError, source: str, what: str = "scene") -> str:
    """``source: invalid <what>`` followed by one ``  key.path: reason`` line per error."""
    lines = [f"{source}: invalid {what}"]
    for e in err.errors():
        loc = error_key(e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling and unit suffix)"
        elif e["type"] == "missing":
            msg = "required key is missing"
        elif e["type"] != "value_error" and isinstance(e.get("input"), (bool, int, float, str)):
            msg += f" (got {e['input']!r})"
        head, sep, rest = msg.partition(": ")
        if sep and _KEY.fullmatch(head):   # a model-level check names its key first
            loc, msg = (f"{loc}.{head}" if loc else head), rest
        lines.append(f"  {loc or '<root>'}: {msg}")
    return "\n".join(lines)
