"""The pull-up probe check (circumsense.health): a frozen, grounded or stiff input is UNKNOWN at once,
a live one never, and frames without a probe fall back to counting identical readings."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from circumsense.calibration import Calibration, LogisticParams, fit_calibration, reading_from_gap
from circumsense.calibration.curves import Curves
from circumsense.health import HealthMonitor
from circumsense.kinematics import Robot
from circumsense.messages import MapUpdate, RawFrame, Zone
from circumsense.pipeline import Pipeline
from support.configs import mechanism_config

CONFIG = mechanism_config()
PARAMS = LogisticParams(v_max=900.0, k_per_mm=-2.2, d0_mm=1.6, epsilon=40.0)
Q = Robot(CONFIG.segments).straight_cable_lengths()
#: r / (1 + r) of the 1.2 kOhm load against the weakest pull-up the ATmega328P datasheet allows (50 kOhm)
WEAKEST_DIVIDER = 1.2 / 51.2


def _calibration() -> Calibration:
    d = np.linspace(0.6, 5.0, 60)
    v = np.stack([reading_from_gap(d, PARAMS)] * 4, axis=1) + np.random.default_rng(0).normal(0, 0.3, (60, 4))
    return fit_calibration(d, v, CONFIG.unit_names(), model="logistic4")


def _live(n: int, gap_mm: float = 3.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Readings of four live units at ``gap_mm`` and their probes (weakest pull-up), with ~1 count noise."""
    rng = np.random.default_rng(seed)
    clean = reading_from_gap(np.full(4, gap_mm), PARAMS)
    raw = np.round(clean + rng.normal(0, 1.07, (n, 4)))
    probe = np.round(clean + WEAKEST_DIVIDER * (1023.0 - clean) + rng.normal(0, 1.07, (n, 4)))
    return raw, probe


def _run(raw: np.ndarray, probe: np.ndarray | None) -> list[MapUpdate]:
    pipe = Pipeline(CONFIG, _calibration())
    return [pipe.step(RawFrame(t_s=k / 100, seq=k, readings_counts=raw[k], cable_lengths_mm=Q,
                               probe_counts=None if probe is None else probe[k]))
            for k in range(raw.shape[0])]


def test_a_frozen_unit_is_unknown_from_its_first_frozen_frame_and_recovers(caplog: pytest.LogCaptureFixture) -> None:
    raw, probe = _live(80)
    raw[30:50, 0] = probe[30:50, 0] = raw[29, 0]  # every conversion returns the last reading
    with caplog.at_level(logging.INFO, logger="circumsense.health"):
        updates = _run(raw, probe)
    z = np.array([u.zones for u in updates])
    assert (z[20:30] == Zone.SAFE).all()
    assert (z[30:50, 0] == Zone.UNKNOWN).all()  # not one SAFE frame during the fault
    assert (z[30:50, 1:] == Zone.SAFE).all()  # the others are untouched
    assert "frozen" in updates[30].reasons[0]
    assert (z[60:, 0] == Zone.SAFE).all()
    assert any("unit 0 recovered" in m for m in caplog.messages)


def test_a_unit_stuck_since_power_on_is_never_safe() -> None:
    """The repetition rule only watches units that once varied; the probe needs no history."""
    raw, probe = _live(60)
    raw[:, 2] = probe[:, 2] = 70.0
    z = np.array([u.zones for u in _run(raw, probe)])
    assert not (z[:, 2] == Zone.SAFE).any()
    assert (z[30:, [0, 1, 3]] == Zone.SAFE).all()


def test_a_stiff_input_with_adc_noise_is_unknown_from_its_third_frame_on() -> None:
    """Held by a stiff source (a short to a supply, or a mux fault reading a neighbour's node twice), the
    input ignores its pull-up, but each conversion still carries ~1 count of noise, so probe and reading
    differ by a few counts and rarely repeat. Unanswered (|probe - reading| <= 4) in 3 of the last 5
    frames flags it: from the 3rd faulted frame on it is never SAFE, over 200 frames."""
    raw, probe = _live(240)
    rng = np.random.default_rng(4)
    raw[30:, 1] = np.round(80.0 + rng.normal(0, 1.0, 210))
    probe[30:, 1] = np.round(80.0 + rng.normal(0, 1.0, 210))
    updates = _run(raw, probe)
    need = CONFIG.health.probe_frames
    assert all(u.zones[1] != Zone.SAFE for u in updates[30 + need - 1:])
    assert any("unanswered in" in u.reasons[1] for u in updates[30 + need - 1:])
    assert all(u.zones[0] == Zone.SAFE for u in updates[30:])


