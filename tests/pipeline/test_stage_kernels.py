"""The ranging compiled (circumsense.ranging_kernel) against its numpy code, and whole pipelines with every
compiled stage against the numpy code only: what must be identical is identical, the rest agrees to the
last bits (docs/performance.md, "What is exact")."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense import health_kernel, ranging_kernel
from circumsense.apps.bench import size_config, synthetic_calibration, synthetic_frames
from circumsense.calibration import Calibration, LogisticParams, calibrate_unit, reading_from_gap
from circumsense.calibration.power_law import PowerLawParams
from circumsense.calibration.power_law import reading_from_gap as power_reading
from circumsense.filtering import filter_kernel
from circumsense.kinematics import pose_kernel
from circumsense.mapping import zone_kernel
from circumsense.pipeline import Pipeline
from circumsense.ranging import Ranger
from support.trig import numpy_trig_is_libm

pytest.importorskip("numba")

EXACT = numpy_trig_is_libm()  # the poses, rays and obstacle points bit for bit too


def _mixed_curves():  # type: ignore[no-untyped-def]
    """Every curve family, rising and inverting, and a failed unit."""
    rng = np.random.default_rng(3)
    d = np.linspace(0.0, 6.0, 60)
    lg = reading_from_gap(d, LogisticParams(800.0, -2.5, 2.0, 30.0))
    d15 = np.linspace(0.0, 15.0, 60)
    pl = power_reading(d15, PowerLawParams(3.2e6, -3.0, 4.0, 900.0))
    units = []
    for sign, base in ((1.0, 0.0), (-1.0, 1023.0)):
        s = "r" if sign > 0 else "f"
        units.append(calibrate_unit(d, base + sign * (lg + rng.normal(0, 1, 60)), model="logistic4", name=f"lg{s}"))
        units.append(calibrate_unit(d15, 70000.0 * (sign < 0) + sign * (pl + rng.normal(0, 3, 60)), model="power_law",
                                    name=f"pl{s}"))
        units.append(calibrate_unit(d, base + sign * (lg + rng.normal(0, 1, 60)), model="monotone_spline",
                                    name=f"sp{s}"))
    units.append(calibrate_unit(np.linspace(0, 5, 20), np.full(20, 300.0), name="stuck"))
    return Calibration(units=tuple(units)).curves()


@pytest.mark.parametrize(("scale_min", "scale_max"), [(1.0, 1.0), (0.2 / 0.35, 0.6 / 0.35 ), (0.3, 1.0)])
def test_compiled_ranging_is_the_numpy_ranging(monkeypatch: pytest.MonkeyPatch, scale_min: float,
                                               scale_max: float) -> None:
    """Gaps, gap intervals and statuses, bit for bit, on readings across and beyond every unit's band (its
    edges exactly, NaN), unhealthy units, every family, both directions of the curve, a failed unit."""
    kernels = ranging_kernel.build()
    assert None not in kernels, "numba is installed but the ranging did not compile"
    cv = _mixed_curves()
    assert not cv.ok.all() and cv.rising.any() and not cv.rising[cv.ok].all()
    ranger = Ranger(cv, 5.0, scale_min, scale_max)
    rng = np.random.default_rng(7)
    lo, hi = np.nan_to_num(cv.v_low, nan=0.0), np.nan_to_num(cv.v_high, nan=1000.0)
    statuses = set()
    for i in range(3000):
        v = rng.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo))
        if i % 5 == 0:
            v = np.where(rng.random(v.shape) < 0.5, lo, hi)  # the band's edges exactly
        v[rng.random(v.shape) < 0.1] = np.nan
        unhealthy = rng.random(v.shape) < 0.1
        with monkeypatch.context() as m:
            m.setattr(ranging_kernel, "BAND_KERNEL", kernels[0])
            m.setattr(ranging_kernel, "GAP_KERNEL", kernels[1])
            r1, gmin1, gmax1 = ranger.range_interval(0.5, v, unhealthy)
        with monkeypatch.context() as m:
            m.setattr(ranging_kernel, "BAND_KERNEL", None)
            m.setattr(ranging_kernel, "GAP_KERNEL", None)
            r0, gmin0, gmax0 = ranger.range_interval(0.5, v, unhealthy)
        for a, b, what in ((r1.gap_mm, r0.gap_mm, "gap"), (r1.status, r0.status, "status"), (gmin1, gmin0, "gap_min"),
                           (gmax1, gmax0, "gap_max")):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f"frame {i}: {what}"
        statuses.update(r0.status.tolist())
    assert statuses == {0, 1, 2, 3}


def _all_kernels(pipe: Pipeline) -> dict[tuple[object, str], object]:
    kernels = {(zone_kernel, "KERNEL"): zone_kernel.build(),
               (health_kernel, "KERNEL"): health_kernel.build(pipe.health),
               (filter_kernel, "KERNEL"): filter_kernel.build()}
    for (mod, name), k in zip([(ranging_kernel, "BAND_KERNEL"), (ranging_kernel, "GAP_KERNEL")], ranging_kernel.build(),
                              strict=True):
        kernels[(mod, name)] = k
    for (mod, name), k in zip([(pose_kernel, "POSE_KERNEL"), (pose_kernel, "RAY_KERNEL")], pose_kernel.build(),
                              strict=True):
        kernels[(mod, name)] = k
    assert None not in kernels.values(), "numba is installed but a kernel did not compile"
    return kernels


@pytest.mark.parametrize("n_units", [4, 64])
def test_compiled_pipeline_is_the_numpy_pipeline(monkeypatch: pytest.MonkeyPatch, n_units: int) -> None:
    """The bench's streams (a robot bending every frame, units in every zone): every map update's zones,
    statuses, reasons, gaps, gap intervals and filtered readings bit for bit, compiled and not; the poses,
    sensor rays and obstacle points (the only outputs the poses reach) too where numpy's sin/cos are the C
    library's (``EXACT``), else to 1e-12 of the robot's reach."""
    config = size_config(n_units)
    calibration = synthetic_calibration(config)
    compiled, plain = Pipeline(config, calibration), Pipeline(config, calibration)
    kernels = _all_kernels(compiled)
    reach = sum(s.length_mm for s in config.segments) + 20.0
    for i, frame in enumerate(synthetic_frames(config, 600)):
        with monkeypatch.context() as m:
            for (mod, name), k in kernels.items():
                m.setattr(mod, name, k)
            a = compiled.step(frame)
        with monkeypatch.context() as m:
            for mod, name in kernels:
                m.setattr(mod, name, None)
            b = plain.step(frame)
        where = f"{n_units} units, frame {i}"
        assert a.reasons == b.reasons, where
        for name in ("zones", "status", "gap_mm", "gap_min_mm", "gap_max_mm", "filtered_counts"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f"{where}: {name}"
        for name, scale in (("T_world_disk", reach), ("p_world_sensor_mm", reach), ("o_world_sensor", 1.0),
                            ("p_world_obstacle_mm", reach)):
            x, y = getattr(a, name), getattr(b, name)
            if EXACT:
                assert x.tobytes() == y.tobytes(), f"{where}: {name}"
            assert np.array_equal(np.isnan(x), np.isnan(y)), f"{where}: {name}"
            assert np.nanmax(np.abs(x - y), initial=0.0) <= 1e-12 * scale, f"{where}: {name}"
