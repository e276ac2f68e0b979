"""Every unit's far-branch curve as ``(n_units,)`` arrays: the interface the ranging hot path uses.

``Calibration.curves()`` groups the units by curve family and keeps, per family, the parameters
as arrays, so that a frame of every unit converts in one call per family:

- logistic (logistic3 and logistic4) and power law: the analytic forward curve and its exact
  inverse (:mod:`.model`, :mod:`.power_law`);
- monotone spline: the curve tabulated on 2049 evenly spaced gaps per unit, read by linear
  interpolation, and the exact inverse of that piecewise-linear table (one ``searchsorted`` over
  every spline unit at once: each unit's table is mapped into its own unit interval ``[u, u + 1]``).
  The table departs from the PCHIP it samples by far less than a count (a test bounds it);
- failed units: NaN.

With one family and no failed unit (the usual case) the call is a single vectorised evaluation,
with no gather or scatter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from circumsense.calibration import model as logistic
from circumsense.calibration import power_law
from circumsense.calibration.families import LogisticCurve, PowerLawCurve, SplineCurve
from circumsense.calibration.model import FloatArray, LogisticParams
from circumsense.calibration.power_law import PowerLawParams
from circumsense.calibration.unit import UnitCalibration

#: Samples of each spline unit's table.
SPLINE_TABLE_SIZE = 2049


class _Group:
    """Units of one family: ``idx`` their positions in unit order."""

    idx: np.ndarray

    def forward(self, gap_mm: FloatArray) -> FloatArray:
        raise NotImplementedError

    def inverse(self, reading: FloatArray) -> FloatArray:
        raise NotImplementedError


class _Logistic(_Group):
    def __init__(self, idx: np.ndarray, curves: Sequence[LogisticCurve]) -> None:
        self.idx = idx
        col = [np.array([float(getattr(c.params, f)) for c in curves])
               for f in ("v_max", "k_per_mm", "d0_mm", "epsilon")]
        self.params = LogisticParams(*col)

    def forward(self, gap_mm: FloatArray) -> FloatArray:
        return logistic.reading_from_gap(gap_mm, self.params)

    def inverse(self, reading: FloatArray) -> FloatArray:
        return logistic.gap_from_reading_in_band(reading, self.params)


class _PowerLaw(_Group):
    def __init__(self, idx: np.ndarray, curves: Sequence[PowerLawCurve]) -> None:
        self.idx = idx
        col = [np.array([float(getattr(c.params, f)) for c in curves]) for f in ("a", "b", "delta_mm", "c")]
        self.params = PowerLawParams(*col)

    def forward(self, gap_mm: FloatArray) -> FloatArray:
        return power_law.reading_from_gap(gap_mm, self.params)

    def inverse(self, reading: FloatArray) -> FloatArray:
        return power_law.gap_from_reading_in_band(reading, self.params)


class _Spline(_Group):
    def __init__(self, idx: np.ndarray, curves: Sequence[SplineCurve], n: int = SPLINE_TABLE_SIZE) -> None:
        self.idx = idx
        self.n = n
        tabs = [c.spline.table(n) for c in curves]
        self.g0 = np.array([t[0] for t in tabs])
        self.step = np.array([t[1] for t in tabs])
        table = np.stack([t[2] for t in tabs])  # (n_units, n)
        self.table_flat = table.ravel()
        m = len(curves)
        self.offset = np.arange(m) * n
        self.last = self.offset + n - 2
        self.units = np.arange(m, dtype=np.float64)
        self.sign = np.where(table[:, -1] > table[:, 0], 1.0, -1.0)
        self.t0 = self.sign * table[:, 0]
        self.t_range = self.sign * (table[:, -1] - table[:, 0])
        # each unit's table rises through [u, u + 1]: one sorted key array for every unit
        keys = np.arange(m)[:, None] + (self.sign[:, None] * table - self.t0[:, None]) / self.t_range[:, None]
        self.keys = np.maximum.accumulate(keys.ravel())  # rounding can never unsort it

    def forward(self, gap_mm: FloatArray) -> FloatArray:
        t = (gap_mm - self.g0) / self.step
        # fmin/fmax drop NaN (a NaN gap gets a valid index; the final where puts the NaN back)
        i = np.fmin(np.fmax(np.floor(t), 0.0), self.n - 2).astype(np.intp)
        flat = i + self.offset
        lo = self.table_flat[flat]
        v = lo + (t - i) * (self.table_flat[flat + 1] - lo)
        return np.asarray(np.where((t >= 0.0) & (t <= self.n - 1), v, np.nan), dtype=np.float64)

    def inverse(self, reading: FloatArray) -> FloatArray:
        u = (self.sign * reading - self.t0) / self.t_range
        q = self.units + np.fmin(np.fmax(u, 0.0), 1.0)
        j = np.searchsorted(self.keys, q, side="right") - 1
        j = np.minimum(np.maximum(j, self.offset), self.last)
        k0 = self.keys[j]
        den = self.keys[j + 1] - k0
        frac = (q - k0) / np.where(den > 0, den, np.inf)  # a flat table step (tied keys): its start
        gap = self.g0 + self.step * ((j - self.offset) + frac)
        return np.asarray(np.where((u >= 0.0) & (u <= 1.0), gap, np.nan), dtype=np.float64)


class _Failed(_Group):
    def __init__(self, idx: np.ndarray) -> None:
        self.idx = idx

    def forward(self, gap_mm: FloatArray) -> FloatArray:
        return np.full(gap_mm.shape, np.nan)

    def inverse(self, reading: FloatArray) -> FloatArray:
        return np.full(reading.shape, np.nan)


@dataclass(frozen=True, eq=False)
class Curves:
    """The far-branch curves of every unit, in unit order (``Calibration.curves()``).

    Attributes
    ----------
    ok : ndarray of bool, shape (n_units,)
        False for a failed unit (every other array is NaN there; its readings read ``unknown``).
    rising : ndarray of bool, shape (n_units,)
        True where the reading rises as the gap closes.
    v_low, v_high : ndarray, shape (n_units,)
        The valid band's readings, reading units.
    gap_near_mm, gap_far_mm : ndarray, shape (n_units,)
        The valid band's gaps, mm.
    floor_reading : ndarray, shape (n_units,)
        Each curve's reading with nothing in view.
    full_scale : ndarray, shape (n_units,)
        The largest reading the sensor can output; NaN if unknown.
    clip_gap_mm : ndarray, shape (n_units,)
        Gap at and inside which readings clip at full scale; NaN: none.
    peak_gap_mm, peak_reading, contact_reading : ndarray, shape (n_units,)
        The measured near field (NaN where none was measured).
    near_branch : ndarray of int8, shape (n_units,)
        0: none (monotone to contact), 1: measured, 2: unknown (a version-1 file).
    """

    ok: np.ndarray
    rising: np.ndarray
    v_low: FloatArray
    v_high: FloatArray
    gap_near_mm: FloatArray
    gap_far_mm: FloatArray
    floor_reading: FloatArray
    full_scale: FloatArray
    clip_gap_mm: FloatArray
    peak_gap_mm: FloatArray
    peak_reading: FloatArray
    contact_reading: FloatArray
    near_branch: np.ndarray
    groups: tuple[_Group, ...]

    @property
    def n_units(self) -> int:
        return int(self.ok.shape[0])

    def reading_from_gap(self, gap_mm: ArrayLike) -> FloatArray:
        """Far-branch reading of each unit at a gap.

        Parameters
        ----------
        gap_mm : array_like, shape (n_units,) or (k, n_units)
            Gap per unit, mm.

        Returns
        -------
        ndarray, same shape
            Readings; NaN for failed units (and outside a spline's knots).
        """
        g = np.asarray(gap_mm, dtype=np.float64)
        if len(self.groups) == 1:
            return self.groups[0].forward(g)
        out = np.empty(g.shape)
        for grp in self.groups:
            out[..., grp.idx] = grp.forward(g[..., grp.idx])
        return out

    def gap_from_reading(self, reading: ArrayLike) -> FloatArray:
        """Far-branch gap of each unit's reading.

        Parameters
        ----------
        reading : array_like, shape (n_units,) or (k, n_units)
            One reading per unit (or k of them), inside ``[v_low, v_high]`` (clip first: outside, the
            result is NaN, for the analytic families with numpy's warning).

        Returns
        -------
        ndarray, same shape
            Gap, mm; NaN for failed units.
        """
        v = np.asarray(reading, dtype=np.float64)
        if len(self.groups) == 1:
            return self.groups[0].inverse(v)
        out = np.empty(v.shape)
        for grp in self.groups:
            out[..., grp.idx] = grp.inverse(v[..., grp.idx])
        return out


def curves_of(units: Sequence[UnitCalibration], full_scale: float | None) -> Curves:
    """Build :class:`Curves` for ``units`` (in their order)."""
    n = len(units)
    kinds: dict[str, list[int]] = {}
    for i, u in enumerate(units):
        kinds.setdefault(u.curve.family if (u.ok and u.curve is not None) else "failed", []).append(i)
    groups: list[_Group] = []
    for kind, members in kinds.items():
        idx = np.array(members, dtype=np.intp)
        cs = [units[i].curve for i in members]
        if kind == "logistic":
            groups.append(_Logistic(idx, [c for c in cs if isinstance(c, LogisticCurve)]))
        elif kind == "power_law":
            groups.append(_PowerLaw(idx, [c for c in cs if isinstance(c, PowerLawCurve)]))
        elif kind == "monotone_spline":
            groups.append(_Spline(idx, [c for c in cs if isinstance(c, SplineCurve)]))
        else:
            groups.append(_Failed(idx))

    def col(get: Callable[[UnitCalibration], float]) -> FloatArray:
        return np.array([float(get(u)) if u.ok else math.nan for u in units])

    def opt(x: float | None) -> float:
        return math.nan if x is None else float(x)

    ok = np.array([u.ok for u in units], dtype=bool)
    return Curves(
        ok=ok, rising=np.array([u.ok and u.rising for u in units], dtype=bool),
        v_low=col(lambda u: u.band.v_low), v_high=col(lambda u: u.band.v_high),
        gap_near_mm=col(lambda u: u.band.gap_near_mm), gap_far_mm=col(lambda u: u.band.gap_far_mm),
        floor_reading=col(lambda u: u.floor_reading),
        full_scale=np.full(n, opt(full_scale)),
        clip_gap_mm=col(lambda u: opt(u.clip_gap_mm)),
        peak_gap_mm=col(lambda u: opt(u.near_field.peak_gap_mm if u.near_field else None)),
        peak_reading=col(lambda u: opt(u.near_field.peak_reading if u.near_field else None)),
        contact_reading=col(lambda u: opt(u.near_field.contact_reading if u.near_field else None)),
        near_branch=np.array([u.near_branch if u.ok else 2 for u in units], dtype=np.int8),
        groups=tuple(groups))
