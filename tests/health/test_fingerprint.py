"""Each unit's LED current: the start-up identity check (a swapped or foreign unit) and the drift
rescale, on simulated rings calibrated on their own stage (circumsense.fingerprint)."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from circumsense.config import load_config
from circumsense.fingerprint import LedReference
from circumsense.messages import Zone
from circumsense.pipeline import Pipeline
from circumsense.sim import World
from circumsense.sim.sensor_faults import SensorFault, swapped_calibration
from support import simring

CONFIG = load_config()
H = CONFIG.health


def _updates(calibration, seconds: float = 0.5, seed: int = 0, config=CONFIG, faults=()):
    sim = simring.source("default", World(), seed)
    for f in faults:
        sim.sensor_faults.add(f)
    pipe = Pipeline(config, calibration)
    return pipe, [pipe.step(frame) for frame, _ in sim.frames(seconds)]


def test_the_stage_calibration_records_each_units_led_current() -> None:
    calib = simring.calibration("default", 0)
    sim = simring.source("default", World(), 0)
    seen = np.mean([sim.next_frame()[0].led_counts for _ in range(50)], axis=0)
    fp = np.array([u.fingerprint.led_current_counts for u in calib.units])
    np.testing.assert_allclose(fp, seen, atol=0.3)  # the stage session's mean, within its noise


def test_units_are_unknown_while_checked_then_healthy_ones_read_safe() -> None:
    _, ups = _updates(simring.calibration("default", 0))
    for u in ups[:H.fingerprint_frames - 1]:
        assert (u.zones == Zone.UNKNOWN).all() and all("fingerprint" in r for r in u.reasons)
    assert (ups[-1].zones == Zone.SAFE).all()


def test_a_swapped_pair_is_named_and_stays_unknown(caplog: pytest.LogCaptureFixture) -> None:
    """Seed 0's units 0 and 1 draw 59.4 and 60.1 counts: 1.2 % apart, beyond the 1 % tolerance."""
    swapped = swapped_calibration(simring.calibration("default", 0), 0, 1)
    with caplog.at_level(logging.WARNING, logger="circumsense.health"):
        _, ups = _updates(swapped)
    last = ups[-1]
    # the pair is named; the ring's other units match, but a file that fails anywhere may be another
    # ring's, whose units would match by chance: they are unknown too, and say why
    assert last.zones.tolist() == [Zone.UNKNOWN] * 4
    assert "ring0/u1" in last.reasons[0] and "swapped" in last.reasons[0]
    assert "ring0/u0" in last.reasons[1] and np.isnan(last.gap_mm).all()
    assert all("ring0/u0, ring0/u1 of this ring do not match" in r for r in last.reasons[2:])
    assert sum("not the unit calibrated as" in m for m in caplog.messages) == 2  # once each, not per frame


def test_another_rings_calibration_turns_the_whole_ring_unknown_where_one_unit_matches_by_chance() -> None:
    """Seed 0's calibration file on seed 4's simulated ring (another ring of the same build): unit 1's LED
    current is off, units 0, 2 and 3 match within the tolerance by chance. Trusting unit 0 made it read
    safe with the darkest tissue 1.9 mm in front of it; now every unit of the ring is unknown."""
    _, ups = _updates(simring.calibration("default", 0), seed=4)
    last = ups[-1]
    assert (last.zones == Zone.UNKNOWN).all()
    assert "not the unit calibrated as ring0/u1" in last.reasons[1]
    assert all("ring0/u1 of this ring does not match the calibration" in last.reasons[u] for u in (0, 2, 3))


def test_accepting_the_fingerprint_runs_the_units_as_they_are() -> None:
    swapped = swapped_calibration(simring.calibration("default", 0), 0, 1)
    accepted = CONFIG.with_overrides(health=replace(H, fingerprint_check=False))
    _, ups = _updates(swapped, config=accepted)
    assert (ups[1].zones == Zone.SAFE).all() and (ups[-1].zones == Zone.SAFE).all()  # none held for its fingerprint


