"""Obstacle avoidance on top of the map (issue 7, docs/avoidance.md).

- :class:`AvoidanceController`: a velocity-damper QP over the PCC Jacobian that turns a
  :class:`MotionCommand` and the :class:`~circumsense.mapping.ObstacleMap` into cable-length
  (and insertion) commands;
- :func:`ray_free_space_mm`: the free space each unit's ray has shown, from its gap interval;
- :class:`BodyModel`: backbone points and Jacobians in bend-vector space;
- :func:`run_closed_loop`: the loop on the simulator (imported lazily: it pulls in the pipeline).
"""

from circumsense.control.avoidance import (
    AvoidanceController,
    AvoidanceParams,
    ControlStep,
    MotionCommand,
    ray_free_space_mm,
)
from circumsense.control.body import BodyModel

__all__ = ["AvoidanceController", "AvoidanceParams", "BodyModel", "ControlStep", "MotionCommand", "ray_free_space_mm"]
