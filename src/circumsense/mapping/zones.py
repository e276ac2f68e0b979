"""Zone of each unit from its gap and status (SPEC §3.7).

Pure functions on arrays. ``UNKNOWN`` is the answer whenever the evidence is
missing: an invalid reading, a stale one, or an out-of-range reading from a unit
whose calibrated band ends before the warning distance (it cannot tell
"beyond the band" from "inside the warning zone").
"""

from __future__ import annotations

import numpy as np

from circumsense.messages import FloatArray, IntArray, RangeStatus, Zone

#: How bad a zone is, for combining units (a disk's zone is its worst unit's).
#: ``UNKNOWN`` ranks above ``WARNING``: not knowing may hide an intrusion.
SEVERITY = np.array([2, 0, 1, 3], dtype=np.int8)  # indexed by Zone value
_UNKNOWN, _SAFE, _WARNING, _INTRUSION = (int(z) for z in (Zone.UNKNOWN, Zone.SAFE, Zone.WARNING, Zone.INTRUSION))
_INVALID, _OUT_OF_RANGE = int(RangeStatus.INVALID), int(RangeStatus.OUT_OF_RANGE)
_ZONE_BY_SEVERITY = np.array([Zone.SAFE, Zone.WARNING, Zone.UNKNOWN, Zone.INTRUSION], dtype=np.int8)


def zones_from_gaps(gap_mm: FloatArray, status: IntArray, *, intrusion_mm: float, warning_mm: float,
                    out_of_range_is_safe: np.ndarray | bool = True) -> IntArray:
    """Zone per unit.

    Parameters
    ----------
    gap_mm : ndarray, shape (n_units,)
        Gap per unit, mm (0 for contact, NaN for invalid).
    status : ndarray of int8, shape (n_units,)
        :class:`~circumsense.messages.RangeStatus` per unit.
    intrusion_mm, warning_mm : float
        Thresholds: ``gap <= intrusion_mm`` is intrusion, ``gap <= warning_mm`` warning.
    out_of_range_is_safe : bool or ndarray of bool, shape (n_units,)
        Whether an out-of-range reading proves the gap exceeds ``warning_mm``
        (true when the unit's band reaches beyond the warning distance).

    Returns
    -------
    ndarray of int8, shape (n_units,)
        :class:`~circumsense.messages.Zone` values.
    """
    zone = np.full(gap_mm.shape, _SAFE, dtype=np.int8)
    zone[gap_mm <= warning_mm] = _WARNING  # NaN compares False
    zone[gap_mm <= intrusion_mm] = _INTRUSION
    if out_of_range_is_safe is not True:
        zone[(status == _OUT_OF_RANGE) & ~np.asarray(out_of_range_is_safe)] = _UNKNOWN
    zone[status == _INVALID] = _UNKNOWN
    return zone


def worst_zone(zones: IntArray) -> Zone:
    """The most severe zone among ``zones`` (UNKNOWN if empty)."""
    if zones.size == 0:
        return Zone.UNKNOWN
    return Zone(int(_ZONE_BY_SEVERITY[SEVERITY[zones].max()]))


def is_safe(zone: int) -> bool:
    """Only ``SAFE`` is safe; ``UNKNOWN`` is not."""
    return int(zone) == Zone.SAFE
