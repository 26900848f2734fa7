"""Where files named in scenes and studies are found.

A relative path is resolved once, when the scene is loaded: against the folder of the file that
names it, then against the repository root (the bundled ``assets/`` and ``scenes/``). The model
stores the absolute path, so a scene renders the same from any working directory.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["REPO_ROOT", "resolve_file"]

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
