"""The preprocessing step compiled (circumsense.filtering.filter_kernel, with numba) against its numpy code."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.config import FilterConfig
from circumsense.filtering import StreamingFilter, filter_kernel

pytest.importorskip("numba")

AVERAGE = ("buffer", "head", "count", "total", "steps_since_recompute", "count_min")
REJECT = ("buffer", "head", "count", "all_full", "last")


def _stream(n: int, n_frames: int, seed: int, integer: bool):  # type: ignore[no-untyped-def]
    """Readings wandering and stepping, spikes of 20-200 counts, missing samples (some frames mostly
    missing), and now and then some channels reset (a recovered unit); integer counts or not (readings
    rescaled by an LED's drift)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(50.0, 900.0, n)
    for i in range(n_frames):
        x = x + rng.normal(0.0, 2.0, n)
        if rng.random() < 0.01:
            x = x + rng.choice([-150.0, 150.0], n) * (rng.random(n) < 0.3)
        v = x + rng.uniform(20.0, 200.0, n) * rng.choice([-1.0, 1.0], n) * (rng.random(n) < 0.05)
        v = np.round(v) if integer else v * (1.0 + 0.01 * np.sin(0.01 * i))
        v[rng.random(n) < (0.5 if i % 97 == 0 else 0.03)] = np.nan
        if i == 5:
            v[:] = np.inf  # a frame of nothing
        reset = rng.random(n) < 0.3 if i % 400 == 399 else None
        yield v, reset


@pytest.mark.parametrize("order", ["reject_first", "average_first"])
@pytest.mark.parametrize("integer", [True, False], ids=["integer", "non-integer"])
@pytest.mark.parametrize(("n", "ma", "iqr", "floor"), [(4, 10, 20, 2.0), (9, 1, 4, 0.0), (33, 7, 11, 0.5)])
def test_compiled_filter_is_the_numpy_filter(monkeypatch: pytest.MonkeyPatch, order: str, integer: bool, n: int,
                                            ma: int, iqr: int, floor: float) -> None:
    """Every output (filtered readings, rejections) and every state array and counter, bit for bit, after
    every frame of 3000, the two filters fed the same frames."""
    kernel = filter_kernel.build()
    assert kernel is not None, "numba is installed but the filter did not compile"
    cfg = FilterConfig(order=order, ma_window=ma, iqr_window=iqr, iqr_floor_counts=floor)
    compiled, plain = StreamingFilter(n, cfg), StreamingFilter(n, cfg)
    rejections = 0
    for i, (v, reset) in enumerate(_stream(n, 3000, seed=n + ma, integer=integer)):
        if reset is not None:
            compiled.reset_channels(reset)
            plain.reset_channels(reset)
        with monkeypatch.context() as m:
            m.setattr(filter_kernel, "KERNEL", kernel)
            y1 = compiled.step(v)
        with monkeypatch.context() as m:
            m.setattr(filter_kernel, "KERNEL", None)
            y0 = plain.step(v)
        where = f"frame {i}"
        assert y1.tobytes() == y0.tobytes(), where
        assert compiled.last_rejected.tobytes() == plain.last_rejected.tobytes(), where
        rejections += int(np.count_nonzero(plain.last_rejected))
        for stage, names in ((("average", AVERAGE)), ("reject", REJECT)):
            a, b = getattr(compiled.state, stage), getattr(plain.state, stage)
            for name in names:
                x, y = getattr(a, name), getattr(b, name)
                if isinstance(y, np.ndarray):
                    assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f"{where}: {stage}.{name}"
                else:
                    assert x == y, f"{where}: {stage}.{name}"
    assert rejections > 100  # the comparison covers the replacement path


def test_the_numpy_quartiles_are_numpy_percentile() -> None:
    """The fences' median and quartiles are np.percentile's, bit for bit, on readings that are not integers
    (the compiled step repeats the same arithmetic: the test above)."""
    from circumsense.filtering.tukey import lerp, quantile_positions

    rng = np.random.default_rng(0)
    lo, hi, t = quantile_positions(20)
    for c in range(1, 21):
        window = np.sort(rng.normal(400.0, 30.0, c) * 1.0137)
        got = lerp(window[lo[c]], window[hi[c]], t[c])
        want = np.percentile(window, [50, 25, 75])
        assert got.tobytes() == want.tobytes(), c
