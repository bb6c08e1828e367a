"""The unified object taxonomy and the per-source label maps into it.

The unified classes are the ten nuScenes detection classes (the field's common denominator), plus the two
traffic-control classes that CARLA logs carry, plus ``ignore`` for everything a benchmark drops.
"""

from __future__ import annotations

DETECTION_CLASSES: tuple[str, ...] = (
    "car", "truck", "bus", "trailer", "construction_vehicle",
    "pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier",
)
TRAFFIC_CLASSES: tuple[str, ...] = ("traffic_light", "traffic_sign")
IGNORE = "ignore"
UNIFIED_CATEGORIES: frozenset[str] = frozenset((*DETECTION_CLASSES, *TRAFFIC_CLASSES, IGNORE))
