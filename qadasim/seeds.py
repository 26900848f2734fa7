"""Seeds of the parts of a run, derived from its seed and the part's indices (a leaf module).

One rule for every part (a study's chunks, noise levels, an engine's shared precomputation), so a
result depends only on the seed and which part it is, never on how the work is split or ordered.
"""
from __future__ import annotations

import numpy as np

__all__ = ["derive_seed"]


def derive_seed(*parts: int) -> int:
    """A 32-bit seed from integer ``parts`` (``SeedSequence(parts)``'s first word) [-]."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])
