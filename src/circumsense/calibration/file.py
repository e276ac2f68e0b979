"""All units' calibrations together, and the versioned calibration file (docs/calibration.md).

The file is JSON (human-readable, diff-able). Version 2::

    {"format": "circumsense.calibration", "version": 2, "reading_unit": "counts",
     "full_scale": 1023 | null, "saturation": "fault" | "clip_near",
     "provenance": {"points_file", "points_sha256", "n_points", "date", "model", "max_sigma_mm", "epsilon",
                    "full_scale_source", "circumsense_version", "source"},
     "units": [{"name", "status": "ok", "model", "params": {...per model...}, "r2", "covariance",
                "covariance_params", "residual_std", "sigma_gap_mm_at_band", "max_sigma_mm",
                "valid_band": {"v_low", "v_high", "gap_near_mm", "gap_far_mm"}, "floor_reading",
                "clip_gap_mm", "near_field": null | "unknown" | {...}, "fingerprint": {...},
                "candidates": [...], "n_points", "excluded": {"near_branch_below_mm", "clipped"},
                "points": {"distance_mm": [...], "reading": [...]}},
               {"name", "status": "failed", "reason", "points"}]}

Version-1 files (one logistic per unit, no status) still load: ``full_scale`` null, saturation
``"fault"``, the near branch unknown, the fingerprint empty.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from circumsense import __version__
from circumsense.calibration.curves import Curves, curves_of
from circumsense.calibration.families import Curve, LogisticCurve, PowerLawCurve, SplineCurve
from circumsense.calibration.fit import DEFAULT_MAX_SIGMA_MM, MODEL_CHOICES, MODELS, calibrate_unit
from circumsense.calibration.model import PARAM_NAMES, FloatArray, LogisticParams
from circumsense.calibration.power_law import PowerLawParams
from circumsense.calibration.spline import MonotoneSpline
from circumsense.calibration.unit import (
    NEAR_MEASURED,
    NEAR_NONE,
    NEAR_UNKNOWN,
    STATUS_FAILED,
    STATUS_OK,
    Candidate,
    Fingerprint,
    KnownState,
    NearField,
    UnitCalibration,
    ValidBand,
    failed_unit,
    sigma_gap_of_curve,
)
from circumsense.errors import CalibrationError, read_user_file

FORMAT = "circumsense.calibration"
VERSION = 2
READ_VERSIONS = (1, 2)
#: Run-time meanings of a full-scale reading.
SATURATIONS = ("fault", "clip_near")
#: Fewest readings equal to the maximum that make a clipped plateau (``full_scale="auto"``).
CLIP_PLATEAU_MIN = 3


@dataclass(frozen=True, eq=False)
class CalibrationArrays:
    """Per-unit logistic parameters and band as ``(n_units,)`` float arrays (logistic units only).

    ``gap_from_reading(readings, arrays.params)`` converts a whole frame at once.
    :meth:`Calibration.curves` serves every model.
    """

    v_max: FloatArray
    k_per_mm: FloatArray
    d0_mm: FloatArray
    epsilon: FloatArray
    v_low: FloatArray
    v_high: FloatArray
    gap_near_mm: FloatArray
    gap_far_mm: FloatArray

    @property
    def params(self) -> LogisticParams:
        return LogisticParams(v_max=self.v_max, k_per_mm=self.k_per_mm, d0_mm=self.d0_mm,
                              epsilon=self.epsilon)


@dataclass(frozen=True, eq=False)
class Calibration:
    """The calibration of every unit, with where it came from.

    Attributes
    ----------
    units : tuple of UnitCalibration
        Every unit, fitted or failed (a failed unit reads ``unknown`` at run time).
    provenance : dict
        ``points_file``, ``points_sha256``, ``n_points``, ``date`` (UTC, ISO 8601), ``model`` (as
        requested, e.g. ``"auto"``), ``max_sigma_mm``, ``epsilon``, ``full_scale_source``,
        ``circumsense_version``, ``source`` (free text).
    reading_unit : str
        Unit of the readings, e.g. ``"counts"`` or ``"V"``.
    full_scale : float or None
        The largest reading the sensor can output (None: unknown).
    saturation : str
        What a full-scale reading means at run time: ``"fault"`` (the UNO circuit's output caps
        below full scale, so full scale is a fault: unknown) or ``"clip_near"`` (the sensor clips
        when a target is near: the gap is within ``[0, clip_gap_mm]``).
    """

    units: tuple[UnitCalibration, ...]
    provenance: dict[str, Any] = field(default_factory=dict)
    reading_unit: str = "counts"
    full_scale: float | None = None
    saturation: str = "fault"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.units)

    @property
    def failed(self) -> tuple[UnitCalibration, ...]:
        """The units that could not be calibrated."""
        return tuple(u for u in self.units if not u.ok)

    def __len__(self) -> int:
        return len(self.units)

    def unit(self, name: str) -> UnitCalibration:
        """The calibration of the unit called ``name``."""
        for u in self.units:
            if u.name == name:
                return u
        raise CalibrationError(f"no unit {name!r} in the calibration (units: {', '.join(self.names)})")

    def __getitem__(self, name: str) -> UnitCalibration:
        return self.unit(name)

    def subset(self, names: Iterable[str]) -> Calibration:
        """A calibration of just ``names``, in that order (e.g. one ring's units)."""
        by_name = {u.name: u for u in self.units}
        units = tuple(by_name[n] if n in by_name else self.unit(n) for n in names)  # unit(): the error
        return replace(self, units=units, provenance=dict(self.provenance))

    def with_dark_fingerprints(self, dark_counts: Sequence[float | None]) -> Calibration:
        """This calibration with each unit's dark level on the stage, counts (None: unmeasured).

        ``calibrate record`` measures it (the mean LED-off conversion of protocol v3 frames); the run-time
        dark-level check starts from it (:class:`circumsense.health.HealthMonitor`).
        """
        return self._with_fingerprint_field("dark_counts", dark_counts, "dark levels")

    def with_led_fingerprints(self, led_current_counts: Sequence[float | None]) -> Calibration:
        """This calibration with each unit's LED current, counts, as its fingerprint (None: unmeasured).

        ``calibrate record`` measures the currents on the stage (protocol v3 frames); the run-time
        identity check and drift tracking compare with them (:mod:`circumsense.fingerprint`).
        """
        return self._with_fingerprint_field("led_current_counts", led_current_counts, "LED currents")

    def _with_fingerprint_field(self, field: str, values: Sequence[float | None], what: str) -> Calibration:
        """This calibration with one measured fingerprint field set per unit, counts rounded to 0.001
        (None or non-finite: unmeasured)."""
        if len(values) != len(self.units):
            raise CalibrationError(f"{len(values)} {what} for {len(self.units)} units")
        rounded: list[dict[str, Any]] = [{field: None if c is None or not math.isfinite(c) else round(float(c), 3)}
                                         for c in values]
        units = tuple(replace(u, fingerprint=replace(u.fingerprint, **r))
                      for u, r in zip(self.units, rounded, strict=True))
        return replace(self, units=units)

    def curves(self) -> Curves:
        """Every unit's far-branch curve, band and near field as ``(n_units,)`` arrays (:mod:`.curves`)."""
        return curves_of(self.units, self.full_scale)

    def arrays(self) -> CalibrationArrays:
        """``(n_units,)`` arrays of logistic parameters and band, in unit order.

        Raises
        ------
        CalibrationError
            If a unit failed or is not a logistic (use :meth:`curves`, which serves every model).
        """
        for u in self.units:
            if not isinstance(u.curve, LogisticCurve):
                what = "failed" if not u.ok else f"a {u.model} unit"
                raise CalibrationError(f"unit {u.name!r} is {what}: arrays() holds logistic parameters only "
                                       "(Calibration.curves() serves every model and failed units)")

        def col(get: Any) -> FloatArray:
            return np.array([float(get(u)) for u in self.units], dtype=np.float64)
        return CalibrationArrays(
            v_max=col(lambda u: u.params.v_max), k_per_mm=col(lambda u: u.params.k_per_mm),
            d0_mm=col(lambda u: u.params.d0_mm), epsilon=col(lambda u: u.params.epsilon),
            v_low=col(lambda u: u.band.v_low), v_high=col(lambda u: u.band.v_high),
            gap_near_mm=col(lambda u: u.band.gap_near_mm), gap_far_mm=col(lambda u: u.band.gap_far_mm))

    def to_dict(self) -> dict[str, Any]:
        """The JSON document, version 2 (see the module docstring)."""
        return {"format": FORMAT, "version": VERSION, "reading_unit": self.reading_unit,
                "full_scale": self.full_scale, "saturation": self.saturation,
                "provenance": dict(self.provenance), "units": [_unit_to_dict(u) for u in self.units]}

    def save(self, path: str | Path) -> None:
        """Write the calibration file (JSON, UTF-8)."""
        p = Path(path)
        try:
            p.write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")
        except OSError as exc:
            raise CalibrationError(f"{p}: cannot write the calibration file ({exc})") from None


def _points_dict(d: FloatArray, v: FloatArray) -> dict[str, Any]:
    return {"distance_mm": d.tolist(), "reading": v.tolist()}


def _unit_to_dict(u: UnitCalibration) -> dict[str, Any]:
    if not u.ok or u.curve is None:
        return {"name": u.name, "status": STATUS_FAILED, "reason": u.reason,
                "points": _points_dict(u.distance_mm, u.reading)}
    nf = u.near_field
    near: Any = None
    if u.near_branch == NEAR_UNKNOWN:
        near = "unknown"
    elif nf is not None:
        near = {"peak_gap_mm": nf.peak_gap_mm, "peak_reading": nf.peak_reading,
                "contact_reading": nf.contact_reading, "points": _points_dict(nf.distance_mm, nf.reading)}
    fp = u.fingerprint
    return {
        "name": u.name, "status": STATUS_OK, "model": u.model, "params": u.curve.params_dict(),
        "r2": u.r2, "covariance": u.covariance.tolist(), "covariance_params": list(u.covariance_params),
        "residual_std": u.residual_std, "sigma_gap_mm_at_band": u.sigma_gap_mm_at_band,
        "max_sigma_mm": u.max_sigma_mm,
        "valid_band": {"v_low": u.band.v_low, "v_high": u.band.v_high, "gap_near_mm": u.band.gap_near_mm,
                       "gap_far_mm": u.band.gap_far_mm},
        "floor_reading": u.floor_reading, "clip_gap_mm": u.clip_gap_mm, "near_field": near,
        "fingerprint": {"led_current_counts": fp.led_current_counts,
                        "reference_floor_counts": fp.reference_floor_counts, "dark_counts": fp.dark_counts,
                        "peak_reading": fp.peak_reading, "peak_gap_mm": fp.peak_gap_mm,
                        "known_state": None if fp.known_state is None else
                        {"gap_mm": fp.known_state.gap_mm, "reading": fp.known_state.reading}},
        "candidates": [{"model": c.model, "cv_rmse_mm": c.cv_rmse_mm, "r2": c.r2,
                        "band_mm": None if c.band_mm is None else list(c.band_mm), "chosen": c.chosen,
                        "reason": c.reason} for c in u.candidates],
        "n_points": u.n_points, "excluded": {"near_branch_below_mm": u.excluded_near_mm, "clipped": u.n_clipped},
        "points": _points_dict(u.distance_mm, u.reading),
    }


def detect_full_scale(readings: ArrayLike) -> float | None:
    """The full scale a points table shows: its maximum, if some unit reads it at least 3 times (a
    plateau of identical maxima is what clipping leaves); else None."""
    v = np.asarray(readings, dtype=np.float64)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return None
    top = float(v.max())
    per_unit = (v == top).sum(axis=0) if v.ndim == 2 else np.array([(v == top).sum()])
    return top if int(per_unit.max()) >= CLIP_PLATEAU_MIN else None


def fit_calibration(distance_mm: ArrayLike, readings: ArrayLike, names: Sequence[str], *,
                    model: str = "logistic3", max_sigma_mm: float = DEFAULT_MAX_SIGMA_MM,
                    reading_unit: str = "counts", points_file: str | Path | None = None,
                    source: str = "", full_scale: float | str | None = "auto",
                    epsilon: float | str = "floor") -> Calibration:
    """Fit every unit of a points table; a unit that fails is kept, with why, and does not stop the others.

    Parameters
    ----------
    distance_mm : array_like, shape (n,)
    readings : array_like, shape (n, n_units)
    names : sequence of str, length n_units
    model : {"logistic3", "logistic4", "power_law", "monotone_spline", "auto"}
    max_sigma_mm : float
        Band tolerance, mm (see :func:`~circumsense.calibration.fit.fit_unit`).
    reading_unit : str
    points_file : path, optional
        Recorded in the provenance with its SHA-256.
    source : str
        Free-text provenance, e.g. ``"sim displacement stage, seed 1"``.
    full_scale : float, "auto" or None
        The largest reading the sensor can output. ``"auto"``: the table's maximum if a unit reads
        it at least 3 times (clipping), else unknown. None: unknown.
    epsilon : "floor" or float
        logistic3's fixed parameter (see :func:`~circumsense.calibration.fit.fit_unit`).

    Returns
    -------
    Calibration
        Every unit; check :attr:`Calibration.failed`.

    Raises
    ------
    CalibrationError
        Mismatched shapes, empty or duplicate names, a bad argument, or a reading above the given
        full scale (a points file and a scale that contradict each other).
    """
    d = np.asarray(distance_mm, dtype=np.float64)
    v = np.asarray(readings, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if d.ndim != 1 or v.ndim != 2 or v.shape != (d.size, len(names)):
        raise CalibrationError(f"readings of shape {v.shape}: expected (n_points, n_units) = "
                               f"({d.size}, {len(names)}) for the distances and names given")
    for i, n in enumerate(names):
        if not isinstance(n, str) or not n.strip():
            raise CalibrationError(f"unit name {i} = {n!r}: expected a non-empty name")
    if len(set(names)) != len(names):
        raise CalibrationError(f"unit names {list(names)!r}: expected distinct names")
    if model not in MODEL_CHOICES:
        raise CalibrationError(f"model = {model!r}: expected one of {', '.join(MODEL_CHOICES)}")
    if full_scale == "auto":
        fs = detect_full_scale(v)
        fs_source = "detected" if fs is not None else "unknown"
    elif full_scale is None:
        fs, fs_source = None, "unknown"
    elif isinstance(full_scale, int | float) and not isinstance(full_scale, bool) and math.isfinite(full_scale) \
            and full_scale > 0:
        fs, fs_source = float(full_scale), "given"
        finite = v[np.isfinite(v)]
        if finite.size and float(finite.max()) > fs:
            r, c = (int(i) for i in np.unravel_index(int(np.nanargmax(v)), v.shape))
            raise CalibrationError(f"unit {names[c]!r}: reading {v[r, c]:g} at {d[r]:g} mm is above full_scale = "
                                   f"{fs:g}: expected readings <= the sensor's full scale (pass its full scale, "
                                   "e.g. --full-scale 65535, or --full-scale auto)")
    else:
        raise CalibrationError(f"full_scale = {full_scale!r}: expected a reading > 0, 'auto' or None")
    units = tuple(calibrate_unit(d, v[:, i], model=model, name=n, max_sigma_mm=max_sigma_mm, epsilon=epsilon,
                                 full_scale=fs) for i, n in enumerate(names))
    saturation = "clip_near" if any(u.ok and u.clip_gap_mm is not None for u in units) else "fault"
    provenance: dict[str, Any] = {
        "points_file": str(points_file) if points_file is not None else None,
        "points_sha256": _sha256(points_file) if points_file is not None else None,
        "n_points": int(d.size),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "model": model, "max_sigma_mm": max_sigma_mm, "epsilon": epsilon, "full_scale_source": fs_source,
        "circumsense_version": __version__, "source": source,
    }
    return Calibration(units=units, provenance=provenance, reading_unit=reading_unit, full_scale=fs,
                       saturation=saturation)


def _sha256(path: str | Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the points file to hash it ({exc})") from None


# --------------------------------------------------------------------------------------------
# Reading


class _Doc:
    """Typed access into the parsed JSON, with errors naming the key path."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, key: str, value: Any, expected: str) -> CalibrationError:
        shown = repr(value)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        return CalibrationError(f"{self.file}: {key} = {shown}: expected {expected}")

    def get(self, obj: dict[str, Any], key: str, path: str) -> Any:
        if key not in obj:
            raise CalibrationError(f"{self.file}: {path}: missing key")
        return obj[key]

    def table(self, obj: dict[str, Any], key: str, path: str) -> dict[str, Any]:
        v = self.get(obj, key, path)
        if not isinstance(v, dict):
            raise self.fail(path, v, "an object")
        return v

    @staticmethod
    def _is_number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    def number(self, obj: dict[str, Any], key: str, path: str, *, check: Any = None, expected: str = "") -> float:
        v = self.get(obj, key, path)
        if not self._is_number(v):
            raise self.fail(path, v, "a finite number")
        if check is not None and not check(float(v)):
            raise self.fail(path, v, expected)
        return float(v)

    def opt_number(self, obj: dict[str, Any], key: str, path: str, *, check: Any = None,
                   expected: str = "") -> float | None:
        v = self.get(obj, key, path)
        if v is None:
            return None
        if not self._is_number(v):
            raise self.fail(path, v, "a finite number or null")
        if check is not None and not check(float(v)):
            raise self.fail(path, v, expected)
        return float(v)

    def string(self, obj: dict[str, Any], key: str, path: str) -> str:
        v = self.get(obj, key, path)
        if not isinstance(v, str):
            raise self.fail(path, v, "a string")
        return v

    def integer(self, obj: dict[str, Any], key: str, path: str) -> int:
        v = self.get(obj, key, path)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise self.fail(path, v, "an integer >= 0")
        return v

    def numbers(self, obj: dict[str, Any], key: str, path: str) -> FloatArray:
        v = self.get(obj, key, path)
        if not isinstance(v, list) or not all(self._is_number(x) for x in v):
            raise self.fail(path, v, "a list of finite numbers")
        return np.array(v, dtype=np.float64)

    def points(self, obj: dict[str, Any], key: str, path: str) -> tuple[FloatArray, FloatArray]:
        pts = self.table(obj, key, path)
        dist = self.numbers(pts, "distance_mm", f"{path}.distance_mm")
        reading = self.numbers(pts, "reading", f"{path}.reading")
        if dist.shape != reading.shape:
            raise self.fail(f"{path}.reading", f"{reading.size} values",
                            f"as many values as {path.rsplit('.', 1)[-1]}.distance_mm ({dist.size})")
        return dist, reading


def _covariance(doc: _Doc, u: dict[str, Any], path: str, allowed: tuple[str, ...],
                model: str) -> tuple[FloatArray, tuple[str, ...]]:
    names_raw = doc.get(u, "covariance_params", f"{path}.covariance_params")
    if not isinstance(names_raw, list) or not all(isinstance(n, str) and n in allowed for n in names_raw) \
            or len(set(names_raw)) != len(names_raw) or (allowed and not names_raw):
        what = ("a list of distinct parameter names from " + ", ".join(allowed)) if allowed else \
            f"[] ({model} has no parameters)"
        raise doc.fail(f"{path}.covariance_params", names_raw, what)
    cov_raw = doc.get(u, "covariance", f"{path}.covariance")
    n_par = len(names_raw)
    if not (isinstance(cov_raw, list) and len(cov_raw) == n_par and all(
            isinstance(r, list) and len(r) == n_par and all(doc._is_number(x) for x in r) for r in cov_raw)):
        raise doc.fail(f"{path}.covariance", cov_raw, f"a {n_par} x {n_par} matrix of finite numbers "
                       "(one row per covariance_params entry)")
    cov = np.array(cov_raw, dtype=np.float64).reshape(n_par, n_par)
    return cov, tuple(names_raw)


def _logistic_curve(doc: _Doc, pt: dict[str, Any], path: str) -> LogisticCurve:
    params = LogisticParams(**{k: doc.number(pt, k, f"{path}.{k}") for k in PARAM_NAMES})
    if params.v_max <= 0 or params.k_per_mm == 0:
        raise doc.fail(path, pt, "v_max > 0 and k_per_mm != 0")
    return LogisticCurve(params)


def _curve(doc: _Doc, model: str, pt: dict[str, Any], path: str) -> Curve:
    if model in ("logistic3", "logistic4"):
        return _logistic_curve(doc, pt, path)
    if model == "power_law":
        a = doc.number(pt, "a", f"{path}.a", check=lambda x: x != 0, expected="a number != 0")
        b = doc.number(pt, "b", f"{path}.b", check=lambda x: x < 0, expected="a number < 0")
        delta = doc.number(pt, "delta_mm", f"{path}.delta_mm", check=lambda x: x > 0, expected="a number > 0 mm")
        return PowerLawCurve(PowerLawParams(a=a, b=b, delta_mm=delta, c=doc.number(pt, "c", f"{path}.c")))
    gap = doc.numbers(pt, "gap_mm", f"{path}.gap_mm")
    reading = doc.numbers(pt, "reading", f"{path}.reading")
    if gap.size < 2 or gap.shape != reading.shape:
        raise doc.fail(f"{path}.reading", f"{reading.size} knots", f"as many knots as gap_mm ({gap.size}), >= 2")
    if not np.all(np.diff(gap) > 0):
        raise doc.fail(f"{path}.gap_mm", gap.tolist(), "strictly increasing knot gaps")
    dv = np.diff(reading)
    if not (np.all(dv > 0) or np.all(dv < 0)):
        raise doc.fail(f"{path}.reading", reading.tolist(), "strictly monotone knot readings")
    return SplineCurve(MonotoneSpline(gap, reading))


def _band(doc: _Doc, u: dict[str, Any], path: str, curve: Curve, full_scale: float | None) -> ValidBand:
    bt = doc.table(u, "valid_band", path)
    band = ValidBand(**{k: doc.number(bt, k, f"{path}.{k}") for k in ("v_low", "v_high", "gap_near_mm",
                                                                        "gap_far_mm")})
    if not (band.v_low < band.v_high and band.gap_near_mm < band.gap_far_mm):
        raise doc.fail(path, bt, "v_low < v_high and gap_near_mm < gap_far_mm")
    r_lo, r_hi = curve.reading_range()
    g_lo, g_hi = curve.gap_domain_mm()
    if not (r_lo < band.v_low and band.v_high < r_hi and g_lo <= band.gap_near_mm and band.gap_far_mm <= g_hi):
        raise doc.fail(path, bt, f"a band inside the fitted curve's range (readings {r_lo:.6g} to {r_hi:.6g}, "
                       f"gaps {g_lo:.6g} to {g_hi:.6g} mm)")
    ends = sorted(float(x) for x in curve.reading_from_gap(np.array([band.gap_near_mm, band.gap_far_mm])))
    tol = 1e-3 * (band.v_high - band.v_low)
    if not (abs(ends[0] - band.v_low) <= tol and abs(ends[1] - band.v_high) <= tol):
        raise doc.fail(path, bt, f"the curve's readings at gap_near_mm and gap_far_mm ({ends[0]:.6g}, "
                       f"{ends[1]:.6g})")
    if full_scale is not None and not band.v_high < full_scale:
        raise doc.fail(f"{path}.v_high", band.v_high, f"a reading below full_scale = {full_scale:g}")
    return band


def _near_field(doc: _Doc, u: dict[str, Any], path: str) -> tuple[NearField | None, int]:
    raw = doc.get(u, "near_field", path)
    if raw is None:
        return None, NEAR_NONE
    if raw == "unknown":
        return None, NEAR_UNKNOWN
    if not isinstance(raw, dict):
        raise doc.fail(path, raw, 'null, "unknown" or an object {peak_gap_mm, peak_reading, contact_reading, '
                       "points}")
    d, v = doc.points(raw, "points", f"{path}.points")
    return NearField(peak_gap_mm=doc.number(raw, "peak_gap_mm", f"{path}.peak_gap_mm"),
                     peak_reading=doc.number(raw, "peak_reading", f"{path}.peak_reading"),
                     contact_reading=doc.number(raw, "contact_reading", f"{path}.contact_reading"),
                     distance_mm=d, reading=v), NEAR_MEASURED


def _fingerprint(doc: _Doc, u: dict[str, Any], path: str) -> Fingerprint:
    ft = doc.table(u, "fingerprint", path)
    ks_raw = doc.get(ft, "known_state", f"{path}.known_state")
    known = None
    if ks_raw is not None:
        if not isinstance(ks_raw, dict):
            raise doc.fail(f"{path}.known_state", ks_raw, "null or an object {gap_mm, reading}")
        known = KnownState(gap_mm=doc.number(ks_raw, "gap_mm", f"{path}.known_state.gap_mm"),
                           reading=doc.number(ks_raw, "reading", f"{path}.known_state.reading"))
    return Fingerprint(
        led_current_counts=doc.opt_number(ft, "led_current_counts", f"{path}.led_current_counts"),
        reference_floor_counts=doc.opt_number(ft, "reference_floor_counts", f"{path}.reference_floor_counts"),
        # written since 2026-12-18: a file from before has no such key (the check then starts from the session)
        dark_counts=doc.opt_number(ft, "dark_counts", f"{path}.dark_counts") if "dark_counts" in ft else None,
        peak_reading=doc.opt_number(ft, "peak_reading", f"{path}.peak_reading"),
        peak_gap_mm=doc.opt_number(ft, "peak_gap_mm", f"{path}.peak_gap_mm"), known_state=known)


def _candidates(doc: _Doc, u: dict[str, Any], path: str) -> tuple[Candidate, ...]:
    raw = doc.get(u, "candidates", path)
    if not isinstance(raw, list):
        raise doc.fail(path, raw, "a list of candidate objects")
    out = []
    for i, c in enumerate(raw):
        p = f"{path}[{i}]"
        if not isinstance(c, dict):
            raise doc.fail(p, c, "an object")
        m = doc.string(c, "model", f"{p}.model")
        if m not in MODELS:
            raise doc.fail(f"{p}.model", m, "one of " + ", ".join(MODELS))
        band_raw = doc.get(c, "band_mm", f"{p}.band_mm")
        band: tuple[float, float] | None = None
        if band_raw is not None:
            if not (isinstance(band_raw, list) and len(band_raw) == 2 and all(doc._is_number(x) for x in band_raw)
                    and band_raw[0] < band_raw[1]):
                raise doc.fail(f"{p}.band_mm", band_raw, "null or [gap_near_mm, gap_far_mm] with near < far")
            band = (float(band_raw[0]), float(band_raw[1]))
        chosen = doc.get(c, "chosen", f"{p}.chosen")
        if not isinstance(chosen, bool):
            raise doc.fail(f"{p}.chosen", chosen, "true or false")
        out.append(Candidate(model=m, cv_rmse_mm=doc.opt_number(c, "cv_rmse_mm", f"{p}.cv_rmse_mm",
                                                                 check=lambda x: x >= 0, expected=">= 0 mm"),
                             r2=doc.opt_number(c, "r2", f"{p}.r2"), band_mm=band, chosen=chosen,
                             reason=doc.string(c, "reason", f"{p}.reason")))
    return tuple(out)


def _unit_v2(doc: _Doc, u: Any, path: str, full_scale: float | None) -> UnitCalibration:
    if not isinstance(u, dict):
        raise doc.fail(path, u, "an object")
    name = _name(doc, u, path)
    status = doc.string(u, "status", f"{path}.status")
    dist, reading = doc.points(u, "points", f"{path}.points")
    if status == STATUS_FAILED:
        reason = doc.string(u, "reason", f"{path}.reason")
        if not reason.strip():
            raise doc.fail(f"{path}.reason", reason, "a non-empty reason")
        return failed_unit(name, reason, dist, reading)
    if status != STATUS_OK:
        raise doc.fail(f"{path}.status", status, '"ok" or "failed"')
    model = doc.string(u, "model", f"{path}.model")
    if model not in MODELS:
        raise doc.fail(f"{path}.model", model, "one of " + ", ".join(MODELS))
    curve = _curve(doc, model, doc.table(u, "params", f"{path}.params"), f"{path}.params")
    cov, cov_names = _covariance(doc, u, path, curve.param_names, model)
    near_field, near_branch = _near_field(doc, u, f"{path}.near_field")
    ex = doc.table(u, "excluded", f"{path}.excluded")
    return UnitCalibration(
        name=name, model=model, curve=curve, r2=doc.number(u, "r2", f"{path}.r2"), covariance=cov,
        covariance_params=cov_names,
        residual_std=doc.number(u, "residual_std", f"{path}.residual_std", check=lambda x: x >= 0,
                                expected="a number >= 0"),
        band=_band(doc, u, f"{path}.valid_band", curve, full_scale), n_points=doc.integer(u, "n_points",
                                                                                          f"{path}.n_points"),
        excluded_near_mm=doc.number(ex, "near_branch_below_mm", f"{path}.excluded.near_branch_below_mm",
                                    check=lambda x: x >= 0, expected="a gap >= 0 mm"),
        distance_mm=dist, reading=reading, status=STATUS_OK,
        n_clipped=doc.integer(ex, "clipped", f"{path}.excluded.clipped"),
        clip_gap_mm=doc.opt_number(u, "clip_gap_mm", f"{path}.clip_gap_mm", check=lambda x: x >= 0,
                                   expected="null or a gap >= 0 mm"),
        floor_reading=doc.number(u, "floor_reading", f"{path}.floor_reading"),
        near_field=near_field, near_branch=near_branch,
        fingerprint=_fingerprint(doc, u, f"{path}.fingerprint"),
        candidates=_candidates(doc, u, f"{path}.candidates"),
        max_sigma_mm=doc.opt_number(u, "max_sigma_mm", f"{path}.max_sigma_mm", check=lambda x: x > 0,
                                    expected="null or a number > 0 mm"),
        sigma_gap_mm_at_band=doc.number(u, "sigma_gap_mm_at_band", f"{path}.sigma_gap_mm_at_band",
                                        check=lambda x: x >= 0, expected="a number >= 0 mm"))


def _unit_v1(doc: _Doc, u: Any, path: str, max_sigma: float | None) -> UnitCalibration:
    if not isinstance(u, dict):
        raise doc.fail(path, u, "an object")
    name = _name(doc, u, path)
    model = doc.string(u, "model", f"{path}.model")
    if model not in ("logistic3", "logistic4"):
        raise doc.fail(f"{path}.model", model, "logistic3 or logistic4 (version 1)")
    curve = _logistic_curve(doc, doc.table(u, "params", f"{path}.params"), f"{path}.params")
    cov, cov_names = _covariance(doc, u, path, PARAM_NAMES, model)
    band = _band(doc, u, f"{path}.valid_band", curve, None)
    dist, reading = doc.points(u, "points", f"{path}.points")
    residual_std = doc.number(u, "residual_std", f"{path}.residual_std")
    grid = np.linspace(band.gap_near_mm, band.gap_far_mm, 201)
    sigma_edge = float(np.nanmax(sigma_gap_of_curve(grid, curve, cov, cov_names, residual_std)))
    return UnitCalibration(
        name=name, model=model, curve=curve, r2=doc.number(u, "r2", f"{path}.r2"), covariance=cov,
        covariance_params=cov_names, residual_std=residual_std, band=band,
        n_points=doc.integer(u, "n_points", f"{path}.n_points"),
        excluded_near_mm=doc.number(u, "excluded_near_mm", f"{path}.excluded_near_mm"),
        distance_mm=dist, reading=reading, floor_reading=curve.floor_reading,
        # the version-1 stage started beyond contact: whether the response falls again there is unknown
        near_field=None, near_branch=NEAR_UNKNOWN, max_sigma_mm=max_sigma, sigma_gap_mm_at_band=sigma_edge)


def _name(doc: _Doc, u: dict[str, Any], path: str) -> str:
    name = doc.string(u, "name", f"{path}.name")
    if not name.strip():
        raise doc.fail(f"{path}.name", name, "a non-empty unit name")
    return name


def calibration_from_dict(obj: Any, file: str = "<dict>") -> Calibration:
    """Validate and build a :class:`Calibration` from a parsed calibration document (version 1 or 2)."""
    doc = _Doc(file)
    if not isinstance(obj, dict):
        raise doc.fail("<top level>", obj, "a JSON object")
    fmt = obj.get("format")
    if fmt != FORMAT:
        raise doc.fail("format", fmt, f'"{FORMAT}" (is this a circumsense calibration file?)')
    version = obj.get("version")
    if isinstance(version, bool) or version not in READ_VERSIONS:
        raise doc.fail("version", version, f"1 or 2 (the versions this circumsense {__version__} reads)")
    reading_unit = doc.string(obj, "reading_unit", "reading_unit")
    provenance = doc.table(obj, "provenance", "provenance")
    units_raw = doc.get(obj, "units", "units")
    if not isinstance(units_raw, list) or not units_raw:
        raise doc.fail("units", units_raw, "a non-empty list of unit objects")
    if version == 1:
        ms = provenance.get("max_sigma_mm")
        max_sigma = float(ms) if isinstance(ms, int | float) and doc._is_number(ms) and ms > 0 else None
        units = tuple(_unit_v1(doc, u, f"units[{i}]", max_sigma) for i, u in enumerate(units_raw))
        full_scale, saturation = None, "fault"
    else:
        full_scale = doc.opt_number(obj, "full_scale", "full_scale", check=lambda x: x > 0,
                                    expected="null or a reading > 0")
        saturation = doc.string(obj, "saturation", "saturation")
        if saturation not in SATURATIONS:
            raise doc.fail("saturation", saturation, " or ".join(f'"{s}"' for s in SATURATIONS))
        units = tuple(_unit_v2(doc, u, f"units[{i}]", full_scale) for i, u in enumerate(units_raw))
    seen: dict[str, int] = {}
    for i, u in enumerate(units):
        if u.name in seen:
            raise doc.fail(f"units[{i}].name", u.name, f"distinct unit names (units[{seen[u.name]}] has it too)")
        seen[u.name] = i
    return Calibration(units=units, provenance=provenance, reading_unit=reading_unit, full_scale=full_scale,
                       saturation=saturation)


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file written by :meth:`Calibration.save` (version 2) or an older version 1.

    Raises
    ------
    CalibrationError
        Missing or unreadable file, invalid JSON (with line and column), wrong ``format``, unknown
        ``version``, a missing / ill-typed key (named by its path, e.g. ``units[2].params.k_per_mm``),
        a band outside the fitted curve's range, an empty or duplicate unit name.
    """
    p = Path(path)
    text = read_user_file(p, "calibration", CalibrationError)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{p}: line {exc.lineno}, column {exc.colno}: not valid JSON "
                               f"({exc.msg})") from None
    return calibration_from_dict(obj, file=str(p))
