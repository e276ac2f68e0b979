"""The dark level in the calibration file: the dark-level check starts from each unit's dark level on
the stage, so a phototransistor already stuck when the session starts is caught as well.

A detector stuck at a constant current reads the same with its LED lit and dark: lit - dark reads
"nothing in view" and the pull-up probe answers as a live input does. Referenced to its own first
frames (a calibration without dark levels), a detector stuck from power-on is its own reference and
reads ``safe`` with tissue at 1.5 mm; referenced to its calibrated dark level, it is ``unknown``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from circumsense.calibration import load_calibration, read_dark_fingerprints, write_points_csv
from circumsense.config import load_config
from circumsense.messages import Zone
from circumsense.pipeline import Pipeline
from circumsense.sim.scenes import SceneSpec, build_scene
from circumsense.sim.sensor_faults import SensorFault
from circumsense.sim.source import SimSource

CONFIG = load_config()
PLATE = SceneSpec("plate", unit=0, gap_mm=1.5, from_mm=5.0, speed_mm_s=4.0)  # calibration tissue, held at 1.5 mm


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)


def _zones_of_unit0(with_dark: bool, level_counts: float, seed: int = 1) -> list[int]:
    built = build_scene(CONFIG, PLATE, seed)
    calibration = SimSource(CONFIG, built.world, built.motion, seed, mocap=None).stage_calibration(seed=seed)[1]
    assert all(u.fingerprint.dark_counts is not None for u in calibration.units), "the stage records dark levels"
    if not with_dark:
        calibration = calibration.with_dark_fingerprints([None] * CONFIG.n_units)
    built = build_scene(CONFIG, PLATE, seed)
    stuck = SensorFault("stuck_mid", unit=0, t_start_s=0.0, level_counts=level_counts)
    sim = SimSource(CONFIG, built.world, built.motion, seed, mocap=None, sensor_faults=[stuck])
    pipe = Pipeline(CONFIG, calibration)
    zones = []
    for _ in range(300):
        frame, truth = sim.next_frame()
        update = pipe.step(frame)
        if update is not None and frame.t_s >= 1.5:  # the plate at 1.5 mm since ~0.9 s
            assert truth.gap_mm[0] == pytest.approx(1.5)
            zones.append(int(update.zones[0]))
    return zones


def test_a_detector_stuck_before_the_session_is_caught_against_its_calibrated_dark_level() -> None:
    zones = _zones_of_unit0(with_dark=True, level_counts=30.0)
    assert zones and all(z == Zone.UNKNOWN for z in zones)


def test_without_the_calibrated_dark_level_the_same_detector_reads_safe() -> None:
    """The documented miss this closes: its own first frames are its reference."""
    zones = _zones_of_unit0(with_dark=False, level_counts=30.0)
    assert zones.count(Zone.SAFE) > 0.9 * len(zones)


def test_a_healthy_ring_with_calibrated_dark_levels_reads_its_zones() -> None:
    built = build_scene(CONFIG, PLATE, 2)
    sim = SimSource(CONFIG, built.world, built.motion, 2, mocap=None)
    pipe = Pipeline(CONFIG, sim.stage_calibration(seed=2)[1])
    late = []
    for _ in range(300):
        frame, _ = sim.next_frame()
        update = pipe.step(frame)
        if update is not None and frame.t_s >= 1.5:
            late.append(update.zones.copy())
    z = np.array(late)
    assert (z[:, 0] == Zone.INTRUSION).all() and (z[:, 1:] == Zone.SAFE).all()


def test_the_dark_levels_go_through_the_points_file_and_the_calibration_file(tmp_path: Path) -> None:
    points = tmp_path / "points.csv"
    write_points_csv(points, [1.0, 2.0], [[100.0, 90.0], [50.0, 45.0]], ["a", "b"], led_current_counts=[58.0, 59.0],
                     dark_counts=[9.25, 12.5])
    assert read_dark_fingerprints(points, 2) == [9.25, 12.5]
    built = build_scene(CONFIG, PLATE, 3)
    calibration = SimSource(CONFIG, built.world, built.motion, 3, mocap=None).stage_calibration(seed=3)[1]
    calibration.save(tmp_path / "c.json")
    back = load_calibration(tmp_path / "c.json")
    assert [u.fingerprint.dark_counts for u in back.units] == [u.fingerprint.dark_counts for u in calibration.units]