def test_a_grounded_input_is_unknown_at_once_but_a_spike_clipped_to_zero_is_not() -> None:
    raw, probe = _live(60, gap_mm=4.0)
    raw[30:, 0] = probe[30:, 0] = 0.0  # shorted to ground: the pull-up cannot lift it
    raw[35, 3] = 0.0  # one negative spike clipped at the rail; its probe still shows the pull-up
    updates = _run(raw, probe)
    assert all(u.zones[0] == Zone.UNKNOWN and u.reasons[0].startswith("no signal") for u in updates[30:])
    assert all(u.zones[3] == Zone.SAFE for u in updates[30:])


def test_full_scale_is_unknown_on_its_first_sample() -> None:
    raw, probe = _live(40)
    raw[30, 2] = probe[30, 2] = 1023.0
    updates = _run(raw, probe)
    assert updates[29].zones[2] == Zone.SAFE
    assert updates[30].zones[2] == Zone.UNKNOWN and "saturated" in updates[30].reasons[2]


def test_near_the_output_cap_the_probe_is_no_evidence() -> None:
    """Above health.probe_max_counts the pull-up's shift can shrink to a count: a quiet probe there
    proves nothing, so only the repetition rule (20 identical readings) can flag the unit."""
    cfg = CONFIG.health
    mon = HealthMonitor(CONFIG, _curves(_calibration()))
    rng = np.random.default_rng(3)
    flagged = []
    for k in range(cfg.stuck_samples + 5):
        raw = np.array([cfg.probe_max_counts + 100.0 + rng.integers(0, 3), 200.0 + k % 2, 201.0 - k % 2,
                        150.0 + k % 3])
        probe = raw + np.array([1.0, 20.0, 21.0, 23.0])  # unit 0: barely moved, as near the cap
        flagged.append(bool(mon.check(k / 100, k, raw, raw, np.isfinite(raw), probe)[0]))
    assert not any(flagged)


def test_frames_without_a_probe_fall_back_to_counting_identical_readings() -> None:
    raw, _ = _live(80)
    raw[30:, 0] = raw[29, 0]
    z = np.array([u.zones[0] for u in _run(raw, None)])
    n = CONFIG.health.stuck_samples
    first_unknown = 30 + int(np.argmax(z[30:] == Zone.UNKNOWN))
    assert first_unknown == 29 + n - 1  # frame 29 is the first of n identical readings


@pytest.mark.parametrize("gap_mm", [0.8, 1.8, 2.5, 4.0, 6.0])
def test_a_live_unit_is_never_flagged_even_with_the_weakest_pull_up(gap_mm: float) -> None:
    """Spike-free noise (~1 count), readings from near the probe's limit to dark, the datasheet's weakest
    pull-up: no unit may be flagged in 20 000 frames. (Spikes make the frozen rule fire ~2 times per
    unit-hour: benchmarks/bench_latency.py measures it.)"""
    mon = HealthMonitor(CONFIG, _curves(_calibration()))
    raw, probe = _live(20_000, gap_mm=gap_mm, seed=int(gap_mm * 10))
    keep = raw <= CONFIG.health.probe_max_counts
    assert keep.all() or gap_mm < 1.0  # inside the probe's range (0.8 mm: above it, the probe is no evidence)
    bad = 0
    for k in range(raw.shape[0]):
        bad += int(mon.check(k / 100, k, raw[k], raw[k], np.isfinite(raw[k]), probe[k]).sum())
    assert bad == 0


def test_a_nan_probe_is_no_evidence_and_no_crash() -> None:
    raw, probe = _live(40)
    probe[10:, 1] = np.nan
    z = np.array([u.zones for u in _run(raw, probe)])
    assert (z[20:] == Zone.SAFE).all()


