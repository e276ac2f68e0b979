"""All units' calibrations together, and the versioned calibration file (SPEC §6).

The file is JSON (human-readable, diff-able)::

    {"format": "circumsense.calibration", "version": 1, "reading_unit": "counts",
     "provenance": {"points_file": ..., "points_sha256": ..., "n_points": ..., "date": ...,
                    "model": ..., "circumsense_version": ..., "source": ...},
     "units": [{"name", "model", "params": {"v_max", "k_per_mm", "d0_mm", "epsilon"}, "r2",
                "covariance", "covariance_params", "residual_std",
                "valid_band": {"v_low", "v_high", "gap_near_mm", "gap_far_mm"},
                "n_points", "excluded_near_mm", "points": {"distance_mm": [...], "reading": [...]}}]}
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from circumsense import __version__
from circumsense.calibration.fit import DEFAULT_MAX_SIGMA_MM, MODELS, UnitCalibration, ValidBand, fit_unit
from circumsense.calibration.model import PARAM_NAMES, FloatArray, LogisticParams
from circumsense.errors import CalibrationError, read_user_file

FORMAT = "circumsense.calibration"
VERSION = 1


@dataclass(frozen=True, eq=False)
class CalibrationArrays:
    """Per-unit calibration values as ``(n_units,)`` float arrays, for the ranging hot path.

    ``gap_from_reading(readings, arrays.params)`` converts a whole frame at once.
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
    provenance : dict
        ``points_file``, ``points_sha256``, ``n_points``, ``date`` (UTC, ISO 8601),
        ``model``, ``circumsense_version``, ``source`` (free text).
    reading_unit : str
        Unit of the readings, e.g. ``"counts"`` or ``"V"``.
    """

    units: tuple[UnitCalibration, ...]
    provenance: dict[str, Any] = field(default_factory=dict)
    reading_unit: str = "counts"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.units)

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
        return Calibration(units=tuple(self.unit(n) for n in names), provenance=dict(self.provenance),
                           reading_unit=self.reading_unit)

    def arrays(self) -> CalibrationArrays:
        """``(n_units,)`` arrays of parameters and band, in unit order."""
        def col(get: Any) -> FloatArray:
            return np.array([float(get(u)) for u in self.units], dtype=np.float64)
        return CalibrationArrays(
            v_max=col(lambda u: u.params.v_max), k_per_mm=col(lambda u: u.params.k_per_mm),
            d0_mm=col(lambda u: u.params.d0_mm), epsilon=col(lambda u: u.params.epsilon),
            v_low=col(lambda u: u.band.v_low), v_high=col(lambda u: u.band.v_high),
            gap_near_mm=col(lambda u: u.band.gap_near_mm), gap_far_mm=col(lambda u: u.band.gap_far_mm))

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (see the module docstring)."""
        return {"format": FORMAT, "version": VERSION, "reading_unit": self.reading_unit,
                "provenance": dict(self.provenance), "units": [_unit_to_dict(u) for u in self.units]}

    def save(self, path: str | Path) -> None:
        """Write the calibration file (JSON, UTF-8)."""
        p = Path(path)
        try:
            p.write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")
        except OSError as exc:
            raise CalibrationError(f"{p}: cannot write the calibration file ({exc})") from None


def _unit_to_dict(u: UnitCalibration) -> dict[str, Any]:
    p = u.params
    return {
        "name": u.name, "model": u.model,
        "params": {"v_max": float(p.v_max), "k_per_mm": float(p.k_per_mm), "d0_mm": float(p.d0_mm),
                   "epsilon": float(p.epsilon)},
        "r2": u.r2, "covariance": u.covariance.tolist(), "covariance_params": list(u.covariance_params),
        "residual_std": u.residual_std,
        "valid_band": {"v_low": u.band.v_low, "v_high": u.band.v_high, "gap_near_mm": u.band.gap_near_mm,
                       "gap_far_mm": u.band.gap_far_mm},
        "n_points": u.n_points, "excluded_near_mm": u.excluded_near_mm,
        "points": {"distance_mm": u.distance_mm.tolist(), "reading": u.reading.tolist()},
    }


