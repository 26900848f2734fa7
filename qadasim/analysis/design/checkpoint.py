"""A design run's finished designs on disk, so that a killed run resumes where it stopped.

The folder holds ``identity.json`` (the hashes of the resolved scene and of the options, and the
qadasim version) and one ``design-NNNN.pkl`` per finished design, each written to a temporary
name and moved into place (a kill leaves no half-written design). A folder of other inputs is
refused, naming what differs: designs of two runs never mix.
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
from pathlib import Path

from ...config import Scene
from ...errors import OptionsError
from ...version import __version__

__all__ = ["Checkpoint"]


def _hash(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


class Checkpoint:
    """The finished designs of one run in ``folder`` (module docstring)."""

    def __init__(self, folder: Path, identity: dict[str, str]):
        self.folder = Path(folder)
        self.identity = identity

    @classmethod
    def open(cls, folder, scene: Scene, opts, resume: bool) -> "Checkpoint":
        """The checkpoint of this scene and these options in ``folder``; an existing one of the same
        inputs only with ``resume``. Raises OptionsError naming the folder and what differs."""
        folder = Path(folder)
        ident = {"scene": _hash(scene.model_dump(mode="json")), "options": _hash(opts.model_dump(mode="json")),
                 "version": __version__}
        f = folder / "identity.json"
        if f.is_file():
            try:
                old = json.loads(f.read_text())
            except (OSError, ValueError):
                old = {}
            differ = [k for k in ident if old.get(k) != ident[k]]
            if differ:
                raise OptionsError(f"resume: {folder} holds the designs of another run (its {', '.join(differ)} "
                                   "differ); remove it or write to another --out")
            if not resume:
                raise OptionsError(f"resume: {folder} holds an unfinished run of these inputs; give --resume to "
                                   "continue it, or remove it")
        else:
            folder.mkdir(parents=True, exist_ok=True)
            f.write_text(json.dumps(ident, indent=2) + "\n")
        return cls(folder, ident)

    def _path(self, n: int) -> Path:
        return self.folder / f"design-{n:04d}.pkl"

    def get(self, n: int):
        """The ``n``-th design if it was finished, else None (an unreadable file: not finished)."""
        p = self._path(n)
        if not p.is_file():
            return None
        try:
            with p.open("rb") as fh:
                return pickle.load(fh)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, ValueError):
            return None

    def put(self, n: int, design) -> None:
        tmp = self._path(n).with_suffix(".tmp")
        with tmp.open("wb") as fh:
            pickle.dump(design, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, self._path(n))

    def done(self) -> int:
        """The designs finished so far."""
        return len(list(self.folder.glob("design-*.pkl")))

    def remove(self) -> None:
        """Delete the folder (the run's outputs are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)
