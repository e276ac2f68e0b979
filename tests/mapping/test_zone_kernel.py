"""The zone rule compiled (circumsense.mapping.zone_kernel, with numba) against its numpy code, frame by frame."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from circumsense.calibration import calibration_from_dict
from circumsense.config import TissueConfig, ZoneConfig
from circumsense.mapping import zone_kernel
from circumsense.mapping.zones import ZoneRule
from circumsense.messages import RangeStatus
from support.maps import rule_config

pytest.importorskip("numba")

REF = Path(__file__).resolve().parents[1] / "reference" / "pipeline" / "stream_4.json"
STATE = ("_no_data_run", "_top", "_latched", "_far_known", "_held", "_release_run", "zone", "ambiguous")


def _curves(n_units: int):  # type: ignore[no-untyped-def]
    """The reference stream's fitted units, repeated, with every kind of near branch and a failed unit."""
    cal = calibration_from_dict(json.loads(REF.read_text())["calibration"])
    units = tuple(dataclasses.replace(cal.units[i % len(cal.units)], name=f"u{i}") for i in range(n_units))
    cv = dataclasses.replace(cal, units=units).curves()
    ok = np.ones(n_units, dtype=bool)
    ok[-1] = False
    return dataclasses.replace(cv, near_branch=np.array([[1, 2, 0][i % 3] for i in range(n_units)], dtype=np.int8),
                               ok=ok)


def _stream(rule: ZoneRule, n_units: int, n_frames: int, seed: int):  # type: ignore[no-untyped-def]
    """Inputs of ``decide``: readings wandering across every threshold of the rule (warning, intrusion, their
    exits, the near field's proof and peak levels), NaNs, every status, health failures, evidence lost,
    gaps in the data, with and without the near field's own median."""
    rng = np.random.default_rng(seed)
    levels = np.concatenate([rule._thr.reshape(4, -1), rule.near_proof[None], rule.near_cross[None]]) * rule.sign
    levels = np.where(np.isfinite(levels), levels, 500.0)
    lo, hi = np.nanmin(levels, axis=0) - 40.0, np.nanmax(levels, axis=0) + 40.0
    x = rng.uniform(lo, hi)
    for i in range(n_frames):
        x = np.clip(x + rng.normal(0.0, 0.04, n_units) * (hi - lo), lo, hi)
        if rng.random() < 0.05:  # a jump onto a level
            x = levels[rng.integers(0, levels.shape[0], n_units), np.arange(n_units)] + rng.normal(0, 0.5, n_units)
        filtered = np.where(rng.random(n_units) < 0.04, np.nan, x)
        fast = np.where(rng.random(n_units) < 0.06, np.nan, x + rng.normal(0.0, 3.0, n_units))
        near = None if i % 7 == 0 else fast + rng.normal(0.0, 1.0, n_units)
        status = rng.choice([1, 1, 1, 1, 2, 3], n_units).astype(np.int8)
        status[np.isnan(filtered)] = RangeStatus.INVALID
        status[rng.random(n_units) < 0.02] = RangeStatus.INVALID
        unhealthy = rng.random(n_units) < (0.3 if (i // 50) % 4 == 3 else 0.02)
        reasons = [f"stuck: unit {u}" if b else "" for u, b in enumerate(unhealthy.tolist())]
        evidence = None if i % 3 == 0 else ~unhealthy & (rng.random(n_units) > 0.05)
        yield filtered, fast, status, unhealthy, reasons, evidence, bool(rng.random() < 0.01), near


@pytest.mark.parametrize(("n_units", "release", "tissue"), [
    (4, 3, TissueConfig()), (7, 1, TissueConfig(max_tilt_deg=0.0)), (24, 5, TissueConfig(reflectance_min_rel=0.5))])
def test_compiled_rule_is_the_numpy_rule(monkeypatch: pytest.MonkeyPatch, n_units: int, release: int,
                                         tissue: TissueConfig) -> None:
    """Every output (zones, reasons, the near-branch flags) and every state array, bit for bit, after
    every frame of 3000, the two rules fed the same inputs."""
    config = dataclasses.replace(rule_config(ZoneConfig(release_samples=release), tissue, n_units=n_units),
                                 rate_hz=200.0)
    curves = _curves(n_units)
    kernel = zone_kernel.build()
    assert kernel is not None, "numba is installed but the zone rule did not compile"
    compiled, plain = ZoneRule(config, curves), ZoneRule(config, curves)
    seen = set()
    for i, (filtered, fast, status, unhealthy, reasons, evidence, gap, near) in enumerate(
            _stream(compiled, n_units, 3000, seed=n_units)):
        with monkeypatch.context() as m:
            m.setattr(zone_kernel, "KERNEL", kernel)
            z1, r1 = compiled.decide(filtered, fast, status, unhealthy, reasons, evidence, gap, near)
        with monkeypatch.context() as m:
            m.setattr(zone_kernel, "KERNEL", None)
            z2, r2 = plain.decide(filtered, fast, status, unhealthy, reasons, evidence, gap, near)
        assert z1.tobytes() == z2.tobytes() and r1 == r2, f"frame {i}"
        for name in STATE:
            a, b = getattr(compiled, name), getattr(plain, name)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f"frame {i}: {name}"
        seen.update(r.split(":")[0] for r in r1)
        seen.update(f"zone {z}" for z in z1.tolist())
    # the stream reached every zone and most reasons
    assert {"zone 0", "zone 1", "zone 2", "zone 3"} <= seen
    assert len(seen) >= 4 + 8, seen
