"""A twin of the seed paper's experiment (§6, Table 2): its receiver in its room under the
hypotheses for its errors, calibrated and evaluated as the paper did (:mod:`.run`); options in
:mod:`.options`; the page is written by :mod:`qadasim.report.twin`."""
from .options import PLACEMENTS, TwinOptions
from .run import QUANTITIES, TwinResult, run_twin, table2_stats, with_tail

__all__ = ["PLACEMENTS", "QUANTITIES", "TwinOptions", "TwinResult", "run_twin", "table2_stats", "with_tail"]
