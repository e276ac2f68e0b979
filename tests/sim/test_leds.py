"""LED switching in the simulator (wire protocol v3): lit, dark, probe and LED current, and the LED fault handles."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from circumsense.codec.wire import WireRoundTrip
from circumsense.config import load_config
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.sim.electronics import Electronics, ElectronicsParams, LedState, probe_volts
from circumsense.sim.lumens import Tube
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.source import SimFrameSource, SimSource
from circumsense.sim.world import World

QUIET = ElectronicsParams(white_var_counts2=0.0, drift_var_counts2=0.0, spike_rate=0.0, sense_white_var_counts2=0.0)
CFG = load_config()
#: every unit sees its wall at 1.0 mm (lumen radius 6.5 mm): a strong signal on all four (up to ~580 counts)
LUMEN = World((Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 6.5),))
#: walls at 2.5 mm: lit - dark 57..176 counts, low on the soft cap (slope 0.96..0.99), so light adds nearly linearly
FAR = World((Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 8.0),))


def _sim(params: ElectronicsParams = QUIET, world: World = LUMEN, seed: int = 0, **kw: object) -> SimSource:
    motion = Motion(Robot(CFG.segments), StraightTrajectory((60.0,)))
    kw.setdefault("leds", False)  # a v2 ring unless a test switches the LEDs
    return SimSource(CFG, world, motion, seed=seed, electronics=params, mocap=None, **kw)  # type: ignore[arg-type]


def _frames(sim: SimSource, n: int) -> dict[str, np.ndarray]:
    frames = [sim.next_frame()[0] for _ in range(n)]
    return {name: np.stack([getattr(f, name) for f in frames])
            for name in ("readings_counts", "dark_counts", "probe_counts", "led_counts")}


def _led_counts(vf_v: np.ndarray, p: ElectronicsParams = QUIET) -> np.ndarray:
    """The LED conversion of a healthy LED of forward voltage vf_v, counts, by Ohm's law (noise free)."""
    return np.rint((p.led_pin_v - vf_v) / (p.led_series_ohm + p.sense_ohm + p.led_pin_ohm) * p.sense_ohm
                   * 1024 / p.v_ref_v)


def test_frames_carry_lit_minus_dark_dark_probe_and_led() -> None:
    """Every v3 field present; readings = lit - dark with dark the unit's dark offset; each LED conversion
    is its own current by Ohm's law (its own forward voltage); the probe is the pull-up divider of the
    dark level (taken LED off)."""
    sim = _sim(leds=True)
    f = _frames(sim, 5)
    g, p = sim.electronics.gains, QUIET
    assert sim.electronics.leds is not None
    np.testing.assert_array_equal(f["dark_counts"][0], np.rint(g.dark_v * p.counts_per_v))
    np.testing.assert_array_equal(f["led_counts"][0], _led_counts(sim.electronics.leds.vf_v))
    expected_probe = np.rint(probe_volts(g.dark_v, sim.electronics.pullup_ohm, p) * p.counts_per_v)  # type: ignore[arg-type]
    np.testing.assert_array_equal(f["probe_counts"][0], expected_probe)
    assert np.all(f["readings_counts"] > 100)  # the wall at 1 mm, dark offset removed
    lit = f["readings_counts"] + f["dark_counts"]
    v2 = _sim().next_frame()[0].readings_counts  # the same seed without LED switching
    np.testing.assert_array_equal(lit[0], v2)


def test_healthy_led_currents_spread_with_the_forward_voltage() -> None:
    """Vf uniform in 1.2 ± 0.1 V through 1325 Ω into 100 Ω: 57.2 .. 60.3 counts (noise 0.5 count σ on
    top); 400 units cover that range and stay inside it, within the noise."""
    p = ElectronicsParams()
    e = Electronics(p, 400, 100.0, np.random.default_rng(0), probe_rng=np.random.default_rng(1),
                    led_rng=np.random.default_rng(2))
    led = e.sample_leds(np.zeros(400)).led
    lo, hi = _led_counts(np.array([1.3, 1.1]), p)
    assert (lo, hi) == (57.0, 60.0)
    assert led.min() >= lo - 2 and led.max() <= hi + 2
    assert np.ptp(led) >= 3


def test_a_dead_led_reads_no_current_and_lit_equals_dark_others_untouched() -> None:
    """Unit 1's LED open (drive 0): its LED conversion 0, its lit - dark 0 although its wall is at
    1 mm -- the reading of "nothing in view" -- while the other units' frames are bit for bit those
    of the healthy ring (the fault draws nothing from the noise streams)."""
    healthy = _frames(_sim(ElectronicsParams(), leds=True, seed=2), 20)
    sim = _sim(ElectronicsParams(), leds=True, seed=2)
    assert sim.electronics.leds is not None
    sim.electronics.leds.kill(1)
    dead = _frames(sim, 20)
    assert np.all(dead["led_counts"][:, 1] <= 1)
    assert np.all(np.abs(dead["readings_counts"][:, 1]) <= 8)  # two conversions' noise (and rare spikes)
    assert np.median(np.abs(dead["readings_counts"][:, 1])) <= 2
    assert np.all(healthy["readings_counts"][:, 1] > 100)
    for name, arr in dead.items():
        np.testing.assert_array_equal(np.delete(arr, 1, axis=1), np.delete(healthy[name], 1, axis=1), err_msg=name)
    np.testing.assert_array_equal(dead["dark_counts"][:, 1], healthy["dark_counts"][:, 1])


