"""Paper Algorithm 1: one frame in, one map update out (docs/design.md, "Data flow").

::

    RawFrame --> filter --> ranging --> zones --> map --> MapUpdate
       |  (smoothed and fast readings)   ^
       |  health checks -----------------+
    cable lengths --> kinematics --> disk poses --> sensor rays --^

The pipeline never knows which source it has (serial, replay, simulator); given the same frames
it produces bit-identical updates. Each stage holds its own state and has one implementation,
vectorised across every unit of every ring:

- **preprocess** (line 1): Tukey fences + MA(10) give the smoothed reading (the reported gap);
  the running median of the last ``filter.fast_window`` raw samples is the *fast* reading, which
  may only make a zone more severe (docs/latency.md);
- **health**: :class:`~circumsense.health.HealthMonitor` turns units failing a sensor or link
  check ``UNKNOWN`` with the reason; a recovered unit's filter windows start afresh. With LED
  currents in the frames (protocol v3), :class:`~circumsense.fingerprint.LedReference` checks each
  unit's identity at start and rescales its reading by its LED current's drift;
- **kinematics and sensor poses** (lines 2-4): cable lengths -> PCC arcs -> disk poses -> each
  unit's position and outward ray; unknown actuation leaves the gaps and zones standing but
  places no obstacle point;
- **ranging** (lines 5-11): the smoothed reading through the unit's calibrated inverse, clamped by
  the band to contact or out of range;
- **zones**: the one zone rule (:class:`~circumsense.mapping.zones.ZoneRule`: immediate entry,
  hysteresis and a dwell on exit, unknown with a reason);
- **map** (line 12): obstacle points and planes, remembered and aged.

Each update carries the host time the frame cost (``MapUpdate.compute_s``).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import replace

import numpy as np

from circumsense.calibration import Calibration
from circumsense.config import Config
from circumsense.errors import CalibrationError
from circumsense.filtering import StreamingFilter
from circumsense.filtering.fast import median_init, median_push, median_reset_channels
from circumsense.fingerprint import LedReference
from circumsense.health import HealthMonitor
from circumsense.kinematics import Robot
from circumsense.kinematics.errors import KinematicsError
from circumsense.mapping import ObstacleMap
from circumsense.mapping.zones import NEAR_MEDIAN_WINDOW, NEAR_PEAK_MAX_MM, ZoneRule, with_unknown
from circumsense.messages import BoolArray, FloatArray, LinkStatus, MapUpdate, Ranges, RawFrame
from circumsense.ranging import Ranger
from circumsense.sensing import SensorLayout

log = logging.getLogger("circumsense")


def match_calibration(config: Config, calibration: Calibration) -> Calibration:
    """The calibration's units in the configuration's unit order.

    Units are matched by exact name (``ring0/u0`` ...). A calibration none of whose names match but
    whose unit count does is taken in order (a points file with columns named ``A0``-``A3``, say),
    with a warning line saying so. A unit the file lists as failed matches like any other and
    reads ``unknown`` ("not calibrated").

    Raises
    ------
    CalibrationError
        Some names match and others do not (two units swapped in an edited file, a name with a
        trailing space, another ring's file): naming the configured units without a match and the
        file's names left over; or no name matches and the unit counts differ.
    """
    names = config.unit_names()
    have = [u.name for u in calibration.units]
    if set(names) <= set(have):
        return calibration.subset(names)
    matched = set(names) & set(have)
    if matched:
        missing = [n for n in names if n not in matched]
        spare = [h for h in have if h not in matched]
        raise CalibrationError(
            f"calibration units match the configuration ({config.source}) only in part: no calibration for "
            f"{', '.join(map(repr, missing))}; the calibration's {', '.join(map(repr, spare)) or 'nothing'} left "
            "over. Expected every configured unit by its exact name (a swapped or misspelt entry would "
            "give a unit another unit's curve)")
    if len(have) != len(names):
        raise CalibrationError(
            f"calibration has {len(have)} units ({', '.join(have)}) but the configuration "
            f"({config.source}) has {len(names)} ({', '.join(names)}): expected one calibrated unit per "
            "configured unit, matched by name or in order")
    log.warning("calibration units %s match no configured name: taken in order as %s", ", ".join(have),
                ", ".join(names))
    return calibration


def failsafes_off(config: Config) -> list[str]:
    """The fail-safes ``config`` switches off, one line each (the pipeline warns of them at every start)."""
    h = config.health
    off = []
    if not h.enabled:
        off.append("health.enabled = false: no sensor or link check runs; a dead, stuck or disconnected unit, "
                   "a lost frame or a corrupt link reads as if it were healthy")
    elif not h.fingerprint_check:
        off.append("health.fingerprint_check = false: a swapped or foreign unit is not recognised at start")
    for ring in config.rings:
        if ring.optical_offset_mm >= NEAR_PEAK_MAX_MM:
            off.append(f"{ring.name}: optical_offset_mm = {ring.optical_offset_mm:g}: the near branch is taken as "
                       f"unreachable (sensors recessed >= {NEAR_PEAK_MAX_MM:g} mm); a unit pressed on tissue "
                       "is not tracked past its peak")
    return off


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
    One frame of a simulated ring with nothing in view (after calibrating the very units on the
    simulated displacement stage):

    >>> from circumsense.config import load_config
    >>> from circumsense.kinematics import Robot
    >>> from circumsense.messages import Zone
    >>> from circumsense.sim import Motion, SimSource, StraightTrajectory, World
    >>> config = load_config()
    >>> sim = SimSource(config, World(), Motion(Robot(config.segments), StraightTrajectory((60.0,))), seed=0)
    >>> pipe = Pipeline(config, sim.stage_calibration()[1])
    >>> for _ in range(30):
    ...     update = pipe.step(sim.next_frame()[0])
    >>> [Zone(z).name for z in update.zones]
    ['SAFE', 'SAFE', 'SAFE', 'SAFE']
    """

    def __init__(self, config: Config, calibration: Calibration) -> None:
        self.config = config
        for line in failsafes_off(config):
            log.warning("fail-safe off: %s", line)
        self.calibration = match_calibration(config, calibration)
        curves = self.calibration.curves()
        self.robot = Robot(config.segments)
        self.layout = SensorLayout.from_config(config)
        self.unit_channels = np.asarray(config.unit_channels, dtype=np.intp)
        self.n_channels = config.n_channels
        self.filter = StreamingFilter(config.n_units, config.filter)
        self.fast = median_init(config.n_units, config.filter.fast_window)
        # The near field's spike-proof reading: the fast path's own median when it has that window.
        same = config.filter.fast_window == NEAR_MEDIAN_WINDOW
        self.near = None if same else median_init(config.n_units, NEAR_MEDIAN_WINDOW)
        dark = [u.fingerprint.dark_counts for u in self.calibration.units]
        self.health = HealthMonitor(config, curves, np.array([math.nan if d is None else float(d) for d in dark]))
        self.led_reference = LedReference(config, self.calibration)
        self.ranger = Ranger(curves, config.ranging.max_distance_mm, config.tissue.scale_min, config.tissue.scale_max)
        self.zone_rule = ZoneRule(config, curves)
        self.curves = curves
        self.map = ObstacleMap(config)
        self._unhealthy_before = np.zeros(config.n_units, dtype=bool)
        # the cable lengths of the last poses and rays (_rays), and those
        self._rays_key: tuple[str, tuple[int, ...], bytes] | None = None
        self._rays_last: tuple[FloatArray, FloatArray, FloatArray] = (np.empty(0), np.empty(0), np.empty(0))
        self.last_ranges: Ranges | None = None
        self.last_fast_counts = np.full(config.n_units, np.nan)  #: the fast path's running median, counts

    def set_link_health(self, link: LinkStatus | None) -> None:
        """Report the link's state (e.g. ``SerialSource.health()``): new CRC errors or a closed port
        make every unit ``UNKNOWN`` from the next frame until the link has delivered
        ``health.link_recover_frames`` good frames in a row. Frame gaps are seen from ``RawFrame.seq``."""
        self.health.set_link_health(link)

    def _units(self, channel_values: FloatArray) -> FloatArray:
        """Each unit's value from a frame's channels, shape (n_units,); a short frame's missing channels are NaN."""
        v = np.asarray(channel_values, dtype=np.float64)
        if v.shape[0] < self.n_channels:
            v = np.concatenate([v, np.full(self.n_channels - v.shape[0], np.nan)])
        return v[self.unit_channels]

    def _rays(self, cable_lengths_mm: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lines 2-4: each ring's disk pose and each unit's position and outward ray, world frame.

        Unknown actuation (wrong length, a non-finite or unreachable cable length) claims no pose:
        NaN poses and rays, so no obstacle point is placed; the gaps and zones still stand.

        The cable lengths often stay put from frame to frame (a robot held still, a device that
        reports its last command), so the last result is kept with the lengths (their bytes) and handed
        out again, read-only (successive map updates share it), while they do not change.
        """
        q = np.asarray(cable_lengths_mm)
        key = (q.dtype.str, q.shape, q.tobytes())
        if key != self._rays_key:
            rays = self._poses_and_rays(cable_lengths_mm)
            for a in rays:
                a.flags.writeable = False
            self._rays_key, self._rays_last = key, rays
        return self._rays_last

    def _poses_and_rays(self, cable_lengths_mm: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        try:
            T_world_disk = self.robot.T_world_disk(cable_lengths_mm, self.layout.disks)
        except (KinematicsError, ValueError):
            n_rings, n_units = self.layout.n_rings, self.layout.n_units
            return np.full((n_rings, 4, 4), np.nan), np.full((n_units, 3), np.nan), np.full((n_units, 3), np.nan)
        p_world_sensor, o_world_sensor = self.layout.rays_world(T_world_disk)
        return T_world_disk, p_world_sensor, o_world_sensor

    def step(self, frame: RawFrame) -> MapUpdate:
        """Process one frame (Algorithm 1, lines 1-13) and return the map update."""
        t0 = time.perf_counter()
        raw = self._units(frame.readings_counts)
        valid = np.isfinite(raw)
        probe = None if frame.probe_counts is None else self._units(frame.probe_counts)
        dark = None if frame.dark_counts is None else self._units(frame.dark_counts)
        led = None if frame.led_counts is None else self._units(frame.led_counts)
        led_bad = self.led_reference.step(led)  # the LED's identity and drift (protocol v3)
        reading = raw if led is None else raw * self.led_reference.scale
        filtered = self.filter.push(reading, valid)  # line 1: the smoothed reading ...
        fast = median_push(self.fast, reading, valid)  # ... and the fast one
        near = fast if self.near is None else median_push(self.near, reading, valid)
        unhealthy = self.health.check(frame.t_s, frame.seq, raw, fast, valid, probe, dark, led)
        T_world_disk, p_world_sensor, o_world_sensor = self._rays(frame.cable_lengths_mm)  # lines 2-4
        # lines 5-11, and the gap interval of tissue unlike the calibration target; an unhealthy unit's
        # reading is no evidence: no gap, status invalid (so no obstacle point)
        ranges, gap_min, gap_max = self.ranger.range_interval(frame.t_s, filtered, unhealthy)
        zones, reasons = self.zone_rule.decide(filtered, fast, ranges.status, unhealthy, self.health.reasons(),
                                               evidence=~self.health.unit_unhealthy, data_gap=self.health.data_gap,
                                               near_counts=near)
        p_obstacle = self.map.observe(frame.t_s, ranges, p_world_sensor, o_world_sensor)  # line 12
        self._forget_recovered(unhealthy)
        self.last_ranges, self.last_fast_counts = ranges, fast
        gap_min[self.zone_rule.ambiguous] = 0.0  # the near branch: contact cannot be excluded
        update = MapUpdate(
            t_s=frame.t_s, seq=frame.seq, zones=zones, gap_mm=ranges.gap_mm, gap_min_mm=gap_min,
            gap_max_mm=gap_max, status=ranges.status, filtered_counts=filtered,
            p_world_sensor_mm=p_world_sensor, o_world_sensor=o_world_sensor, p_world_obstacle_mm=p_obstacle,
            T_world_disk=T_world_disk, reasons=reasons, compute_s=time.perf_counter() - t0)
        if np.count_nonzero(led_bad):
            # After the zone rule, which keeps following the readings (its near-field evidence among them):
            # a unit not yet identified, not the one calibrated, or drifted too far is unknown whatever it reads.
            update = with_unknown(update, led_bad, self.led_reference.reasons())
            update = replace(update, compute_s=time.perf_counter() - t0)
        self.map.last = update
        return update

    def _forget_recovered(self, unhealthy: BoolArray) -> None:
        """A unit back from a fault starts its filter windows afresh: the fault's samples must not vote."""
        recovered = self._unhealthy_before & ~unhealthy
        if np.count_nonzero(recovered):
            self.filter.reset_channels(recovered)
            median_reset_channels(self.fast, recovered)
            if self.near is not None:
                median_reset_channels(self.near, recovered)
        self._unhealthy_before = unhealthy

    def poll(self, t_now_s: float) -> MapUpdate | None:
        """The map as of ``t_now_s`` when no frame has come: stale units turn ``UNKNOWN``, and every
        unit does while the link is reported faulty (:meth:`set_link_health`)."""
        update = self.map.at(t_now_s)
        reason = self.health.link_reason if self.health.enabled else ""
        if update is None or not reason:
            return update
        return with_unknown(update, np.ones(update.n_units, dtype=bool), reason, t_s=t_now_s)
