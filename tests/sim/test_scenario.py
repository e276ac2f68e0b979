"""Demo scenario: every unit gets approaches with intrusions, repeating for any duration."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.config import load_config
from circumsense.sim.scenario import Approach, demo_scenario
from circumsense.sim.source import SimSource


def test_approach_profile_hand_values() -> None:
    """far 6, near 0.8, 2 mm/s, dwell 1 s from t = 1: travel 2.6 s; at t = 2 the gap is 4.0 mm;
    dwell 3.6-4.6 s; at 5.6 s 2.8 mm; gone from 7.2 s; 1.0 mm crossed at 3.5 s and 4.7 s."""
    a = Approach(unit=0, t_start_s=1.0, far_mm=6.0, near_mm=0.8, speed_mm_s=2.0, dwell_s=1.0)
    assert a.standoff_mm(0.5) == np.inf
    assert a.standoff_mm(2.0) == pytest.approx(4.0)
    assert a.standoff_mm(4.0) == pytest.approx(0.8)
    assert a.standoff_mm(5.6) == pytest.approx(2.8)
    assert a.standoff_mm(7.2) == np.inf
    assert a.crossing_times_s(1.0) == pytest.approx((3.5, 4.7))
    assert a.crossing_times_s(0.5) is None


def test_twenty_seconds_hold_several_intrusions_and_every_unit_is_approached() -> None:
    cfg = load_config()
    world, motion, schedule = demo_scenario(cfg, seed=0)
    assert {a.unit for a in schedule.approaches} == set(range(cfg.n_units))
    for a in schedule.approaches:
        assert 0.7 <= a.near_mm <= 0.9 and 1.0 <= a.speed_mm_s <= 3.0 and a.far_mm > 5.0
    events = schedule.events_until(20.0)
    assert len(events) >= 3
    assert sum(e.t_near_s < 20.0 for e in events) >= 2
    sim = SimSource(cfg, world, motion, seed=0, mocap=None)
    for e in events[:3]:
        assert sim.true_gaps(e.t_near_s)[e.approach.unit] == pytest.approx(e.approach.near_mm, abs=1e-9)
        # mid-dwell the plate tracks the unit; only the disk's slow rotation (δ < 1°) changes the
        # along-ray gap, by near (1 / cos δ - 1) < 1e-3 mm
        g = sim.true_gaps(e.t_near_s + 0.5 * e.approach.dwell_s)
        assert g[e.approach.unit] == pytest.approx(e.approach.near_mm, abs=1e-3)
        others = np.delete(g, e.approach.unit)
        assert np.all(np.isinf(others) | (others > 2.0))


def test_cycles_repeat_for_long_runs() -> None:
    """The bend has the cycle's period, so the truth an hour in equals the truth in cycle 0."""
    cfg = load_config()
    world, motion, schedule = demo_scenario(cfg, seed=1)
    sim = SimSource(cfg, world, motion, seed=0, mocap=None)
    a = schedule.approaches[2]
    k = int(3600 // schedule.period_s)
    t = a.t_near_s - 0.3
    np.testing.assert_allclose(sim.true_gaps(t + k * schedule.period_s), sim.true_gaps(t), atol=1e-6)
    assert len(schedule.events_until(3600.0)) >= 4 * k


def test_tilted_plates_keep_the_designed_gap_along_the_ray() -> None:
    """A plate through the point s along the ray is hit at s at any tilt; cos_incidence = cos(tilt)."""
    cfg = load_config()
    tilt = np.radians(30.0)
    world, motion, schedule = demo_scenario(cfg, seed=0, tilt_rad=float(tilt))
    sim = SimSource(cfg, world, motion, seed=0, mocap=None)
    a = schedule.approaches[1]
    gap, cos_inc = sim.true_state(a.t_near_s)[4:6]
    assert gap[a.unit] == pytest.approx(a.near_mm, abs=1e-6)
    assert cos_inc[a.unit] == pytest.approx(np.cos(tilt), abs=1e-6)
