"""Ego-frame geometry, the lane graph and its legally reachable areas, the rasteriser, drawings."""
