"""Simulated optical motion capture: the ground truth the evaluation compares against.

The paper measured gaps with a NOKOV Mars 4H at 180 Hz, ±0.1 mm. We read
"±0.1 mm" as 2σ: each mocap gap sample is the true gap plus Gaussian noise of
σ = 0.05 mm, independent per unit and sample, time-stamped on the mocap's own
180 Hz clock (sample k at ``k / rate_hz``), which is not synchronous with the
sensor's 100 Hz frames: :func:`interpolate_mocap` brings it to frame times.
Layout: ``t_s (m,)``, ``gap_mm (m, n_units)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from circumsense.errors import ConfigError
from circumsense.messages import FloatArray


@dataclass(frozen=True)
class MocapParams:
    """Motion capture stream: rate (Hz) and gap noise σ (mm)."""

    rate_hz: float = 180.0
    sigma_mm: float = 0.05

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError(f"MocapParams.rate_hz = {self.rate_hz}: expected a rate > 0 Hz")
        if not self.sigma_mm >= 0:
            raise ConfigError(f"MocapParams.sigma_mm = {self.sigma_mm}: expected >= 0 mm")

    def sample_times(self, t0_s: float, t1_s: float) -> FloatArray:
        """Mocap sample times in the half-open interval (t0_s, t1_s], s."""
        # One rounding rule for both ends, so consecutive intervals tile the clock exactly.
        k0 = math.floor(t0_s * self.rate_hz + 1e-9)
        k1 = math.floor(t1_s * self.rate_hz + 1e-9)
        return np.arange(k0 + 1, k1 + 1) / self.rate_hz

    def measure(self, true_gap_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        """Noisy mocap gaps for true gaps of any shape, mm (inf stays inf)."""
        return true_gap_mm + self.sigma_mm * rng.standard_normal(np.shape(true_gap_mm))


@dataclass
class MocapRecord:
    """An accumulated mocap stream: ``t_s (m,)``, ``gap_mm (m, n_units)``."""

    t_s: FloatArray
    gap_mm: FloatArray

    @classmethod
    def concatenate(cls, parts: list[tuple[FloatArray, FloatArray]], n_units: int) -> MocapRecord:
        """Join per-frame pieces ``(t_s (k,), gap_mm (k, n_units))``."""
        if not parts:
            return cls(np.empty(0), np.empty((0, n_units)))
        return cls(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts], axis=0))


def interpolate_mocap(t_mocap_s: FloatArray, gap_mocap_mm: FloatArray, t_query_s: FloatArray) -> FloatArray:
    """Linear interpolation of a mocap stream at query times.

    Parameters
    ----------
    t_mocap_s : ndarray, shape (m,)
        Increasing mocap times, s.
    gap_mocap_mm : ndarray, shape (m, n_units)
        Mocap gaps, mm (inf where the unit sees nothing).
    t_query_s : ndarray, shape (n,)
        Times to evaluate, s.

    Returns
    -------
    ndarray, shape (n, n_units)
        Interpolated gaps, mm; NaN outside the stream's time span; inf where
        either neighbouring sample is inf.
    """
    t_m = np.asarray(t_mocap_s, dtype=np.float64)
    g = np.asarray(gap_mocap_mm, dtype=np.float64)
    t_q = np.asarray(t_query_s, dtype=np.float64)
    out = np.full((t_q.shape[0], g.shape[1]), np.nan)
    if t_m.shape[0] < 2:
        return out
    i = np.clip(np.searchsorted(t_m, t_q, side="right") - 1, 0, t_m.shape[0] - 2)
    w = ((t_q - t_m[i]) / (t_m[i + 1] - t_m[i]))[:, None]
    lo, hi = g[i], g[i + 1]
    finite = np.isfinite(lo) & np.isfinite(hi)
    with np.errstate(invalid="ignore"):
        val = np.where(finite, lo + w * (np.where(finite, hi, 0.0) - np.where(finite, lo, 0.0)), np.inf)
    inside = (t_q >= t_m[0]) & (t_q <= t_m[-1])
    out[inside] = val[inside]
    return out