def fit_calibration(distance_mm: ArrayLike, readings: ArrayLike, names: Sequence[str], *,
                    model: str = "logistic3", max_sigma_mm: float = DEFAULT_MAX_SIGMA_MM,
                    reading_unit: str = "counts", points_file: str | Path | None = None,
                    source: str = "") -> Calibration:
    """Fit every unit of a points table.

    Parameters
    ----------
    distance_mm : array_like, shape (n,)
    readings : array_like, shape (n, n_units)
    names : sequence of str, length n_units
    model : {"logistic3", "logistic4"}
    max_sigma_mm : float
        Band tolerance, mm (see :func:`~circumsense.calibration.fit.fit_unit`).
    reading_unit : str
    points_file : path, optional
        Recorded in the provenance with its SHA-256.
    source : str
        Free-text provenance, e.g. ``"sim displacement stage, seed 1"``.

    Returns
    -------
    Calibration
    """
    d = np.asarray(distance_mm, dtype=np.float64)
    v = np.asarray(readings, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if d.ndim != 1 or v.ndim != 2 or v.shape != (d.size, len(names)):
        raise CalibrationError(f"readings of shape {v.shape}: expected (n_points, n_units) = "
                               f"({d.size}, {len(names)}) for the distances and names given")
    if len(set(names)) != len(names):
        raise CalibrationError(f"unit names {list(names)!r}: expected distinct names")
    units = tuple(fit_unit(d, v[:, i], model=model, name=n, max_sigma_mm=max_sigma_mm)
                  for i, n in enumerate(names))
    provenance: dict[str, Any] = {
        "points_file": str(points_file) if points_file is not None else None,
        "points_sha256": _sha256(points_file) if points_file is not None else None,
        "n_points": int(d.size),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "model": model, "max_sigma_mm": max_sigma_mm,
        "circumsense_version": __version__, "source": source,
    }
    return Calibration(units=units, provenance=provenance, reading_unit=reading_unit)


def _sha256(path: str | Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the points file to hash it ({exc})") from None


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
            return self.missing(path)
        return obj[key]

    def missing(self, path: str) -> Any:
        raise CalibrationError(f"{self.file}: {path}: missing key")

    def table(self, obj: dict[str, Any], key: str, path: str) -> dict[str, Any]:
        v = self.get(obj, key, path)
        if not isinstance(v, dict):
            raise self.fail(path, v, "an object")
        return v

    def number(self, obj: dict[str, Any], key: str, path: str) -> float:
        v = self.get(obj, key, path)
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise self.fail(path, v, "a finite number")
        return float(v)

    def string(self, obj: dict[str, Any], key: str, path: str) -> str:
        v = self.get(obj, key, path)
        if not isinstance(v, str):
            raise self.fail(path, v, "a string")
        return v

    def numbers(self, obj: dict[str, Any], key: str, path: str) -> FloatArray:
        v = self.get(obj, key, path)
        if not isinstance(v, list) or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x) for x in v):
            raise self.fail(path, v, "a list of finite numbers")
        return np.array(v, dtype=np.float64)


