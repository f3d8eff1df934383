"""Pedestrian navigation with foot-mounted IMUs: stance detection (docs/pedestrian.md)."""
