"""The obstacle map: points, planes, zones, ageing (SPEC §3.7)."""

from circumsense.mapping.obstacle_map import Obstacle, ObstacleMap
from circumsense.mapping.zones import SEVERITY, is_safe, worst_zone, zones_from_gaps

__all__ = ["SEVERITY", "Obstacle", "ObstacleMap", "is_safe", "worst_zone", "zones_from_gaps"]
