"""Geometry: ellipsoids for object shapes, safety regions, sensor and communication ranges."""
