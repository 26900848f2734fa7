"""Reproduction of the seed paper's simulated figures (Figs. 3–10 and the §5 numbers) under SNR
definitions: :mod:`.paper` holds its stated numbers and how they are compared, :mod:`.run` runs
the bundled studies and compares. The page is written by :mod:`qadasim.report.reproduce`."""
from .paper import CLAIMS, MATCH, PAPER_CALIBRATION, QUALITATIVE, TABLE2, Claim
from .run import FIGURES, ReproduceOptions, ReproduceResult, claim_rows, figure_stats, resolve_reference, run_reproduce

__all__ = ["CLAIMS", "Claim", "FIGURES", "MATCH", "PAPER_CALIBRATION", "QUALITATIVE", "ReproduceOptions",
           "ReproduceResult", "TABLE2", "claim_rows", "figure_stats", "resolve_reference", "run_reproduce"]
