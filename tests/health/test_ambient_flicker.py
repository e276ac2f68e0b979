"""A flickering light lit - dark cannot cancel: the flicker check (docs/safety.md, "Flickering light").

Each unit's dark and lit conversions are ~0.36 ms apart; a lamp that changes within that time (a PWM-dimmed
LED light near 0.5, 1 or 2 kHz, in step with the 100 Hz frames or nearly) leaves its change in lit - dark.
Before the check, darkest tissue held at 1.9 mm before unit 0 read ``safe`` on up to 133 of its 400 scored
frames (0.3 V peak to peak; the simulator converts each unit in its own slot of the frame, as the firmware
does, and the probe 107 µs after the dark conversion). The check reads the light's change in the probe.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from circumsense.config import Config, load_config
from circumsense.health import HealthMonitor
from circumsense.messages import Zone
from circumsense.pipeline import Pipeline
from circumsense.sim.electronics import ElectronicsParams
from circumsense.sim.scenes import SceneSpec, build_scene
from circumsense.sim.source import SimSource

CONFIG = load_config()
#: darkest tissue the [tissue] section allows, held inside the warning distance before unit 0
SCENE = SceneSpec("plate", unit=0, gap_mm=1.9, from_mm=5.0, speed_mm_s=4.0, albedo=0.2)


def _with_limit(config: Config, limit: float) -> Config:
    return dataclasses.replace(config, health=dataclasses.replace(config.health, flicker_max_counts=limit))


def _run(config: Config, seed: int, electronics: ElectronicsParams, n_frames: int = 500, from_s: float = 1.0,
         scene: SceneSpec = SCENE) -> tuple[int, int, list[str]]:
    """(false-safe frames of unit 0, its unknown frames, its reasons) from ``from_s`` on."""
    built = build_scene(config, scene, seed)
    calibration = SimSource(config, built.world, built.motion, seed, mocap=None).stage_calibration(seed=seed)[1]
    built = build_scene(config, scene, seed)
    sim = SimSource(config, built.world, built.motion, seed, mocap=None, electronics=electronics)
    pipe = Pipeline(config, calibration)
    false_safe = unknown = 0
    reasons = []
    for _ in range(n_frames):
        frame, truth = sim.next_frame()
        update = pipe.step(frame)
        if update is None or frame.t_s < from_s:
            continue
        zone = update.zones[0]
        false_safe += int(zone == Zone.SAFE and truth.gap_mm[0] <= config.zones.warning_mm)
        unknown += int(zone == Zone.UNKNOWN)
        if zone == Zone.UNKNOWN:
            reasons.append(update.reasons[0])
    return false_safe, unknown, reasons


@pytest.mark.parametrize(("flicker_v", "flicker_hz", "seed"),
                         [(0.3, 1000.2, 1), (0.3, 2000.4, 4), (0.3, 500.3, 2), (0.3, 17302.0, 2)])
def test_a_flicker_near_the_frame_rate_s_multiples_never_reads_safe_and_says_why(
        caplog: pytest.LogCaptureFixture, flicker_v: float, flicker_hz: float, seed: int) -> None:
    """Without the check (its limit at full scale) the flicker reads safe on tissue inside the warning
    distance; with the shipped limit never: unknown, on most frames for the flicker (the dark-level check,
    which sees each unit's dark sample at its own phase, takes some of the others)."""
    caplog.set_level(logging.ERROR)
    electronics = ElectronicsParams(flicker_v=flicker_v, flicker_hz=flicker_hz)
    unchecked, _, _ = _run(_with_limit(CONFIG, 1023.0), seed, electronics)
    assert unchecked > 0, "the flicker no longer fools the ring without the check: choose a harder case"
    false_safe, unknown, reasons = _run(CONFIG, seed, electronics)
    assert false_safe == 0
    flickering = sum(r.startswith("ambient light flickering") for r in reasons)
    assert unknown == 400 and flickering >= 200, (flickering, reasons[-1])  # the rest: the dark-level check


@pytest.mark.parametrize(("flicker_hz", "seed"), [(1000.2, 1), (500.3, 2), (2000.4, 1)])
def test_a_lamp_flickering_from_power_on_never_reads_safe_from_the_first_frame(
        caplog: pytest.LogCaptureFixture, flicker_hz: float, seed: int) -> None:
    """The lamp is on before the probe's share is learned and the plate is inside the warning distance
    from the start (2 mm, approaching to 1.9): every frame scored, the start-up ones too. (Near 17 300 Hz,
    where every unit's dark sample sees the lamp at one phase, this case is not closed: docs/safety.md.)"""
    caplog.set_level(logging.ERROR)
    near = SceneSpec("plate", unit=0, gap_mm=1.9, from_mm=2.0, speed_mm_s=4.0, albedo=0.2)
    electronics = ElectronicsParams(flicker_v=0.3, flicker_hz=flicker_hz)
    unchecked, _, _ = _run(_with_limit(CONFIG, 1023.0), seed, electronics, n_frames=300, from_s=0.0, scene=near)
    assert unchecked > 0, "the lamp no longer fools the ring without the check: choose a harder case"
    false_safe, _, _ = _run(CONFIG, seed, electronics, n_frames=300, from_s=0.0, scene=near)
    assert false_safe == 0


def test_steady_light_even_or_not_and_no_light_flag_nothing(caplog: pytest.LogCaptureFixture) -> None:
    """No flicker (4 seeds x 500 frames), a steady lamp of 1 V and mains flicker of 0.1 V at 120 Hz (its change
    in 0.36 ms is ~3 counts): never unknown for a flicker."""
    caplog.set_level(logging.ERROR)
    for seed in (1, 2, 3, 4):
        for electronics in (ElectronicsParams(), ElectronicsParams(ambient_v=1.0),
                            ElectronicsParams(flicker_v=0.1, flicker_hz=120.0)):
            _, _, reasons = _run(CONFIG, seed, electronics)
            assert not [r for r in reasons if r.startswith("ambient")]


DARK = np.array([9.0, 12.0, 5.0, 14.0])
DIVIDER = np.array([0.024, 0.06, 0.035, 0.045])  # the 1.2 kOhm load against 50, 20, 34 and 27 kOhm pull-ups


def _session(darks: np.ndarray, moved: np.ndarray, config: Config = CONFIG) -> np.ndarray:
    """Unknown flags per frame, nothing in view, for dark conversions (frames, units) whose probes carry
    ``moved`` counts of the light's change on top of the pull-up's shift."""
    mon = HealthMonitor(config, _calibration().curves(), dark_reference_counts=DARK)
    rng = np.random.default_rng(9)
    out = []
    for k, dark in enumerate(darks):
        reading = np.full(4, 2.0)
        probe = np.minimum(np.round(dark + DIVIDER * (1023.0 - dark) + moved[k] + rng.normal(0.0, 1.0, 4)), 1023.0)
        out.append(mon.check(k / 100, k, reading, reading, np.isfinite(reading), probe, dark, np.full(4, 58.0)).copy())
    return np.array(out)


def _calibration():  # type: ignore[no-untyped-def]
    built = build_scene(CONFIG, SCENE, 1)
    return SimSource(CONFIG, built.world, built.motion, 1, mocap=None).stage_calibration(seed=1)[1]


def test_one_unit_moving_or_spiking_or_a_lamp_switched_on_is_no_flicker() -> None:
    """A lamp switched on (every dark level up 150 counts at once: the divider's shift follows it), one unit's
    probe spiking by 50 counts every third frame, and one unit's probe off by 30 counts throughout pass;
    two units off by 12 counts for 20 frames do not, within the ``ma_window`` frames they are averaged over."""
    rng = np.random.default_rng(3)
    base = DARK + np.round(rng.normal(0.0, 1.0, (80, 4)))
    none = np.zeros((80, 4))
    lamp = base + np.where(np.arange(80)[:, None] >= 30, 150.0, 0.0)
    assert not _session(lamp, none).any()
    spikes = none.copy()
    spikes[20:60:3, 2] = 50.0
    assert not _session(base, spikes).any()
    one = none.copy()
    one[:, 1] = 30.0
    assert not _session(base, one).any()
    two = none.copy()
    two[40:60, :2] = 12.0
    flags = _session(base, two).all(axis=1)
    assert not flags[:40].any() and flags[40 + CONFIG.filter.ma_window:60].all()


def test_two_unplugged_units_leave_the_rest_of_their_ring_healthy() -> None:
    """Units 0 and 1 unplugged from frame 20 (their probes lift to full scale: disconnected): the probe
    check explains their probes, so the two healthy units of the ring are not made unknown for a flicker."""
    rng = np.random.default_rng(6)
    darks = DARK + np.round(rng.normal(0.0, 1.0, (120, 4)))
    moved = np.zeros((120, 4))
    moved[20:, :2] = 1023.0
    flags = _session(darks, moved)
    assert flags[21:, :2].all() and not flags[:, 2:].any()


def test_a_noisy_unit_is_no_flicker() -> None:
    """Probe noise of 5 counts (σ) on every unit: its running mean keeps the ring healthy (each frame
    alone would be off by more than 6 counts on two units or more 24 % of the time)."""
    rng = np.random.default_rng(5)
    darks = DARK + np.round(rng.normal(0.0, 1.0, (300, 4)))
    assert not _session(darks, np.round(rng.normal(0.0, 5.0, (300, 4)))).any()


def test_the_ring_stays_unknown_for_the_hold_after_the_flicker() -> None:
    """Flickering frames 30-59 (two units off by 12 counts, of opposite signs): unknown by the time the
    running mean has taken it in, throughout, and ``flicker_hold_s`` (2 s) after; then healthy again."""
    hold = round(CONFIG.health.flicker_hold_s * 100)
    n = 60 + hold + 60
    rng = np.random.default_rng(4)
    darks = DARK + np.round(rng.normal(0.0, 1.0, (n, 4)))
    moved = np.zeros((n, 4))
    moved[30:60, 0], moved[30:60, 2] = 12.0, -12.0
    flags = _session(darks, moved).all(axis=1)
    assert not flags[:30].any() and flags[30 + CONFIG.filter.ma_window:60 + hold].all()
    assert not flags[60 + hold + 20:].any()
