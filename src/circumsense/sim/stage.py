"""A calibration bench in simulation: a displacement stage and a stability test.

The stage puts a flat target at normal incidence at each of N distances in
front of every unit (paper: 60 points per unit; by default 0-6 mm, from contact) and reads K consecutive
samples per point through the same response, electronics and noise as the
live simulation, reporting their mean (K = 1 gives single samples). The
output is the points table the calibration fit takes:
``distance_mm (n_points,)``, ``readings_counts (n_points, n_units)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from circumsense.errors import ConfigError
from circumsense.messages import FloatArray
from circumsense.sim.electronics import Electronics, ElectronicsParams, UnitGains
from circumsense.sim.optics import OpticalWindow, SensorResponse
from circumsense.sim.world import TISSUE_ALBEDO


@dataclass(frozen=True)
class StagePoints:
    """Calibration points: ``distance_mm (n_points,)``, ``readings_counts (n_points, n_units)``, and
    with LED switching each unit's mean LED current over the session, counts (``(n_units,)``)."""

    distance_mm: FloatArray
    readings_counts: FloatArray
    samples_per_point: int
    albedo: float
    led_current_counts: FloatArray | None = None
    dark_counts: FloatArray | None = None  #: with LED switching, each unit's mean LED-off conversion, counts


def default_stage_distances(n_points: int = 60, near_mm: float = 0.0, far_mm: float = 6.0) -> FloatArray:
    """Evenly spaced stage positions, mm. The default starts at contact (0 mm), so a calibration
    sees the near branch too: the response peaks near 0.6 mm and falls again toward contact
    (the fit keeps the far branch and records where it cut)."""
    if n_points < 2 or not 0 <= near_mm < far_mm:
        raise ConfigError(f"stage distances: n_points = {n_points}, near_mm = {near_mm}, far_mm = {far_mm}: "
                          "expected n_points >= 2 and 0 <= near_mm < far_mm")
    return np.linspace(near_mm, far_mm, n_points)


def displacement_stage(response: SensorResponse, params: ElectronicsParams, gains: UnitGains,
                       rng: np.random.Generator, distance_mm: FloatArray | None = None,
                       samples_per_point: int = 10, albedo: float = TISSUE_ALBEDO,
                       fs_hz: float = 100.0, window: OpticalWindow | None = None,
                       light: FloatArray | None = None) -> StagePoints:
    """Read every unit at each stage distance.

    Parameters
    ----------
    response : SensorResponse
    params : ElectronicsParams
    gains : UnitGains
        The units under test (use the live simulation's, ``SimSource.electronics.gains``).
    rng : numpy.random.Generator
        Noise of the bench session.
    distance_mm : ndarray, shape (n_points,), optional
        Stage positions, mm (default :func:`default_stage_distances`).
    samples_per_point : int
        K consecutive samples at ``fs_hz`` averaged per point (1: single samples).
    albedo : float
        Target albedo (default tissue, 0.35).
    fs_hz : float
        Sampling rate of the K samples, Hz.
    window : OpticalWindow, optional
        Recessed faces: distances are from the sleeve's surface, the optics see them plus each
        unit's offset, and the window's reflection adds (default: faces flush, no window).
    light : ndarray, shape (n_units, n_units), optional
        What reaches each unit's detector from each unit's response, relative to its own LED lit
        alone at nominal current (default: the identity). One LED line lights every LED at once, at
        a lower current, and each unit sees its neighbours' light too: the stage then reads the
        ring as the frames will.

    Returns
    -------
    StagePoints
    """
    if samples_per_point < 1:
        raise ConfigError(f"samples_per_point = {samples_per_point}: expected an integer >= 1")
    d = default_stage_distances() if distance_mm is None else np.asarray(distance_mm, dtype=np.float64)
    n_units = gains.n_units
    electronics = Electronics(params, n_units, fs_hz, rng, gains=gains)
    if window is None or not window.any:
        r = response(d, np.ones_like(d), np.full_like(d, albedo))                # (n_points,)
        relative = np.repeat(r, samples_per_point)[:, None] * np.ones(n_units)   # (n_points K, n_units)
    else:
        g = (d[:, None] + window.offset_mm[None, :]).ravel()                     # (n_points n_units,)
        r2 = response(g, np.ones_like(g), np.full_like(g, albedo)).reshape(d.shape[0], n_units)
        relative = np.repeat(r2 + window.reflection, samples_per_point, axis=0)
    if light is not None:
        relative = relative @ np.asarray(light, dtype=np.float64).T
    counts = electronics.sample_block(relative)
    readings = counts.reshape(d.shape[0], samples_per_point, n_units).mean(axis=1)
    return StagePoints(distance_mm=d, readings_counts=readings, samples_per_point=samples_per_point,
                       albedo=albedo)


@dataclass(frozen=True)
class StabilityResult:
    """Variances over windows at fixed positions, counts²: per position and their means."""

    raw_var_counts2: FloatArray  #: (n_positions,)
    ma_var_counts2: FloatArray  #: (n_positions,)

    @property
    def raw_mean(self) -> float:
        return float(self.raw_var_counts2.mean())

    @property
    def ma_mean(self) -> float:
        return float(self.ma_var_counts2.mean())


def stability_test(response: SensorResponse, params: ElectronicsParams, rng: np.random.Generator,
                   n_positions: int = 20, n_samples: int = 200, ma_window: int = 10,
                   gap_range_mm: tuple[float, float] = (0.7, 4.0), fs_hz: float = 100.0) -> StabilityResult:
    """Paper E1: a unit held at random fixed gaps, variance of 200 samples raw and after MA(10).

    Each position uses a freshly drawn unit (gain) at a uniform random gap in
    ``gap_range_mm``; ``n_samples + ma_window - 1`` samples are read so both the
    raw and the moving-averaged variance are over ``n_samples`` values
    (sample variance, ddof = 1).
    """
    raw = np.empty(n_positions)
    ma = np.empty(n_positions)
    kernel = np.ones(ma_window) / ma_window
    for i in range(n_positions):
        electronics = Electronics(params, 1, fs_hz, rng)
        gap = np.array([rng.uniform(*gap_range_mm)])
        r = response(gap, np.ones(1), np.full(1, TISSUE_ALBEDO))
        x = electronics.sample_block(np.repeat(r[None, :], n_samples + ma_window - 1, axis=0))[:, 0]
        raw[i] = x[ma_window - 1:].var(ddof=1)
        ma[i] = np.convolve(x, kernel, mode="valid").var(ddof=1)
    return StabilityResult(raw, ma)
