"""Shared test set-up and fixtures.

Mitsuba's variant is process-wide: it is chosen by the ``backend`` fixture (parametrized over the
variants this machine has: LLVM always, CUDA where a device is present), never at import time.
"""
import os
import tempfile

import numpy as np
import pytest

os.environ.setdefault("DRJIT_CACHE_DIR", os.path.join(tempfile.gettempdir(), "qadasim-drjit-cache"))
os.environ.setdefault("MPLBACKEND", "Agg")


def _variants() -> list[str]:
    out = ["llvm_ad_mono"]
    try:
        from qadasim.engines.raytrace.backend import prepare_environment

        prepare_environment()
        import drjit as dr

        if dr.has_backend(dr.JitBackend.CUDA):
            out.append("cuda_ad_mono")
    except Exception:  # noqa: BLE001 — no CUDA driver: LLVM only
        pass
    return out


@pytest.fixture(scope="session", params=_variants())
def backend(request):
    """The Mitsuba backend, configured once per variant (:func:`qadasim.engines.raytrace.configure`)."""
    from qadasim.engines.raytrace import configure

    return configure(request.param)


def _random_poses(n: int, seed: int = 0, tilt: float = 0.15, z: float = 0.0, xy: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-xy, xy, n), rng.uniform(-xy, xy, n), np.full(n, z),
                            rng.normal(0, tilt, n), rng.normal(0, tilt, n), rng.uniform(-np.pi, np.pi, n)])


@pytest.fixture(scope="session")
def random_poses():
    """``random_poses(n, seed, tilt, z, xy)`` → (n, 6) poses: x, y uniform in ±xy [m], height z [m],
    tilts N(0, tilt²) [rad], yaw uniform [rad]."""
    return _random_poses
