"""Fitting the logistic curve to one unit's (distance, reading) points (SPEC §3.5).

Procedure (docs/calibration.md has the derivation):

1. sort by distance and keep the monotonic branch: a lens-less reflective
   sensor peaks near 0.5-0.8 mm and falls again toward contact (SPEC §7); if the
   readings rise then fall (or fall then rise), the points are cut at the
   extremum and the side with the larger distance range is kept;
2. normalise distance and reading to [0, 1], so the starting values below
   work on any scale (µm to m, counts or volts) and either sign of ``k``;
3. start at ``d0`` = where the monotone envelope crosses half height, ``|k|``
   from the 25 %-75 % width (``2 ln 3 / |k|`` for a logistic), the sign of
   ``k`` from the correlation of reading and distance;
4. Levenberg-Marquardt (``scipy.optimize.curve_fit``, analytic Jacobian), then
   un-normalise the parameters and their covariance;
5. valid band: where the implied distance uncertainty
   ``σ_d(d) = sqrt(σ_V² + g Σ gᵀ) / |dV/dd|`` stays within ``max_sigma_mm``,
   the contiguous run around the best point, inside the measured distances.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from circumsense.calibration.model import (
    PARAM_NAMES,
    FloatArray,
    LogisticParams,
    gap_from_reading,
    jacobian_wrt_params,
    reading_from_gap,
    slope_from_gap,
)
from circumsense.errors import CalibrationError

#: Model names: the paper's three-parameter form (ε fixed) and ours with a fitted ε.
MODELS: tuple[str, ...] = ("logistic3", "logistic4")
#: Fewest distinct distances each model accepts (one more than its parameter count).
MIN_POINTS: dict[str, int] = {"logistic3": 4, "logistic4": 5}
#: Default tolerance on the implied distance uncertainty inside the valid band, mm.
DEFAULT_MAX_SIGMA_MM = 0.1
#: Below this R² a fit is refused: the readings show no logistic trend.
MIN_R2 = 0.5
#: An interior extremum is a near-field peak when both sides fall away from it
#: by at least this fraction of the reading span (after a 5-point running median).
PEAK_REBOUND_FRACTION = 0.1
#: Normalised midpoint range beyond which the unbounded fit has "run off" (see _curve_fit_normalised):
#: within one distance span of the data.
_X0_RANGE_N = (-1.0, 2.0)
_MAX_FEV = 250
_BAND_GRID = 2001
_SMOOTH = 5


@dataclass(frozen=True)
class ValidBand:
    """Where a unit's curve can be inverted to within the tolerance.

    Attributes
    ----------
    v_low, v_high : float
        Reading band, reading units, ``v_low < v_high``.
    gap_near_mm, gap_far_mm : float
        The corresponding gaps, mm, ``gap_near_mm < gap_far_mm``. With ``k < 0``,
        ``v_high`` is reached at ``gap_near_mm``; with ``k > 0``, at ``gap_far_mm``.
    """

    v_low: float
    v_high: float
    gap_near_mm: float
    gap_far_mm: float


@dataclass(frozen=True, eq=False)
class UnitCalibration:
    """One sensing unit's fitted curve, its uncertainty and its valid band.

    Attributes
    ----------
    name : str
        Unit name (the points file's column), e.g. ``"ring0/u0"``.
    model : str
        ``"logistic3"`` or ``"logistic4"``.
    params : LogisticParams
        Fitted parameters (scalars).
    r2 : float
        Coefficient of determination on the fitted points.
    covariance : ndarray, shape (p, p)
        Covariance of the fitted parameters, in :attr:`covariance_params` order
        (3 × 3 without ``epsilon`` for logistic3), in the parameters' own units.
    covariance_params : tuple of str
        Names of the fitted parameters.
    residual_std : float
        Residual standard deviation, reading units (``n - p`` degrees of freedom).
    band : ValidBand
    n_points : int
        Points used in the fit (after the near-field cut).
    excluded_near_mm : float
        Points at gaps below this were excluded as the near-field branch; 0.0 if none.
    distance_mm, reading : ndarray, shape (n,)
        All the points given, sorted by distance.
    """

    name: str
    model: str
    params: LogisticParams
    r2: float
    covariance: FloatArray
    covariance_params: tuple[str, ...]
    residual_std: float
    band: ValidBand
    n_points: int
    excluded_near_mm: float
    distance_mm: FloatArray
    reading: FloatArray

    def sigma_gap_mm(self, gap_mm: ArrayLike) -> FloatArray:
        """Implied distance uncertainty at a gap, mm (1 σ).

        ``σ_d = sqrt(σ_V² + g Σ gᵀ) / |dV/dd|`` with ``g = ∂V/∂p`` over the fitted
        parameters, ``Σ`` their covariance and ``σ_V`` the residual std: the
        spread of the gap a single reading implies, noise plus fit uncertainty.

        Parameters
        ----------
        gap_mm : array_like, shape (...)

        Returns
        -------
        ndarray, same shape as ``gap_mm``
        """
        return sigma_gap_mm(gap_mm, self.params, self.covariance, self.covariance_params,
                            self.residual_std)

    def gap_from_reading(self, reading: ArrayLike) -> FloatArray:
        """Inverse curve, mm (NaN outside ``(ε, ε + v_max)``; not clamped to the band)."""
        return gap_from_reading(reading, self.params)

    def reading_from_gap(self, gap_mm: ArrayLike) -> FloatArray:
        """Forward curve, reading units."""
        return reading_from_gap(gap_mm, self.params)


def sigma_gap_mm(gap_mm: ArrayLike, params: LogisticParams, covariance: FloatArray,
                 covariance_params: tuple[str, ...], residual_std: float) -> FloatArray:
    """Implied distance uncertainty, mm; see :meth:`UnitCalibration.sigma_gap_mm`."""
    d = np.asarray(gap_mm, dtype=np.float64)
    flat = d.reshape(-1)
    idx = [PARAM_NAMES.index(n) for n in covariance_params]
    g = jacobian_wrt_params(flat, params)[:, idx]
    var_fit = np.einsum("ni,ij,nj->n", g, covariance, g)
    slope = np.abs(slope_from_gap(flat, params))
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.sqrt(residual_std**2 + np.maximum(var_fit, 0.0)) / slope
    return np.asarray(sigma.reshape(d.shape), dtype=np.float64)


def _running_median(v: FloatArray, width: int) -> FloatArray:
    if v.size < 2 * width:
        return v.copy()
    half = width // 2
    padded = np.pad(v, half, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, width)
    return np.asarray(np.median(windows, axis=1), dtype=np.float64)


def _far_field_floor(v: FloatArray) -> float:
    """The lowest 5-point median over full windows of the distance-sorted readings (no edge padding,
    which would let a single low end sample through)."""
    if v.size < _SMOOTH:
        return float(v.min())
    windows = np.lib.stride_tricks.sliding_window_view(v, _SMOOTH)
    return float(np.median(windows, axis=1).min())


def _monotonic_branch(d: FloatArray, v: FloatArray) -> tuple[slice, float]:
    """Slice of the sorted points on one side of a near-field peak, and the cut gap."""
    ys = _running_median(v, _SMOOTH)
    span = float(ys.max() - ys.min())
    n = ys.size
    for i, sign in ((int(np.argmax(ys)), 1.0), (int(np.argmin(ys)), -1.0)):
        if i == 0 or i == n - 1:
            continue
        rebound_near = sign * (ys[i] - (ys[:i].min() if sign > 0 else ys[:i].max()))
        rebound_far = sign * (ys[i] - (ys[i + 1:].min() if sign > 0 else ys[i + 1:].max()))
        if min(rebound_near, rebound_far) < PEAK_REBOUND_FRACTION * span:
            continue
        # the running median can shift the extremum by a sample: refine on the raw points nearby
        lo, hi = max(i - _SMOOTH // 2, 1), min(i + _SMOOTH // 2 + 1, n - 1)
        i = lo + int(np.argmax(sign * v[lo:hi]))
        if d[-1] - d[i] >= d[i] - d[0]:
            return slice(i, n), float(d[i])
        return slice(0, i + 1), 0.0
    return slice(0, n), 0.0


def _check_points(name: str, d: FloatArray, v: FloatArray, model: str) -> None:
    if d.ndim != 1 or v.ndim != 1 or d.shape != v.shape:
        raise CalibrationError(f"unit {name!r}: distance_mm and reading must be 1-D arrays of equal "
                               f"length, got shapes {d.shape} and {v.shape}")
    for label, arr in (("distance_mm", d), ("reading", v)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise CalibrationError(f"unit {name!r}: {label}[{bad[0]}] = {arr[bad[0]]}: expected a finite "
                                   f"number ({bad.size} non-finite value(s))")
    need = MIN_POINTS[model]
    n_distinct = np.unique(d).size
    if n_distinct < need:
        raise CalibrationError(f"unit {name!r}: {n_distinct} distinct distance(s) in {d.size} point(s): "
                               f"model {model} needs at least {need}")


def _initial_guess(x: FloatArray, y: FloatArray) -> tuple[float, float, float]:
    """Sign-aware (k_n, x0_n, sign) start for normalised data, ``x, y`` in [0, 1]."""
    corr = float(np.corrcoef(x, y)[0, 1])
    sign = 1.0 if corr >= 0 else -1.0
    rising = _running_median(y if sign > 0 else 1.0 - y, _SMOOTH)
    envelope = np.maximum.accumulate(rising)
    x25, x0, x75 = np.interp([0.25, 0.5, 0.75], envelope, x)
    width = max(float(x75 - x25), 1.0 / max(x.size, 1))
    k_n = float(np.clip(2.0 * math.log(3.0) / width, 1.0, 100.0))
    return sign * k_n, float(x0), sign


def fit_unit(distance_mm: ArrayLike, reading: ArrayLike, *, model: str = "logistic3", name: str = "u0",
             max_sigma_mm: float = DEFAULT_MAX_SIGMA_MM) -> UnitCalibration:
    """Fit the logistic curve to one unit's calibration points.

    Parameters
    ----------
    distance_mm : array_like, shape (n,)
        Gap at each point, mm (any order; repeats allowed).
    reading : array_like, shape (n,)
        Reading at each point, in the points file's unit (counts, volts, ...).
    model : {"logistic3", "logistic4"}
        ``"logistic3"`` (paper): fit ``v_max, k, d0`` with ``ε`` fixed to the
        far-field floor, the minimum of the 5-point running median of the kept
        readings (sorted by distance). ``"logistic4"``: fit ``ε`` too.
    name : str
        Unit name, used in messages and the file.
    max_sigma_mm : float
        Tolerance on the implied distance uncertainty defining the valid band, mm.

    Returns
    -------
    UnitCalibration

    Raises
    ------
    CalibrationError
        Too few distinct distances (< 4 for logistic3, < 5 for logistic4), a
        non-finite value, a flat signal, no convergence, unidentifiable
        parameters, R² < 0.5, or no distance where ``σ_d <= max_sigma_mm``.

    See Also
    --------
    circumsense.calibration.model.reading_from_gap : the curve (paper eq. 6).
    """
    if model not in MODELS:
        raise CalibrationError(f"unit {name!r}: model = {model!r}: expected one of {', '.join(MODELS)}")
    if not (isinstance(max_sigma_mm, int | float) and math.isfinite(max_sigma_mm) and max_sigma_mm > 0):
        raise CalibrationError(f"unit {name!r}: max_sigma_mm = {max_sigma_mm!r}: expected a number > 0 mm")
    d_all = np.asarray(distance_mm, dtype=np.float64)
    v_all = np.asarray(reading, dtype=np.float64)
    _check_points(name, d_all, v_all, model)
    order = np.argsort(d_all, kind="stable")
    d_all, v_all = d_all[order], v_all[order]
    if np.ptp(v_all) <= 0.0:
        raise CalibrationError(f"unit {name!r}: reading is flat ({v_all[0]} at every distance): expected a "
                               "reading that changes with distance (is the unit connected?)")

    branch, excluded_near_mm = _monotonic_branch(d_all, v_all)
    d, v = d_all[branch], v_all[branch]
    n_distinct = np.unique(d).size
    if n_distinct < MIN_POINTS[model]:
        raise CalibrationError(f"unit {name!r}: only {n_distinct} distinct distance(s) remain on the "
                               f"monotonic branch (near-field peak cut at {excluded_near_mm:g} mm): model "
                               f"{model} needs at least {MIN_POINTS[model]}")

    d_min, d_span = float(d.min()), float(np.ptp(d))
    v_min, v_span = float(v.min()), float(np.ptp(v))
    if v_span <= 0.0:
        raise CalibrationError(f"unit {name!r}: reading is flat on the monotonic branch: expected a "
                               "reading that changes with distance")
    x = (d - d_min) / d_span
    y = (v - v_min) / v_span
    k0, x00, _sign = _initial_guess(x, y)

    fit_eps = model == "logistic4"
    eps_fixed_n = 0.0
    if not fit_eps:
        eps_fixed_n = (_far_field_floor(v) - v_min) / v_span

    p_n, pcov, free = _curve_fit_normalised(name, model, x, y, k0, x00, eps_fixed_n, fit_eps)
    a_n, k_n, x0_n, e_n = (float(t) for t in p_n)
    if a_n < 0:
        if not fit_eps:
            raise CalibrationError(f"unit {name!r}: logistic3 fit put the fixed floor ε above the curve "
                                   "(v_max < 0): expected readings with a far-field plateau; try logistic4")
        # A s(z) + e = (-A) s(-z) + (e + A): fold back to v_max > 0
        flip = np.array([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [1.0, 0, 0, 1.0]])[free][:, free]
        a_n, k_n, e_n = -a_n, -k_n, e_n + a_n
        pcov = flip @ pcov @ flip.T

    n_par = len(free)
    scale = np.array([v_span, 1.0 / d_span, d_span, v_span])[free]
    cov = pcov * np.outer(scale, scale)
    params = LogisticParams(v_max=a_n * v_span, k_per_mm=k_n / d_span, d0_mm=d_min + x0_n * d_span,
                            epsilon=v_min + e_n * v_span)

    resid = v - reading_from_gap(d, params)
    ss_res = float(resid @ resid)
    ss_tot = float(((v - v.mean()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot
    residual_std = math.sqrt(ss_res / (v.size - n_par))
    if not r2 >= MIN_R2:
        raise CalibrationError(f"unit {name!r}: the {model} fit explains R² = {r2:.3f} of the reading "
                               f"variance: expected >= {MIN_R2} (no logistic trend; is the unit connected?)")
    cov_names = tuple(PARAM_NAMES[i] for i in free)
    band = _valid_band(name, d, params, cov, cov_names, residual_std, max_sigma_mm)
    return UnitCalibration(name=name, model=model, params=params, r2=r2, covariance=cov,
                           covariance_params=cov_names, residual_std=residual_std, band=band,
                           n_points=int(v.size), excluded_near_mm=excluded_near_mm,
                           distance_mm=d_all, reading=v_all)


def _curve_fit_normalised(name: str, model: str, x: FloatArray, y: FloatArray, k0: float, x00: float,
                          eps_fixed_n: float, fit_eps: bool) -> tuple[FloatArray, FloatArray, list[int]]:
    """Fit ``y = a s(k (x - x0)) + e`` on normalised data.

    Returns the full parameter vector ``[a, k, x0, e]``, the covariance of the free ones and their
    indices. Normally every parameter of the model is free (Levenberg-Marquardt, ~1-3 ms). If the
    points show only an exponential tail, the unbounded fit runs off (``x0 -> ±inf``, ``a -> inf``:
    the two trade off without limit and the covariance is numerically meaningless); then ``x0`` is
    held at one distance span beyond the data on the side it ran to, and the rest refitted.
    """
    import scipy.optimize  # lazy: ~1 s to import

    def make(free: list[int], fixed: FloatArray) -> tuple[Any, Any]:
        # s = (1 + tanh(z/2))/2 is the logistic without overflow (no np.errstate in the inner loop:
        # it costs more than the arithmetic on 60 points).
        slots = [-1, -1, -1, -1]
        for n, i in enumerate(free):
            slots[i] = n

        def unpack(theta: tuple[float, ...]) -> tuple[float, float, float, float]:
            a, k, x0, e = (theta[slots[i]] if slots[i] >= 0 else fixed[i] for i in range(4))
            return a, k, x0, e

        def f(xx: FloatArray, *theta: float) -> FloatArray:
            a, k, x0, e = unpack(theta)
            return np.asarray(a * (0.5 + 0.5 * np.tanh(0.5 * k * (xx - x0))) + e, dtype=np.float64)

        def j(xx: FloatArray, *theta: float) -> FloatArray:
            a, k, x0, _e = unpack(theta)
            u = xx - x0
            s = 0.5 + 0.5 * np.tanh(0.5 * k * u)
            ads = a * s * (1.0 - s)
            cols = (s, ads * u, -ads * k, np.ones_like(xx))
            return np.stack([cols[i] for i in free], axis=-1)

        return f, j

    def run(free: list[int], start: FloatArray) -> tuple[FloatArray, FloatArray]:
        f, j = make(free, start)
        # converged fits take 15-80 evaluations; a fit running off to x0 -> inf would take 1000+
        popt, pcov = scipy.optimize.curve_fit(f, x, y, p0=start[free], jac=j, method="lm", maxfev=_MAX_FEV)
        p = start.copy()
        p[free] = popt
        return p, np.asarray(pcov, dtype=np.float64)

    a0 = 1.0 if fit_eps else max(1.0 - eps_fixed_n, 0.1)
    start = np.array([a0, k0, x00, 0.0 if fit_eps else eps_fixed_n])
    free = [0, 1, 2, 3] if fit_eps else [0, 1, 2]
    fail = ""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.optimize.OptimizeWarning)
        try:
            p, pcov = run(free, start)
            ran_off = not _X0_RANGE_N[0] <= p[2] <= _X0_RANGE_N[1]
            sides = [_X0_RANGE_N[0] if p[2] < _X0_RANGE_N[0] else _X0_RANGE_N[1]]
            restart = p
        except (RuntimeError, ValueError) as exc:
            ran_off, sides, fail, restart = True, list(_X0_RANGE_N), str(exc), start
        if ran_off:
            free = [i for i in free if i != 2]
            best: tuple[float, FloatArray, FloatArray] | None = None
            for x0_held in sides:
                s0 = restart.copy()
                s0[2] = x0_held
                s0[0] = float(np.clip(abs(s0[0]), 0.1, 1e3))
                try:
                    p_try, cov_try = run(free, s0)
                except (RuntimeError, ValueError) as exc:
                    fail = str(exc)
                    continue
                if not np.all(np.isfinite(cov_try)):
                    continue
                f, _ = make(free, p_try)
                ss = float(np.sum((f(x, *p_try[free]) - y) ** 2))
                if best is None or ss < best[0]:
                    best = (ss, p_try, cov_try)
            if best is None:
                raise CalibrationError(f"unit {name!r}: the {model} fit did not converge ({fail}): expected "
                                       "readings that follow a logistic curve over the distances given")
            _, p, pcov = best
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(pcov))):
        raise CalibrationError(f"unit {name!r}: the {model} fit left its parameters undetermined "
                               "(infinite covariance): expected points spread across the curve's "
                               "steep part")
    return p, pcov, free


def _valid_band(name: str, d: FloatArray, params: LogisticParams, cov: FloatArray,
                cov_names: tuple[str, ...], residual_std: float, max_sigma_mm: float) -> ValidBand:
    grid = np.linspace(float(d.min()), float(d.max()), _BAND_GRID)
    sigma = sigma_gap_mm(grid, params, cov, cov_names, residual_std)
    ok = np.isfinite(sigma) & (sigma <= max_sigma_mm)
    if not ok.any():
        best = int(np.nanargmin(sigma)) if np.isfinite(sigma).any() else 0
        raise CalibrationError(f"unit {name!r}: implied distance uncertainty is at best "
                               f"{sigma[best]:.3g} mm (at {grid[best]:.3g} mm): expected <= "
                               f"max_sigma_mm = {max_sigma_mm} mm somewhere in the calibrated range "
                               "(noisier sensor? raise --max-sigma-mm)")
    best = int(np.nanargmin(np.where(ok, sigma, np.nan)))
    gaps_before = np.flatnonzero(~ok[:best])
    gaps_after = np.flatnonzero(~ok[best:])
    lo = int(gaps_before[-1]) + 1 if gaps_before.size else 0
    hi = best + int(gaps_after[0]) - 1 if gaps_after.size else grid.size - 1
    near, far = float(grid[lo]), float(grid[hi])
    v_near, v_far = (float(x) for x in reading_from_gap(np.array([near, far]), params))
    return ValidBand(v_low=min(v_near, v_far), v_high=max(v_near, v_far), gap_near_mm=near, gap_far_mm=far)
