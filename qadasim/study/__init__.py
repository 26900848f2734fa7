"""Studies: declarative sweeps of poses × noise × algorithms × engines, chunked, on Dask.

=======  =========================================================================
module   what it holds
=======  =========================================================================
spec     the study file's model, its validation and identity
sweep    running a study (chunks, workers, resume)
store    the results table (Parquet chunks, merge, metadata): what reports read
=======  =========================================================================

The names below load on first use, so reading a finished study's table (:mod:`.store`) does not
import the engines and the pipeline.
"""
from importlib import import_module

from ..errors import StudyError

_LAZY = {"Study": "spec", "load_study": "spec", "run_study": "sweep"}

__all__ = ["Study", "StudyError", "load_study", "run_study"]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
