"""Readings to gaps, with thresholds and a status per unit (paper Algorithm 1, lines 5-11; SPEC §3.5).

Each unit's calibration gives a logistic curve and a valid reading band
``[v_low, v_high]``. Inside the band the gap comes from the inverse curve; a
reading beyond the band is *contact* (gap 0) or *out of range* (gap
``max_distance_mm``) depending on which side it falls. The side is decided by
the sign of the curve's slope, never by the threshold's name: for this sensor
``k < 0`` (the reading rises as the gap closes), so a reading above ``v_high``
is contact; an inverted circuit (``k > 0``) flips it. The paper's
``reading < threshold_low -> 0`` is right only for an inverted circuit.
"""

from __future__ import annotations

import math

import numpy as np

from circumsense.calibration import Calibration, LogisticParams
from circumsense.calibration.model import gap_from_reading_in_band
from circumsense.filtering.ring import any_true
from circumsense.messages import FloatArray, Ranges, RangeStatus

# Plain ints: IntEnum attribute access costs more than the arithmetic on a few units.
_INVALID, _IN_RANGE = int(RangeStatus.INVALID), int(RangeStatus.IN_RANGE)
_OUT_OF_RANGE, _CONTACT = int(RangeStatus.OUT_OF_RANGE), int(RangeStatus.CONTACT)


class Ranger:
    """Vectorised gap estimation for every unit at once.

    Parameters
    ----------
    calibration : Calibration
        One unit calibration per configured unit, in unit order.
    max_distance_mm : float
        ``MAX-DISTANCE`` of Algorithm 1: the gap reported beyond the band.
    """

    def __init__(self, calibration: Calibration, max_distance_mm: float) -> None:
        a = calibration.arrays()
        self.calibration = calibration
        self.max_distance_mm = float(max_distance_mm)
        self._params = LogisticParams(v_max=a.v_max, k_per_mm=a.k_per_mm, d0_mm=a.d0_mm, epsilon=a.epsilon)
        self.gap_near_mm: FloatArray = np.asarray(a.gap_near_mm, dtype=float)
        self.gap_far_mm: FloatArray = np.asarray(a.gap_far_mm, dtype=float)
        rising_is_near = np.asarray(a.k_per_mm) < 0  # the reading rises as the gap closes
        # "reading * sign > limit * sign" lets one comparison serve both polarities.
        self._sign = np.where(rising_is_near, 1.0, -1.0)
        self._near_limit = np.where(rising_is_near, a.v_high, a.v_low) * self._sign
        self._far_limit = np.where(rising_is_near, a.v_low, a.v_high) * self._sign
        self._band_lo = np.minimum(a.v_low, a.v_high)
        self._band_hi = np.maximum(a.v_low, a.v_high)
        self._all_rising = bool(rising_is_near.all())
        self._all_in_range = np.full(self._sign.shape[0], _IN_RANGE, dtype=np.int8)

    @property
    def n_units(self) -> int:
        return int(self._sign.shape[0])

    def range(self, t_s: float, filtered_counts: FloatArray) -> Ranges:
        """Gap and status for each unit.

        Parameters
        ----------
        t_s : float
            Time of the frame, s.
        filtered_counts : ndarray, shape (n_units,)
            Filtered readings in the calibration's reading unit; NaN = missing.

        Returns
        -------
        Ranges
            ``gap_mm`` is 0 for contact, ``max_distance_mm`` out of range, NaN for invalid.
        """
        # The common calibration (reading rises as the gap closes): the sign is +1, skip the product.
        signed = filtered_counts if self._all_rising else filtered_counts * self._sign
        contact = signed > self._near_limit  # NaN compares False: neither contact nor far
        far = signed < self._far_limit
        # Inside the band the inverse is defined; clipping first keeps it warning-free and bounded.
        # (np.maximum/np.minimum: np.clip's Python wrapper costs more than the arithmetic at a few units.)
        gap = gap_from_reading_in_band(np.minimum(np.maximum(filtered_counts, self._band_lo), self._band_hi),
                                       self._params)
        status = self._all_in_range.copy()
        # Each fix-up only when needed: the common frame has every unit in range.
        if any_true(contact):
            gap[contact] = 0.0
            status[contact] = _CONTACT
        if any_true(far):
            gap[far] = self.max_distance_mm
            status[far] = _OUT_OF_RANGE
        if not math.isfinite(sum(filtered_counts.tolist())):
            status[np.isnan(filtered_counts)] = _INVALID
        return Ranges(t_s, filtered_counts, gap, status)  # positional: cheaper to build, same fields
