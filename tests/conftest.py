"""Shared test setup. Mitsuba's variant is process-wide: it is chosen once, by the ray-tracing
tests' fixtures through :mod:`qadasim.engines.raytrace.backend`, never at import time."""
import os
import tempfile

os.environ.setdefault("DRJIT_CACHE_DIR", os.path.join(tempfile.gettempdir(), "qadasim-drjit-cache"))
os.environ.setdefault("MPLBACKEND", "Agg")