def test_a_dead_led_darkens_a_v2_reading_too() -> None:
    """The LED state holds in every mode: without LED switching a dead LED's reading is its dark level."""
    sim = _sim()
    assert sim.electronics.leds is not None
    sim.electronics.leds.kill(0)
    r = sim.next_frame()[0].readings_counts
    assert r[0] == np.rint(sim.electronics.gains.dark_v[0] * QUIET.counts_per_v) and np.all(r[1:] > 100)


def test_efficiency_dims_the_light_and_leaves_the_current() -> None:
    """A fouled window (efficiency 0.5) halves lit - dark (noise free, low on the soft cap: within 3 %
    and rounding) and leaves the LED current as it was: the current cannot see it. Half the drive halves
    both."""
    ref = _frames(_sim(world=FAR, leds=True), 1)
    sim = _sim(world=FAR, leds=True)
    assert sim.electronics.leds is not None
    sim.electronics.leds.set_efficiency(2, 0.5)
    sim.electronics.leds.set_drive(3, 0.5)
    f = _frames(sim, 1)
    np.testing.assert_array_equal(f["led_counts"][:, :3], ref["led_counts"][:, :3])
    assert abs(f["led_counts"][0, 3] - ref["led_counts"][0, 3] / 2) <= 1  # the drive halves the current
    for u in (2, 3):
        half = ref["readings_counts"][0, u] / 2
        assert abs(f["readings_counts"][0, u] - half) <= 0.03 * half + 1, u
    np.testing.assert_array_equal(f["readings_counts"][:, :2], ref["readings_counts"][:, :2])
    with pytest.raises(ConfigError, match="set_drive"):
        sim.electronics.leds.set_drive(0, -0.1)


def test_lit_minus_dark_cancels_a_steady_ambient() -> None:
    """1 V of steady ambient light lifts dark (and lit) by ~200 counts (204.8 less the soft cap's ~2 %);
    lit - dark moves only by the soft
    cap's compression (the lit voltage sits 1 V higher on the tanh: at most ~12 % of the signal here),
    toward less, where the v2 reading moves by ~200."""
    base = _frames(_sim(world=FAR, leds=True), 1)
    amb = _frames(_sim(replace(QUIET, ambient_v=1.0), world=FAR, leds=True), 1)
    assert np.all(np.abs(amb["dark_counts"] - base["dark_counts"] - 201.0) <= 4)
    shift = amb["readings_counts"] - base["readings_counts"]
    assert np.all(shift <= 1) and np.all(shift >= -0.12 * base["readings_counts"] - 1)
    v2 = [_sim(q, world=FAR).next_frame()[0].readings_counts for q in (replace(QUIET, ambient_v=1.0), QUIET)]
    assert np.all(v2[0] - v2[1] > 150)


def test_flicker_leaves_the_residue_of_the_dark_to_lit_delay() -> None:
    """120 Hz flicker of 0.5 V, sampled at 100 Hz: the v2 reading swings 92.6 counts peak to peak; lit - dark
    keeps only the change over the 364 µs between the dark and lit samples, F/2 (cos ωt_u - cos ω(t_u - Δ)),
    ~14 counts at most: the expected residue, sample by sample, within the two conversions' rounding. Each
    unit is converted in its own slot of the frame, 578 µs after the last (t_u), and its dark sample sees
    the flicker at its own phase: the host can see the light move between frames in the dark samples."""
    p = replace(QUIET, flicker_v=0.5, flicker_hz=120.0)
    f = _frames(_sim(p, world=World(), leds=True), 50)  # nothing in view: lit - dark is the residue alone
    offsets = p.lit_offset_s(4)
    assert offsets[1] == pytest.approx(578e-6) and offsets[3] == pytest.approx(3 * 578e-6)
    t = np.arange(50)[:, None] / CFG.rate_hz + offsets[None, :]
    w, d = 2 * np.pi * 120.0, p.dark_to_lit_s(4)[0]
    assert d == pytest.approx(364e-6)
    residue = 0.25 * (np.cos(w * t) - np.cos(w * (t - d))) * p.counts_per_v
    assert np.all(np.abs(f["readings_counts"] - residue) <= 1.5)
    assert np.abs(residue).max() == pytest.approx(14.0, abs=0.5)
    dark = 0.25 * (1.0 + np.cos(w * (t - d))) * p.counts_per_v  # the flicker's part of each dark sample
    assert np.all(np.abs(f["dark_counts"] - f["dark_counts"].min(axis=0) - (dark - dark.min(axis=0))) <= 2.5)
    v2 = np.array([r.readings_counts for r, _ in _sim(p, world=World()).frames(0.5)])
    assert np.ptp(v2[:, 0]) == pytest.approx(92.6, abs=1.5)


