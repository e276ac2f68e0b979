"""sim:// scenes: a held or approaching plate, a tube, a stage; the options refused with one line each."""

from __future__ import annotations

import math
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

from circumsense.config import load_config
from circumsense.errors import ConfigError
from circumsense.io.serial_source import SerialSource
from circumsense.messages import RawFrame
from circumsense.sim.device import SimDevice, check_sim_url, parse_sim_url

CFG = load_config()


def _frames(url: str, n: int) -> list[tuple[object, object]]:
    """``n`` (frame, truth) pairs through SerialSource (the host's path)."""
    out = []
    with SerialSource(url, CFG) as src:
        while len(out) < n:
            frame = src.read(5.0)
            assert frame is not None, f"{url}: the port went silent"
            out.append((frame, src.truth(frame.seq)))
    return out


def _device_frames_raw(url: str, n: int) -> list[RawFrame]:
    """``n`` raw frames of the simulator behind the URL's device (its frames before the wire)."""
    dev = SimDevice(parse_sim_url(url))
    return [dev.sim.next_frame()[0] for _ in range(n)]


def _device_frames(url: str, n: int) -> list[object]:
    """The truths of ``n`` frames straight from the simulated device (no host in between)."""
    dev = SimDevice(parse_sim_url(url))
    truths = []
    for _ in range(n):
        assert dev.next_bytes()
        truths.append(dev.truth_for(dev.seq - 1))
    return truths


def test_a_plate_at_gap_g_on_unit_1_is_seen_by_unit_1_alone() -> None:
    got = _frames("sim://?scene=plate&unit=1&gap_mm=0.5&pace=fast", 20)
    for _frame, truth in got:
        np.testing.assert_allclose(truth.gap_mm[1], 0.5, atol=1e-9)
        assert np.all(np.isinf(truth.gap_mm[[0, 2, 3]]))
    # near the response's peak unit 1 reads far above the units that see nothing
    last = np.mean([f.readings_counts for f, _ in got], axis=0)
    assert last[1] > 3 * max(last[0], last[2], last[3])


def test_the_plate_approaches_from_f_at_v_then_holds() -> None:
    """from 3 mm at 2 mm/s to 0.5 mm: 3.0 at t = 0, 2.0 at 0.5 s, 0.5 from 1.25 s on (100 Hz)."""
    truths = _device_frames("sim://?scene=plate&unit=2&gap_mm=0.5&from_mm=3&speed_mm_s=2&pace=fast", 200)
    gap = np.array([t.gap_mm[2] for t in truths])
    t = np.arange(200) / 100.0
    np.testing.assert_allclose(gap, np.maximum(3.0 - 2.0 * t, 0.5), atol=1e-9)


def test_a_tilted_plate_keeps_its_gap_along_the_ray_and_its_albedo() -> None:
    truths = _device_frames("sim://?scene=plate&unit=0&gap_mm=1.2&tilt_deg=30&albedo=0.6&pace=fast", 3)
    for t in truths:
        assert t.gap_mm[0] == pytest.approx(1.2)
        assert t.cos_incidence[0] == pytest.approx(math.cos(math.radians(30)))
        assert t.albedo[0] == pytest.approx(0.6)


def test_a_brighter_plate_reads_higher_at_the_same_gap() -> None:
    def mean_reading(albedo: float) -> float:
        got = _frames(f"sim://?scene=plate&unit=3&gap_mm=1.5&albedo={albedo}&pace=fast&seed=4", 30)
        return float(np.mean([f.readings_counts[3] for f, _ in got]))

    dark, grey, white = mean_reading(0.1), mean_reading(0.35), mean_reading(0.9)
    assert dark < grey < white


def test_in_the_tube_every_unit_sees_half_the_bore_less_the_sleeve_radius() -> None:
    r = CFG.rings[0].sleeve_diameter_mm / 2
    for bore in (15.0, 11.0):
        for _frame, truth in _frames(f"sim://?scene=tube&bore_mm={bore}&pace=fast", 5):
            np.testing.assert_allclose(truth.gap_mm, bore / 2 - r, atol=1e-9)
            np.testing.assert_allclose(truth.cos_incidence, 1.0, atol=1e-12)


