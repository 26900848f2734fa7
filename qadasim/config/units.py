"""Units: the scale of every unit suffix used in scene keys, and the conversion of a dumped model
to SI (``side_mm: 2.75`` → ``side: 0.00275`` [m])."""
from __future__ import annotations

import math
from typing import Any

__all__ = ["DEG", "MM", "UM", "NM", "SUFFIX_SCALE", "to_si"]

DEG = math.pi / 180.0
MM = 1e-3
UM = 1e-6
NM = 1e-9

#: key suffix → factor to SI (m, rad, W, A, V, s, Hz, m², F)
SUFFIX_SCALE = {"_pf": 1e-12, "_mm2": 1e-6, "_mm": MM, "_um": UM, "_nm": NM, "_deg": DEG,
                "_m": 1.0, "_w": 1.0, "_hz": 1.0, "_a": 1.0, "_k": 1.0, "_v": 1.0, "_rad": 1.0,
                "_w_m2": 1.0, "_a_per_w": 1.0, "_v_per_a": 1.0, "_a_rthz": 1.0, "_v_rthz": 1.0}
_BY_LENGTH = sorted(SUFFIX_SCALE, key=len, reverse=True)


def to_si(obj: Any) -> Any:
    """A dumped model (dicts, lists, numbers) with unit suffixes dropped from the keys and the
    values scaled to SI."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            key, scale = k, 1.0
            for suf in _BY_LENGTH:
                if k.endswith(suf) and len(k) > len(suf):
                    key, scale = k[: -len(suf)], SUFFIX_SCALE[suf]
                    break
            v = to_si(v)
            if scale != 1.0:
                v = _scale(v, scale)
            out[key] = v
        return out
    if isinstance(obj, (list, tuple)):
        return [to_si(v) for v in obj]
    return obj


def _scale(v: Any, s: float) -> Any:
    if isinstance(v, list):
        return [_scale(x, s) for x in v]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return v * s
    return v
