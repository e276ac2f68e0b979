"""Readings to gaps, with thresholds and a status per unit (paper Algorithm 1, lines 5-11).

Each unit's calibration gives a monotone curve ``V(d)`` and a valid reading band
``[v_low, v_high]``. Inside the band the gap comes from the inverse curve; a reading beyond the
band is *contact* (gap 0) or *out of range* (gap ``max_distance_mm``) depending on which side it
falls. The side is decided by the direction of the curve, never by the threshold's name: for the
paper's sensor the reading rises as the gap closes, so a reading above ``v_high`` is contact; an
inverted circuit flips it. (The paper's ``reading < threshold_low -> 0`` is right only for an
inverted circuit.)

The ranging needs of a calibration only what :class:`~circumsense.calibration.curves.Curves`
holds: per unit the direction, the band, and a vectorised monotone inverse, whatever the curve's
family (logistic, power law, monotone spline; docs/calibration.md). A unit whose fit failed has
no curve: its readings are invalid, never a gap.
"""

from __future__ import annotations

import numpy as np

from circumsense import ranging_kernel
from circumsense.calibration.curves import Curves
from circumsense.messages import BoolArray, FloatArray, Ranges, RangeStatus

_INVALID, _IN_RANGE = int(RangeStatus.INVALID), int(RangeStatus.IN_RANGE)
_OUT_OF_RANGE, _CONTACT = int(RangeStatus.OUT_OF_RANGE), int(RangeStatus.CONTACT)


def curve_sign(curves: Curves) -> FloatArray:
    """+1 where the reading rises as the gap closes, -1 otherwise: ``sign * V`` grows as the gap closes."""
    return np.where(curves.rising, 1.0, -1.0)


def reading_at_or_nearer(curves: Curves, gap_mm: float | FloatArray) -> FloatArray:
    """Per unit, the signed reading ``t`` with ``gap(V) <= gap_mm  <=>  sign V >= t``, shape (n_units,)
    (``gap_mm`` one gap for every unit, or one per unit).

    With the ranging's conventions at the band's edges (beyond the near edge is contact, gap 0;
    beyond the far edge is out of range): inside the band it is ``sign V(gap_mm)``; nearer than the
    band only contact qualifies (just above the near edge); beyond the band anything not out of
    range qualifies (the far edge). NaN for a failed unit (no reading qualifies).
    """
    sign = curve_sign(curves)
    near = np.where(curves.rising, curves.v_high, curves.v_low) * sign
    far = np.where(curves.rising, curves.v_low, curves.v_high) * sign
    g = np.where(curves.ok, np.clip(gap_mm, curves.gap_near_mm, curves.gap_far_mm), np.nan)
    inside = curves.reading_from_gap(g) * sign
    return np.asarray(np.where(gap_mm < curves.gap_near_mm, np.nextafter(near, np.inf),
                               np.where(gap_mm > curves.gap_far_mm, far, inside)), dtype=np.float64)


def light_zero(curves: Curves) -> FloatArray:
    """Each unit's reading with no light from its LED: the level the tissue's reflectance scales about.

    For the paper's sensor (the reading rises with the light) it is taken as 0: with LED switching
    (wire protocol v3, readings lit - dark) that is exactly the reading of no light; without it the
    dark level is unknown to the host (a fitted curve's lower plateau lies above it, as no stage
    reaches far enough), and 0 errs on the near side: the dark level is read as a little light. For
    an inverting circuit (the reading falls with the light) it is the curve's far plateau.
    """
    return np.where(curves.rising, 0.0, curves.floor_reading)


def gap_interval(curves: Curves, reading: FloatArray, scale_min: float, scale_max: float
                 ) -> tuple[FloatArray, FloatArray]:
    """The far-branch gap interval of readings from tissue unlike the calibration target.

    A reading ``V`` of a surface whose signal is ``s`` times the calibration target's is
    ``zero + s (V_cal(d) - zero)`` (``zero``: :func:`light_zero`). The nearest gap it allows is the darkest tissue's
    (``s_min``), the farthest the brightest's (``s_max``). Per frame, build a :class:`GapInterval`
    once and call it: this is the same, its per-unit constants made anew.

    Parameters
    ----------
    curves : Curves
    reading : ndarray, shape (n_units,)
        Filtered readings (NaN: none).
    scale_min, scale_max : float
        ``[tissue]``'s range of ``s`` (:class:`~circumsense.config.TissueConfig`).

    Returns
    -------
    gap_min_mm, gap_max_mm : ndarray, shape (n_units,)
        ``gap_min_mm`` is 0 where even the darkest tissue would be nearer than the band (contact
        cannot be excluded); ``gap_max_mm`` is +inf where the brightest would be beyond the band.
        NaN where there is no reading or no curve.
    """
    return GapInterval(curves, scale_min, scale_max)(reading)