def test_an_open_input_is_unknown_at_once_but_a_spike_on_a_strong_pull_up_is_not() -> None:
    """Unplugged, nothing holds the pin: the pull-up lifts it to full scale. A connected load lets the
    strongest pull-up (20 kOhm) lift it by ~6 % of the way, and a +50 count spike on top is still far
    below the open-input rule (a quarter of the way)."""
    raw, probe = _live(60, gap_mm=2.5)
    strongest = 1.2 / 21.2
    probe[:, 1] = np.round(raw[:, 1] + strongest * (1023.0 - raw[:, 1]))
    probe[25:60:5, 1] += 50.0  # spikes on the strongest unit's probe
    raw[30:, 0] = raw[29, 0] + np.arange(30) % 3  # a floating reading, low ...
    probe[30:, 0] = 1023.0
    raw[30:, 2] = 540.0 + np.arange(30) % 3  # ... or high, charge left by the conversions before
    probe[30:, 2] = 1023.0  # a connected output caps near 4.7 V: its probe never reaches full scale
    updates = _run(raw, probe)
    for unit in (0, 2):
        assert all(u.zones[unit] == Zone.UNKNOWN and "disconnected" in u.reasons[unit] for u in updates[30:])
    assert all(u.zones[1] == Zone.SAFE for u in updates[20:])


def test_a_probe_spike_that_cancels_the_shift_while_the_reading_repeats_is_a_short_unknown() -> None:
    """The one spike the probe cannot tell from a frozen conversion: it lands the probe exactly on the
    reading while the reading repeats. The unit is UNKNOWN for that frame and the exit dwell, then SAFE
    again; never WARNING or INTRUSION (docs/latency.md counts how often this happens)."""
    raw, probe = _live(60)
    raw[40, 1] = raw[39, 1]
    probe[40, 1] = raw[40, 1]  # a negative spike of exactly the shift
    z = np.array([u.zones[1] for u in _run(raw, probe)])
    assert z[40] == Zone.UNKNOWN
    assert (z[30:40] == Zone.SAFE).all() and (z[45:] == Zone.SAFE).all()
    assert set(z[40:45].tolist()) <= {Zone.UNKNOWN, Zone.SAFE}


def test_a_unit_that_can_read_safe_above_the_probes_range_is_named_at_start(caplog: pytest.LogCaptureFixture) -> None:
    """A high-gain unit reads more than health.probe_max_counts at the warning distance: its safe readings
    are beyond what the probe vouches for, and the monitor says so once, naming the unit."""
    d = np.linspace(0.6, 5.0, 60)
    strong = LogisticParams(v_max=2600.0, k_per_mm=-2.2, d0_mm=1.6, epsilon=40.0)  # reads ~850 at 2 mm
    v = np.stack([reading_from_gap(d, PARAMS)] * 3 + [np.minimum(reading_from_gap(d, strong), 1000.0)], axis=1)
    v = v + np.random.default_rng(0).normal(0, 0.3, v.shape)
    with caplog.at_level(logging.WARNING, logger="circumsense.health"):
        mon = HealthMonitor(CONFIG, _curves(fit_calibration(d, v, CONFIG.unit_names(),
                                                                          model="logistic4")))
    assert mon.probe_blind_units == [3]
    assert any("unit 3 can read safe above health.probe_max_counts" in m for m in caplog.messages)
    assert HealthMonitor(CONFIG, _curves(_calibration())).probe_blind_units == []


def _curves(calibration: Calibration) -> Curves:
    return calibration.curves()


def test_with_led_switching_a_probe_spike_onto_a_repeating_dark_level_is_not_a_frozen_conversion() -> None:
    """With LED switching the probe follows the dark conversion, whose level repeats often (~1 count of
    noise). A spike landing the probe on it is not a frozen conversion: that would return one value to
    every conversion, the lit one included. A real freeze (lit = dark = probe = the last lit) still is."""
    mon = HealthMonitor(CONFIG, _curves(_calibration()))
    n = CONFIG.n_units
    rng = np.random.default_rng(5)
    led = np.full(n, 58.0)
    flagged = []
    lit_prev = None
    for k in range(40):
        dark = np.full(n, 12.0)  # repeats every frame
        lit = 112.0 + rng.integers(-1, 2, n).astype(float)
        probe = dark + 35.0
        if k == 30:
            probe[0] = dark[0]  # a spike of exactly the shift
        if k == 35:
            assert lit_prev is not None
            lit[0] = dark[0] = probe[0] = lit_prev[0]  # frozen: every conversion returns the last lit one
        reading = lit - dark
        flagged.append(bool(mon.check(k / 100, k, reading, reading, np.isfinite(reading), probe, dark, led)[0]))
        lit_prev = lit
    assert not any(flagged[:35]), [k for k, f in enumerate(flagged) if f]
    assert flagged[35]


