"""The binary form of recorded map updates (circumsense.codec.recorded, recording format 3)."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest

from circumsense.codec import recorded
from circumsense.errors import RecordingError
from circumsense.io.recording import updates_equal
from support.io_fakes import make_update

_ODD = np.array([np.nan, -0.0, np.inf, -np.inf, 5e-324, 1 / 3, -1e300])
_NAN_PAYLOAD = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF))[0]


def _same(a: object, b: object) -> bool:
    """The same bits (and dtype and shape), None as None."""
    if a is None or b is None:
        return a is None and b is None
    x, y = np.asarray(a), np.asarray(b)
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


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


def test_the_update_layout_is_the_documented_one() -> None:
    """The header and the first arrays as the module docstring gives them (a reader in another language
    follows that text)."""
    update = make_update(3)
    data = recorded.encode_update(update)
    n, r = update.zones.shape[0], update.T_world_disk.shape[0]
    assert struct.unpack_from("<B7xdqdII", data) == (1, update.t_s, update.seq, update.compute_s, n, r)
    assert np.frombuffer(data, "i1", n, 40).tolist() == update.zones.tolist()
    np.testing.assert_array_equal(np.frombuffer(data, "<f8", n, 40 + 2 * n), update.gap_mm)
