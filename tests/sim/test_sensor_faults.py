"""Sensor faults inside the signal chain change the readings as their physics says, from T_START on.

Each test runs two simulators of the same seed side by side, one with the fault: their noise streams
are the same draws, so before the fault the readings are bit-identical, and after it each reading
differs from the healthy one by exactly the change of the noise-free output the fault's physics
predicts (to the ADC's rounding: 1 count).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from circumsense.calibration import Calibration
from circumsense.config import load_config
from circumsense.errors import ConfigError
from circumsense.io.serial_source import SerialSource
from circumsense.sim.electronics import ElectronicsParams, probe_volts, volts_from_response
from circumsense.sim.scenes import SceneSpec, build_scene
from circumsense.sim.sensor_faults import (
    SensorFault,
    format_sensor_fault,
    parse_sensor_fault,
    swapped_calibration,
)
from circumsense.sim.source import SimSource
from circumsense.sim.world import World

CFG = load_config()
RATE = CFG.rate_hz
PARAMS = ElectronicsParams(spike_rate=0.0)  # a spike clipped at 0 in one run only would break the pairing


def _pair(faults: list[SensorFault], *, bore_mm: float | None = 13.0, n: int = 300, seed: int = 5):  # type: ignore[no-untyped-def]
    """(healthy sim, faulty sim, healthy [(frame, truth)], faulty [(frame, truth)]) in a tube (gap
    bore/2 - 5.5 mm) or, with ``bore_mm`` None, with nothing in view."""
    if bore_mm is None:
        scene = build_scene(CFG, SceneSpec("tube", bore_mm=13.0), seed)
        world = World()
    else:
        scene = build_scene(CFG, SceneSpec("tube", bore_mm=bore_mm), seed)
        world = scene.world

    def make(f: list[SensorFault]) -> SimSource:
        return SimSource(CFG, world, scene.motion, seed, electronics=PARAMS, mocap=None, sensor_faults=f,
                         leds=False)  # v2 readings (LED on, dark included): the expectations below

    healthy, faulty = make([]), make(faults)
    return (healthy, faulty, [healthy.next_frame() for _ in range(n)], [faulty.next_frame() for _ in range(n)])


def _counts(sim: SimSource, relative: np.ndarray, t_s: float) -> np.ndarray:
    """Noise-free counts of every unit for these relative responses at ``t_s``."""
    return volts_from_response(relative, sim.electronics.gains, PARAMS, t_s) * PARAMS.counts_per_v


def _check_predicted(healthy: SimSource, ref, got, unit: int, t_start_s: float,  # type: ignore[no-untyped-def]
                     faulty_relative) -> None:
    """Before ``t_start_s`` identical; after, unit ``unit`` shifted by the predicted noise-free change
    (to 1 count) and every other unit identical."""
    ch = CFG.unit_channels
    n_after = 0
    for (f0, truth), (f1, _) in zip(ref, got, strict=True):
        r0 = healthy.response(truth.gap_mm, truth.cos_incidence, truth.albedo)
        if f0.t_s < t_start_s:
            np.testing.assert_array_equal(f1.readings_counts, f0.readings_counts, err_msg=f"t = {f0.t_s}")
            continue
        n_after += 1
        others = [c for i, c in enumerate(ch) if i != unit]
        np.testing.assert_array_equal(f1.readings_counts[others], f0.readings_counts[others])
        r1 = r0.copy()
        r1[unit] = faulty_relative(r0[unit], f0.t_s)
        predicted = (_counts(healthy, r1, f0.t_s) - _counts(healthy, r0, f0.t_s))[unit]
        change = f1.readings_counts[ch[unit]] - f0.readings_counts[ch[unit]]
        assert abs(change - predicted) <= 1.0, (f0.t_s, change, predicted)
    assert n_after > 50


def test_a_dead_led_leaves_the_dark_level_and_draws_no_current() -> None:
    fault = SensorFault("dead_led", unit=1, t_start_s=1.0)
    healthy, faulty, ref, got = _pair([fault])
    _check_predicted(healthy, ref, got, 1, 1.0, lambda r, t: 0.0)
    late = np.array([f.readings_counts[1] for f, _ in got[150:]])
    dark = faulty.electronics.gains.dark_v[1] * PARAMS.counts_per_v
    assert abs(late.mean() - dark) < 1.5  # nothing but the dark current
    drive = faulty.sensor_faults.led_drive
    assert drive(0.99)[1] == 1.0 and drive(1.0)[1] == 0.0 and drive(1.0)[0] == 1.0


def test_a_fouled_window_attenuates_the_scene_and_adds_its_own_backscatter() -> None:
    fault = SensorFault("fouled_window", unit=0, t_start_s=1.2, transmission=0.4, backscatter=0.2)
    healthy, _faulty, ref, got = _pair([fault])
    _check_predicted(healthy, ref, got, 0, 1.2, lambda r, t: 0.2 + 0.4 * r)


def test_a_fouled_window_reads_its_backscatter_with_nothing_in_view() -> None:
    """The film's own signal is constant and the electronics live: noise as a healthy unit's."""
    fault = SensorFault("fouled_window", unit=2, t_start_s=0.5, backscatter=0.25)
    healthy, faulty, ref, got = _pair([fault], bore_mm=None)
    _check_predicted(healthy, ref, got, 2, 0.5, lambda r, t: 0.25 + 0.5 * r)
    late = np.array([f.readings_counts[2] for f, _ in got[100:]])
    level = _counts(faulty, np.full(4, 0.25), 0.0)[2]
    assert abs(late.mean() - level) < 1.5
    healthy_std = np.std([f.readings_counts[2] for f, _ in ref[100:]])
    assert late.std() == pytest.approx(healthy_std, rel=0.3)


@pytest.mark.parametrize("cause", ["efficiency", "current"])
def test_gain_drift_ramps_the_optical_gain(cause: str) -> None:
    """Down 30 % over 1 s from 1 s, then held; a current sag shows in the LED drive, an efficiency loss does not."""
    fault = SensorFault("gain_drift", unit=2, t_start_s=1.0, change=-0.3, over_s=1.0, cause=cause)
    healthy, faulty, ref, got = _pair([fault])

    def gain(t: float) -> float:
        return 1.0 - 0.3 * min(max(t - 1.0, 0.0), 1.0)

    _check_predicted(healthy, ref, got, 2, 1.0, lambda r, t: gain(t) * r)
    inj = faulty.sensor_faults
    assert inj.emission(1.5)[2] == pytest.approx(0.85) and inj.emission(2.7)[2] == pytest.approx(0.7)
    assert inj.led_drive(2.7)[2] == pytest.approx(0.7 if cause == "current" else 1.0)


def test_a_stuck_phototransistor_reads_its_level_whatever_it_sees_with_live_electronics() -> None:
    fault = SensorFault("stuck_mid", unit=3, t_start_s=1.0, level_counts=600)
    healthy, faulty, ref, got = _pair([fault])
    _h2, _far, _ref2, got_far = _pair([fault], bore_mm=20.0)  # another scene, the same stuck reading
    ch = CFG.unit_channels[3]
    for (f0, truth), (f1, _), (f2, _) in zip(ref, got, got_far, strict=True):
        if f0.t_s < 1.0:
            assert f1.readings_counts[ch] == f0.readings_counts[ch]
            continue
        r0 = healthy.response(truth.gap_mm, truth.cos_incidence, truth.albedo)
        noise_free = _counts(healthy, r0, f0.t_s)[3]
        assert abs((f1.readings_counts[ch] - f0.readings_counts[ch]) - (600.0 - noise_free)) <= 1.0
        assert abs(f2.readings_counts[ch] - f1.readings_counts[ch]) <= 1.0
    late = np.array([f.readings_counts[ch] for f, _ in got[150:]])
    assert abs(late.mean() - 600.0) < 1.5 and late.std() > 0.5  # noisy, not frozen
    # the input answers the pull-up probe as a live current source into its load does
    v = 600.0 / PARAMS.counts_per_v
    v_lin = PARAMS.saturation_v * math.atanh(v / PARAMS.saturation_v)
    assert faulty.electronics.pullup_ohm is not None
    shift = (probe_volts(np.array([v_lin]), faulty.electronics.pullup_ohm[3:4], PARAMS)[0] - v) * PARAMS.counts_per_v
    measured = np.mean([f.probe_counts[ch] - f.readings_counts[ch] for f, _ in got[150:]])
    assert shift > 4 and abs(measured - shift) < 1.0


def test_an_intermittent_connector_alternates_good_and_floating_readings() -> None:
    fault = SensorFault("intermittent", unit=0, t_start_s=1.0, t_end_s=5.0, good_s=0.2, bad_s=0.05)
    _healthy, _faulty, ref, got = _pair([fault], n=600)
    ch = CFG.unit_channels[0]
    others = [c for c in range(CFG.n_channels) if c != ch]
    states = []
    for (f0, _), (f1, _) in zip(ref, got, strict=True):
        np.testing.assert_array_equal(f1.readings_counts[others], f0.readings_counts[others])
        same = f1.readings_counts[ch] == f0.readings_counts[ch] and f1.probe_counts[ch] == f0.probe_counts[ch]
        if not 1.0 <= f0.t_s < 5.0:
            assert same, f0.t_s
            continue
        if not same:  # open: the probe lifts the floating pin to full scale; the reading is the kept charge
            assert f1.probe_counts[ch] == 1023
            kept = 0.5 * (f1.probe_counts[(ch - 1) % CFG.n_channels] + 1023)
            assert abs(f1.readings_counts[ch] - kept) <= 10
        states.append(not same)
    assert states[0]  # the fault starts with a break
    share_open = np.mean(states)
    assert 0.05 < share_open < 0.5  # mean dwells 0.05 s open, 0.2 s closed: ~20 % open
    switches = int(np.sum(np.diff(np.asarray(states, dtype=int)) != 0))
    assert switches > 10  # alternating, not one long break


def test_faults_through_the_url_and_added_to_a_running_source() -> None:
    def unit1(url: str) -> dict[int, float]:
        """Unit 1's reading by frame seq (a slow reader may miss frames: compare by seq)."""
        with SerialSource(url, CFG) as src:
            out: dict[int, float] = {}
            while len(out) < 120:
                frame = src.read(5.0)
                assert frame is not None
                out[frame.seq] = float(frame.readings_counts[1])
        return out

    base = "sim://?scene=tube&bore_mm=13&pace=fast&seed=2"
    healthy, dead = unit1(base), unit1(base + "&sensor_fault=dead_led:1@0.6")
    both = sorted(set(healthy) & set(dead))
    before = [k for k in both if k < 60]
    after = [k for k in both if k >= 70]
    assert before and after
    assert [dead[k] for k in before] == [healthy[k] for k in before]
    assert np.mean([dead[k] for k in after]) < 20 < np.mean([healthy[k] for k in after])
    sim = SimSource(CFG, World(), build_scene(CFG, SceneSpec(), 0).motion, 0, mocap=None)
    sim.sensor_faults.add(SensorFault("stuck_mid", unit=0, t_start_s=0.0))
    frames = [sim.next_frame()[0] for _ in range(50)]
    lit = [f.readings_counts[0] + f.dark_counts[0] for f in frames]  # type: ignore[index]
    assert abs(np.mean(lit) - 512) < 3  # the stuck level, lit and dark alike: lit - dark reads nothing
    assert np.all([f.readings_counts[0] == 0 and f.dark_counts[0] == lit[0] for f in frames[:1]])
    with pytest.raises(ConfigError, match="unit 4"):
        sim.sensor_faults.add(SensorFault("dead_led", unit=4))