def test_one_led_at_a_time_has_no_crosstalk_a_shared_line_has_it_and_sums_the_currents() -> None:
    """Crosstalk 0.05: with each LED lit alone lit - dark is the unit's own light (the same as with no
    crosstalk); on a shared line every LED is on, so the end units read (1 + c) and the inner ones (1 + 2c)
    of it, and every unit's LED field holds the ring's total current: 4 LEDs through the common pin and
    100 Ω draw 8.9 mA (183 counts), not 4 × 2.87 mA. One dies: the field drops to 81 % in every unit
    (which one, it cannot say) and the other three, drawing 8 % more, shine 8 % brighter."""
    own = _frames(_sim(leds=True), 1)["readings_counts"][0]
    per_unit = _frames(_sim(replace(QUIET, crosstalk=0.05), leds=True), 1)
    np.testing.assert_array_equal(per_unit["readings_counts"][0], own)
    sim = _sim(replace(QUIET, crosstalk=0.05), leds=True, shared_led_line=True)
    shared = _frames(sim, 1)
    ratio = shared["readings_counts"][0] / own
    np.testing.assert_allclose(ratio, [1.05, 1.1, 1.1, 1.05], atol=0.02)
    leds = sim.electronics.leds
    assert leds is not None
    total = np.rint(leds.current_a(QUIET, shared=True).sum() * QUIET.sense_ohm * QUIET.counts_per_v)
    assert shared["led_counts"][0].tolist() == [total] * 4 and 175 <= total <= 190
    assert leds.current_a(QUIET, shared=True).sum() < 0.85 * leds.current_a(QUIET).sum()
    leds.kill(2)
    after = _frames(sim, 1)
    assert np.all(after["led_counts"][0] == after["led_counts"][0, 0])
    assert abs(after["led_counts"][0, 0] - 0.81 * total) <= 2  # one of four gone: which, the current cannot say
    brighter = after["readings_counts"][0, [0, 1, 3]] / shared["readings_counts"][0, [0, 1, 3]]
    assert np.all(np.abs(brighter - 1.079) <= 0.03) and abs(after["readings_counts"][0, 2]) <= 1


def test_the_wire_round_trip_of_a_v3_frame_is_lossless() -> None:
    """Simulated v3 frames through the firmware's bytes and back: the same four fields, every frame."""
    sim = _sim(ElectronicsParams(), leds=True, seed=5)
    src = SimFrameSource(_sim(ElectronicsParams(), leds=True, seed=5), frames=30, wire=True)
    for _ in range(30):
        want, got = sim.next_frame()[0], src.read()
        assert got is not None
        for name in ("readings_counts", "dark_counts", "probe_counts", "led_counts"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert isinstance(src.wire, WireRoundTrip) and src.wire.decoder.errors == 0


def test_stage_points_with_leds_are_the_stage_less_the_dark_level() -> None:
    """The calibration stage reads what the frames read: lit - dark, i.e. the v2 stage less each unit's
    dark offset, so a calibration fitted on it holds for the v3 frames."""
    a = _sim(ElectronicsParams(), seed=3).stage_points(seed=9)
    b = _sim(ElectronicsParams(), seed=3, leds=True).stage_points(seed=9)
    dark = _sim(ElectronicsParams(), seed=3).electronics.gains.dark_v * QUIET.counts_per_v
    np.testing.assert_allclose(b.readings_counts, a.readings_counts - dark)


def test_leds_need_the_probe_and_a_shared_line_needs_leds() -> None:
    with pytest.raises(ConfigError, match="needs probe=True"):
        _sim(leds=True, probe=False)
    with pytest.raises(ConfigError, match="needs leds=True"):
        _sim(shared_led_line=True, leds=False)
    with pytest.raises(ConfigError, match="led_rng"):
        Electronics(QUIET, 2, 100.0, np.random.default_rng(0), probe_rng=np.random.default_rng(1)).sample_leds(
            np.zeros(2))


def test_shared_line_light_factor_is_relative_to_a_healthy_ring() -> None:
    """Healthy ring on a shared line: light factor 1 for every unit; it needs the parameters."""
    leds = LedState.healthy(np.array([1.1, 1.2, 1.3]))
    np.testing.assert_allclose(leds.light_factor(QUIET, shared=True), 1.0)
    with pytest.raises(ConfigError, match="needs the ElectronicsParams"):
        leds.light_factor(shared=True)


def test_led_state_doc_example_and_short() -> None:
    """A shorted LED: current of Vf = 0 (drive ≈ 1.3), no light (efficiency 0)."""
    leds = LedState.healthy(np.array([1.2]))
    short = (QUIET.led_pin_v - 0.0) / (QUIET.led_pin_v - 1.2)
    leds.set_drive(0, short)
    leds.set_efficiency(0, 0.0)
    assert leds.light_factor().tolist() == [0.0]
    assert leds.current_a(QUIET)[0] == pytest.approx(5.0 / 1325.0)
