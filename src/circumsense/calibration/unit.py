"""One unit's calibration as data: the fitted curve (or why there is none), its band, near field
and fingerprint. :mod:`.fit` makes these; :mod:`.file` reads and writes them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from circumsense.calibration.families import Curve, LogisticCurve
from circumsense.calibration.model import FloatArray, LogisticParams
from circumsense.errors import CalibrationError

#: ``near_branch`` codes (also :attr:`circumsense.calibration.curves.Curves.near_branch`).
NEAR_NONE = 0  #: the response rises monotonically to contact (no peak on the stage)
NEAR_MEASURED = 1  #: the stage saw the peak and the fall toward contact (:class:`NearField`)
NEAR_UNKNOWN = 2  #: not known (a version-1 file: its stage started beyond contact)

STATUS_OK = "ok"
STATUS_FAILED = "failed"


@dataclass(frozen=True)
class ValidBand:
    """Where a unit's curve can be inverted to within the tolerance.

    Attributes
    ----------
    v_low, v_high : float
        Reading band, reading units, ``v_low < v_high``.
    gap_near_mm, gap_far_mm : float
        The corresponding gaps, mm, ``gap_near_mm < gap_far_mm``. When the reading rises as the
        gap closes, ``v_high`` is reached at ``gap_near_mm``; for an inverting circuit at ``gap_far_mm``.
    """

    v_low: float
    v_high: float
    gap_near_mm: float
    gap_far_mm: float


#: The band of a unit without a curve.
NO_BAND = ValidBand(math.nan, math.nan, math.nan, math.nan)


@dataclass(frozen=True, eq=False)
class NearField:
    """The near branch the stage saw: from contact up to the response's peak.

    Attributes
    ----------
    peak_gap_mm : float
        Gap of the peak (the far branch, which the curve fits, starts here), mm.
    peak_reading : float
        Reading at the peak (the median of its samples), reading units.
    contact_reading : float
        Reading at the stage's nearest position (contact when the stage starts at 0 mm).
    distance_mm, reading : ndarray, shape (m,)
        The points from the nearest position up to and including the peak.
    """

    peak_gap_mm: float
    peak_reading: float
    contact_reading: float
    distance_mm: FloatArray
    reading: FloatArray


@dataclass(frozen=True)
class KnownState:
    """A reference state the unit can be checked against later: a gap and its reading."""

    gap_mm: float
    reading: float


@dataclass(frozen=True)
class Fingerprint:
    """What identifies the unit's optics and electronics at calibration time (None: not measured).

    Filled by whoever can measure it (LED current through the sense resistor, an LED-off floor);
    the fit records what the stage itself shows (the peak) and keeps the rest as it finds it.
    """

    led_current_counts: float | None = None
    reference_floor_counts: float | None = None
    #: The unit's conversion with its LED off on the stage (wire protocol v3), counts: its own dark level,
    #: the dark-level check's first reference (circumsense.health).
    dark_counts: float | None = None
    peak_reading: float | None = None
    peak_gap_mm: float | None = None
    known_state: KnownState | None = None


@dataclass(frozen=True)
class Candidate:
    """One model tried on a unit (``--model auto`` tries every model).

    Attributes
    ----------
    model : str
    cv_rmse_mm : float or None
        Held-out k-fold error, mm (None: not cross-validated, or the model failed).
    r2 : float or None
        On the fitted points (None: the fit failed).
    band_mm : (float, float) or None
        ``(gap_near_mm, gap_far_mm)`` of its band (None: no band at the tolerance).
    chosen : bool
    reason : str
        Why it was chosen, or what failed.
    """

    model: str
    cv_rmse_mm: float | None
    r2: float | None
    band_mm: tuple[float, float] | None
    chosen: bool
    reason: str


@dataclass(frozen=True, eq=False)
class UnitCalibration:
    """One sensing unit's fitted curve, its uncertainty and its valid band -- or why it failed.

    Attributes
    ----------
    name : str
        Unit name (the points file's column), e.g. ``"ring0/u0"``.
    model : str
        ``"logistic3"``, ``"logistic4"``, ``"power_law"`` or ``"monotone_spline"``; ``""`` if failed.
    curve : Curve or None
        The fitted curve (:mod:`.families`); None for a failed unit.
    r2 : float
        Coefficient of determination on the fitted points (NaN if failed).
    covariance : ndarray, shape (p, p)
        Covariance of the curve's parameters named by :attr:`covariance_params`, in their own units
        (parameters held fixed or at a bound are left out; ``0 x 0`` for the spline).
    covariance_params : tuple of str
    residual_std : float
        Residual standard deviation of the fitted points, reading units.
    band : ValidBand
        NaN for a failed unit.
    n_points : int
        Points used in the fit (the far branch, without clipped readings).
    excluded_near_mm : float
        Points at gaps below this were excluded as the near-field branch; 0.0 if none.
    distance_mm, reading : ndarray, shape (n,)
        All the points given, sorted by distance.
    status : str
        ``"ok"`` or ``"failed"``.
    reason : str
        Why the unit failed (one line); ``""`` if ok.
    n_clipped : int
        Points excluded because they read full scale (or shared a stage position with one that did).
    clip_gap_mm : float or None
        Largest gap whose readings clip at full scale, near the sensor; None if none clip there.
    floor_reading : float
        The curve's reading with nothing in view (NaN if failed).
    near_field : NearField or None
    near_branch : int
        :data:`NEAR_NONE`, :data:`NEAR_MEASURED` or :data:`NEAR_UNKNOWN`.
    fingerprint : Fingerprint
    candidates : tuple of Candidate
    max_sigma_mm : float or None
        The band's tolerance on the implied distance uncertainty, mm.
    sigma_gap_mm_at_band : float
        The largest implied distance uncertainty inside the band (at its edges, as a rule), mm.
    """

    name: str
    model: str
    curve: Curve | None
    r2: float
    covariance: FloatArray
    covariance_params: tuple[str, ...]
    residual_std: float
    band: ValidBand
    n_points: int
    excluded_near_mm: float
    distance_mm: FloatArray
    reading: FloatArray
    status: str = STATUS_OK
    reason: str = ""
    n_clipped: int = 0
    clip_gap_mm: float | None = None
    floor_reading: float = math.nan
    near_field: NearField | None = None
    near_branch: int = NEAR_NONE
    fingerprint: Fingerprint = field(default_factory=Fingerprint)
    candidates: tuple[Candidate, ...] = ()
    max_sigma_mm: float | None = None
    sigma_gap_mm_at_band: float = math.nan

    @property
    def ok(self) -> bool:
        """True if the unit has a curve (status ``"ok"``)."""
        return self.status == STATUS_OK and self.curve is not None

    @property
    def rising(self) -> bool:
        """True if the reading rises as the gap closes (False for a failed unit)."""
        return self.curve is not None and self.curve.rising

    @property
    def near_branch_known(self) -> bool:
        """False when the calibration cannot say whether the response falls again toward contact."""
        return self.near_branch != NEAR_UNKNOWN

    @property
    def params(self) -> LogisticParams:
        """The logistic parameters (for logistic3 / logistic4 units).

        Raises
        ------
        CalibrationError
            For a failed unit or another model (use :attr:`curve`).
        """
        if isinstance(self.curve, LogisticCurve):
            return self.curve.params
        what = "failed" if self.curve is None else f"a {self.model} unit"
        raise CalibrationError(f"unit {self.name!r} is {what}: it has no logistic parameters")

    def sigma_gap_mm(self, gap_mm: ArrayLike) -> FloatArray:
        """Implied distance uncertainty of one reading at a gap, mm (1 σ; NaN for a failed unit).

        ``σ_d = sqrt(σ_V² + g Σ gᵀ) / |dV/dd|`` with ``g = ∂V/∂p`` over :attr:`covariance_params`,
        ``Σ`` their covariance and ``σ_V`` the residual std: noise plus fit uncertainty. For the
        monotone spline ``g`` is empty: ``σ_d = σ_V / |dV/dd|`` (residual noise over the slope; the
        knots' own uncertainty is not included).

        Parameters
        ----------
        gap_mm : array_like, shape (...)

        Returns
        -------
        ndarray, same shape as ``gap_mm``
        """
        d = np.asarray(gap_mm, dtype=np.float64)
        if self.curve is None:
            return np.full(d.shape, np.nan)
        return sigma_gap_of_curve(d, self.curve, self.covariance, self.covariance_params, self.residual_std)

    def gap_from_reading(self, reading: ArrayLike) -> FloatArray:
        """Inverse curve, mm (NaN where the curve never takes the reading; not clamped to the band)."""
        if self.curve is None:
            return np.full(np.shape(reading), np.nan)
        return self.curve.gap_from_reading(reading)

    def reading_from_gap(self, gap_mm: ArrayLike) -> FloatArray:
        """Forward curve, reading units (NaN for a failed unit)."""
        if self.curve is None:
            return np.full(np.shape(gap_mm), np.nan)
        return self.curve.reading_from_gap(gap_mm)


def sigma_gap_of_curve(gap_mm: ArrayLike, curve: Curve, covariance: FloatArray,
                       covariance_params: tuple[str, ...], residual_std: float) -> FloatArray:
    """``σ_d(d)`` of any curve; see :meth:`UnitCalibration.sigma_gap_mm`."""
    d = np.asarray(gap_mm, dtype=np.float64)
    flat = d.reshape(-1)
    var_fit = np.zeros(flat.shape)
    if covariance_params:
        idx = [curve.param_names.index(n) for n in covariance_params]
        g = curve.jacobian(flat)[:, idx]
        var_fit = np.einsum("ni,ij,nj->n", g, covariance, g)
    slope = np.abs(curve.slope_from_gap(flat))
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.sqrt(residual_std**2 + np.maximum(var_fit, 0.0)) / slope
    return np.asarray(sigma.reshape(d.shape), dtype=np.float64)


def failed_unit(name: str, reason: str, distance_mm: FloatArray, reading: FloatArray) -> UnitCalibration:
    """A unit that could not be calibrated: its points and why (it reads ``unknown`` at run time)."""
    return UnitCalibration(name=name, model="", curve=None, r2=math.nan, covariance=np.zeros((0, 0)),
                           covariance_params=(), residual_std=math.nan, band=NO_BAND, n_points=0,
                           excluded_near_mm=0.0, distance_mm=distance_mm, reading=reading,
                           status=STATUS_FAILED, reason=reason, near_branch=NEAR_UNKNOWN)
