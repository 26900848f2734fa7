"""Analyses built on the public pipeline: validation of the QADA approximation and aperture design.

============  ==================================================================================
package       what it does
============  ==================================================================================
validate      exact laws of the QADA (linear range, saturation, gap law, disc edge), image points
              and poses from (a) the pinhole, (b) analytic + eq. 3, (c) analytic + exact inverse,
              (d) ray-traced direct + eq. 3, (e) ray-traced with multipath + eq. 3, and the pose
              shift of each physical effect, one factor at a time (``qadasim validate``)
design        aperture design charts over a grid of aperture parameters: field of view, linear
              range, sensitivity, CRLB and simulated positioning error, and mesh apertures through
              the ray tracer (``qadasim design``)
common        helpers shared by both: pose sets, shifts and their statistics, ratio errors, JSON
============  ==================================================================================

Each analysis computes data (typed results with ``to_json()``); files and figures are written by
:mod:`qadasim.report`.
"""
