"""Imported first by every module of this package that imports Dr.Jit or Mitsuba: it sets their
environment (kernel cache, libLLVM ≥ 17) before either is loaded (:func:`.backend.prepare_environment`),
so the package itself can be imported without them."""
from .backend import prepare_environment

prepare_environment()
