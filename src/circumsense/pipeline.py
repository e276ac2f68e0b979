"""Paper Algorithm 1: one frame in, one map update out (SPEC §5).

::

    RawFrame --> filter --> ranging --> map --> MapUpdate
    cable lengths --> kinematics --> disk poses --> sensor poses --^

The pipeline never knows which source it has (serial, replay, simulator); given
the same frames it produces bit-identical updates. Each update carries the host
time this frame cost (``MapUpdate.compute_s``).
"""

from __future__ import annotations

import time

import numpy as np

from circumsense.calibration import Calibration
from circumsense.config import Config
from circumsense.errors import CalibrationError
from circumsense.filtering import StreamingFilter
from circumsense.kinematics import Robot
from circumsense.mapping import ObstacleMap
from circumsense.messages import MapUpdate, Ranges, RawFrame
from circumsense.ranging import Ranger
from circumsense.sensing import SensorLayout


def match_calibration(config: Config, calibration: Calibration) -> Calibration:
    """The calibration's units in the configuration's unit order.

    Units are matched by name (``ring0/u0`` ...); a calibration whose names do not
    match but whose unit count does is taken in order (a points file with
    columns named ``A0``-``A3``, say).

    Raises
    ------
    CalibrationError
        If the unit counts differ, naming both.
    """
    names = config.unit_names()
    have = [u.name for u in calibration.units]
    if set(names) <= set(have):
        return calibration.subset(names)
    if len(have) != len(names):
        raise CalibrationError(
            f"calibration has {len(have)} units ({', '.join(have)}) but the configuration "
            f"({config.source}) has {len(names)} ({', '.join(names)}): expected one calibrated unit per "
            "configured unit, matched by name or in order")
    return calibration


class Pipeline:
    """Algorithm 1 as a streaming object.

    Parameters
    ----------
    config : Config
        Robot, rings, filter, ranging and zones.
    calibration : Calibration
        One calibrated unit per configured unit (matched by :func:`match_calibration`).

    Examples
    --------
    >>> from circumsense.config import load_config
    >>> from circumsense.sim.demo import calibrate_on_stage          # doctest: +SKIP
    >>> pipe = Pipeline(load_config(), calibrate_on_stage(load_config(), seed=0))  # doctest: +SKIP
    >>> update = pipe.step(frame)                                      # doctest: +SKIP
    """

    def __init__(self, config: Config, calibration: Calibration) -> None:
        self.config = config
        self.calibration = match_calibration(config, calibration)
        self.robot = Robot(config.segments)
        self.layout = SensorLayout.from_config(config)
        self.ring_disks = self.layout.disks
        self.n_cables = config.n_cables_total
        self._nan_poses = np.full((len(config.rings), 4, 4), np.nan)
        self._nan_rays = np.full((config.n_units, 3), np.nan)
        self.unit_channels = np.asarray(config.unit_channels, dtype=np.intp)
        self.n_channels = config.n_channels
        self.filter = StreamingFilter(config.n_units, config.filter)
        self.ranger = Ranger(self.calibration, config.ranging.max_distance_mm)
        self.map = ObstacleMap(config, self.ranger.gap_far_mm)
        self.last_ranges: Ranges | None = None

    def _unit_readings(self, frame: RawFrame) -> np.ndarray:
        r = frame.readings_counts
        if r.shape[0] >= self.n_channels:
            return np.asarray(r[self.unit_channels], dtype=float)
        # A short frame: the channels it lacks are missing readings, not an error.
        out = np.full(self.unit_channels.shape[0], np.nan)
        have = self.unit_channels < r.shape[0]
        out[have] = r[self.unit_channels[have]]
        return out

    def step(self, frame: RawFrame) -> MapUpdate:
        """Process one frame (Algorithm 1, lines 1-13) and return the map update."""
        t0 = time.perf_counter()
        filtered = self.filter.step(self._unit_readings(frame))
        q = frame.cable_lengths_mm
        if q.shape == (self.n_cables,) and np.isfinite(q).all():
            T_world_disk = self.robot.T_world_disk(q, self.ring_disks)
            p_world_sensor, o_world_sensor = self.layout.rays_world(T_world_disk)
        else:
            # Actuation unknown: the gaps (and so the zones) still stand, but no pose can be claimed,
            # so no obstacle point is placed in the world.
            T_world_disk = self._nan_poses
            p_world_sensor = o_world_sensor = self._nan_rays
        ranges = self.ranger.range(frame.t_s, filtered)
        self.last_ranges = ranges
        return self.map.update(frame.t_s, frame.seq, ranges, p_world_sensor, o_world_sensor, T_world_disk,
                               compute_t0=t0)

    def poll(self, t_now_s: float) -> MapUpdate | None:
        """The map as of ``t_now_s`` when no frame has come: stale units turn ``UNKNOWN``."""
        return self.map.at(t_now_s)
