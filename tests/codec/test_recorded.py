"""The binary form of recorded raw frames and map updates (circumsense.codec.recorded, recording format 3)."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest

from circumsense.codec import recorded
from circumsense.errors import RecordingError
from circumsense.io.recording import updates_equal
from circumsense.messages import RawFrame
from support.io_fakes import make_frame, make_update

_ODD = np.array([np.nan, -0.0, np.inf, -np.inf, 5e-324, 1 / 3, -1e300])
_NAN_PAYLOAD = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF))[0]


def _same(a: object, b: object) -> bool:
    """The same bits (and dtype and shape), None as None."""
    if a is None or b is None:
        return a is None and b is None
    x, y = np.asarray(a), np.asarray(b)
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


@pytest.mark.parametrize("extras", ["none", "probe", "all"])
def test_a_frame_reads_back_bit_for_bit(extras: str) -> None:
    """Every field, NaN payloads, signed zeros, infinities and subnormals included; absent extras stay absent."""
    base = make_frame(3, probe=extras != "none")
    readings = np.concatenate([base.readings_counts, _ODD, [_NAN_PAYLOAD]])
    frame = dataclasses.replace(
        base, readings_counts=readings, cable_lengths_mm=np.array([60.0, -0.0, 1 / 7]),
        dark_counts=readings[::-1].copy() if extras == "all" else None,
        led_counts=np.arange(readings.shape[0], dtype=float) / 3 if extras == "all" else None,
        device_t_us=None if extras == "all" else base.device_t_us)
    back = recorded.decode_frame(recorded.encode_frame(frame))
    assert (back.t_s, back.seq, back.device_t_us) == (frame.t_s, frame.seq, frame.device_t_us)
    for name in ("readings_counts", "cable_lengths_mm", "probe_counts", "dark_counts", "led_counts"):
        assert _same(getattr(back, name), getattr(frame, name)), name
    back.readings_counts[0] = 1.0  # writable, not a view of the message


def test_an_update_reads_back_bit_for_bit_and_matches_by_bytes() -> None:
    update = dataclasses.replace(make_update(5), reasons=("", "stuck: 20 identical readings", "é", "link"),
                                 compute_s=0.00123)
    data = recorded.encode_update(update)
    back = recorded.decode_update(data)
    for f in dataclasses.fields(update):
        a, b = getattr(back, f.name), getattr(update, f.name)
        assert _same(a, b) if isinstance(b, np.ndarray) else a == b, f.name
    # the bytes decide equality, except the host's timing
    assert recorded.update_bytes_match(recorded.encode_update(dataclasses.replace(update, compute_s=9.0)), data)
    moved = update.p_world_obstacle_mm.copy()
    moved[2, 1] = np.nextafter(moved[2, 1], np.inf)
    assert not recorded.update_bytes_match(
        recorded.encode_update(dataclasses.replace(update, p_world_obstacle_mm=moved)), data)
    assert not recorded.update_bytes_match(recorded.encode_update(dataclasses.replace(update, reasons=("",) * 4)), data)
    assert updates_equal(back, update)


def test_an_update_of_another_shape_is_refused() -> None:
    update = make_update(1)
    with pytest.raises(ValueError, match="gap_min_mm has shape"):
        recorded.encode_update(dataclasses.replace(update, gap_min_mm=update.gap_min_mm[:3]))
    with pytest.raises(ValueError, match="reasons has 2 entries"):
        recorded.encode_update(dataclasses.replace(update, reasons=("a", "b")))


@pytest.mark.hostile
@pytest.mark.parametrize("damage", ["short", "layout", "length", "no_readings"])
def test_damaged_frame_bytes_are_one_clear_error(damage: str) -> None:
    data = bytearray(recorded.encode_frame(make_frame(1, probe=True)))
    if damage == "short":
        data = data[:20]
    elif damage == "layout":
        data[0] = 7
    elif damage == "length":
        data = data[:-8]
    else:
        data[32:36] = struct.pack("<i", -1)
    with pytest.raises(RecordingError) as err:
        recorded.decode_frame(bytes(data), "/circumsense/raw_frames message 4")
    text = str(err.value)
    assert text.startswith("/circumsense/raw_frames message 4: ") and "\n" not in text


@pytest.mark.hostile
@pytest.mark.parametrize("damage", ["short", "layout", "truncated", "reasons"])
def test_damaged_update_bytes_are_one_clear_error(damage: str) -> None:
    data = bytearray(recorded.encode_update(make_update(2)))
    if damage == "short":
        data = data[:30]
    elif damage == "layout":
        data[0] = 2
    elif damage == "truncated":
        data = data[:100]
    else:
        data = data[:-3]  # the reasons' JSON cut
    with pytest.raises(RecordingError) as err:
        recorded.decode_update(bytes(data), "/circumsense/map_updates message 9")
    text = str(err.value)
    assert text.startswith("/circumsense/map_updates message 9: ") and "\n" not in text


def test_the_frame_layout_is_the_documented_one() -> None:
    """The header as the module docstring gives it (a reader in another language follows that text)."""
    frame = RawFrame(t_s=1.5, seq=7, readings_counts=np.array([1.0, 2.0]), cable_lengths_mm=np.array([60.0]),
                     device_t_us=None, probe_counts=np.array([3.0, 4.0]))
    data = recorded.encode_frame(frame)
    assert struct.unpack_from("<BB6xdqq5i", data) == (1, 0, 1.5, 7, 0, 2, 1, 2, -1, -1)
    assert np.frombuffer(data, "<f8", offset=52).tolist() == [1.0, 2.0, 60.0, 3.0, 4.0]