@pytest.mark.parametrize("high_units, all_flagged", [((0,), False), ((1, 2, 3), True), ((1, 2), True)])
def test_an_led_current_high_on_several_units_turns_every_unit_unknown(high_units: tuple[int, ...],
                                                                          all_flagged: bool) -> None:
    """Each LED-current conversion lights one LED through a shared sense resistor. One unit reading high
    is its own LED (shorted: ~30 % high): that unit alone. Several reading high carry an LED that does
    not switch off, which hides what its own unit sees -- and that unit's current reads normal: every
    unit is unknown, and the reason says an LED stays lit."""
    mon = HealthMonitor(CONFIG, _curves(_calibration()))
    n = CONFIG.n_units
    rng = np.random.default_rng(6)
    bad = np.zeros(n, dtype=bool)
    for k in range(10):
        dark = 12.0 + rng.integers(-1, 2, n).astype(float)
        lit = 112.0 + rng.integers(-1, 2, n).astype(float)
        probe = dark + 35.0
        led = np.full(n, 58.0) + rng.integers(-1, 2, n)
        if k >= 5:
            led[list(high_units)] = 116.0
        reading = lit - dark
        bad = mon.check(k / 100, k, reading, reading, np.isfinite(reading), probe, dark, led)
        if k < 5:
            assert not bad.any()
    expected = np.ones(n, dtype=bool) if all_flagged else np.isin(np.arange(n), high_units)
    np.testing.assert_array_equal(bad, expected)
    reasons = mon.reasons()
    assert all(("stays lit" in reasons[u]) == all_flagged for u in np.flatnonzero(expected))


def test_a_dark_level_that_moves_off_its_start_turns_the_unit_unknown_and_a_common_change_does_not() -> None:
    """v3 frames. After the first health.fingerprint_frames frames each unit's dark level is its reference.
    Every unit's dark rising by 40 counts together (a lamp) is the ring's common change: nothing. Unit 2's
    alone moving by 15 (a detector stuck at a constant current near dark, which reads lit = dark,
    'nothing in view') is flagged on its health.dark_shift_frames-th frame, with a reason saying so;
    a one-frame spike of 50 counts is not."""
    cfg = CONFIG.health
    mon = HealthMonitor(CONFIG, _curves(_calibration()))
    n = CONFIG.n_units
    rng = np.random.default_rng(7)
    base = np.array([9.0, 12.0, 5.0, 14.0])[:n]
    flagged = []
    for k in range(60):
        dark = base + rng.normal(0, 1.0, n)
        if 25 <= k:
            dark = dark + 40.0  # every unit: the ring's common change
        if k == 30:
            dark[1] += 50.0  # a spike, one frame
        if k >= 40:
            dark[2] += 15.0  # unit 2 alone
        lit = dark + 100.0 + rng.normal(0, 1.0, n)
        probe = dark + 35.0
        reading = lit - dark
        bad = mon.check(k / 100, k, reading, reading, np.isfinite(reading), probe, dark, np.full(n, 58.0))
        flagged.append(bad.copy())
    f = np.array(flagged)
    assert not f[:40].any(), np.argwhere(f[:40])
    first = 40 + cfg.dark_shift_frames - 1
    assert not f[40:first, 2].any() and f[first:, 2].all() and not f[40:, [0, 1, 3]].any()
    assert "dark level moved" in mon.reasons()[2]


def test_the_dark_levels_common_change_is_taken_out_ring_by_ring() -> None:
    """Three rings of 8 (a NaN reading among them): ring 0's units all brighten by 40 counts with the LED
    off (a lamp on that side), ring 2's unit 17 alone by 15: only unit 17 is flagged."""
    from circumsense.apps.bench import size_config, synthetic_calibration

    config = size_config(24)
    mon = HealthMonitor(config, synthetic_calibration(config).curves())
    n = config.n_units
    rng = np.random.default_rng(8)
    base = rng.uniform(4.0, 14.0, n)
    bad = np.zeros(n, dtype=bool)
    for k in range(40):
        dark = base + rng.normal(0, 1.0, n)
        if k >= 25:
            dark[:8] += 40.0
            dark[17] += 15.0
            dark[5] = np.nan  # one missing conversion in ring 0
        reading = np.full(n, 2.0)
        bad = mon.check(k / 100, k, reading, reading, np.isfinite(reading), dark + 35.0, dark, np.full(n, 58.0))
    np.testing.assert_array_equal(np.flatnonzero(bad), [17])


