"""One LED line for the ring (``make LED_SHARED=1``, ``sampling.led_line = "shared"``), end to end on the
simulator: the ring reads its zones, and an LED that dies on the line, or a line that stays lit, is not
read as "nothing in view".

Before ``led_line`` existed the host judged the line's one current (every LED's, ~182 counts at four
units) against one LED's window (35-75 counts): a healthy one-line ring was unknown on every frame.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from circumsense.calibration import Calibration
from circumsense.config import Config, load_config
from circumsense.messages import MapUpdate, Truth, Zone
from circumsense.pipeline import Pipeline
from circumsense.sim.scenes import SceneSpec, build_scene
from circumsense.sim.sensor_faults import SensorFault
from circumsense.sim.source import SimSource

SHARED = dataclasses.replace(load_config(), led_line="shared")
#: calibration tissue, approaching unit 0 from 5 mm and held at 1.5 mm (inside the warning distance)
PLATE = SceneSpec("plate", unit=0, gap_mm=1.5, from_mm=5.0, speed_mm_s=4.0)
T_FAULT_S = 1.5


def _session(config: Config, faults: tuple[SensorFault, ...] = (), seed: int = 1,
             calibration: Calibration | None = None, n_frames: int = 300
             ) -> list[tuple[float, MapUpdate, Truth]]:
    """Frames of the plate scene through the pipeline, on a ring wired as ``SHARED`` says (one line)."""
    built = build_scene(SHARED, PLATE, seed)
    if calibration is None:
        calibration = SimSource(SHARED, built.world, built.motion, seed, mocap=None).stage_calibration(seed=seed)[1]
    built = build_scene(SHARED, PLATE, seed)
    sim = SimSource(SHARED, built.world, built.motion, seed, mocap=None, sensor_faults=faults)
    assert sim.shared_led_line, "the simulator takes its LED wiring from sampling.led_line"
    pipe = Pipeline(config, calibration)
    out = []
    for _ in range(n_frames):
        frame, truth = sim.next_frame()
        update = pipe.step(frame)
        if update is not None:
            out.append((frame.t_s, update, truth))
    return out


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)


def test_a_one_line_ring_reads_its_zones_when_the_configuration_says_so() -> None:
    steps = _session(SHARED)
    late = [u for t, u, _ in steps if t >= 1.5]  # the plate has been at 1.5 mm since ~0.9 s
    assert late
    for u in late:
        assert u.zones[0] in (Zone.INTRUSION, Zone.WARNING), u.reasons[0]
        assert all(z == Zone.SAFE for z in u.zones[1:]), u.reasons


def test_a_one_line_ring_configured_per_unit_is_unknown_and_the_reason_names_the_key() -> None:
    steps = _session(dataclasses.replace(SHARED, led_line="per_unit"))
    late = [u for t, u, _ in steps if t >= 0.5]
    assert all((u.zones == Zone.UNKNOWN).all() for u in late)
    assert 'sampling.led_line = "shared"' in late[-1].reasons[0]


@pytest.mark.parametrize("fingerprints", [True, False], ids=["fingerprint", "no-fingerprint"])
@pytest.mark.parametrize("unit", [0, 2])
def test_an_led_dying_on_the_line_makes_every_unit_unknown_on_its_first_frame(unit: int, fingerprints: bool) -> None:
    """The line's current falls by about one LED's share (19 % at four); which LED, it cannot say. With no
    fingerprint the session's first frames are the reference."""
    built = build_scene(SHARED, PLATE, 1)
    calibration = SimSource(SHARED, built.world, built.motion, 1, mocap=None).stage_calibration(seed=1)[1]
    if not fingerprints:
        calibration = calibration.with_led_fingerprints([None] * SHARED.n_units)
    steps = _session(SHARED, (SensorFault("dead_led", unit=unit, t_start_s=T_FAULT_S),), calibration=calibration)
    before = [u for t, u, _ in steps if 1.0 <= t < T_FAULT_S]
    after = [u for t, u, _ in steps if t >= T_FAULT_S]
    assert not any((u.zones == Zone.UNKNOWN).any() for u in before)
    assert all((u.zones == Zone.UNKNOWN).all() for u in after)
    assert "the LED line's current" in after[0].reasons[unit]


def test_a_line_that_stays_lit_is_not_read_as_nothing_in_view() -> None:
    """Every LED lit through the dark conversion too: lit - dark reads ~0 whatever is there. The unit facing
    tissue sees its dark level rise with the tissue's light (the ring's other units do not): it is unknown.
    No unit says safe with the tissue within the warning distance."""
    faults = tuple(SensorFault("led_stuck_on", unit=u, t_start_s=T_FAULT_S) for u in range(SHARED.n_units))
    steps = _session(SHARED, faults)
    warning = SHARED.zones.warning_mm
    after = [(t, u, truth) for t, u, truth in steps if t >= T_FAULT_S]
    for _, u, truth in after:
        near = np.asarray(truth.gap_mm) <= warning
        assert not ((u.zones == Zone.SAFE) & near).any()
    assert all(u.zones[0] == Zone.UNKNOWN for t, u, _ in after if t >= T_FAULT_S + 0.03)
    assert "dark level moved" in after[-1][1].reasons[0]


