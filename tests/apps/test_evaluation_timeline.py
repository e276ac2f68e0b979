"""The evaluator's timeline (what the demo's timeseries.png draws) carries the gap interval the zones are
decided from, so a plot shows where the point estimate errs and the interval does not."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.apps.evaluation import Evaluator
from circumsense.kinematics import Robot
from circumsense.pipeline import Pipeline
from circumsense.sim import Motion, MovingPlate, SimSource, StraightTrajectory, World
from circumsense.viz.figures import plot_timeseries
from support import simring

CONFIG = simring.CONFIGS["default"]
SEED = 1


def test_the_timeline_holds_the_interval_and_it_holds_the_true_gap_on_dark_tissue(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Tissue of albedo 0.2 (the darkest of [tissue]) held at 2.2 mm: the point estimate, calibrated on the
    0.35 target, reads it farther; the interval in the timeline holds the true gap."""
    motion = Motion(Robot(CONFIG.segments), StraightTrajectory(tuple(s.length_mm for s in CONFIG.segments)))
    probe = SimSource(CONFIG, World(), motion, seed=SEED, mocap=None)
    _, _, p, o, _, _, _ = probe.true_state(0.0)
    unit, gap = 1, 2.2
    world = World((MovingPlate(p[unit], -o[unit], lambda t: max(gap, 6.0 - 5.0 * t), radius_mm=2.0, albedo=0.2),))
    sim = SimSource(CONFIG, world, motion, seed=SEED, mocap=None)
    pipe, ev = Pipeline(CONFIG, simring.calibration("default", SEED)), Evaluator(CONFIG)
    for frame, truth in sim.frames(1.6):
        ev.add(pipe.step(frame), frame, truth.gap_mm)
    held = [row for row in ev.timeline if row.t_s > 1.0 and row.true_gap_mm[unit] == pytest.approx(gap)]
    assert len(held) > 20
    point = np.array([row.gap_mm[unit] for row in held])
    lo = np.array([row.gap_min_mm[unit] for row in held])
    hi = np.array([row.gap_max_mm[unit] for row in held])
    assert np.min(point) > gap + 0.2  # the point estimate errs toward far on dark tissue ...
    assert np.all(lo <= gap) and np.all(gap <= hi)  # ... the interval holds the truth
    out = plot_timeseries(tmp_path / "t.png", CONFIG.unit_names(), list(ev.timeline), intrusion_mm=1.0,
                          warning_mm=2.0, max_distance_mm=5.0)
    assert out.stat().st_size > 0
