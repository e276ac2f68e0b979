"""The zone decision: fast entry, hysteresis and a minimum dwell on the way out (docs/latency.md).

Two estimates of each unit's state come in: the *smoothed* gap (Tukey fences + MA(10), the gap
the map reports) and the *fast* reading (running median of the last 5 raw samples). Per unit and
frame:

1. **Unknown first.** The map's zone is ``UNKNOWN`` (no valid smoothed reading, or a band that
   cannot vouch for safety) or a health check failed: ``UNKNOWN`` at once.
2. **Entry is immediate.** The candidate is the worse of the smoothed zone and the fast zone
   (the fast path may only add ``WARNING`` or ``INTRUSION``; it never makes a unit safer). If the
   candidate is at least as severe as the current zone, it is taken now.
3. **Exit needs evidence.** A less severe zone is taken only after ``release_samples``
   consecutive frames in which both estimates clear the thresholds raised by ``hysteresis_mm``;
   until then the current zone stands. Leaving ``UNKNOWN`` after a failed health check goes
   through the same dwell; a unit's first decision, and its first after a missing sample, is
   taken as it is (there is nothing to hold).

The fast path is compared in counts, not mm: for each unit and threshold d the reading
``V_thr(d)`` with ``gap(V) <= d  <=>  s V >= s V_thr(d)`` (s = +1 when the reading rises as the
gap closes, the sign of Algorithm 1's sides) is precomputed from the calibration, with the
ranging's conventions at the band edges (beyond the near edge: contact, gap 0; beyond the far
edge: out of range, gap ``max_distance_mm``). So the fast path costs two comparisons per unit.

Severity follows :data:`~circumsense.mapping.zones.SEVERITY` (safe < warning < unknown < intrusion).
The smoothed path is compared in counts too (``gap(V) <= d`` is the same test on the filtered
reading), so the worse of the two estimates is simply the larger signed reading.
"""

from __future__ import annotations

import numpy as np

from circumsense.calibration import Calibration, reading_from_gap
from circumsense.config import ZoneConfig
from circumsense.filtering.ring import SMALL, all_true, any_true
from circumsense.messages import FloatArray, IntArray, Zone

_UNKNOWN, _SAFE, _WARNING, _INTRUSION = (int(z) for z in (Zone.UNKNOWN, Zone.SAFE, Zone.WARNING, Zone.INTRUSION))
_ZONE_BY_RANK = np.array([_SAFE, _WARNING, _INTRUSION], dtype=np.int8)
_RANK_UNKNOWN = 1.5

REASON_INVALID = "invalid reading (missing sample)"
REASON_BAND = "out of range, but the calibrated band ends before the warning distance"


def signed_reading_thresholds(calibration: Calibration, gap_mm: float) -> tuple[FloatArray, FloatArray]:
    """Per-unit sign ``s`` and signed reading threshold ``t`` with ``gap(V) <= gap_mm  <=>  s V >= t``.

    Parameters
    ----------
    calibration : Calibration
        Units in unit order.
    gap_mm : float
        The zone threshold, mm.

    Returns
    -------
    sign : ndarray, shape (n_units,)
        +1 where the reading rises as the gap closes (k < 0), else -1.
    threshold : ndarray, shape (n_units,)
        Signed reading (counts): ``V_thr(gap_mm) * sign`` inside the band; just above the near edge
        when ``gap_mm`` is nearer than the band (only contact qualifies); the far edge when it is
        beyond the band (anything not out of range qualifies).
    """
    a = calibration.arrays()
    sign = np.where(np.asarray(a.k_per_mm) < 0, 1.0, -1.0)
    near = np.where(sign > 0, a.v_high, a.v_low) * sign
    far = np.where(sign > 0, a.v_low, a.v_high) * sign
    inside = reading_from_gap(np.clip(gap_mm, a.gap_near_mm, a.gap_far_mm), a.params) * sign
    threshold = np.where(gap_mm < a.gap_near_mm, np.nextafter(near, np.inf),
                         np.where(gap_mm > a.gap_far_mm, far, inside))
    return sign, np.asarray(threshold, dtype=float)


