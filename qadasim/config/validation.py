"""One-line-per-problem messages from pydantic validation errors, naming the key the user wrote."""
from __future__ import annotations

import re

from pydantic import ValidationError

__all__ = ["format_error", "one_line"]

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*")

#: discriminator tags that pydantic puts into error locations; they add noise, not information
_TAGS = ("lambertian", "table", "qada", "photodiode")


def format_error(err: ValidationError, source: str, what: str = "scene") -> str:
    """``source: invalid <what>`` followed by one ``  key.path: reason`` line per error."""
    lines = [f"{source}: invalid {what}"]
    for e in err.errors():
        loc = ""
        for part in e["loc"]:
            if isinstance(part, int):
                loc += f"[{part}]"
            elif part in _TAGS:
                continue
            else:
                loc += ("." if loc else "") + str(part)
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


def one_line(message: str) -> str:
    """A multi-line error (``source: invalid scene`` and one line per problem) as one line: the
    first problem and how many more there are."""
    lines = [l.strip() for l in str(message).splitlines() if l.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else ""
    more = f" (and {len(lines) - 2} more)" if len(lines) > 2 else ""
    return f"{lines[0]}: {lines[1]}{more}"
