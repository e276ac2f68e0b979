"""The demo scenario: plates approach every unit in turn while the robot bends slowly.

One *cycle* is an approach per unit, units in an interleaved order (0, 2, 1,
3, ...: successive plates come from different sides). Each approach: a finite
plate appears at ``far_mm`` (beyond the ranging's max distance) on the unit's
ray, closes at constant speed (1-3 mm/s) to ``near_mm`` (0.7-0.9 mm: past the
1.0 mm intrusion threshold, short of the ≈0.6 mm response peak below which the
reading is ambiguous), dwells, retreats at the same speed and vanishes. The
next approach starts when the previous one starts retreating (two plates, on
different units, may be in view at once), so even slow draws put several
intrusions in 20 s. At 2 mm/s the MA(10) filter's 45 ms lag alone is a
0.09 mm range error while the plate moves, so faster approaches raise the RMSE.

The plate's normal is ``-o`` of its unit at the start of the dwell (normal
incidence; ``tilt_rad`` rotates it about the axis ``o × z_disk``). By default
the plate's offset is measured from the unit's current position
(``track_unit``): the robot bending at ~0.2 mm/s would otherwise move the
closest gap by up to ±0.2 mm during a 1 s dwell, past the 0.6 mm peak. The robot's slow bend has the cycle's
period, so every cycle repeats the first exactly and any duration works.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from circumsense.config import Config
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.messages import FloatArray
from circumsense.sensing import SensorLayout
from circumsense.sim.motion import Motion, SlowBendTrajectory
from circumsense.sim.world import TISSUE_ALBEDO, World, cast_plane


@dataclass(frozen=True)
class Approach:
    """One approach of a plate to one unit; times relative to the cycle start, s."""

    unit: int
    t_start_s: float
    far_mm: float
    near_mm: float
    speed_mm_s: float
    dwell_s: float
    tilt_rad: float = 0.0

    @property
    def travel_s(self) -> float:
        return (self.far_mm - self.near_mm) / self.speed_mm_s

    @property
    def t_near_s(self) -> float:
        """Arrival at ``near_mm`` (start of the dwell)."""
        return self.t_start_s + self.travel_s

    @property
    def t_retreat_s(self) -> float:
        return self.t_near_s + self.dwell_s

    @property
    def t_end_s(self) -> float:
        return self.t_retreat_s + self.travel_s

    def standoff_mm(self, t_s: float) -> float:
        """Designed gap along the ray at cycle time ``t_s``, mm (inf when the plate is absent)."""
        if t_s < self.t_start_s or t_s >= self.t_end_s:
            return math.inf
        if t_s < self.t_near_s:
            return self.far_mm - self.speed_mm_s * (t_s - self.t_start_s)
        if t_s < self.t_retreat_s:
            return self.near_mm
        return self.near_mm + self.speed_mm_s * (t_s - self.t_retreat_s)

    def crossing_times_s(self, gap_mm: float) -> tuple[float, float] | None:
        """Designed cycle times when the gap passes ``gap_mm`` inward and outward; None if never."""
        if not self.near_mm <= gap_mm <= self.far_mm:
            return None
        dt = (self.far_mm - gap_mm) / self.speed_mm_s
        return self.t_start_s + dt, self.t_end_s - dt


@dataclass(frozen=True)
class ApproachEvent:
    """An approach placed in absolute time: cycle ``cycle``, times in s."""

    cycle: int
    index: int
    approach: Approach
    t_start_s: float
    t_near_s: float
    t_retreat_s: float
    t_end_s: float


class ApproachSchedule:
    """A periodic sequence of approaching plates; also a :class:`~circumsense.sim.world.Surface`.

    Parameters
    ----------
    approaches : tuple of Approach
        One cycle, sorted by start (they may overlap in time).
    period_s : float
        Cycle period, s (>= the last approach's end).
    anchors_mm, directions, normals : ndarray, shape (n_approaches, 3)
        Each plate's anchor and ray direction (its unit's position and outward
        direction at dwell start) and the plate's normal; the plate passes
        through ``anchor + s(t) direction``.
    radius_mm : float
        Plate radius, mm.
    track_unit : bool
        True: the plate's offset is measured from its unit's *current* position
        (the rays passed to :meth:`intersect` must then be all units, in order),
        so the designed gap profile holds exactly while the robot bends; the
        plate keeps its orientation. False: the plate is fixed in the world at
        its anchor and the robot's bend adds to (or subtracts from) the gap.
    """

    def __init__(self, approaches: tuple[Approach, ...], period_s: float, anchors_mm: FloatArray,
                 directions: FloatArray, normals: FloatArray, radius_mm: float = 4.0, albedo: float = TISSUE_ALBEDO,
                 track_unit: bool = True) -> None:
        self.approaches = approaches
        self.period_s = period_s
        self.anchors_mm = np.asarray(anchors_mm, dtype=np.float64)
        self.directions = np.asarray(directions, dtype=np.float64)
        self.normals = np.asarray(normals, dtype=np.float64)
        self.radius_mm = radius_mm
        self.albedo = albedo
        self.track_unit = track_unit
        self._starts = [a.t_start_s for a in approaches]
        self._longest_s = max((a.t_end_s - a.t_start_s for a in approaches), default=0.0)
        if approaches and max(a.t_end_s for a in approaches) > period_s:
            raise ConfigError(f"ApproachSchedule: period_s = {period_s} s ends before the last approach "
                              f"({max(a.t_end_s for a in approaches)} s)")

    def active(self, t_s: float) -> tuple[list[int], float]:
        """Indices of the approaches in progress at ``t_s`` and the cycle time, s."""
        t_c = t_s % self.period_s
        i = bisect.bisect_right(self._starts, t_c) - 1
        out = []
        while i >= 0 and self._starts[i] > t_c - self._longest_s:
            if t_c < self.approaches[i].t_end_s:
                out.append(i)
            i -= 1
        return out, t_c

    def intersect(self, t_s: float, p_world: FloatArray, o_world: FloatArray
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = p_world.shape[0]
        albedo = np.full(n, self.albedo)
        gap, cos_inc = np.full(n, np.inf), np.zeros(n)
        active, t_c = self.active(t_s)
        for i in active:
            approach = self.approaches[i]
            base = p_world[approach.unit] if self.track_unit else self.anchors_mm[i]
            q = base + approach.standoff_mm(t_c) * self.directions[i]
            d, c = cast_plane(q, self.normals[i], p_world, o_world, self.radius_mm)
            if len(active) == 1:
                return d, c, albedo
            nearer = d < gap
            gap = np.where(nearer, d, gap)
            cos_inc = np.where(nearer, c, cos_inc)
        return gap, cos_inc, albedo

    def events_until(self, duration_s: float, t0_s: float = 0.0) -> list[ApproachEvent]:
        """Every approach starting in ``[t0_s, t0_s + duration_s)``, in absolute time."""
        out = []
        k = math.floor(t0_s / self.period_s)
        while k * self.period_s < t0_s + duration_s:
            base = k * self.period_s
            for i, a in enumerate(self.approaches):
                if t0_s <= base + a.t_start_s < t0_s + duration_s:
                    out.append(ApproachEvent(k, i, a, base + a.t_start_s, base + a.t_near_s,
                                             base + a.t_retreat_s, base + a.t_end_s))
            k += 1
        return out


def tilted_normal(o: FloatArray, z_disk: FloatArray, tilt_rad: float) -> FloatArray:
    """The normal of a plate facing a unit, tilted: ``-o`` rotated by ``tilt_rad`` about ``o × z_disk``
    (Rodrigues), so the plate leans along the robot's axis; the ray meets it at ``cos(tilt_rad)``.

    ``o`` is the unit's sensing direction and ``z_disk`` its disk's axis, world frame, unit vectors.
    """
    n = -o
    if tilt_rad == 0.0:
        return n
    axis = np.cross(o, z_disk)
    axis /= np.linalg.norm(axis)
    return n * math.cos(tilt_rad) + np.cross(axis, n) * math.sin(tilt_rad)


def demo_scenario(config: Config, seed: int, far_mm: float = 6.0, near_range_mm: tuple[float, float] = (0.7, 0.9),
                  speed_range_mm_s: tuple[float, float] = (1.0, 3.0), dwell_s: float = 1.0,
                  pause_s: float = 0.5, tilt_rad: float = 0.0, theta_max_rad: float = 0.12,
                  plate_radius_mm: float = 4.0, track_unit: bool = True
                  ) -> tuple[World, Motion, ApproachSchedule]:
    """Plates approaching every unit in turn while the robot bends slowly, repeating forever.

    Parameters
    ----------
    config : Config
    seed : int
        Draws each approach's near gap and speed (uniform in the ranges).
    far_mm, near_range_mm, speed_range_mm_s, dwell_s, pause_s
        Approach design, mm, mm/s, s (``pause_s``: before the first approach and
        after the last one of a cycle).
    tilt_rad : float
        Plate tilt from normal incidence, rad.
    theta_max_rad : float
        Peak bend of every segment, rad (slow: one bend per cycle).
    track_unit : bool
        See :class:`ApproachSchedule` (default True: designed gaps hold exactly).

    Returns
    -------
    world : World
        Holds the schedule as its one surface.
    motion : Motion
    schedule : ApproachSchedule
        The events (``schedule.events_until(duration_s)``).
    """
    rng = np.random.default_rng(seed)
    layout = SensorLayout.from_config(config)
    approaches = []
    t = pause_s
    order = list(range(0, layout.n_units, 2)) + list(range(1, layout.n_units, 2))
    for unit in order:
        a = Approach(unit=unit, t_start_s=t, far_mm=far_mm, near_mm=float(rng.uniform(*near_range_mm)),
                     speed_mm_s=float(rng.uniform(*speed_range_mm_s)), dwell_s=dwell_s, tilt_rad=tilt_rad)
        approaches.append(a)
        t = a.t_retreat_s
    period_s = max(a.t_end_s for a in approaches) + pause_s
    robot = Robot(config.segments)
    trajectory = SlowBendTrajectory(lengths_mm=tuple(s.length_mm for s in config.segments),
                                    theta_max_rad=theta_max_rad, period_s=period_s)
    motion = Motion(robot, trajectory)
    anchors = np.empty((len(approaches), 3))
    directions = np.empty((len(approaches), 3))
    normals = np.empty((len(approaches), 3))
    disks = list(layout.disks)
    for i, a in enumerate(approaches):
        T = motion.T_world_disk(a.t_near_s, disks)
        p, o = layout.rays_world(T)
        anchors[i] = p[a.unit]
        directions[i] = o[a.unit]
        normals[i] = tilted_normal(o[a.unit], T[layout.ring_of_unit[a.unit], :3, 2], tilt_rad)
    schedule = ApproachSchedule(tuple(approaches), period_s, anchors, directions, normals, radius_mm=plate_radius_mm,
                                track_unit=track_unit)
    return World((schedule,)), motion, schedule