class ZoneDecider:
    """Streaming zone decision for ``n_units`` units.

    Parameters
    ----------
    zones : ZoneConfig
        Thresholds, ``hysteresis_mm`` and ``release_samples``.
    calibration : Calibration
        The units' calibrations (unit order), for the fast path's count thresholds.
    """

    def __init__(self, zones: ZoneConfig, calibration: Calibration) -> None:
        self.cfg = zones
        h = zones.hysteresis_mm
        self.sign, self._thr_i = signed_reading_thresholds(calibration, zones.intrusion_mm)
        self._thr_w = signed_reading_thresholds(calibration, zones.warning_mm)[1]
        self._thr_i_hi = signed_reading_thresholds(calibration, zones.intrusion_mm + h)[1]
        self._thr_w_hi = signed_reading_thresholds(calibration, zones.warning_mm + h)[1]
        self._all_rising = bool((self.sign > 0).all())
        n = self.sign.shape[0]
        self.zone: IntArray = np.zeros(n, dtype=np.int8)  # UNKNOWN before the first frame
        # Rank of the zone held: 0 safe, 1 warning, 1.5 unknown, 2 intrusion; -1 nothing to hold.
        self._cur = np.full(n, -1.0)
        self._release_run = np.zeros(n, dtype=np.int64)
        self._holding = False  # any release counter running
        self._small = n <= SMALL

    def decide(self, filtered_counts: FloatArray, fast_counts: FloatArray, unknown: np.ndarray,
               unhealthy: np.ndarray | None) -> IntArray:
        """Zones after one frame.

        Parameters
        ----------
        filtered_counts : ndarray, shape (n_units,)
            The smoothed reading (Tukey + MA), counts; NaN where missing.
        fast_counts : ndarray, shape (n_units,)
            The fast path's running median, counts (NaN: no fast evidence).
        unknown : ndarray of bool, shape (n_units,)
            Units without evidence this frame (invalid reading, band that cannot vouch, unhealthy).
        unhealthy : ndarray of bool, shape (n_units,), or None
            The subset of ``unknown`` failing a health check (their exit goes through the dwell);
            None: no unit is unhealthy.

        Returns
        -------
        ndarray of int8, shape (n_units,)
            :class:`Zone` per unit (also kept as :attr:`zone`).
        """
        if self._all_rising:
            s = np.fmax(filtered_counts, fast_counts)  # the nearer-looking estimate; NaN ignored
        else:
            s = np.fmax(filtered_counts * self.sign, fast_counts * self.sign)
        # Rank: 0 safe, 1 warning, 2 intrusion (intrusion implies warning: thr_i >= thr_w).
        entry = (s >= self._thr_w).view(np.int8) + (s >= self._thr_i).view(np.int8)  # NaN compares False
        cur = self._cur
        escalate = entry >= cur
        any_unknown = any_true(unknown)
        if not any_unknown and not self._holding and all_true(escalate):  # the common frame
            np.copyto(cur, entry)
            self.zone = _ZONE_BY_RANK.take(entry)  # take: cheaper than fancy indexing at a few units
            return self.zone
        held = (s >= self._thr_w_hi).view(np.int8) + (s >= self._thr_i_hi).view(np.int8)
        releasing = ~escalate & (held < cur)
        run = np.where(releasing, self._release_run + 1, 0)
        release_now = releasing & (run >= self.cfg.release_samples)
        new = np.where(escalate, entry, np.where(release_now, held, cur))  # float64: cur is float64
        run[release_now] = 0
        if any_unknown:
            # After a failed health check the way out goes through the dwell; after a mere missing
            # sample (the filters skip it) the next valid sample is taken as it is.
            new[unknown] = -1.0 if unhealthy is None else np.where(unhealthy[unknown], _RANK_UNKNOWN, -1.0)
            run[unknown] = 0
        # Ranks -1 (nothing held) and 1.5 (unknown, fixed up below) truncate into 0..2; take clips.
        zone = _ZONE_BY_RANK.take(new.astype(np.intp), mode="clip")
        # Each fix-up only when it can change something (a list test is cheap at a few units).
        if not self._small or _RANK_UNKNOWN in new.tolist():
            zone[new == _RANK_UNKNOWN] = _UNKNOWN
        if any_unknown:
            zone[unknown] = _UNKNOWN
        self._release_run = run
        self._holding = any_true(run > 0)
        self._cur = new
        self.zone = zone
        return zone
