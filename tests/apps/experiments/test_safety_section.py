"""The false-safe audit counts what the user relies on: a unit reported SAFE while tissue is within
the warning distance. It must be able to see one (a ring configured for the calibration tissue
alone, facing dark tilted tissue, says SAFE too early), and see none with the shipped defaults."""

from __future__ import annotations

from dataclasses import replace

import pytest

from circumsense.apps.experiments import safety
from circumsense.config import TissueConfig, load_config

CONFIG = load_config()
#: A user who declares the tissue to be the calibration target exactly (no darker, no tilt).
NARROW = CONFIG.with_overrides(tissue=TissueConfig(reflectance_min_rel=1.0, reflectance_max_rel=1.0,
                                                   max_tilt_deg=0.0))
DARK_APPROACH = safety.Cell(gap_mm=1.0, albedo=0.2, tilt_deg=45.0, motion="approaching", speed_mm_s=20.0, seed=0)


def test_the_audit_sees_a_false_safe_where_the_tissue_is_darker_than_the_range_admits() -> None:
    row = safety.run_cell(NARROW, DARK_APPROACH)
    assert row["false_safe_frames"] > 0, row


def test_with_the_shipped_tissue_range_the_same_approach_has_no_false_safe() -> None:
    row = safety.run_cell(CONFIG, DARK_APPROACH)
    assert row["frames"] > 100 and row["false_safe_frames"] == 0, row


@pytest.mark.parametrize("motion", ["static", "retreating"])
def test_contact_on_the_darkest_tissue_is_never_safe(motion: str) -> None:
    cell = replace(DARK_APPROACH, gap_mm=0.1, motion=motion)
    row = safety.run_cell(CONFIG, cell)
    assert row["frames"] >= 100 and row["false_safe_frames"] == 0, row


def test_the_quick_grid_covers_contact_both_ends_of_the_tissue_range_and_both_tilts() -> None:
    grid = safety.cells(CONFIG, quick=True, seed=0)
    assert {0.0, 0.1, 0.2, 0.3, 0.5} <= {c.gap_mm for c in grid}
    assert {c.albedo for c in grid} == {0.2, 0.6} and {c.tilt_deg for c in grid} == {0.0, 45.0}
    assert {(c.motion, c.speed_mm_s) for c in grid} == set(safety.MOTIONS)


def test_an_approach_starts_after_the_rings_start_so_the_unit_it_meets_reports() -> None:
    """Started at the first frame, a 20 mm/s approach crossed the warning distance while every unit was
    still unknown (the 16-frame fingerprint check): the audit tested the start-up, not the approach."""
    cell = replace(DARK_APPROACH, speed_mm_s=20.0)
    crossing_s = safety.LEAD_S + (safety.FAR_MM - CONFIG.zones.warning_mm) / cell.speed_mm_s
    assert crossing_s > 2 * CONFIG.health.fingerprint_frames / CONFIG.rate_hz
    assert cell.standoff(safety.LEAD_S) == safety.FAR_MM and cell.standoff(crossing_s) == pytest.approx(2.0)


#: The darkest tissue driven into contact at 35 mm/s: 0.35 mm a frame at 100 Hz.
FAST = replace(DARK_APPROACH, gap_mm=0.1, speed_mm_s=35.0)


def test_an_approach_faster_than_the_zones_keep_up_with_is_seen_as_false_safe() -> None:
    """The near field's median of 5 needs three samples near the sensor's peak to see the reading rise
    to it and fall back; at 35 mm/s the tissue passes the peak between them, and its reading at contact,
    read as the far side's, says safe while the tissue touches the sensor."""
    rows = [safety.run_cell(CONFIG, FAST, unit=u) for u in range(CONFIG.n_units)]
    assert sum(r["safe_in_intrusion_frames"] for r in rows) > 0, rows


def test_max_approach_keeps_up_with_that_speed() -> None:
    """Entered 0.7 mm early (35 mm/s x the fast path's two frames of lag), and the peak taken as reached
    within three frames' travel of it."""
    config = CONFIG.with_overrides(zones=replace(CONFIG.zones, max_approach_mm_s=35.0))
    assert config.zones.lead_mm(config.filter.fast_window, config.rate_hz) == pytest.approx(0.7)
    rows = [safety.run_cell(config, FAST, unit=u) for u in range(CONFIG.n_units)]
    assert all(r["frames"] > 100 for r in rows)
    assert sum(r["false_safe_frames"] + r["under_severity_frames"] for r in rows) == 0, rows


def test_max_approach_zero_is_the_zone_rule_as_it_was() -> None:
    """The setting's two changes (the lead, the near field's skip level) are off at 0: the audit's figures
    hold; set, each unit enters its zones at a lower reading (farther) and counts its peak reached sooner."""
    from circumsense.mapping.zones import ZoneRule
    from circumsense.pipeline import Pipeline

    pipe = Pipeline(CONFIG, safety._calibration(CONFIG, 0))
    base = pipe.zone_rule
    fast = ZoneRule(CONFIG.with_overrides(zones=replace(CONFIG.zones, max_approach_mm_s=35.0)), pipe.curves)
    assert base.lead_mm == 0.0 and fast.lead_mm == pytest.approx(0.7)
    assert (fast.near_cross <= base.near_cross).all() and (fast.near_cross < base.near_cross).any()
    assert (fast._thr <= base._thr).all() and (fast._thr < base._thr).any()