@pytest.mark.parametrize("blocker", ["missing", "bright"])
def test_one_unit_missing_or_bright_from_power_on_leaves_the_others_dark_level_checked(blocker: str) -> None:
    """Each unit's dark reference comes from its own frames: unit 3 without a dark conversion (NaN), or
    bright from power-on, must not switch the check off for the rest (review: it did, and a detector of
    unit 0 stuck later read safe)."""
    mon = HealthMonitor(CONFIG, _curves(_calibration()))
    n = CONFIG.n_units
    rng = np.random.default_rng(9)
    base = np.array([9.0, 12.0, 5.0, 14.0])[:n]
    bad = np.zeros(n, dtype=bool)
    for k in range(50):
        dark = base + rng.normal(0, 1.0, n)
        dark[3] = np.nan if blocker == "missing" else 400.0
        if k >= 40:
            dark[0] += 20.0  # unit 0's detector stuck near dark
        reading = np.full(n, 2.0) + rng.normal(0, 1.0, n)
        bad = mon.check(k / 100, k, reading, reading, np.isfinite(reading), dark + 35.0, dark, np.full(n, 58.0))
    assert bad[0] and "dark level moved" in mon.reasons()[0]
    assert not bad[1] and not bad[2]


def _dark_session(mon: HealthMonitor, darks: list[np.ndarray], seed: int = 11) -> np.ndarray:
    """Unhealthy flags of each frame, nothing in view, for the given dark conversions."""
    n = CONFIG.n_units
    rng = np.random.default_rng(seed)
    flagged = []
    for k, dark in enumerate(darks):
        reading = np.full(n, 2.0) + rng.normal(0, 1.0, n)
        bad = mon.check(k / 100, k, reading, reading, np.isfinite(reading), dark + 35.0, dark, np.full(n, 58.0))
        flagged.append(bad.copy())
    return np.array(flagged)


BASE_DARK = np.array([9.0, 12.0, 5.0, 14.0])


def test_light_on_the_ring_at_start_only_keeps_no_unit_unknown_with_calibrated_dark_levels() -> None:
    """The robot started on the bench under a lamp (30-200 counts, unevenly, in the first frames) and then
    inserted. Referenced to the dark levels of the calibration file, the units are unknown while the
    light is on them and recover when it goes (referenced to those first frames they stayed unknown to
    the end: the review's case, the price of a calibration without dark levels)."""
    n = CONFIG.n_units
    rng = np.random.default_rng(12)
    lamp = np.array([120.0, 60.0, 30.0, 200.0])[:n]
    darks = [BASE_DARK[:n] + (lamp if k < 16 else 0.0) + rng.normal(0, 1.0, n) for k in range(120)]
    f = _dark_session(HealthMonitor(CONFIG, _curves(_calibration()), dark_reference_counts=BASE_DARK[:n]), darks)
    assert f[:16].any() and not f[20:].any(), np.argwhere(f[20:])
    session = _dark_session(HealthMonitor(CONFIG, _curves(_calibration())), darks)
    assert session[60:].any(), "referenced to the lit first frames, a unit stays unknown"


def test_a_detector_stuck_below_the_reference_is_not_followed_when_the_light_goes() -> None:
    """A lamp lights every unit (+100 counts) from the start, so the session's references hold it; unit 0's
    detector sticks at 60 counts; then the lamp goes off. The stuck unit must stay unknown throughout
    (review: a reference that followed the dark level down followed it too and read safe)."""
    n = CONFIG.n_units
    rng = np.random.default_rng(13)
    darks = []
    for k in range(200):
        dark = BASE_DARK[:n] + (100.0 if k < 120 else 0.0) + rng.normal(0, 1.0, n)
        if k >= 60:
            dark[0] = 60.0 + rng.normal(0, 1.0)
        darks.append(dark)
    f = _dark_session(HealthMonitor(CONFIG, _curves(_calibration())), darks)
    assert f[62:, 0].all() and not f[20:60].any()


def test_a_missing_dark_conversion_every_other_frame_does_not_hide_a_stuck_detector() -> None:
    """A frame with no dark conversion holds the check's count of frames in a row (review: reset, it let a
    unit stuck at 100 counts with every 2nd dark conversion NaN read safe)."""
    n = CONFIG.n_units
    rng = np.random.default_rng(14)
    darks = []
    for k in range(120):
        dark = BASE_DARK[:n] + rng.normal(0, 1.0, n)
        if k >= 40:
            dark[0] = 100.0 + rng.normal(0, 1.0)
            if k % 2:
                dark[0] = np.nan
        darks.append(dark)
    f = _dark_session(HealthMonitor(CONFIG, _curves(_calibration())), darks)
    assert f[44:, 0].all() and not f[20:, 1:].any()
