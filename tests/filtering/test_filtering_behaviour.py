"""Behaviour of the streaming filter that could be wrong: spikes, steps, missing data, state, drift."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.config import FilterConfig
from circumsense.errors import ConfigError, FrameError
from circumsense.filtering import StreamingFilter, filter_init, ma_init, ma_step

ORDERS = ["reject_first", "average_first"]


def noise(seed: int, n_samples: int, n_channels: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round(500 + rng.normal(0, 1.2, (n_samples, n_channels)))


@pytest.mark.parametrize(("order", "iqr_window", "amplitude"), [
    ("reject_first", 20, 50.0), ("reject_first", 20, -50.0), ("reject_first", 20, 20.0),
    ("reject_first", 20, 10.0), ("average_first", 48, 50.0), ("average_first", 48, -50.0),
])
def test_single_spike_moves_output_less_than_one_count(order: str, iqr_window: int,
                                                       amplitude: float) -> None:
    """A lone spike on ~1.2-count noise: the output differs from the spike-free run by < 1 count.

    Average-first needs an IQR window longer than 4 MA windows: the MA smears the spike over
    N = 10 samples, and once a quarter of the IQR window holds smeared values Q3 moves up and
    the rest of the smear is accepted (see the next test and docs/filtering.md). It cannot reject
    a 20-count spike at all: smeared to +2 counts, that is inside the fences of the averaged stream.
    """
    for seed in range(5):
        x = noise(seed, 300, 1)
        spiky = x.copy()
        spiky[150, 0] += amplitude
        cfg = FilterConfig(order=order, iqr_window=iqr_window)
        y_clean = StreamingFilter(1, cfg).process(x)
        f = StreamingFilter(1, cfg)
        y_spiky, rejected = f.process_with_mask(spiky)
        assert rejected[150:160].any()
        assert np.max(np.abs(y_spiky - y_clean)) < 1.0


def test_average_first_with_paper_windows_leaks_the_smeared_spike() -> None:
    """Average-first, MA 10 / IQR 20, noise-free: a +50 spike is rejected for 6 samples, then leaks.

    The smear (+5 counts for 10 samples) enters the IQR window even when rejected (it must, or a
    true step could never pass). Q3 sits at sorted position 14.25: with 5 smeared values in the
    window Q3 = 501.25, IQR floored to 2, fence 504.25 < 505 (rejected); with 6, Q3 = 505 and
    the last 4 smeared samples pass.
    """
    x = np.full((100, 1), 500.0)
    x[50, 0] += 50
    y, rejected = StreamingFilter(1, FilterConfig(order="average_first")).process_with_mask(x)
    assert rejected[50:56, 0].all() and not rejected[56:60, 0].any()
    np.testing.assert_allclose(y[50:56, 0], 500.0)
    np.testing.assert_allclose(y[56:60, 0], 505.0)


def test_step_reject_first_noise_free_derivation() -> None:
    """+100-count step on a constant 500 (MA 10, IQR 20, k 1.5, floor 2), reject-first.

    Sample j (1-based) after the onset is tested against the previous 20 samples, j − 1 of them
    at 600. Q3 is at sorted position 0.75·19 = 14.25: with j − 1 = 5 highs (positions 15–19),
    Q3 = 500 + 0.25·100 = 525, IQR 25, upper fence 562.5 -> 600 rejected (replaced by the median
    500); with j − 1 = 6, Q3 = 600, IQR = 100 -> accepted. So samples 1–6 are rejected and the
    moving average of the cleaned stream rises 10 counts a sample from sample 7: 50 % at
    sample 11, 90 % at 15, 100 % at 16.
    """
    x = np.full((60, 1), 500.0)
    x[30:] = 600.0
    y, rejected = StreamingFilter(1, FilterConfig(order="reject_first")).process_with_mask(x)
    assert rejected[30:36, 0].all() and not rejected[36:, 0].any() and not rejected[:30].any()
    after = y[30:, 0]
    np.testing.assert_allclose(after[:6], 500.0)
    np.testing.assert_allclose(after[6:16], 500 + 10 * np.arange(1, 11))
    assert np.argmax(after >= 550) + 1 == 11
    assert np.argmax(after >= 590) + 1 == 15


def test_step_average_first_noise_free_derivation() -> None:
    """Same step, average-first: the MA stream is 510, 520, … 600 at samples 1–10.

    Sample j is tested against the previous 20 averaged values, j − 1 of them raised by
    10, 20, … At j = 9 (highs 510–580 at sorted positions 12–19) Q3 = 530 + 0.25·10 = 532.5,
    Q1 = 500, upper fence 532.5 + 1.5·32.5 = 581.25 < 590: rejected, output held at 500. At
    j = 10 Q3 = 542.5, fence 606.25 >= 600: accepted. The output jumps 500 -> 600 at sample 10.
    """
    x = np.full((60, 1), 500.0)
    x[30:] = 600.0
    y, rejected = StreamingFilter(1, FilterConfig(order="average_first")).process_with_mask(x)
    after = y[30:, 0]
    assert rejected[30:39, 0].all() and not rejected[39:, 0].any()
    np.testing.assert_allclose(after[:9], 500.0)
    np.testing.assert_allclose(after[9:], 600.0)


@pytest.mark.parametrize("order", ORDERS)
def test_noisy_step_gets_through_within_documented_samples(order: str) -> None:
    """docs/filtering.md: 90 % of a +100 step within 17 samples (reject-first) / 12 (average-first)."""
    x = noise(3, 260, 64)
    x[200:] += 100
    y = StreamingFilter(64, FilterConfig(order=order)).process(x)
    base = y[180:200].mean(axis=0)
    first_90 = np.argmax(y[200:] >= base + 90, axis=0) + 1
    assert (y[200:] >= base + 90).any(axis=0).all()
    assert first_90.max() <= (17 if order == "reject_first" else 12)


@pytest.mark.parametrize("order", ORDERS)
def test_missing_sample_outputs_nan_and_keeps_history(order: str) -> None:
    """A channel with NaN gaps gives, at its valid samples, exactly the output of the gap-free series."""
    x = noise(4, 200, 2)
    x[50, 0] += 40
    gaps = np.zeros(200, dtype=bool)
    gaps[[3, 10, 11, 12, 60, 61, 150]] = True
    with_gaps = x.copy()
    with_gaps[gaps, 0] = np.nan
    cfg = FilterConfig(order=order)
    y = StreamingFilter(2, cfg).process(with_gaps)
    assert np.isnan(y[gaps, 0]).all() and np.isfinite(y[~gaps, 0]).all()
    compact = StreamingFilter(1, cfg).process(x[~gaps, :1])
    np.testing.assert_array_equal(y[~gaps, 0], compact[:, 0])
    np.testing.assert_array_equal(y[:, 1], StreamingFilter(1, cfg).process(x[:, 1:])[:, 0])


@pytest.mark.parametrize("order", ORDERS)
def test_reset_channels_restarts_only_those_channels(order: str) -> None:
    x = noise(5, 100, 3)
    x[60:, 1] += 200  # the unit came back at another level after a reconnect
    cfg = FilterConfig(order=order)
    f = StreamingFilter(3, cfg)
    y_before = f.process(x[:60])
    f.reset_channels(np.array([False, True, False]))
    y_after = f.process(x[60:])
    np.testing.assert_array_equal(y_after[:, 1], StreamingFilter(1, cfg).process(x[60:, 1:2])[:, 0])
    whole = StreamingFilter(3, cfg).process(x)
    np.testing.assert_array_equal(np.concatenate([y_before, y_after])[:, [0, 2]], whole[:, [0, 2]])
    f.reset()
    np.testing.assert_array_equal(f.process(x), whole)


def test_warm_up_outputs_average_of_what_is_there() -> None:
    """Before the windows fill: no rejection with < 4 samples, output = mean so far."""
    x = np.array([[500.0], [502.0], [900.0], [504.0]])
    y, rejected = StreamingFilter(1, FilterConfig(order="reject_first")).process_with_mask(x)
    np.testing.assert_allclose(y[:, 0], [500.0, 501.0, 634.0, 601.5])
    assert not rejected[:3].any()


def test_state_size_is_bounded_over_1e5_steps() -> None:
    f = StreamingFilter(4, FilterConfig())
    size0 = f.state.nbytes()
    rng = np.random.default_rng(6)
    x = np.round(500 + rng.normal(0, 1.2, (100_000, 4)))
    x[rng.random(x.shape) < 0.001] = np.nan
    for i in range(100_000):
        f.step(x[i])
    assert f.state.nbytes() == size0
    assert size0 < 64 * (10 + 20) * 4 * 8


def test_running_sum_does_not_drift() -> None:
    """A 1e12 burst then small values: an unrecomputed running sum would keep ~1e-4 of error.

    After the burst leaves the window, the output must equal the plain mean of the last N
    samples; and after 2e5 steps the running sum equals a fresh sum of the window.
    """
    n = 10
    state = ma_init(2, n)
    rng = np.random.default_rng(8)
    for _ in range(n):
        state, _, _ = ma_step(state, np.array([1e12, 3e11]))
    values = rng.normal(0, 1e-3, (200_000, 2)) + 0.1
    for i in range(200_000):
        state, y, _ = ma_step(state, values[i])
        if i == 3 * n:
            np.testing.assert_allclose(y, values[i - n + 1:i + 1].mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, values[-n:].mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.total, state.buffer.sum(axis=1), rtol=0, atol=1e-12)


def test_bad_config_and_shapes_raise_named_errors() -> None:
    with pytest.raises(ConfigError, match=r"filter\.order"):
        filter_init(4, FilterConfig(order="sideways"))
    with pytest.raises(ConfigError, match=r"filter\.iqr_window"):
        StreamingFilter(4, FilterConfig(iqr_window=3))
    with pytest.raises(ConfigError, match=r"filter\.ma_window"):
        StreamingFilter(4, FilterConfig(ma_window=0))
    with pytest.raises(ConfigError, match=r"filter\.iqr_k"):
        StreamingFilter(4, FilterConfig(iqr_k=0.0))
    f = StreamingFilter(4)
    with pytest.raises(FrameError, match=r"expected \(4,\)"):
        f.step(np.zeros(3))
    with pytest.raises(FrameError, match="chunk shape"):
        f.process(np.zeros((5, 3)))
