"""The health checks compiled (circumsense.health_kernel, with numba) against their numpy code, frame by frame."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from circumsense import health_kernel
from circumsense.apps.bench import size_config, synthetic_calibration
from circumsense.health import HealthMonitor

pytest.importorskip("numba")

STATE = ("_prev_raw", "_prev_conversion", "_prev_reference", "_last_change", "_rail_run", "_rail_high",
         "_probe_hist", "_probe_frozen", "_probe_open", "_probe_bad", "_jump_active", "_jump_base", "_jump_t",
         "_jump_frames", "unit_unhealthy", "unhealthy")


def _frames(n_units: int, n_frames: int, seed: int, probe: bool, leds: bool):  # type: ignore[no-untyped-def]
    """Readings of every kind the checks look for: noise, repeats (frozen and stuck units), both rails,
    missing samples, a probe that lifts, stays silent or opens, jumps of whole rings up and down, lost
    frames, a sequence going back; LED currents and dark conversions (v3 frames) when ``leds``."""
    rng = np.random.default_rng(seed)
    level = rng.uniform(80.0, 400.0, n_units)
    dark_level = rng.uniform(5.0, 30.0, n_units)
    seq = 0
    for i in range(n_frames):
        raw = np.round(level + rng.normal(0.0, 1.2, n_units))
        if i % 97 < 30:  # a few units frozen for a while
            raw[:3] = np.round(level[:3])
        if 400 <= i < 460:
            raw[12] = 0.0
        if 500 <= i < 560:
            raw[13] = 1023.0
        if i % 53 == 0:  # a ring jumps together, up or down
            ring = rng.integers(0, n_units // 8)
            level[ring * 8:ring * 8 + 8] += rng.choice([-60.0, 60.0])
            level = np.clip(level, 40.0, 420.0)
        raw[rng.random(n_units) < 0.02] = np.nan
        shift = np.full(n_units, 24.0) + rng.normal(0.0, 1.0, n_units)
        if 600 <= i < 660:
            shift[14] = 600.0  # an open input
        if 700 <= i < 760:
            shift[15] = rng.uniform(-3, 3)  # a probe that goes unanswered
        dark = np.round(dark_level + rng.normal(0.0, 1.0, n_units)) if leds else None
        if dark is not None and 300 <= i < 360:
            dark[11] = 900.0
        p = (raw if dark is None else dark) + shift if probe else None  # with LED switching it follows dark
        if p is not None and 800 <= i < 805:
            p[5] = raw[5] = raw[5] if i == 800 else p[5]  # reading = probe = last reading (a frozen conversion)
        if p is not None and dark is not None and 900 <= i < 930:  # a flickering lamp: the light moves by the probe
            p = p + np.where(np.arange(n_units) % 2 == 0, 20.0, -20.0)  # in step with the frames: a bias
        led = rng.uniform(55.0, 62.0, n_units) if leds else None
        if led is not None and 200 <= i < 260:
            led[10] = 0.0
        seq += 1 if i not in (1500, 1700) else (5 if i == 1500 else -3)
        yield 0.01 * i, seq, raw, p, dark, led


@pytest.mark.parametrize(("probe", "leds"), [(True, False), (False, False), (True, True)])
def test_compiled_checks_are_the_numpy_checks(monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture,
                                              probe: bool, leds: bool) -> None:
    """Every output (unhealthy units, reasons) and every state array, bit for bit, after every frame of
    2000, the two monitors fed the same frames; the stream fails every kind of check at least once."""
    caplog.set_level(logging.ERROR)
    config = size_config(64)
    curves = synthetic_calibration(config).curves()
    compiled, plain = HealthMonitor(config, curves), HealthMonitor(config, curves)
    kernel = health_kernel.build(compiled)
    assert kernel is not None, "numba is installed but the health checks did not compile"
    n = config.n_units
    kinds = set()
    fast = np.full(n, np.nan)
    for i, (t, seq, raw, p, dark, led) in enumerate(_frames(n, 2000, seed=int(probe) + 2 * int(leds), probe=probe,
                                                             leds=leds)):
        reading = raw if dark is None else raw - dark
        valid = np.isfinite(reading)
        fast = np.where(valid, reading, fast)[:, None].repeat(2, axis=1)[:, 0]  # a strided column, as the median's
        with monkeypatch.context() as m:
            m.setattr(health_kernel, "KERNEL", kernel)
            b1 = compiled.check(t, seq, reading, fast, valid, p, dark, led)
        with monkeypatch.context() as m:
            m.setattr(health_kernel, "KERNEL", None)
            b2 = plain.check(t, seq, reading, fast, valid, p, dark, led)
        assert b1.tobytes() == b2.tobytes() and compiled.reasons() == plain.reasons(), f"frame {i}"
        for name in STATE:
            a, b = np.asarray(getattr(compiled, name)), np.asarray(getattr(plain, name))
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f"frame {i}: {name}"
        kinds.update(r.split(":")[0].split(" (")[0] for r in compiled.reasons() if r)
    want = {"no signal", "saturated", "stuck", "link", "implausible jump"} if not leds else \
        {"no signal", "stuck", "link", "LED or optics", "bright with the LED off",
         "ambient light flickering"}
    if probe:
        want.add("disconnected")
    assert want <= kinds, kinds
