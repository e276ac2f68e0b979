"""The sensing ring: sensor poses from disk poses (SPEC §3.4)."""

from circumsense.sensing.ring import RingGeometry, SensorLayout

__all__ = ["RingGeometry", "SensorLayout"]
