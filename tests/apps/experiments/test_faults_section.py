"""The faults section's figures, each against the bound its detection rule documents (docs/latency.md).

Every fault from 1.0 s to 2.0 s, in an empty scene (a healthy unit reads SAFE, so an unnoticed fault
reads SAFE too) and with calibration tissue held at 1.5 mm in front of unit 0 (inside the warning
distance: a fault that makes the unit read farther shows as a false safe); the host polls every 5 ms.

- no false safe anywhere, and never SAFE on corrupt data after the 50 ms deadline;
- time to unknown: a fault of the input or the optics that the frame itself shows (dead, stuck,
  saturated, disconnected, a dead LED, a stuck detector, an open connector) on its first faulted
  frame (0 ms); corrupt frames at the next poll after the CRC errors are reported; a stalled link
  once the last frame is older than ``zones.stale_s``; a swapped calibration from the start (the
  start-up fingerprint check);
- what cannot be seen in one frame is bounded instead: a film on the window reads as tissue
  (warning or intrusion, at most one frame safe with nothing in view), an emitter losing efficiency
  dims like darker tissue (its clearance, the gap interval's near end, never passes the true gap;
  only the point estimate errs far), a sagging LED current is rescaled (no gap error beyond the
  hysteresis), an ambient flash is cancelled by lit - dark;
- beyond the defaults (``faults_beyond``): a film absorbing more, or a deeper drift, breaks the
  interval, and the sweep shows where -- monotone in the film's transmission;
- the reason names the fault;
- recovery in the empty scene: every unit as in the fault-free run again, no sooner than the exit
  dwell less one frame (the first good frame counts) and no later than the windows the recovery
  must refill plus that dwell.
"""

from __future__ import annotations

import re
from typing import Any

import pytest

from circumsense.apps.experiments.base import ExperimentContext
from circumsense.apps.experiments.faults import (
    BEYOND_FAULTS,
    BEYOND_SCENES,
    DEADLINE_S,
    KINDS,
    POLL_S,
    SCENES,
    SWAP_SCENES,
    T_CLEAR_S,
    T_END_S,
    run,
    run_fault,
)
from circumsense.config import load_config

CONFIG = load_config()
FRAME_MS = 1000.0 / CONFIG.rate_hz
STALE_MS = 1000.0 * CONFIG.zones.stale_s
DWELL_MS = CONFIG.zones.release_samples * FRAME_MS
#: Frames a new level waits before the fast path's running median shows it (2 for a median of 5).
FAST_LAG_FRAMES = CONFIG.filter.fast_window // 2
REASON = {
    "dead": r"no signal|ground",
    "stuck": r"stuck:|frozen",
    "saturation": r"saturat|full scale",
    "disconnected": r"disconnect|open input|unplugged",
    "link_stall": r"stale|no fresh",
    "corruption": r"CRC|corrupt",
    "dead_led": r"LED or optics: LED current",
    "stuck_mid": r"LED off|stuck detector",
    "intermittent": r"disconnect|open input",
    "swapped_calibration": r"fingerprint.*swapped",
    "led_stuck_on": r"stays lit",
    "flicker": r"flickering",
}
AT_ONCE = ("dead", "stuck", "saturation", "disconnected", "dead_led", "stuck_mid", "intermittent",
           "swapped_calibration", "led_stuck_on")
LINK_KINDS = ("link_stall", "corruption")


