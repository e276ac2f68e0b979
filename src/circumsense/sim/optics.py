"""Optical response of one reflective proximity unit (SPEC §7).

Conventions: gaps in mm along the unit's sensing ray; ``cos_incidence`` is the
cosine of the angle between the ray and the surface normal (1 = normal
incidence); ``albedo`` is the surface's diffuse albedo at 900 nm. The response
is *relative*: 1.0 at the peak gap, at normal incidence, on a surface of the
reference albedo. The electronics (:mod:`circumsense.sim.electronics`) turn it
into volts and counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from circumsense.errors import ConfigError
from circumsense.messages import FloatArray


class SensorResponse(Protocol):
    """Relative photocurrent of a unit as a function of what its ray hits.

    Any object with this call signature can replace :class:`ReflectiveResponse`
    (e.g. a tabulated radiometric integral, issue 3).
    """

    def __call__(self, gap_mm: FloatArray, cos_incidence: FloatArray, albedo: FloatArray) -> FloatArray:
        """Relative response, shape (n,), for rays of shape (n,); 0 where ``gap_mm`` is inf."""
        ...


@dataclass(frozen=True)
class ReflectiveResponse:
    """Near-field peak, far-field ~cos^p(tilt)/d², sub-surface floor at contact.

    With ``x = d / d_0`` the distance profile is::

        r(d) = s (a + 2 x²) / (1 + x⁴),   s = sqrt(1 - ρ),  a = ρ / s,  d_0 = d_peak / sqrt(s)

    which has exactly one maximum, ``r(d_peak) = 1``, takes ``r(0) = ρ`` at
    contact (light diffusing through tissue, SPEC §7), rises monotonically to
    the peak and falls monotonically beyond it, and tends to ``2 d_peak² / d²``
    (the far-field inverse square). Derivation: r'(x) ∝ x (1 - a x² - x⁴), zero
    at x² = s where s² + a s - 1 = 0; the peak value is 1/s before the factor s,
    and ρ = a s = 1 - s².

    The response scales with ``cos_incidence ** tilt_exponent`` (p = 1.35 gives
    0.82 at 30° and 0.63 at 45°, SPEC §7) and linearly with
    ``albedo / reference_albedo``. Specular reflection is not modelled.

    Attributes
    ----------
    peak_gap_mm : float
        Gap of maximum response, mm (SPEC §7: 0.5-0.8 mm).
    contact_floor : float
        Response at zero gap as a fraction of the peak, in [0, 1).
    tilt_exponent : float
        Exponent p of ``cos(tilt)`` (dimensionless).
    reference_albedo : float
        Albedo at which the peak response is 1 (tissue ≈ 0.35, SPEC §7).
    """

    peak_gap_mm: float = 0.6
    contact_floor: float = 0.45
    tilt_exponent: float = 1.35
    reference_albedo: float = 0.35

    def __post_init__(self) -> None:
        if not (self.peak_gap_mm > 0 and math.isfinite(self.peak_gap_mm)):
            raise ConfigError(f"ReflectiveResponse.peak_gap_mm = {self.peak_gap_mm}: expected a number > 0 mm")
        if not 0.0 <= self.contact_floor < 1.0:
            raise ConfigError(f"ReflectiveResponse.contact_floor = {self.contact_floor}: expected 0 <= x < 1")
        if not self.tilt_exponent >= 0:
            raise ConfigError(f"ReflectiveResponse.tilt_exponent = {self.tilt_exponent}: expected >= 0")
        if not self.reference_albedo > 0:
            raise ConfigError(f"ReflectiveResponse.reference_albedo = {self.reference_albedo}: expected > 0")

    def distance_profile(self, gap_mm: FloatArray) -> FloatArray:
        """Relative response at normal incidence and reference albedo.

        Parameters
        ----------
        gap_mm : ndarray, shape (n,)
            Gap along the ray, mm; negative gaps are treated as contact, inf gives ~0
            (the value at 1 m, ~1e-7).

        Returns
        -------
        ndarray, shape (n,)
            Response, 1 at ``peak_gap_mm``.
        """
        s = math.sqrt(1.0 - self.contact_floor)
        a = self.contact_floor / s
        inv_d0_sq = s / (self.peak_gap_mm * self.peak_gap_mm)  # 1 / d_0²
        # Clamp: negative -> contact; inf (no hit) -> 1 m, where r is ~1e-7 of the peak (and ~0 counts).
        g = np.minimum(np.maximum(np.asarray(gap_mm, dtype=np.float64), 0.0), 1e3)
        x2 = g * g * inv_d0_sq
        return s * (a + 2.0 * x2) / (1.0 + x2 * x2)

    def __call__(self, gap_mm: FloatArray, cos_incidence: FloatArray, albedo: FloatArray) -> FloatArray:
        """Relative response, shape (n,), of rays with these gaps (mm), incidences and albedos."""
        c = np.minimum(np.maximum(cos_incidence, 0.0), 1.0)
        tilt = c if self.tilt_exponent == 1.0 else c**self.tilt_exponent
        return self.distance_profile(gap_mm) * tilt * (np.asarray(albedo) * (1.0 / self.reference_albedo))
