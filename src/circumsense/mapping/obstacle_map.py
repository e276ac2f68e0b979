"""The local obstacle map around the robot (paper §IV-C; docs/design.md, "Zones").

For each unit with a valid reading the map holds the obstacle point
``p = p_sensor + d o_sensor`` (world frame, mm) and the obstacle plane through it
with normal ``-o_sensor``. It keeps recent observations with time stamps in a
fixed-size ring buffer (bounded memory for any run length), ages them out after
``max_age_s``, and marks a unit ``UNKNOWN`` when its last valid reading is older
than ``stale_s``.

Queries a controller needs: zone and clearance per unit and per disk, the
closest obstacle, and the remembered obstacle points in any frame. The zones themselves come
from the one zone rule (:mod:`circumsense.mapping.zones`); the map only remembers and ages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from circumsense.config import Config
from circumsense.mapping.zones import REASON_STALE, with_unknown, worst_zone
from circumsense.messages import FloatArray, IntArray, MapUpdate, Ranges, RangeStatus, Zone

# Plain ints in the per-frame code: an IntEnum member lookup costs more than the comparison.
_INVALID, _IN_RANGE, _CONTACT = int(RangeStatus.INVALID), int(RangeStatus.IN_RANGE), int(RangeStatus.CONTACT)
#: Per status: the unit saw a surface (in range or in contact), so its ray places an obstacle point.
_SEEN = np.zeros(max(int(s) for s in RangeStatus) + 1, dtype=bool)
_SEEN[[_IN_RANGE, _CONTACT]] = True


def _gap_max(ranges: Ranges) -> FloatArray:
    """Upper end of the gap interval: +inf beyond the band (nothing bounds it), else the gap."""
    return np.where(ranges.status == RangeStatus.OUT_OF_RANGE, np.inf, ranges.gap_mm)


@dataclass(frozen=True)
class Obstacle:
    """One obstacle observation."""

    unit: int
    gap_mm: float
    p_world_mm: FloatArray  #: (3,) obstacle point
    normal_world: FloatArray  #: (3,) plane normal, pointing from the obstacle toward the robot
    t_s: float


class ObstacleMap:
    """Streaming obstacle map with ageing and staleness.

    Parameters
    ----------
    config : Config
        Stale and age limits, ring layout.
    history_capacity : int, optional
        Observations kept; defaults to ``max_age_s * rate_hz * n_units`` (+10 %).
    """

    def __init__(self, config: Config, history_capacity: int | None = None) -> None:
        self.config = config
        z = config.zones
        self.stale_s, self.max_age_s = z.stale_s, z.max_age_s
        self.n_units = config.n_units
        self.ring_of_unit = np.repeat(np.arange(len(config.rings)), [r.n_units for r in config.rings])
        self.last_valid_t_s = np.full(self.n_units, -math.inf)
        frames = (history_capacity or int(1.1 * z.max_age_s * config.rate_hz * self.n_units) + 1) // self.n_units
        cap = max(4, frames) * self.n_units  # whole frames: slot i always holds unit i % n_units
        self._hist_frame_t = np.full(cap // self.n_units, -math.inf)  # one time stamp per stored frame
        self._hist_unit = np.tile(np.arange(self.n_units, dtype=np.int32), cap // self.n_units)
        self._hist_p = np.full((cap, 3), np.nan)
        self._hist_gap = np.full(cap, np.nan)
        self._hist_next = 0
        self.last: MapUpdate | None = None

    # --- update -------------------------------------------------------------------------------------
    def observe(self, t_s: float, ranges: Ranges, p_world_sensor_mm: FloatArray,
                o_world_sensor: FloatArray) -> FloatArray:
        """Fold one frame's ranges into the map's memory (``UpdateMap`` of Algorithm 1).

        Returns the obstacle point per unit, shape (n_units, 3), NaN where the unit saw none
        (an invalid reading, or out of range). The pipeline decides zones with the zone rule
        and then sets :attr:`last`.
        """
        status = ranges.status
        self.last_valid_t_s[status != _INVALID] = t_s
        seen = _SEEN[status]
        p_obstacle = np.where(seen[:, None], p_world_sensor_mm + ranges.gap_mm[:, None] * o_world_sensor, np.nan)
        # Every unit takes a slot each frame (NaN where it saw nothing): a fixed-size write, no indexing.
        self._remember(t_s, p_obstacle, ranges.gap_mm)
        return p_obstacle

    def _remember(self, t_s: float, p: FloatArray, gap: FloatArray) -> None:
        n = self.n_units
        start = self._hist_next
        self._hist_frame_t[start // n] = t_s
        self._hist_p[start:start + n] = p
        self._hist_gap[start:start + n] = gap
        self._hist_next = 0 if start + 2 * n > self._hist_gap.shape[0] else start + n

    def at(self, t_now_s: float) -> MapUpdate | None:
        """The last update as seen at ``t_now_s``: units without a fresh reading become ``UNKNOWN``.

        Call this when no frame has arrived (a stalled link): after ``stale_s`` every unit
        whose last valid reading is older turns ``UNKNOWN``.
        """
        last = self.last
        if last is None:
            return None
        stale = (t_now_s - self.last_valid_t_s) > self.stale_s
        if not stale.any():
            return last
        return with_unknown(last, stale, REASON_STALE, t_s=t_now_s)

    # --- queries --------------------------------------------------------------------------------------
    def zones(self, t_now_s: float | None = None) -> IntArray:
        """Current zone per unit (all ``UNKNOWN`` before the first frame)."""
        u = self.last if t_now_s is None else self.at(t_now_s)
        return np.zeros(self.n_units, dtype=np.int8) if u is None else u.zones

    def clearance_mm(self, t_now_s: float | None = None) -> FloatArray:
        """Current gap per unit, mm; NaN where unknown (a controller must treat NaN as no clearance)."""
        u = self.last if t_now_s is None else self.at(t_now_s)
        return np.full(self.n_units, np.nan) if u is None else u.gap_mm

    def ring_zone(self, ring: int, t_now_s: float | None = None) -> Zone:
        """Worst zone among the units of one ring (i.e. one sensing disk)."""
        return worst_zone(self.zones(t_now_s)[self.ring_of_unit == ring])

    def ring_clearance_mm(self, ring: int, t_now_s: float | None = None) -> float:
        """Smallest gap among a ring's units, mm; NaN if any of them is unknown."""
        z = self.zones(t_now_s)[self.ring_of_unit == ring]
        if (z == Zone.UNKNOWN).any():
            return math.nan
        return float(np.min(self.clearance_mm(t_now_s)[self.ring_of_unit == ring]))

    def closest_obstacle(self, t_now_s: float | None = None) -> Obstacle | None:
        """The current observation with the smallest gap, or None if no unit sees an obstacle."""
        u = self.last if t_now_s is None else self.at(t_now_s)
        if u is None:
            return None
        seen = np.isfinite(u.p_world_obstacle_mm[:, 0])
        if not seen.any():
            return None
        i = int(np.flatnonzero(seen)[np.argmin(u.gap_mm[seen])])
        return Obstacle(unit=i, gap_mm=float(u.gap_mm[i]), p_world_mm=u.p_world_obstacle_mm[i],
                        normal_world=-u.o_world_sensor[i], t_s=u.t_s)

    def obstacle_points(self, t_now_s: float, T_frame_world: FloatArray | None = None,
                        max_age_s: float | None = None) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Remembered obstacle points not older than ``max_age_s`` (default: the map's).

        Parameters
        ----------
        t_now_s : float
            The present, s.
        T_frame_world : ndarray, shape (4, 4), optional
            Express the points in this frame (e.g. ``inv(T_world_disk)`` for the disk frame).

        Returns
        -------
        points_mm : ndarray, shape (n, 3)
        age_s : ndarray, shape (n,)
        unit : ndarray of int, shape (n,)
        """
        horizon = self.max_age_s if max_age_s is None else max_age_s
        age = t_now_s - np.repeat(self._hist_frame_t, self.n_units)
        # A unit that saw nothing (beyond the band) has a finite gap, the max distance, but no point.
        keep = (age >= 0) & (age <= horizon) & np.isfinite(self._hist_gap) & np.isfinite(self._hist_p[:, 0])
        p = self._hist_p[keep]
        if T_frame_world is not None:
            p = p @ T_frame_world[:3, :3].T + T_frame_world[:3, 3]
        return p, age[keep], self._hist_unit[keep]