def test_the_stage_records_the_lines_current_as_every_units_fingerprint() -> None:
    """The frames carry the line's one current in every unit's field; the fingerprint must be the same
    quantity, or the start check compares a sum with a share."""
    built = build_scene(SHARED, PLATE, 3)
    sim = SimSource(SHARED, built.world, built.motion, 3, mocap=None)
    fp = np.array([u.fingerprint.led_current_counts for u in sim.stage_calibration(seed=3)[1].units])
    led = np.mean([sim.next_frame()[0].led_counts for _ in range(50)], axis=0)
    assert np.all(led == led[0])
    np.testing.assert_allclose(fp, led, rtol=0.01)


#: An LED shorted at T_FAULT_S: it draws ~1.3x its current (forward voltage 0) and gives no light.
SHORTED = (SensorFault("gain_drift", unit=0, t_start_s=T_FAULT_S, change=0.3, over_s=0.01, cause="current"),
           SensorFault("gain_drift", unit=0, t_start_s=T_FAULT_S, change=-0.99, over_s=0.01, cause="efficiency"))
#: One LED's current halved (a joint's resistance rising): the line moves by ~9 % only.
SAGGED = (SensorFault("gain_drift", unit=0, t_start_s=T_FAULT_S, change=-0.5, over_s=0.05, cause="current"),)


def _no_false_safe_and_unknown_after(steps: list[tuple[float, MapUpdate, Truth]], unit: int, after_s: float) -> None:
    warning = SHARED.zones.warning_mm
    for t, u, truth in steps:
        assert not ((u.zones == Zone.SAFE) & (np.asarray(truth.gap_mm) <= warning)).any(), (t, u.reasons)
        if t >= after_s:
            assert u.zones[unit] == Zone.UNKNOWN, (t, u.reasons[unit])


@pytest.mark.parametrize("fault", [SHORTED, SAGGED], ids=["shorted", "halved"])
def test_a_shorted_or_weakened_led_on_the_line_is_no_false_safe(fault: tuple[SensorFault, ...]) -> None:
    """Review: the line's current moved by +5 % (shorted) or -9 % (halved), inside half an LED's share,
    and the drift rescale by the line then left the faulty unit reading far: 326 and 320 false-safe
    frames. The line's running mean is judged against led_line_tolerance_frac (3 %), and a line is not
    rescaled."""
    steps = _session(SHARED, fault)
    _no_false_safe_and_unknown_after(steps, 0, T_FAULT_S + 0.15)
    assert "the LED line's current" in steps[-1][1].reasons[0]


def test_a_shorted_led_with_one_pin_per_led_is_no_false_safe() -> None:
    """Per-unit wiring: ~1.3x a current of <= 57 counts stays under led_max_counts (75), and read safe
    (review, pre-existing). A current risen past led_rise_max_frac (15 %) is unknown."""
    per_unit = dataclasses.replace(SHARED, led_line="per_unit")
    built = build_scene(per_unit, PLATE, 2)
    calibration = SimSource(per_unit, built.world, built.motion, 2, mocap=None).stage_calibration(seed=2)[1]
    built = build_scene(per_unit, PLATE, 2)
    sim = SimSource(per_unit, built.world, built.motion, 2, mocap=None, sensor_faults=SHORTED)
    pipe = Pipeline(per_unit, calibration)
    steps = []
    for _ in range(300):
        frame, truth = sim.next_frame()
        update = pipe.step(frame)
        if update is not None:
            steps.append((frame.t_s, update, truth))
    _no_false_safe_and_unknown_after(steps, 0, T_FAULT_S + 0.15)
    assert "shorted LED" in steps[-1][1].reasons[0]


def test_a_unit_without_an_led_reading_does_not_blind_the_line_check() -> None:
    """Review: np.median of the fields with one NaN is NaN, and NaN compares False: a dead LED passed."""
    built = build_scene(SHARED, PLATE, 1)
    calibration = SimSource(SHARED, built.world, built.motion, 1, mocap=None).stage_calibration(seed=1)[1]
    built = build_scene(SHARED, PLATE, 1)
    sim = SimSource(SHARED, built.world, built.motion, 1, mocap=None,
                    sensor_faults=[SensorFault("dead_led", unit=0, t_start_s=T_FAULT_S)])
    pipe = Pipeline(SHARED, calibration)
    after = []
    for _ in range(300):
        frame, _ = sim.next_frame()
        assert frame.led_counts is not None
        frame.led_counts[3] = np.nan
        update = pipe.step(frame)
        if update is not None and frame.t_s >= T_FAULT_S:
            after.append(update)
    assert after and all((u.zones == Zone.UNKNOWN).all() for u in after)