class GapInterval:
    """:func:`gap_interval` with the units' constants (zero level, direction, band edges) computed once.

    The arithmetic is :meth:`Ranger.range_interval`'s (one implementation of the band's inverse).

    Parameters
    ----------
    curves : Curves
    scale_min, scale_max : float
        ``[tissue]``'s range of ``s``.
    """

    def __init__(self, curves: Curves, scale_min: float, scale_max: float) -> None:
        self.curves = curves
        self.scale_min, self.scale_max = float(scale_min), float(scale_max)
        self._ranger = Ranger(curves, 0.0, self.scale_min, self.scale_max)
        self._none = np.zeros(curves.n_units, dtype=bool)

    def __call__(self, reading: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(gap_min_mm, gap_max_mm)`` of filtered readings (n_units,), as :func:`gap_interval`."""
        _, gap_min, gap_max = self._ranger.range_interval(0.0, reading, self._none)
        return gap_min, gap_max


class Ranger:
    """Vectorised gap estimation for every unit at once.

    Parameters
    ----------
    curves : Curves
        One calibrated curve per configured unit, in unit order (``Calibration.curves()``).
    max_distance_mm : float
        ``MAX-DISTANCE`` of Algorithm 1: the gap reported beyond the band.
    scale_min, scale_max : float
        ``[tissue]``'s range of ``s`` for the gap interval of :meth:`range_interval` (default 1:
        the calibration target itself).

    Examples
    --------
    A unit whose reading rises as the gap closes, band 100..800 counts:

    >>> import numpy as np
    >>> from circumsense.calibration import fit_calibration, LogisticParams, reading_from_gap
    >>> d = np.linspace(0.6, 5.0, 60)
    >>> v = reading_from_gap(d, LogisticParams(v_max=900.0, k_per_mm=-2.0, d0_mm=1.5, epsilon=40.0))
    >>> ranger = Ranger(fit_calibration(d, v[:, None], ["u0"], model="logistic4").curves(), 5.0)
    >>> r = ranger.range(0.0, np.array([490.0]))
    >>> round(float(r.gap_mm[0]), 3), RangeStatus(int(r.status[0])).name
    (1.5, 'IN_RANGE')
    >>> [RangeStatus(int(s)).name for s in ranger.range(0.0, np.array([2000.0])).status]
    ['CONTACT']
    """

    def __init__(self, curves: Curves, max_distance_mm: float, scale_min: float = 1.0,
                 scale_max: float = 1.0) -> None:
        self.curves = curves
        self.max_distance_mm = float(max_distance_mm)
        self.gap_near_mm = curves.gap_near_mm
        self.gap_far_mm = curves.gap_far_mm
        n = curves.n_units
        self._failed = ~curves.ok
        sign = curve_sign(curves)
        # "reading * sign > limit * sign": one comparison serves both directions of the curve.
        self._sign = sign
        self._near_limit = np.where(curves.rising, curves.v_high, curves.v_low) * sign
        self._far_limit = np.where(curves.rising, curves.v_low, curves.v_high) * sign
        self._floor = light_zero(curves)
        # The three readings of a frame's ranging, one row each: the reading itself (the gap), then the
        # calibration target's reading of the same gap for the darkest and the brightest tissue (its
        # interval). Beyond the band's near and far edges each row has its own gap.
        self._scale = np.array([[float(scale_min)], [float(scale_max)]])
        self._beyond_near = np.stack([np.zeros(n), np.zeros(n), curves.gap_near_mm])
        self._beyond_far = np.stack([np.full(n, self.max_distance_mm), curves.gap_far_mm, np.full(n, np.inf)])
        self._none = np.zeros(n, dtype=bool)
        ranging_kernel.compile_kernels()  # now (or the cached machine code loaded), not at the first frame

    @property
    def n_units(self) -> int:
        return self.curves.n_units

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
        return self.range_interval(t_s, filtered_counts, self._none)[0]

    def range_interval(self, t_s: float, filtered_counts: FloatArray, unhealthy: BoolArray
                       ) -> tuple[Ranges, FloatArray, FloatArray]:
        """:meth:`range` and the far-branch gap interval (:func:`gap_interval`) of one frame, with the
        units in ``unhealthy`` believed no more: no gap, no interval, status invalid.

        The three readings go through one clip and one inverse of the curves, shape (3, n_units).

        Returns
        -------
        ranges : Ranges
        gap_min_mm, gap_max_mm : ndarray, shape (n_units,)
        """
        c = self.curves
        band, assemble = ranging_kernel.BAND_KERNEL, ranging_kernel.GAP_KERNEL
        if band is not None and assemble is not None:  # the same steps compiled (circumsense.ranging_kernel)
            n = filtered_counts.shape[0]
            f = np.ascontiguousarray(filtered_counts, dtype=np.float64)
            clipped, near_b, far_b = np.empty((3, n)), np.empty((3, n), dtype=bool), np.empty((3, n), dtype=bool)
            band(f, self._floor, self._scale, self._sign, self._near_limit, self._far_limit, c.v_low, c.v_high,
                 clipped, near_b, far_b)
            gaps, status_k = np.empty((3, n)), np.empty(n, dtype=np.int8)
            assemble(c.gap_from_reading(clipped), near_b, far_b, self._beyond_near, self._beyond_far, f,
                     self._failed, np.ascontiguousarray(unhealthy), gaps, status_k)
            return Ranges(t_s, filtered_counts, gaps[0], status_k), gaps[1], gaps[2]
        v = np.empty((3, filtered_counts.shape[0]))
        v[0] = filtered_counts
        np.add(self._floor, (filtered_counts - self._floor) / self._scale, out=v[1:])
        signed = v * self._sign
        near = signed > self._near_limit  # NaN compares False: neither beyond the near edge nor the far one
        far = signed < self._far_limit
        # Inside the band the inverse is defined; clipping first keeps it warning-free and bounded.
        gap = c.gap_from_reading(np.minimum(np.maximum(v, c.v_low), c.v_high))
        gap = np.where(near, self._beyond_near, np.where(far, self._beyond_far, gap))
        # no reading, no curve or no belief: NaN (a missing reading is neither beyond the near edge nor the far)
        missing = np.isnan(filtered_counts) | self._failed | unhealthy
        gap[:, missing] = np.nan
        status = near[0].view(np.int8) * np.int8(_CONTACT - _IN_RANGE) + far[0].view(np.int8) * np.int8(
            _OUT_OF_RANGE - _IN_RANGE) + np.int8(_IN_RANGE)
        status[missing] = _INVALID
        return Ranges(t_s, filtered_counts, gap[0], status), gap[1], gap[2]
