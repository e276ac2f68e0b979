"""The compact binary form of a map update, as recordings of format 3 store them.

A recording's ``/circumsense/map_updates`` messages (docs/recording.md) are the map updates bit for
bit: little-endian, every float a float64 as it is in memory (NaN payloads, signed zeros and
infinities included), with ``message_encoding`` :data:`MESSAGE_ENCODING` and no schema. Reading one is
a few ``np.frombuffer`` calls, where the JSON of formats 1 and 2 cost a Python float per number. A
replay compares a re-computed update with the recorded one by their bytes (:func:`update_bytes_match`),
decoding only when they differ. The raw frames stay JSON (the jsonschema channel every MCAP tool reads
and Foxglove plots: the raw counts are what a lab looks at first): they are small, and reading them as
JSON costs ~12 µs a frame at 4 units (docs/performance.md).

Map update (:func:`encode_update`), ``n`` units and ``r`` rings::

    u8 layout (1), 7 bytes zero, f64 t_s, i64 seq, f64 compute_s, u32 n, u32 r,
    int8 zones (n), int8 status (n),
    float64 gap_mm, gap_min_mm, gap_max_mm, filtered_counts (n each),
    p_world_sensor_mm, o_world_sensor, p_world_obstacle_mm (n x 3 each), T_world_disk (r x 4 x 4),
    then the reasons: a JSON list of n strings, UTF-8.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from circumsense.errors import RecordingError
from circumsense.messages import MapUpdate

#: The MCAP ``message_encoding`` of the binary map updates (format 3).
MESSAGE_ENCODING = "circumsense.binary"
LAYOUT = 1

_UPDATE_HEAD = struct.Struct("<B7xdqdII")
#: Bytes of the update's header before ``compute_s`` and where ``compute_s`` ends (host timing, not compared).
_COMPUTE_AT, _COMPUTE_END = 24, 32
_F8 = np.dtype("<f8")
_I1 = np.dtype("i1")
_UPDATE_FLOATS = ("gap_mm", "gap_min_mm", "gap_max_mm", "filtered_counts")
_UPDATE_RAYS = ("p_world_sensor_mm", "o_world_sensor", "p_world_obstacle_mm")


def _f8(a: object) -> bytes:
    return np.ascontiguousarray(a, dtype=_F8).tobytes()


def encode_update(update: MapUpdate) -> bytes:
    """``update`` in the binary form (module docstring).

    Raises
    ------
    ValueError
        An array of another shape than the update's units and rings give it.
    """
    zones = np.ascontiguousarray(update.zones, dtype=_I1)
    n = int(zones.shape[0])
    T = np.ascontiguousarray(update.T_world_disk, dtype=_F8)
    r = int(T.shape[0]) if T.ndim == 3 else -1
    parts = [b"", zones.tobytes(), np.ascontiguousarray(update.status, dtype=_I1).tobytes()]
    for names, shape in ((_UPDATE_FLOATS, (n,)), (_UPDATE_RAYS, (n, 3))):
        for name in names:
            a = np.ascontiguousarray(getattr(update, name), dtype=_F8)
            if a.shape != shape:
                raise ValueError(f"MapUpdate.{name} has shape {a.shape}: expected {shape} for {n} units")
            parts.append(a.tobytes())
    if T.shape != (r, 4, 4) or len(parts[2]) != n:
        raise ValueError(f"MapUpdate: status has shape {np.shape(update.status)}, T_world_disk {T.shape}: expected "
                         f"({n},) and (n_rings, 4, 4)")
    if len(update.reasons) not in (0, n):
        raise ValueError(f"MapUpdate.reasons has {len(update.reasons)} entries: expected {n} (or none)")
    parts[0] = _UPDATE_HEAD.pack(LAYOUT, float(update.t_s), int(update.seq), float(update.compute_s), n, r)
    parts.append(T.tobytes())
    parts.append(json.dumps(list(update.reasons), separators=(",", ":")).encode())
    return b"".join(parts)


def decode_update(data: bytes, where: str = "map update") -> MapUpdate:
    """The :class:`MapUpdate` of :func:`encode_update`'s bytes (its arrays writable copies).

    Raises
    ------
    RecordingError
        Another layout, too few bytes for the header's unit and ring counts, or reasons that are not
        a JSON list of strings (naming ``where``).
    """
    if len(data) < _UPDATE_HEAD.size:
        raise RecordingError(f"{where}: {len(data)} bytes: expected a binary map update of at least "
                             f"{_UPDATE_HEAD.size}")
    layout, t_s, seq, compute_s, n, r = _UPDATE_HEAD.unpack_from(data)
    if layout != LAYOUT:
        raise RecordingError(f"{where}: binary layout {layout}: expected {LAYOUT} (a newer circumsense wrote it?)")
    end = _UPDATE_HEAD.size + 2 * n + 8 * (4 * n + 9 * n + 16 * r)
    if len(data) < end:
        raise RecordingError(f"{where}: {len(data)} bytes: {n} units and {r} rings need at least {end}")
    at = _UPDATE_HEAD.size

    def take(dtype: np.dtype, count: int, shape: tuple[int, ...]) -> np.ndarray:
        nonlocal at
        a = np.frombuffer(data, dtype, count, at).reshape(shape).copy()
        at += dtype.itemsize * count
        return a

    zones, status = take(_I1, n, (n,)), take(_I1, n, (n,))
    floats = [take(_F8, n, (n,)) for _ in _UPDATE_FLOATS]
    rays = [take(_F8, 3 * n, (n, 3)) for _ in _UPDATE_RAYS]
    T = take(_F8, 16 * r, (r, 4, 4))
    try:
        reasons = json.loads(data[at:])
    except ValueError:
        reasons = None
    if not isinstance(reasons, list) or not all(isinstance(x, str) for x in reasons):
        raise RecordingError(f"{where}: bytes {at}-{len(data)}: expected the reasons as a JSON list of strings")
    return MapUpdate(t_s=t_s, seq=seq, zones=zones, gap_mm=floats[0], gap_min_mm=floats[1], gap_max_mm=floats[2],
                     status=status, filtered_counts=floats[3], p_world_sensor_mm=rays[0], o_world_sensor=rays[1],
                     p_world_obstacle_mm=rays[2], T_world_disk=T, compute_s=compute_s, reasons=tuple(reasons))


def update_bytes_match(a: bytes, b: bytes) -> bool:
    """Two encoded map updates with the same bytes but for ``compute_s`` (host timing): the same update, bit for
    bit. False says nothing: equal values may differ in bits (NaNs of other payloads, -0.0 and 0.0)."""
    return len(a) == len(b) and a[:_COMPUTE_AT] == b[:_COMPUTE_AT] and a[_COMPUTE_END:] == b[_COMPUTE_END:]


__all__ = ["LAYOUT", "MESSAGE_ENCODING", "decode_update", "encode_update", "update_bytes_match"]