def test_the_tube_of_two_rings_of_different_sleeves(tmp_path: Path) -> None:
    """Each ring's units see the bore's radius less their own sleeve's."""
    text = (Path(__file__).parents[2] / "src/circumsense/data/default.toml").read_text()
    second = ('\n[[rings]]\nname = "ring1"\nsegment = 0\ndisk = 8\nn_units = 4\nsleeve_diameter_mm = 9.0\n'
              'unit_spacing_mm = 5.76\nchannels = [4, 5, 6, 7]\n')
    cfg_file = tmp_path / "two.toml"
    cfg_file.write_text(text + second)
    url = f"sim://?scene=tube&bore_mm=14&pace=fast&config={urllib.parse.quote(str(cfg_file))}"
    truth = _device_frames(url, 1)[0]
    np.testing.assert_allclose(truth.gap_mm, [1.5] * 4 + [2.5] * 4, atol=1e-9)


def test_the_stage_moves_where_it_is_told_and_reports_where_it_was() -> None:
    dev = SimDevice(parse_sim_url("sim://?scene=stage&pace=fast&speed_mm_s=5"))
    stage = dev.stage
    assert stage is not None
    for _ in range(5):
        dev.next_bytes()
    assert dev.truth_for(4).gap_mm.tolist() == [0.0] * 4  # the stage starts at contact
    arrive = stage.move_to(2.0)
    assert arrive == 5 + 40  # 2 mm at 5 mm/s: 0.4 s, 40 frames at 100 Hz
    while dev.seq <= arrive + 3:
        dev.next_bytes()
        seq = dev.seq - 1
        gap = dev.truth_for(seq).gap_mm
        np.testing.assert_allclose(gap, stage.position_mm(seq), atol=1e-9)
        assert stage.arrived(seq) == (seq >= arrive)
    np.testing.assert_allclose(gap, 2.0)
    mid = dev.seq + 10  # a move back: halfway after 0.1 s of 0.2 s
    stage.move_to(1.0)
    assert stage.position_mm(mid) == pytest.approx(1.5)


def test_the_stage_of_one_unit_leaves_the_others_blind() -> None:
    truth = _device_frames("sim://?scene=stage&unit=2&gap_mm=1.0&pace=fast", 1)[0]
    assert truth.gap_mm[2] == pytest.approx(1.0)
    assert np.all(np.isinf(truth.gap_mm[[0, 1, 3]]))


def test_the_default_scene_is_the_demo() -> None:
    """No scene: the demo's plates (the truth of sim:// unchanged by the scene grammar)."""
    a = _device_frames("sim://?seed=3&pace=fast", 400)
    b = _device_frames("sim://?seed=3&pace=fast&scene=demo", 400)
    ga = np.array([t.gap_mm for t in a])
    np.testing.assert_array_equal(ga, np.array([t.gap_mm for t in b]))
    assert np.isfinite(ga).any() and np.nanmin(ga) < 6.0  # a plate approaches within 4 s


