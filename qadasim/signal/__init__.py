"""CDMA signal chain: codes, LED waveforms, channel, front end, noise, ADC, matched filters.

Public entry points: :func:`measure` (vectorised over poses and realizations), :func:`trace` (one
realization's time signals for the debug figure) and :func:`predict_ratio_std` (the first-order
analytic spread of the ratios). The settings model lives in :mod:`qadasim.config.signal`.
"""
from ..config import SignalSettings
from .chain import REASONS, Measurement, Trace, measure, resolve_settings, trace
from .predict import predict_ratio_std

__all__ = [
    "REASONS",
    "Measurement",
    "SignalSettings",
    "Trace",
    "measure",
    "predict_ratio_std",
    "resolve_settings",
    "trace",
]
