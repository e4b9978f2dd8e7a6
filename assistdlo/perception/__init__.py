"""Perception: RGB-D frame -> rope mask -> Voronoi trace -> 3D points -> fused RopeState."""
