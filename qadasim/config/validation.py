"""One-line-per-problem messages from pydantic validation errors, naming the key the user wrote."""
from __future__ import annotations

from pydantic import ValidationError

__all__ = ["format_error"]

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
        lines.append(f"  {loc or '<root>'}: {msg}")
    return "\n".join(lines)