@pytest.mark.parametrize("item", [
    "dead_led:1@2", "fouled_window:0@1-5:transmission=0.4:backscatter=0.2",
    "gain_drift:2@0:change=-0.25:over_s=30:cause=current", "stuck_mid:3@4.5:level_counts=600",
    "intermittent:0@3-9:good_s=0.4:bad_s=0.02",
])
def test_the_url_form_round_trips(item: str) -> None:
    fault = parse_sensor_fault(item)
    assert format_sensor_fault(fault) == item
    assert parse_sensor_fault(format_sensor_fault(fault)) == fault


def test_sensor_fault_values_are_checked() -> None:
    for bad, word in [(dict(transmission=0.0), "transmission"), (dict(backscatter=-1.0), "backscatter"),
                      (dict(t_start_s=-1.0), "t_start_s"), (dict(t_start_s=2.0, t_end_s=2.0), "t_end_s"),
                      (dict(over_s=math.inf), "over_s")]:
        with pytest.raises(ConfigError, match=word):
            SensorFault("fouled_window", unit=0, **bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="kind"):
        SensorFault("melted", unit=0)


def test_swapped_calibration_exchanges_two_units_curves_and_keeps_the_names() -> None:
    sim = SimSource(CFG, World(), build_scene(CFG, SceneSpec(), 0).motion, 0, mocap=None)
    calib: Calibration = sim.stage_calibration()[1]
    swapped = swapped_calibration(calib, 0, "ring0/u2")
    assert swapped.names == calib.names
    assert swapped.units[0].params == calib.units[2].params
    assert swapped.units[2].params == calib.units[0].params
    assert swapped.units[1] == calib.units[1] and swapped.units[3] == calib.units[3]
    assert calib.units[0].params != calib.units[2].params  # the original is untouched
    with pytest.raises(ConfigError, match="twice"):
        swapped_calibration(calib, 1, 1)
    with pytest.raises(ConfigError, match="ring9"):
        swapped_calibration(calib, 0, "ring9/u0")


