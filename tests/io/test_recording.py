"""MCAP recording: read back by mcap's own reader, exact floats, crash tolerance (docs/recording.md)."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader

from circumsense.codec import recorded
from circumsense.config import load_config
from circumsense.errors import RecordingError
from circumsense.io.recording import (
    BINARY_TOPICS,
    PREFIX,
    TOPICS,
    Recorder,
    RecordingReader,
    ReplaySource,
    config_from_payload,
    config_to_payload,
    frame_from_dict,
    frame_to_dict,
    updates_equal,
)
from circumsense.messages import MapUpdate, RawFrame
from support.io_fakes import make_frame, make_update


def _bits(a: np.ndarray) -> list[int]:
    return [struct.unpack("<Q", struct.pack("<d", float(x)))[0] for x in np.asarray(a).ravel()]


def _record(path, n: int, probe: bool = False) -> None:
    cfg = load_config()
    with Recorder(path, cfg, None) as rec:
        for i in range(n):
            rec.write_frame(make_frame(i, probe=probe))
            rec.write_update(make_update(i))
            rec.write_truth(0.1 + i * 0.01, {"gap_mm": [1.0, 2.0, math.nan, 4.0]}, seq=i)


def test_mcap_reader_sees_every_channel_and_count(tmp_path) -> None:
    """mcap's own SeekingReader: summary lists the nine raw topics with JSON Schema, counts match
    (the view channels for other tools, when their extras are installed, are tests/interop's)."""
    path = tmp_path / "r.mcap"
    _record(path, 25)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert {PREFIX + t for t in TOPICS} <= set(topics)
        counts = {summary.channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items()}
        assert counts[PREFIX + "raw_frames"] == 25
        assert counts[PREFIX + "map_updates"] == 25
        assert counts[PREFIX + "zones"] == 25
        assert counts[PREFIX + "truth"] == 25
        assert counts[PREFIX + "config"] == 1
        assert counts[PREFIX + "calibration"] == 1
        # cable lengths change every frame in make_frame, so actuation is written each time
        assert counts[PREFIX + "actuation"] == 25
        for ch in summary.channels.values():
            if ch.topic.removeprefix(PREFIX) not in TOPICS:
                continue
            if ch.topic.removeprefix(PREFIX) in BINARY_TOPICS:  # format 3: the binary form, no schema
                assert (ch.message_encoding, ch.schema_id) == (recorded.MESSAGE_ENCODING, 0)
                continue
            assert ch.message_encoding == "json"
            assert summary.schemas[ch.schema_id].encoding == "jsonschema"
            json.loads(summary.schemas[ch.schema_id].data)
        n = sum(1 for _ in reader.iter_messages(topics=[PREFIX + "raw_frames"]))
        assert n == 25
        # the raw counts stay readable by any MCAP tool (and plottable in Foxglove): JSON with its schema
        raw = topics[PREFIX + "raw_frames"]
        assert raw.message_encoding == "json" and summary.schemas[raw.schema_id].encoding == "jsonschema"
        _, _, first = next(reader.iter_messages(topics=[PREFIX + "raw_frames"]))
        assert len(json.loads(first.data)["readings_counts"]) == 4


@pytest.mark.parametrize("probe", [False, True], ids=["v1-no-probe", "v2-probe"])
def test_round_trip_frames_updates_config_exactly(tmp_path, probe: bool) -> None:
    path = tmp_path / "r.mcap"
    _record(path, 10, probe=probe)
    rd = RecordingReader(path)
    assert rd.config == load_config()
    frames = list(rd.frames())
    assert len(frames) == 10
    for i, fr in enumerate(frames):
        ref = make_frame(i, probe=probe)
        assert _bits(fr.readings_counts) == _bits(ref.readings_counts)  # NaN and 1/3 exact
        assert _bits(fr.cable_lengths_mm) == _bits(ref.cable_lengths_mm)
        assert fr.t_s == ref.t_s and fr.seq == ref.seq and fr.device_t_us == ref.device_t_us
        if ref.probe_counts is None:
            assert fr.probe_counts is None
        else:
            assert fr.probe_counts is not None and _bits(fr.probe_counts) == _bits(ref.probe_counts)
    ups = list(rd.map_updates())
    assert all(updates_equal(u, make_update(i)) for i, u in enumerate(ups))
    assert not updates_equal(ups[0], ups[1])
    truth = list(rd.truth())
    assert truth[3][0] == 3 and truth[3][1]["gap_mm"][2] is None  # NaN written as null
    assert not rd.truncated


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=8))
def test_frame_json_float_round_trip_is_bit_exact(values: list[float]) -> None:
    """Every float64 (NaN → null, ±inf → strings) survives JSON encoding bit for bit, readings and probes."""
    frame = RawFrame(t_s=1.5, seq=7, readings_counts=np.array(values), cable_lengths_mm=np.array(values),
                     probe_counts=np.array(values[::-1]))
    back = frame_from_dict(json.loads(json.dumps(frame_to_dict(frame), allow_nan=False)))

    def bits(a: np.ndarray) -> list[int | None]:
        return [b if not math.isnan(v) else None for v, b in zip(a, _bits(a), strict=True)]

    assert bits(back.readings_counts) == bits(np.array(values))
    assert back.probe_counts is not None and bits(back.probe_counts) == bits(np.array(values[::-1]))


def test_raw_frame_probe_is_null_when_absent_and_in_the_schema() -> None:
    """Without a probe the field is written as null; the schema declares it optional (not required)."""
    from circumsense.io.recording import SCHEMAS

    assert frame_to_dict(make_frame(0))["probe_counts"] is None
    assert frame_to_dict(make_frame(0, probe=True))["probe_counts"][3] is None  # NaN probe
    schema = SCHEMAS["raw_frames"]
    assert "probe_counts" in schema["properties"] and "probe_counts" not in schema["required"]