def _unit_from_dict(doc: _Doc, u: Any, path: str) -> UnitCalibration:
    if not isinstance(u, dict):
        raise doc.fail(path, u, "an object")
    name = doc.string(u, "name", f"{path}.name")
    model = doc.string(u, "model", f"{path}.model")
    if model not in MODELS:
        raise doc.fail(f"{path}.model", model, "one of " + ", ".join(MODELS))
    pt = doc.table(u, "params", f"{path}.params")
    params = LogisticParams(**{k: doc.number(pt, k, f"{path}.params.{k}") for k in PARAM_NAMES})
    if params.v_max <= 0 or params.k_per_mm == 0:
        raise doc.fail(f"{path}.params", pt, "v_max > 0 and k_per_mm != 0")
    cov_names_raw = doc.get(u, "covariance_params", f"{path}.covariance_params")
    if not isinstance(cov_names_raw, list) or not cov_names_raw or not all(
            isinstance(n, str) and n in PARAM_NAMES for n in cov_names_raw):
        raise doc.fail(f"{path}.covariance_params", cov_names_raw,
                       "a list of parameter names from " + ", ".join(PARAM_NAMES))
    cov_raw = doc.get(u, "covariance", f"{path}.covariance")
    n_par = len(cov_names_raw)
    try:
        cov = np.array(cov_raw, dtype=np.float64)
        ok = cov.shape == (n_par, n_par) and bool(np.all(np.isfinite(cov)))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise doc.fail(f"{path}.covariance", cov_raw, f"a {n_par} x {n_par} matrix of finite numbers "
                       "(one row per covariance_params entry)")
    bt = doc.table(u, "valid_band", f"{path}.valid_band")
    band = ValidBand(**{k: doc.number(bt, k, f"{path}.valid_band.{k}")
                        for k in ("v_low", "v_high", "gap_near_mm", "gap_far_mm")})
    if not (band.v_low < band.v_high and band.gap_near_mm < band.gap_far_mm):
        raise doc.fail(f"{path}.valid_band", bt, "v_low < v_high and gap_near_mm < gap_far_mm")
    n_points = doc.get(u, "n_points", f"{path}.n_points")
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 0:
        raise doc.fail(f"{path}.n_points", n_points, "an integer >= 0")
    pts = doc.table(u, "points", f"{path}.points")
    dist = doc.numbers(pts, "distance_mm", f"{path}.points.distance_mm")
    reading = doc.numbers(pts, "reading", f"{path}.points.reading")
    if dist.shape != reading.shape:
        raise doc.fail(f"{path}.points.reading", f"{reading.size} values",
                       f"as many values as points.distance_mm ({dist.size})")
    return UnitCalibration(
        name=name, model=model, params=params, r2=doc.number(u, "r2", f"{path}.r2"), covariance=cov,
        covariance_params=tuple(cov_names_raw), residual_std=doc.number(u, "residual_std",
                                                                         f"{path}.residual_std"),
        band=band, n_points=n_points, excluded_near_mm=doc.number(u, "excluded_near_mm",
                                                                  f"{path}.excluded_near_mm"),
        distance_mm=dist, reading=reading)


def calibration_from_dict(obj: Any, file: str = "<dict>") -> Calibration:
    """Validate and build a :class:`Calibration` from a parsed calibration document."""
    doc = _Doc(file)
    if not isinstance(obj, dict):
        raise doc.fail("<top level>", obj, "a JSON object")
    fmt = obj.get("format")
    if fmt != FORMAT:
        raise doc.fail("format", fmt, f'"{FORMAT}" (is this a circumsense calibration file?)')
    version = obj.get("version")
    if version != VERSION or isinstance(version, bool):
        raise doc.fail("version", version, f"{VERSION} (the only version this circumsense "
                       f"{__version__} reads)")
    reading_unit = doc.string(obj, "reading_unit", "reading_unit")
    provenance = doc.table(obj, "provenance", "provenance")
    units_raw = doc.get(obj, "units", "units")
    if not isinstance(units_raw, list) or not units_raw:
        raise doc.fail("units", units_raw, "a non-empty list of unit objects")
    units = tuple(_unit_from_dict(doc, u, f"units[{i}]") for i, u in enumerate(units_raw))
    names = [u.name for u in units]
    if len(set(names)) != len(names):
        raise doc.fail("units[*].name", names, "distinct unit names")
    return Calibration(units=units, provenance=provenance, reading_unit=reading_unit)


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file written by :meth:`Calibration.save`.

    Raises
    ------
    CalibrationError
        Missing or unreadable file, invalid JSON (with line and column), wrong
        ``format``, unknown ``version``, or a missing / ill-typed key (named by
        its path, e.g. ``units[2].params.k_per_mm``).
    """
    p = Path(path)
    text = read_user_file(p, "calibration", CalibrationError)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{p}: line {exc.lineno}, column {exc.colno}: not valid JSON "
                               f"({exc.msg})") from None
    return calibration_from_dict(obj, file=str(p))