def test_an_led_stuck_on_lights_its_dark_conversion_and_every_other_units_current_conversion() -> None:
    """v3 (LED switching, one pin per LED, one shared sense resistor): unit 1's LED stays lit from 1 s.
    Its dark conversion then sees the scene as its lit one does, so lit - dark reads ~0 (nothing in
    view, with the tube wall 1 mm away); every other unit's current conversion carries its current too
    (roughly double); unit 1's own is unchanged."""
    scene = build_scene(CFG, SceneSpec("tube", bore_mm=13.0), 5)

    def make(f: list[SensorFault]) -> SimSource:
        return SimSource(CFG, scene.world, scene.motion, 5, electronics=PARAMS, mocap=None, sensor_faults=f)

    healthy, faulty = make([]), make([SensorFault("led_stuck_on", unit=1, t_start_s=1.0)])
    pairs = [(healthy.next_frame()[0], faulty.next_frame()[0]) for _ in range(200)]
    ch = CFG.unit_channels
    for f0, f1 in pairs:
        assert f0.led_counts is not None and f1.led_counts is not None
        assert f1.dark_counts is not None and f0.dark_counts is not None
        if f0.t_s < 1.0:
            np.testing.assert_array_equal(f1.led_counts, f0.led_counts)
            continue
        assert f0.readings_counts[ch[1]] > 50  # the wall is in view of the healthy unit ...
        assert abs(f1.readings_counts[ch[1]]) < 8  # ... and the stuck-on one reads nothing in view
        assert f1.dark_counts[ch[1]] > f0.dark_counts[ch[1]] + 50
        others = [c for i, c in enumerate(ch) if i != 1]
        assert np.all(f1.led_counts[others] > 1.6 * f0.led_counts[others])
        assert abs(f1.led_counts[ch[1]] - f0.led_counts[ch[1]]) <= 3
