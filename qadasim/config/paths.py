"""Where files named in scenes and studies are found, and file names made from names.

A relative path is resolved once, when the scene is loaded: against the folder of the file that
names it, then against the repository root (the bundled ``assets/`` and ``scenes/``). The model
stores the absolute path, so a scene renders the same from any working directory.

A name that becomes part of a file name (a scene's, in the probe cache and the preview pictures)
goes through :func:`file_stem`: the file stays in its folder and its name is short enough.
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Any

__all__ = ["REPO_ROOT", "resolve_file", "file_stem", "MAX_STEM_BYTES"]

#: root of the repository: the bundled scenes, studies and assets live under it
REPO_ROOT = Path(__file__).resolve().parent.parent.parent


def resolve_file(name: str | Path, context: Any = None, what: str = "file") -> str:
    """Absolute path of an existing file ``name`` [str].

    ``context`` is the pydantic validation context (``{"base_dir": Path}``) or None (the working
    directory). Raises ValueError naming the file and the folders searched."""
    p = Path(name).expanduser()
    base = None
    if isinstance(context, dict) and context.get("base_dir") is not None:
        base = Path(context["base_dir"])
    if p.is_absolute():
        if p.is_file():
            return str(p)
        raise ValueError(f"{what} {str(name)!r} not found")
    bases = [base if base is not None else Path.cwd(), REPO_ROOT]
    for b in bases:
        if (b / p).is_file():
            return str((b / p).resolve())
    raise ValueError(f"{what} {str(name)!r} not found (looked in {bases[0]} and {REPO_ROOT})")


#: longest file-name stem :func:`file_stem` makes [bytes of UTF-8]; a file system allows 255 for the
#: whole name, and the callers add a key, a height or a suffix
MAX_STEM_BYTES = 96

#: characters that do not stay in a file name: path separators, NUL and control characters, those
#: Windows refuses, and glob's wildcards (the probe cache is searched by a pattern)
_UNSAFE = re.compile(r'[\x00-\x1f\x7f/\\<>:"|?*\[\]]')


def file_stem(name: str, max_bytes: int = MAX_STEM_BYTES) -> str:
    """``name`` as a file-name stem that keeps a file in its folder: path separators, NUL, control
    and wildcard characters become ``_``, leading dots and spaces are dropped (no ``..``, no hidden
    file), trailing dots and spaces too, and the stem is cut to ``max_bytes`` of UTF-8. A name
    that had to change gets ``-`` and 8 hex digits of its hash, so distinct names stay distinct
    (``../escaped/probe`` → ``_escaped_probe-<hash>``); a plain name is kept as it is."""
    name = str(name)
    text = name.encode("utf-8", "replace").decode("utf-8")         # a lone surrogate → "?" → "_"
    stem = _UNSAFE.sub("_", text).lstrip(". ").rstrip(". ")
    if stem == name and stem and len(stem.encode()) <= max_bytes:
        return stem
    tag = "-" + hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    keep = stem.encode()[: max(0, max_bytes - len(tag))].decode("utf-8", "ignore")
    return (keep.rstrip(". ") or "_") + tag
