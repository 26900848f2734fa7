"""Reproduction of the seed paper's simulated figures (Figs. 3–10 and the §5 numbers) under SNR
definitions: :mod:`.paper` holds its stated numbers and how they are compared, :mod:`.run` runs
the bundled studies and compares into a tree of frozen dataclasses (:class:`ReproduceResult`; the
γ = 120° maps as :class:`xarray.Dataset`). The page is written by :mod:`qadasim.report.reproduce`."""
from .paper import CLAIMS, MATCH, PAPER_CALIBRATION, QUALITATIVE, TABLE2, Claim
from .run import (FIGURES, AlgorithmStats, ClaimRow, ErrorStat, FigureCurves, Qualitative, ReproduceOptions,
                  ReproduceResult, SnrRange, Verdict, claim_rows, figure_stats, resolve_reference, run_reproduce)

__all__ = ["CLAIMS", "AlgorithmStats", "Claim", "ClaimRow", "ErrorStat", "FIGURES", "FigureCurves", "MATCH",
           "PAPER_CALIBRATION", "QUALITATIVE", "Qualitative", "ReproduceOptions", "ReproduceResult", "SnrRange",
           "TABLE2", "Verdict", "claim_rows", "figure_stats", "resolve_reference", "run_reproduce"]
