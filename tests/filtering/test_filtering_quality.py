"""Signal quality index: reference cases and the raw < filtered property."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.config import FilterConfig
from circumsense.errors import ConfigError
from circumsense.filtering import StreamingFilter, signal_quality_index, slow_window_samples

FS = 100.0


def test_slow_window_is_odd_and_matches_cutoff() -> None:
    assert slow_window_samples(100.0, 5.0) == 21  # 100/5 = 20 -> odd 21
    assert slow_window_samples(1000.0, 5.0) == 201


def test_reference_cases() -> None:
    """A slow sine has SQI ≈ 1; white noise ≈ 1/L (the boxcar passes var/L of it: L = 21 -> ~0.05)."""
    t = np.arange(4000) / FS
    sine = np.sin(2 * np.pi * 0.3 * t)
    assert signal_quality_index(sine, FS) > 0.999
    white = np.random.default_rng(0).normal(0, 1, 4000)
    assert signal_quality_index(white, FS) == pytest.approx(1 / 21, abs=0.015)


def test_filtered_beats_raw_on_noisy_spiky_data() -> None:
    rng = np.random.default_rng(1)
    n = 3000
    t = np.arange(n) / FS
    x = np.round(500 + 10 * np.sin(2 * np.pi * 0.2 * t)[:, None] + rng.normal(0, 1.2, (n, 4)))
    hit = rng.random(x.shape) < 0.004
    x[hit] += rng.choice([-40.0, 40.0], hit.sum())
    raw = signal_quality_index(x, FS)
    for order in ("reject_first", "average_first"):
        filtered = signal_quality_index(StreamingFilter(4, FilterConfig(order=order)).process(x), FS)
        assert filtered.shape == (4,)
        assert (filtered > raw).all()


def test_nan_samples_are_skipped_and_short_input_is_nan() -> None:
    rng = np.random.default_rng(2)
    x = np.sin(2 * np.pi * 0.3 * np.arange(2000) / FS) + rng.normal(0, 0.1, 2000)
    gappy = x.copy()
    gappy[rng.random(2000) < 0.05] = np.nan
    assert signal_quality_index(gappy, FS) == pytest.approx(signal_quality_index(x, FS), abs=0.01)
    assert np.isnan(signal_quality_index(x[:30], FS))
    both = signal_quality_index(np.stack([x, np.full(2000, np.nan)], axis=1), FS)
    assert np.isfinite(both[0]) and np.isnan(both[1])


def test_bad_rates_raise() -> None:
    with pytest.raises(ConfigError, match="fs_hz"):
        signal_quality_index(np.zeros(100), 0.0)
    with pytest.raises(ConfigError, match="slow_hz"):
        signal_quality_index(np.zeros(100), 100.0, slow_hz=60.0)