@pytest.fixture(scope="module")
def full_section(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    res = run(ExperimentContext(config=CONFIG, out_dir=tmp_path_factory.mktemp("faults"), quick=True, seed=0))
    return {**res.results, "md": res.report_md}


@pytest.fixture(scope="module")
def section(full_section: dict[str, Any]) -> tuple[dict[str, dict[str, Any]], str]:
    return full_section["faults"], full_section["md"]


def test_every_fault_kind_is_run_in_every_scene(section) -> None:
    assert tuple(section[0]) == KINDS
    for kind, r in section[0].items():
        assert set(r["scenes"]) == set(SWAP_SCENES if kind == "swapped_calibration" else SCENES)
    assert {"dead_led", "fouled_window", "gain_drift", "swapped_calibration", "stuck_mid",
            "intermittent", "led_stuck_on"} <= set(section[0])


@pytest.mark.parametrize("kind", KINDS)
def test_no_false_safe_and_never_safe_on_corrupt_data_past_the_deadline(section, kind: str) -> None:
    r = section[0][kind]
    assert r["false_safe_frames"] == 0
    assert r["clearance_far_frames"] == 0  # the interval holds the true gap wherever a unit is not unknown
    assert r["safe_reported_during_fault"] is False
    # A fouled window is read as tissue appearing: the fast path's median shows it after its lag.
    # A flicker needs its measure over the limit on dark_shift_frames frames in a row (spikes are single frames).
    bound = {"link_stall": STALE_MS, "fouled_window": FAST_LAG_FRAMES * FRAME_MS,
             "flicker": CONFIG.health.dark_shift_frames * FRAME_MS}.get(kind, FRAME_MS)
    assert r["safe_before_unknown_ms"] <= bound


@pytest.mark.parametrize("kind", KINDS)
def test_time_to_unknown_is_within_the_rules_bound(section, kind: str) -> None:
    r = section[0][kind]
    t = r["time_to_unknown_ms"]
    if kind in AT_ONCE:
        assert t == 0.0
    elif kind == "corruption":
        assert t is not None and 0.0 <= t <= 1000.0 * POLL_S
    elif kind == "link_stall":  # invisible until the last frame is stale
        assert t is not None and STALE_MS - FRAME_MS <= t <= STALE_MS
    elif kind == "flicker":  # the probe shows the light's change: a deep flicker on its own frames
        assert r["corrupt_frames"] > 0 and t is not None and t <= 1000.0 * DEADLINE_S
    elif kind in ("ambient_flash", "gain_drift_current"):  # cancelled, rescaled: nothing reaches the map
        assert r["corrupt_frames"] == 0 and t is None
    elif kind == "fouled_window":  # read as tissue: warning or intrusion, never unknown
        zones = r["zones_on_corrupt_frames"]
        assert t is None and zones["unknown"] == 0 and zones["safe"] <= FAST_LAG_FRAMES
        assert zones["warning"] + zones["intrusion"] >= r["corrupt_frames"] - FAST_LAG_FRAMES
    else:  # gain_drift: dims like darker tissue, which the interval admits: only the point estimate errs
        assert kind == "gain_drift"
        assert r["corrupt_frames"] == 0 and t is None
        assert r["scenes"]["empty"]["point_gap_far_frames"] == 0
        assert r["scenes"]["tissue"]["point_gap_far_frames"] > 0


@pytest.mark.parametrize("kind", sorted(REASON))
def test_the_reason_names_the_fault(section, kind: str) -> None:
    reason = section[0][kind]["reason"]
    assert reason and re.search(REASON[kind], reason, re.IGNORECASE), reason
    exclusive = [k for k in REASON if k not in (kind, "intermittent", "disconnected")
                 and not (k in LINK_KINDS and kind in LINK_KINDS)]
    assert not any(re.search(REASON[k], reason, re.IGNORECASE) for k in exclusive), reason


@pytest.mark.parametrize("kind", [k for k in KINDS if k not in ("swapped_calibration", "fouled_window")])
def test_recovery_in_the_empty_scene(section, kind: str) -> None:
    r = section[0][kind]["scenes"]["empty"]
    if r["corrupt_frames"] == 0 or kind == "intermittent":  # nothing to recover from, or not at the end
        return
    refill = CONFIG.health.link_recover_frames if kind in LINK_KINDS else CONFIG.filter.fast_window
    if kind == "flicker":  # the ring stays unknown flicker_hold_s after the lamp: longer than the run is left
        assert 1000.0 * CONFIG.health.flicker_hold_s >= 1000.0 * (T_END_S - T_CLEAR_S)
        assert r["recovered_ms"] is None
        return
    assert r["recovered_ms"] is not None, "never recovered"
    assert DWELL_MS - FRAME_MS <= r["recovered_ms"] <= refill * FRAME_MS + DWELL_MS


def test_without_led_switching_a_flash_on_every_unit_is_a_jump() -> None:
    """A v2 ring (every LED on, no dark conversion): the flash reaches the readings, and the jump check
    turns the ring unknown on the flash's first frame."""
    r = run_fault(CONFIG, "ambient_flash", 0, "empty", leds=False)
    assert r["corrupt_frames"] > 0 and r["time_to_unknown_ms"] == 0.0
    assert re.search(r"jump|ambient", r["reason"])
    assert r["false_safe_frames"] == 0 and not r["safe_reported_during_fault"]


def test_report_has_one_row_per_fault_and_scene_with_its_figures(section) -> None:
    faults, md = section
    assert md.startswith("## Faults")
    for kind, r in faults.items():
        for scene, s in r["scenes"].items():
            row = next(line for line in md.splitlines() if line.startswith(f"| {kind} | {scene} |"))
            cells = [c.strip() for c in row.strip("|").split("|")]
            assert cells[2] == str(s["corrupt_frames"]) and cells[5] == str(s["false_safe_frames"])
            if s["corrupt_frames"] and s["time_to_unknown_ms"] is not None:
                assert cells[3] == f"{s['time_to_unknown_ms']:.0f}"


def test_beyond_the_defaults_every_fault_runs_in_every_scene(full_section: dict[str, Any]) -> None:
    rows = full_section["faults_beyond"]
    assert len(rows) == len(BEYOND_FAULTS) * len(BEYOND_SCENES)
    assert {(r["scene"], r["gap_mm"], r["albedo"]) for r in rows} == {(k, *v) for k, v in BEYOND_SCENES.items()}
    for r in rows:
        d = r["zones_during_fault"]
        assert sum(d.values()) == 100  # 1 s of frames at 100 Hz
        assert r["false_safe_frames"] >= d["safe"]  # tissue inside the warning distance the whole fault


def test_beyond_the_defaults_a_film_breaks_the_interval_monotonically_in_its_transmission(
        full_section: dict[str, Any]) -> None:
    """Less light through the film never gives fewer false-safe frames; the mildest film of the sweep
    (half the light) keeps every scene's interval; the densest breaks it somewhere (else the sweep
    would not show where the margin ends)."""
    rows = [r for r in full_section["faults_beyond"] if r["kind"] == "fouled_window"]
    for scene in BEYOND_SCENES:
        mine = sorted((r for r in rows if r["scene"] == scene), key=lambda r: -r["params"]["transmission"])
        fs = [r["false_safe_frames"] for r in mine]
        assert fs == sorted(fs), (scene, fs)
        assert mine[0]["false_safe_frames"] == 0 and mine[0]["clearance_far_frames"] == 0
    assert max(r["false_safe_frames"] for r in rows) > 0


def test_beyond_the_defaults_the_report_shows_every_row(full_section: dict[str, Any]) -> None:
    md = full_section["md"]
    assert "### Beyond what the ring can observe" in md
    for r in full_section["faults_beyond"]:
        row = next(line for line in md.splitlines()
                   if line.startswith(f"| {r['fault']} | {r['gap_mm']:g} | {r['albedo']:g} |"))
        cells = [c.strip().strip("*") for c in row.strip("|").split("|")]
        assert cells[4] == str(r["false_safe_frames"]) and cells[5] == str(r["clearance_far_frames"])