def test_a_common_supply_change_is_not_a_foreign_unit() -> None:
    """Every LED current 5 % low (a supply at 4.75 V): the ring's common change cancels in the identity
    check, and the drift rescale takes the readings back by the same 5 %."""
    calib = simring.calibration("default", 0)
    low = calib.with_led_fingerprints([u.fingerprint.led_current_counts / 0.95 for u in calib.units])
    ref = LedReference(CONFIG, low)
    sim = simring.source("default", World(), 0)
    for _ in range(H.fingerprint_frames + 40):
        bad = ref.step(sim.next_frame()[0].led_counts)
    assert not bad.any()
    np.testing.assert_allclose(ref.scale, 1 / 0.95, rtol=0.01)


@pytest.mark.parametrize("change, rescaled", [(-0.2, True), (-0.38, False)])
def test_a_sagging_led_current_is_rescaled_within_the_limit_and_unknown_beyond(change: float, rescaled: bool) -> None:
    """The LED's current (and so its light) sags by 20 % over 0.3 s: the reading is rescaled by the
    current's ratio and the gap of a plate at 1.5 mm stays where it was; by 38 %, beyond
    health.drift_max_frac (35 %) though still above health.led_min_counts: unknown, "drifted"."""
    gaps = [1.5, None, None, None]
    world = simring.plates(CONFIG, gaps)
    calib = simring.calibration("default", 0)
    seconds = 1.6
    runs = {}
    for name, faults in (("clean", ()), ("sag", (SensorFault("gain_drift", 0, 0.8, change=change, over_s=0.3,
                                                             cause="current"),))):
        sim = simring.source("default", world, 0)
        for f in faults:
            sim.sensor_faults.add(f)
        pipe = Pipeline(CONFIG, calib)
        runs[name] = [pipe.step(frame) for frame, _ in sim.frames(seconds)]
    clean, sag = runs["clean"][-1], runs["sag"][-1]
    if rescaled:
        assert sag.zones[0] == clean.zones[0]
        assert abs(sag.gap_mm[0] - clean.gap_mm[0]) <= CONFIG.zones.hysteresis_mm
    else:
        assert sag.zones[0] == Zone.UNKNOWN and "drifted" in sag.reasons[0]


def test_frames_without_led_currents_skip_both_checks() -> None:
    """A v2 ring (no LED currents): nothing to check, no unit held at start for it."""
    sim = simring.source("default", World(), 0)
    ref = LedReference(CONFIG, simring.calibration("default", 0))
    frame = sim.next_frame()[0]
    assert not ref.step(None).any() and not ref.checking.any()
    assert ref.step(frame.led_counts).all()  # with them: checking


def test_a_calibration_without_fingerprints_is_run_unchecked_and_says_so_once(
        caplog: pytest.LogCaptureFixture) -> None:
    """A file from before LED currents were recorded: nothing to check identity against, so the units run
    (no false unknown), and the start says, once, that a foreign or swapped file would go unnoticed."""
    calib = simring.calibration("default", 0)
    bare = replace(calib, units=tuple(replace(u, fingerprint=replace(u.fingerprint, led_current_counts=None))
                                      for u in calib.units))
    with caplog.at_level(logging.WARNING, logger="circumsense.health"):
        _, ups = _updates(bare)
    assert (ups[-1].zones == Zone.SAFE).all()
    lines = [m for m in caplog.messages if "holds no LED fingerprint" in m]
    assert len(lines) == 1 and "ring0/u0, ring0/u1, ring0/u2, ring0/u3" in lines[0]


def test_a_mismatch_also_turns_unknown_a_ring_mate_that_has_no_fingerprint() -> None:
    """A file failing on one unit may be another ring's: a unit without a fingerprint of its own is no
    more trusted than one that matched by chance."""
    calib = simring.calibration("default", 0)
    units = list(calib.units)
    units[3] = replace(units[3], fingerprint=replace(units[3].fingerprint, led_current_counts=None))
    _, ups = _updates(replace(calib, units=tuple(units)), seed=4)
    last = ups[-1]
    assert (last.zones == Zone.UNKNOWN).all()
    assert "ring0/u3 has no fingerprint to check" in last.reasons[3]