@pytest.mark.parametrize(("url", "words"), [
    ("sim://?seed=-1", ["seed", "'-1'", "integer >= 0"]),
    ("sim://?seed=abc", ["seed", "'abc'", "integer >= 0"]),
    ("sim://?frames=-5", ["frames", "'-5'"]),
    ("sim://?bogus=1", ["bogus", "known"]),
    ("sim://?scene=cube", ["scene", "'cube'", "plate"]),
    ("sim://?scene=plate", ["scene=plate", "gap_mm"]),
    ("sim://?scene=plate&gap_mm=-1", ["gap_mm", "'-1'"]),
    ("sim://?scene=plate&gap_mm=1&unit=x", ["unit", "'x'"]),
    ("sim://?scene=plate&gap_mm=1&albedo=1.5", ["albedo", "'1.5'", "0 < A <= 1"]),
    ("sim://?scene=plate&gap_mm=1&tilt_deg=95", ["tilt_deg", "'95'"]),
    ("sim://?scene=plate&gap_mm=1&from_mm=3", ["from_mm", "speed_mm_s"]),
    ("sim://?scene=plate&gap_mm=1&bore_mm=15", ["bore_mm", "scene=tube", "not scene=plate"]),
    ("sim://?gap_mm=1", ["gap_mm", "not scene=demo"]),
    ("sim://?scene=tube", ["scene=tube", "bore_mm"]),
    ("sim://?scene=tube&bore_mm=15&tilt_deg=10", ["tilt_deg", "scene=plate"]),
    ("sim://?scene=stage&speed_mm_s=0", ["speed_mm_s", "'0'"]),
    ("sim://?seed=1&seed=2", ["seed", "twice"]),
    ("sim://?sensor_fault=dead_led:1", ["sensor_fault", "dead_led:1", "KIND:UNIT@T_START"]),
    ("sim://?sensor_fault=melted:1@2", ["melted", "dead_led"]),
    ("sim://?sensor_fault=dead_led:1@2:change=3", ["change=3", "none"]),
    ("sim://?sensor_fault=gain_drift:1@2:cause=magic", ["cause", "magic", "efficiency"]),
    ("sim://?sensor_fault=stuck_mid:0@1:level_counts=2000", ["level_counts", "2000"]),
    ("sim://?sensor_fault=intermittent:0@5-2", ["t_end_s", "t_start_s"]),
    ("sim://?flicker=0.3", ["flicker", "'0.3'", "V@HZ"]),
    ("sim://?flicker=0@1000", ["flicker", "0 < V <= 5"]),
    ("sim://?flicker=0.3@nan", ["flicker", "'0.3@nan'"]),
    ("sim://?flicker=0.3@1000@2-1", ["flicker", "T_END > T_START"]),
])
def test_every_bad_option_is_one_line_naming_it(url: str, words: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        parse_sim_url(url)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(url)
    for w in words:
        assert w in msg, msg


@pytest.mark.parametrize(("url", "words"), [
    ("sim://?scene=plate&unit=4&gap_mm=1", ["unit=4", "0..3"]),
    ("sim://?scene=tube&bore_mm=10", ["bore_mm=10", "11"]),
    ("sim://?sensor_fault=dead_led:7@1", ["unit 7", "0..3"]),
])
def test_what_the_configuration_contradicts_is_refused_before_and_at_open(url: str, words: list[str]) -> None:
    """check_sim_url refuses it at once; SerialSource raises it (a URL that can never open is not retried)."""
    parse_sim_url(url)  # alone, the URL is well formed
    for call in (lambda: check_sim_url(url, CFG), lambda: SerialSource(url, CFG, open_timeout_s=10.0)):
        with pytest.raises(ConfigError) as err:
            call()
        msg = str(err.value)
        assert msg.startswith(url) and "\n" not in msg
        for w in words:
            assert w in msg, msg


def test_a_flickering_lamp_through_the_url_moves_the_dark_and_probe_conversions_only_while_on() -> None:
    """``flicker=0.3@1000.2@1-2``: the same frames as without it before 1 s and after 2 s (the same seed and
    noise), and in between dark conversions swinging by tens of counts (0.3 V is ~61 counts peak to peak)."""
    plain = _device_frames_raw("sim://?seed=4&pace=fast&scene=tube&bore_mm=13", 300)
    lamp = _device_frames_raw("sim://?seed=4&pace=fast&scene=tube&bore_mm=13&flicker=0.3@1000.2@1-2", 300)
    t = np.array([f.t_s for f in plain])
    dark, dark0 = (np.array([f.dark_counts for f in fs]) for fs in (lamp, plain))
    off = (t < 0.99) | (t >= 2.01)
    np.testing.assert_array_equal(dark[off], dark0[off])
    on = (t >= 1.01) & (t < 1.99)
    assert np.ptp(dark[on] - dark0[on]) > 30


def test_the_url_options_are_the_documented_ones() -> None:
    """Every option the parser knows is in the module docstring and docs/simulator.md."""
    import circumsense.sim.device as device

    doc = (Path(__file__).parents[2] / "docs" / "simulator.md").read_text()
    for key in device._PORT_KEYS:
        assert f"{key}=" in (device.__doc__ or ""), key
        assert f"{key}=" in doc, key


def test_the_seed_draws_the_units_and_the_scene_does_not() -> None:
    """Gains differ by seed and not by scene, so one stage calibration of a seed (calibrate_sim,
    what ``run --port sim://`` uses) fits that seed's units in every scene."""
    from circumsense.sim.device import make_sim_source

    a = SimDevice(parse_sim_url("sim://?seed=1&scene=tube&bore_mm=13"))
    b = SimDevice(parse_sim_url("sim://?seed=2&scene=tube&bore_mm=13"))
    demo = SimDevice(parse_sim_url("sim://?seed=1"))
    assert not np.allclose(a.sim.electronics.gains.peak_v, b.sim.electronics.gains.peak_v)
    np.testing.assert_array_equal(a.sim.electronics.gains.peak_v, demo.sim.electronics.gains.peak_v)
    np.testing.assert_array_equal(a.sim.electronics.gains.peak_v, make_sim_source(CFG, 1).electronics.gains.peak_v)
    assert a.stage is None and a.scene.spec.kind == "tube"


@pytest.mark.parametrize("url", ["sim://?seed=-1", "sim://?seed=abc", "sim://?scene=plate&unit=9&gap_mm=1"])
def test_the_cli_refuses_a_bad_sim_url_with_one_line(url: str) -> None:
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "circumsense", "run", "--port", url, "--seconds", "1", "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"circumsense: error: {url}"), r.stderr
