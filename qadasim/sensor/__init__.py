"""Receiver models and their exact laws: the analytic QADA, the bare photodiode, closed forms."""
from .laws import closed_forms, disc_edge_onset, last_light, point_source_law, straddle_limit
from .photodiode import photodiode_power
from .qada import quadrant_areas, quadrant_powers, ratios, ratios_from_direction, spot_polygons

__all__ = ["quadrant_powers", "quadrant_areas", "ratios", "ratios_from_direction", "spot_polygons",
           "photodiode_power", "closed_forms", "straddle_limit", "last_light", "disc_edge_onset",
           "point_source_law"]
