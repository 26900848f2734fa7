"""The base of the configuration models: strict (unknown keys are errors), frozen."""
from __future__ import annotations

from functools import cached_property

from pydantic import BaseModel, ConfigDict

__all__ = ["Strict"]


class Strict(BaseModel):
    """A frozen model that refuses unknown keys (a typo must never be silently ignored)."""

    model_config = ConfigDict(extra="forbid", frozen=True, ignored_types=(cached_property,), defer_build=True)
