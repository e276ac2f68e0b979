"""Motion-capture stream: clock, noise, interpolation."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.sim.mocap import MocapParams, interpolate_mocap


def test_sample_times_on_the_180_hz_clock() -> None:
    m = MocapParams()
    t = m.sample_times(0.0, 0.1)
    assert t.shape == (18,) and t[0] == pytest.approx(1 / 180) and t[-1] == pytest.approx(0.1)
    # consecutive frame intervals tile the clock without gaps or repeats
    parts = np.concatenate([m.sample_times(k / 100, (k + 1) / 100) for k in range(100)])
    np.testing.assert_allclose(parts, np.arange(1, 181) / 180)


def test_noise_sigma() -> None:
    g = MocapParams().measure(np.zeros(100000), np.random.default_rng(0))
    assert g.std() == pytest.approx(0.05, rel=0.02)


def test_interpolation_exact_on_linear_and_nan_outside() -> None:
    """Linear truth g = 2 t is reproduced exactly; outside the span is NaN; an inf neighbour gives inf."""
    t = np.arange(0, 10) / 180
    g = np.stack([2 * t, np.where(t > 0.03, np.inf, t)], axis=1)
    q = np.array([0.0123, 0.04, 0.2])
    out = interpolate_mocap(t, g, q)
    assert out[0, 0] == pytest.approx(2 * 0.0123)
    assert np.isinf(out[1, 1])
    assert np.all(np.isnan(out[2]))
