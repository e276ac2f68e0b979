"""The fast path's running median: equal to an offline median, spike-proof, NaN-transparent."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from circumsense.filtering.fast import median_init, median_reset_channels, median_step


def _offline(x: np.ndarray, m: int) -> np.ndarray:
    """Median of each channel's last m finite samples; NaN while fewer than m or where x is NaN."""
    out = np.full(x.shape, np.nan)
    for c in range(x.shape[1]):
        hist: list[float] = []
        for i, v in enumerate(x[:, c]):
            if not np.isfinite(v):
                continue
            hist.append(float(v))
            if len(hist) >= m:
                out[i, c] = float(np.median(hist[-m:]))
    return out


@given(st.lists(st.lists(st.one_of(st.integers(0, 1023).map(float), st.just(np.nan)), min_size=3, max_size=3),
                min_size=1, max_size=40), st.sampled_from([1, 3, 4, 5]))
def test_running_median_equals_the_offline_median(rows: list[list[float]], m: int) -> None:
    x = np.array(rows)
    s = median_init(3, m)
    got = np.array([median_step(s, row)[1] for row in x])
    np.testing.assert_array_equal(got, _offline(x, m))


def test_up_to_two_outliers_in_five_never_move_the_median_out_of_the_good_samples() -> None:
    """Median of 5: with k <= 2 outliers, 3 good samples remain, and the 3rd order statistic lies
    between the smallest and largest good sample whatever the outliers are."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        good = rng.normal(300.0, 1.0, 5)
        window = good.copy()
        bad = rng.choice(5, size=int(rng.integers(1, 3)), replace=False)
        window[bad] = rng.choice([-1.0, 1.0], bad.size) * 50.0 + 300.0
        s = median_init(1, 5)
        for v in window:
            y = median_step(s, np.array([v]))[1][0]
        keep = np.delete(good, bad)
        assert keep.min() <= y <= keep.max()


def test_step_passes_on_the_third_sample_at_the_new_level() -> None:
    """Window 5 = [a, a, a, a, a] then b, b, b: the median is b once 3 of the 5 samples are b."""
    s = median_init(1, 5)
    ys = [median_step(s, np.array([v]))[1][0] for v in [10.0] * 5 + [90.0] * 3]
    assert ys[5:] == [10.0, 10.0, 90.0]


def test_reset_forgets_a_channel() -> None:
    s = median_init(2, 3)
    for v in (1.0, 2.0, 3.0):
        median_step(s, np.array([v, v]))
    median_reset_channels(s, np.array([True, False]))
    y = median_step(s, np.array([7.0, 7.0]))[1]
    assert np.isnan(y[0]) and y[1] == 3.0
