"""Recording formats: 3 (binary raw frames and updates), 2 (log times in a real epoch); 1 and 2 still replay."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from circumsense.apps.replay import replay_recording
from circumsense.config import TissueConfig, load_config
from circumsense.io.recording import FORMAT_VERSION, PREFIX, Recorder, RecordingReader, updates_equal
from circumsense.messages import Zone
from circumsense.pipeline import Pipeline
from support.io_fakes import make_frame, make_update

V1 = Path(__file__).parent / "data" / "format_v1_sim_40frames.mcap"


def test_a_format_1_recording_still_reads_and_replays_bit_identically() -> None:
    """The fixture was written by the format-1 recorder (log_time = t_s, no view channels)."""
    rd = RecordingReader(V1)
    assert rd.format_version == 1 and FORMAT_VERSION == 3
    frames = list(rd.frames())
    assert len(frames) == 40 and [f.seq for f in frames] == sorted(f.seq for f in frames)
    with open(V1, "rb") as f:
        first = next(make_reader(f).iter_messages(topics=[PREFIX + "raw_frames"]))[2]
    assert first.log_time == int(frames[0].t_s * 1e9)  # the old rule: t_s in ns, a 1970 date
    # Replayed by today's pipeline: the zone rule has changed since (the [tissue] range, the near field),
    # so its map updates differ from those recorded, and the replay says who recorded it
    result = replay_recording(V1)
    assert (result.frames, result.compared) == (40, 40) and result.recorded_by is None
    # With the rules of its time (tissue exactly the calibration target, no near field, a median of 5),
    # every frame read back replays to the recorded update bit for bit: the reader loses nothing.
    rd = RecordingReader(V1)
    then = rd.config.with_overrides(
        tissue=TissueConfig(reflectance_min_rel=1.0, reflectance_max_rel=1.0, max_tilt_deg=0.0),
        rings=tuple(replace(r, optical_offset_mm=0.8) for r in rd.config.rings),
        filter=replace(rd.config.filter, fast_window=5))
    assert rd.calibration is not None
    pipe = Pipeline(then, rd.calibration)
    mismatches = 0
    for f, recorded in zip(rd.frames(), rd.map_updates(), strict=True):
        u = pipe.step(f)
        # what format 1 did not record: the gap interval (read back as the point), the reasons (now given
        # for every zone; then only for an unknown unit, and none at all in this file)
        assert recorded.reasons == () and not (recorded.zones == Zone.UNKNOWN).any()
        u = replace(u, gap_min_mm=recorded.gap_min_mm, gap_max_mm=recorded.gap_max_mm, reasons=())
        mismatches += not updates_equal(u, recorded)
    assert mismatches == 0


def test_log_times_are_unix_time_and_keep_the_frames_offsets(tmp_path) -> None:
    """A simulated source's t_s starts near 0: the log time is the wall clock at the first frame plus
    the offset of t_s from it; the payload keeps t_s itself (device/simulated time)."""
    path = tmp_path / "r.mcap"
    before = time.time_ns()
    with Recorder(path, load_config(), None, views=()) as rec:
        for i in range(20):
            rec.write_frame(make_frame(i))
            rec.write_update(make_update(i))
    after = time.time_ns()
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = [(m.log_time, m.data) for _, _, m in reader.iter_messages(topics=[PREFIX + "raw_frames"])]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    frames = list(RecordingReader(path).frames())
    log_times = np.array([t for t, _ in msgs])
    t_s = np.array([f.t_s for f in frames])
    assert before <= log_times[0] <= after
    np.testing.assert_array_equal(log_times - log_times[0], np.round(t_s * 1e9).astype(np.int64)
                                  - round(t_s[0] * 1e9))
    offset = int(meta["circumsense.clock"]["log_time_offset_ns"])
    np.testing.assert_array_equal(log_times, np.round(t_s * 1e9).astype(np.int64) + offset)
    assert frames[3].t_s == make_frame(3).t_s  # payload unchanged
    assert RecordingReader(path).format_version == 3


V2 = Path(__file__).parent / "data" / "format_v2_sim_20frames.mcap"


def test_a_format_2_recording_still_reads_and_replays() -> None:
    """The fixture was written by the format-2 recorder (JSON raw frames and map updates; ``circumsense record
    --port "sim://?seed=3&format=csv&frames=21&pace=fast"``, view channels included). Every frame and update
    reads back; today's pipeline reproduces each recorded update: zones, statuses, reasons, gaps, gap intervals
    and filtered readings bit for bit, the poses and rays to the last bits (their sums are now written out in
    one order where the BLAS chose its own, docs/performance.md)."""
    rd = RecordingReader(V2)
    assert rd.format_version == 2 and FORMAT_VERSION == 3 and rd.recorded_by is not None
    frames, updates = list(rd.frames()), list(rd.map_updates())
    assert len(frames) == len(updates) == 20 and [f.seq for f in frames] == [u.seq for u in updates]
    assert rd.calibration is not None
    pipe = Pipeline(rd.config, rd.calibration)
    for f, recorded in zip(frames, updates, strict=True):
        u = pipe.step(f)
        assert u.reasons == recorded.reasons
        for name in ("zones", "status", "gap_mm", "gap_min_mm", "gap_max_mm", "filtered_counts"):
            np.testing.assert_array_equal(getattr(u, name), getattr(recorded, name), err_msg=name)
        for name in ("p_world_sensor_mm", "o_world_sensor", "p_world_obstacle_mm", "T_world_disk"):
            np.testing.assert_allclose(getattr(u, name), getattr(recorded, name), rtol=0, atol=1e-12, err_msg=name)
    result = replay_recording(V2)
    assert (result.frames, result.compared) == (20, 20)


def test_a_format_3_recording_replays_bit_for_bit(tmp_path) -> None:
    """The binary raw channels of today's recorder: every update re-computed is the recorded one, bit for bit
    (compared by the bytes), and a frame read back is the frame written."""
    from circumsense.kinematics import Robot
    from circumsense.sim import Motion, SimSource, StraightTrajectory, World

    config = load_config()
    sim = SimSource(config, World(), Motion(Robot(config.segments), StraightTrajectory((60.0,))), seed=2)
    calibration = sim.stage_calibration()[1]
    pipe = Pipeline(config, calibration)
    path = tmp_path / "r.mcap"
    written = []
    with Recorder(path, config, calibration) as rec:
        for _ in range(30):
            frame = sim.next_frame()[0]
            written.append(frame)
            rec.write_frame(frame)
            rec.write_update(pipe.step(frame))
    rd = RecordingReader(path)
    assert rd.format_version == 3
    for a, b in zip(rd.frames(), written, strict=True):
        assert a.readings_counts.tobytes() == b.readings_counts.tobytes() and a.seq == b.seq
    result = replay_recording(path)
    assert (result.frames, result.compared, result.mismatches) == (30, 30, 0)


def test_replaying_a_format_2_recording_says_why_its_updates_differ() -> None:
    """Today's arithmetic differs from the format-2 recorder's in the last bits; the CLI says so instead of
    leaving a user with bare mismatches (review: 14 of 20 updates of the fixture, no word why)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "circumsense", "replay", str(V2), "--fast"],
                         capture_output=True, text=True, timeout=120)
    assert "20 recorded map updates compared" in out.stdout
    assert "a format-2 recording (before 2026-12-18)" in out.stdout, out.stdout