class _JsonRecorder(Recorder):
    """A recorder writing the raw frames and map updates as JSON, as formats 1 and 2 did."""

    binary_raw = False


def test_recording_made_before_probes_still_loads(tmp_path) -> None:
    """A raw_frames message as recordings before wire protocol v2 wrote it (no probe_counts key at
    all) reads back as a frame with probe_counts None, beside frames that carry probes."""
    path = tmp_path / "old.mcap"
    old = frame_to_dict(make_frame(0))
    del old["probe_counts"]
    with _JsonRecorder(path, load_config(), None) as rec:
        rec._write("raw_frames", 0.1, old)  # the message exactly as the old frame_to_dict made it
        rec.write_frame(make_frame(1, probe=True))
    frames = list(RecordingReader(path).frames())
    assert [f.seq for f in frames] == [0, 1]
    assert frames[0].probe_counts is None
    assert _bits(frames[0].readings_counts) == _bits(make_frame(0).readings_counts)
    assert frames[1].probe_counts is not None
    assert _bits(frames[1].probe_counts) == _bits(make_frame(1, probe=True).probe_counts)
    assert [f.probe_counts is None for f in ReplaySource(path)] == [True, False]


def test_config_round_trip_keeps_radians_and_paths() -> None:
    cfg = load_config()
    assert config_from_payload(json.loads(json.dumps(config_to_payload(cfg)))) == cfg


@pytest.mark.parametrize("keep", [0.1, 0.3, 0.5, 0.999])
def test_truncated_file_reads_up_to_last_complete_chunk(tmp_path, keep: float) -> None:
    """A file cut anywhere (a kill -9 before the footer) reads as a prefix of the frames, no exception."""
    path = tmp_path / "full.mcap"
    cfg = load_config()
    with Recorder(path, cfg, None, chunk_size=2048) as rec:
        for i in range(300):
            rec.write_frame(make_frame(i))
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    rd = RecordingReader(cut)
    frames = list(rd.frames())
    assert rd.truncated
    assert [f.seq for f in frames] == list(range(len(frames)))
    # the summary at the end is a small share of the file: cutting at half loses frames, but at
    # most about the chunk in progress (2 KiB ~ 12 frames) more than the bytes cut
    assert int(300 * keep) - 30 <= len(frames) <= 300
    if keep <= 0.5:
        assert len(frames) < 300


def test_reader_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(RecordingError, match="no such recording"):
        RecordingReader(tmp_path / "missing.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match=r"junk\.mcap: not an MCAP recording"):
        RecordingReader(junk)


def test_replay_source_yields_the_recorded_frames(tmp_path) -> None:
    path = tmp_path / "r.mcap"
    _record(path, 12, probe=True)
    src = ReplaySource(path, pace="fast")
    frames = list(src)
    assert [f.seq for f in frames] == list(range(12))
    for f in frames:
        ref = make_frame(f.seq, probe=True).probe_counts
        assert f.probe_counts is not None and ref is not None and _bits(f.probe_counts) == _bits(ref)
    assert src.read(0.0) is None
    assert src.health().frames_ok == 12
    src.close()
    with pytest.raises(RecordingError, match="pace"):
        ReplaySource(path, pace="slow")


def test_replay_recorded_pace_waits_the_recorded_intervals(tmp_path, monkeypatch) -> None:
    """With pace="recorded" the source sleeps so frame k is due k * 10 ms after the first.

    time.sleep is replaced by a fake clock advance, so this checks the schedule, not the machine.
    """
    import circumsense.io.recording as recording

    now = [100.0]
    monkeypatch.setattr(recording.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(recording.time, "sleep", lambda s: now.__setitem__(0, now[0] + s))
    path = tmp_path / "r.mcap"
    _record(path, 10)
    src = ReplaySource(path, pace="recorded")
    due = []
    for _ in src:
        due.append(now[0] - 100.0)
    np.testing.assert_allclose(due, [0.01 * k for k in range(10)], atol=1e-9)


def test_updates_equal_compares_values_not_bits_and_catches_one_changed_value() -> None:
    """Bytes decide the usual case; a NaN of another sign or payload, or -0.0, is still the same value."""
    import dataclasses

    n = 3
    u = MapUpdate(t_s=1.0, seq=4, zones=np.zeros(n, dtype=np.int8), gap_mm=np.array([1.0, np.nan, 0.0]),
                  gap_min_mm=np.zeros(n), gap_max_mm=np.full(n, np.inf), status=np.zeros(n, dtype=np.int8),
                  filtered_counts=np.array([500.0, np.nan, 300.0]), p_world_sensor_mm=np.zeros((n, 3)),
                  o_world_sensor=np.zeros((n, 3)), p_world_obstacle_mm=np.zeros((0, 3)),
                  T_world_disk=np.zeros((1, 4, 4)), compute_s=0.0, reasons=("", "", ""))
    other_nan = np.array([1.0, -np.nan, -0.0])  # another NaN's sign bit, and a negative zero
    assert other_nan.tobytes() != u.gap_mm.tobytes()
    assert updates_equal(u, dataclasses.replace(u, gap_mm=other_nan, compute_s=9.0))
    assert not updates_equal(u, dataclasses.replace(u, gap_mm=np.array([1.0, np.nan, 1e-300])))
    assert not updates_equal(u, dataclasses.replace(u, zones=np.array([0, 1, 0], dtype=np.int8)))
