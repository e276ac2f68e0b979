"""Session recording in MCAP (docs/recording.md), written incrementally and readable after a crash.

Channels (JSON messages, ``message_encoding="json"``, JSON Schema'd; every schema is in
:data:`SCHEMAS` and documented in docs/recording.md), except the map updates, which format 3 writes
in the binary form of :mod:`circumsense.codec.recorded` (``message_encoding``
``"circumsense.binary"``, no schema; formats 1 and 2 wrote them as JSON, and still read)::

    /circumsense/config        once, at start: the Config, so a recording replays alone
    /circumsense/calibration   once, at start: the Calibration
    /circumsense/raw_frames    every RawFrame (probe, dark and LED readings when the frame has them)
    /circumsense/actuation     the cable lengths, whenever they change
    /circumsense/ranges        filtered readings, gaps, statuses
    /circumsense/zones         zone per unit
    /circumsense/map_updates   every MapUpdate (binary)
    /circumsense/truth         the simulator's truth, when there is one
    /circumsense/link          the link reports handed to the pipeline (CRC errors, connection),
                               each with the index of the frame it preceded; when they change

Conventions. Message ``log_time`` is the frame's ``t_s`` in ns (clamped at 0);
``publish_time`` is host-monotonic ns at writing. Floats are written with
Python's shortest round-trip ``repr`` and so read back bit-identical; a NaN
is written as ``null`` and ``±inf`` as the strings ``"inf"``/``"-inf"``. The binary form holds
every float64 as it is in memory.

Crash safety. Chunks are small (``chunk_size``, 64 KiB) and the writer
flushes the chunk in progress at least every ``flush_interval_s`` (0.5 s) of
host time, so a process killed with ``kill -9`` leaves a file readable up to
its last flushed chunk. :class:`RecordingReader` reads records in order with
mcap's non-seeking :class:`mcap.stream_reader.StreamReader` and stops cleanly
at a truncated record or a missing footer (``truncated`` tells which).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import math
import time
from collections.abc import Collection, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from circumsense import __version__
from circumsense.codec import recorded
from circumsense.config import (
    Config,
    FilterConfig,
    RangingConfig,
    RingConfig,
    SegmentConfig,
    ZoneConfig,
    config_from_dict,
    config_to_doc,
)
from circumsense.errors import RecordingError
from circumsense.messages import MapUpdate, Ranges, RawFrame, Truth, Zone
from circumsense.session import SourceDefaults, Step

log = logging.getLogger(__name__)

FORMAT_VERSION = 3
#: Formats this reader replays: 1 (log times = t_s, before the view channels), 2.
READABLE_FORMAT_VERSIONS = (1, 2, 3)
PREFIX = "/circumsense/"
MCAP_MAGIC = b"\x89MCAP0\r\n"
TOPICS = ("config", "calibration", "raw_frames", "actuation", "ranges", "zones", "map_updates", "truth", "link")
#: The raw channels written in the binary form since format 3 (:mod:`circumsense.codec.recorded`); JSON before.
#: The raw frames stay JSON: every MCAP tool reads them, Foxglove plots the raw counts.
BINARY_TOPICS = ("map_updates",)

_NUM = {"type": ["number", "null", "string"], "description": "float; null = NaN, \"inf\"/\"-inf\""}
_ARR = {"type": "array", "items": _NUM}
_INTS = {"type": "array", "items": {"type": "integer"}}
_MAT = {"type": "array", "items": _ARR}

#: JSON Schema of every channel's messages.
SCHEMAS: dict[str, dict[str, Any]] = {
    "config": {
        "title": "circumsense.Config", "type": "object",
        "description": "The configuration (circumsense.config.Config as nested objects; angles in rad)",
        "properties": {"format_version": {"type": "integer"}, "circumsense_version": {"type": "string"},
                       "config": {"type": "object"}},
        "required": ["format_version", "config"],
    },
    "calibration": {
        "title": "circumsense.Calibration", "type": "object",
        "description": "The calibration file's content (docs/calibration.md)",
        "properties": {"format_version": {"type": "integer"}, "calibration": {}},
        "required": ["format_version", "calibration"],
    },
    "raw_frames": {
        "title": "circumsense.RawFrame", "type": "object",
        "properties": {"t_s": _NUM, "seq": {"type": "integer"},
                       "device_t_us": {"type": ["integer", "null"]},
                       "readings_counts": _ARR, "cable_lengths_mm": _ARR,
                       "probe_counts": {"type": ["array", "null"], "items": _NUM,
                                        "description": "pull-up probe readings (wire protocol v2), counts; "
                                                       "null or absent when the source has none"},
                       "dark_counts": {"type": ["array", "null"], "items": _NUM,
                                       "description": "conversions with the LED off (wire protocol v3), counts; "
                                                      "readings_counts is then lit - dark; null or absent "
                                                      "without LED switching"},
                       "led_counts": {"type": ["array", "null"], "items": _NUM,
                                      "description": "each unit's LED current (wire protocol v3), counts"}},
        "required": ["t_s", "seq", "device_t_us", "readings_counts", "cable_lengths_mm"],
    },
    "actuation": {
        "title": "circumsense.Actuation", "type": "object",
        "properties": {"t_s": _NUM, "cable_lengths_mm": _ARR},
        "required": ["t_s", "cable_lengths_mm"],
    },
    "ranges": {
        "title": "circumsense.Ranges", "type": "object",
        "properties": {"t_s": _NUM, "filtered_counts": _ARR, "gap_mm": _ARR, "status": _INTS},
        "required": ["t_s", "filtered_counts", "gap_mm", "status"],
    },
    "zones": {
        "title": "circumsense.Zones", "type": "object",
        "properties": {"t_s": _NUM, "seq": {"type": "integer"}, "zones": _INTS,
                       "names": {"type": "array", "items": {"type": "string"}},
                       "units": {"type": "array", "items": {"type": "string"}}},
        "required": ["t_s", "seq", "zones", "names", "units"],
    },
    "map_updates": {
        "title": "circumsense.MapUpdate", "type": "object",
        "properties": {"t_s": _NUM, "seq": {"type": "integer"}, "zones": _INTS, "gap_mm": _ARR,
                       "gap_min_mm": _ARR, "gap_max_mm": _ARR,
                       "status": _INTS, "filtered_counts": _ARR, "p_world_sensor_mm": _MAT,
                       "o_world_sensor": _MAT, "p_world_obstacle_mm": _MAT,
                       "T_world_disk": {"type": "array", "items": _MAT}, "compute_s": _NUM,
                       "reasons": {"type": "array", "items": {"type": "string"}}},
        "required": ["t_s", "seq", "zones", "gap_mm", "status", "filtered_counts", "p_world_sensor_mm",
                     "o_world_sensor", "p_world_obstacle_mm", "T_world_disk", "compute_s", "reasons"],
    },
    "truth": {
        "title": "circumsense.Truth", "type": "object",
        "description": "The simulator's ground truth at a frame (fields as circumsense.sim's Truth)",
        "properties": {"seq": {"type": ["integer", "null"]}, "truth": {}},
        "required": ["seq", "truth"],
    },
    "link": {
        "title": "circumsense.LinkReport", "type": "object",
        "description": "A link report handed to Pipeline.set_link_health before raw frame number frame_index "
                       "(0-based, in /circumsense/raw_frames order). Written when crc_errors or connected "
                       "changes, and before each frame while disconnected: the reports left out leave the "
                       "pipeline's state as it was (docs/recording.md)",
        "properties": {"t_s": _NUM, "frame_index": {"type": "integer", "minimum": 0},
                       "crc_errors": {"type": "integer"}, "connected": {"type": "boolean"},
                       "health": {"type": ["object", "null"],
                                  "description": "every field of the source's report (LinkHealth for a "
                                                 "serial port), for reading; replay uses crc_errors and "
                                                 "connected"}},
        "required": ["t_s", "frame_index", "crc_errors", "connected"],
    },
}


# -- JSON encoding with exact floats ------------------------------------------------------------------
def _enc_float(x: float) -> float | str | None:
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def _dec_float(x: Any) -> float:
    if x is None:
        return math.nan
    if isinstance(x, str):
        return float(x)
    return float(x)


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types from arrays, dataclasses, enums, paths (floats exact, NaN → None)."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind != "f":
            return obj.tolist()
        finite = np.isfinite(obj)
        if finite.all():  # the common case, at C speed
            return obj.astype(np.float64, copy=False).tolist()
        out = obj.astype(np.float64).astype(object)
        out[np.isnan(obj)] = None
        out[obj == np.inf] = "inf"
        out[obj == -np.inf] = "-inf"
        return out.tolist()
    if isinstance(obj, bool | None | str):
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _enc_float(float(obj))
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if hasattr(obj, "tolist"):
        return to_jsonable(obj.tolist())
    return str(obj)


def _fnd(values: Any, ndim: int) -> np.ndarray:
    """Decode a nested list of encoded floats into an ndarray of ``ndim`` dimensions.

    numpy's float conversion reads the encoding as :func:`_dec_float` does, element by element in C:
    ``None`` becomes NaN and ``"inf"``/``"-inf"`` go through ``float``, so the values are the same bits.
    """
    arr = np.array(values, dtype=np.float64)
    if arr.ndim != ndim:
        arr = arr.reshape((0,) * ndim) if arr.size == 0 else arr
    return arr


def config_to_payload(config: Config) -> dict[str, Any]:
    """The configuration as recorded: the one config codec's document (:func:`circumsense.config.config_to_doc`)
    and where it came from."""
    return {"doc": config_to_doc(config), "source": config.source}


def config_from_payload(d: Any) -> Config:
    """Rebuild the :class:`Config` of a recording, validated as a configuration file is.

    Recordings of format 1 stored the dataclasses' fields instead (angles in rad, no ``[health]``,
    which their sessions then ran with at its defaults): they are read as they were.
    """
    if isinstance(d, dict) and isinstance(d.get("doc"), dict):
        return config_from_dict(d["doc"], file="/circumsense/config").with_overrides(
            source=str(d.get("source", "<recording>")))
    try:
        rings = tuple(RingConfig(**{**r, "channels": tuple(r["channels"]),
                                    "calibration": None if r.get("calibration") is None
                                    else Path(r["calibration"])}) for r in d["rings"])
        return Config(
            segments=tuple(SegmentConfig(**s) for s in d["segments"]),
            rings=rings,
            filter=FilterConfig(**d["filter"]),
            ranging=RangingConfig(**d["ranging"]),
            zones=ZoneConfig(**d["zones"]),
            rate_hz=float(d["rate_hz"]),
            source=str(d.get("source", "<recording>")),
        )
    except (KeyError, TypeError) as exc:
        raise RecordingError(f"/circumsense/config: cannot rebuild the configuration ({exc!r})") from None


def calibration_to_dict(calibration: Any) -> Any:
    """The calibration as JSON types, via its own ``to_dict`` when it has one."""
    if calibration is None:
        return None
    for name in ("to_dict", "as_dict"):
        fn = getattr(calibration, name, None)
        if callable(fn):
            return to_jsonable(fn())
    return to_jsonable(calibration)


def calibration_from_dict(d: Any) -> Any:
    """Rebuild the :class:`~circumsense.calibration.Calibration` of a recording (``None`` if absent)."""
    if d is None:
        return None
    from circumsense.calibration import calibration_from_dict as rebuild

    return rebuild(d, file="/circumsense/calibration")


def frame_to_dict(frame: RawFrame) -> dict[str, Any]:
    return {"t_s": _enc_float(frame.t_s), "seq": int(frame.seq),
            "device_t_us": None if frame.device_t_us is None else int(frame.device_t_us),
            "readings_counts": to_jsonable(frame.readings_counts),
            "cable_lengths_mm": to_jsonable(frame.cable_lengths_mm),
            "probe_counts": None if frame.probe_counts is None else to_jsonable(frame.probe_counts),
            "dark_counts": None if frame.dark_counts is None else to_jsonable(frame.dark_counts),
            "led_counts": None if frame.led_counts is None else to_jsonable(frame.led_counts)}


def frame_from_dict(d: dict[str, Any]) -> RawFrame:
    """Rebuild a frame; ``probe_counts``, ``dark_counts`` and ``led_counts`` are optional (recordings made
    before wire protocols v2 and v3 have none)."""
    probe, dark, led = (d.get(k) for k in ("probe_counts", "dark_counts", "led_counts"))
    return RawFrame(t_s=_dec_float(d["t_s"]), seq=int(d["seq"]),
                    readings_counts=_fnd(d["readings_counts"], 1),
                    cable_lengths_mm=_fnd(d["cable_lengths_mm"], 1),
                    device_t_us=None if d.get("device_t_us") is None else int(d["device_t_us"]),
                    probe_counts=None if probe is None else _fnd(probe, 1),
                    dark_counts=None if dark is None else _fnd(dark, 1),
                    led_counts=None if led is None else _fnd(led, 1))


def update_to_dict(u: MapUpdate) -> dict[str, Any]:
    return {"t_s": _enc_float(u.t_s), "seq": int(u.seq), "zones": to_jsonable(u.zones),
            "gap_mm": to_jsonable(u.gap_mm), "gap_min_mm": to_jsonable(u.gap_min_mm),
            "gap_max_mm": to_jsonable(u.gap_max_mm), "status": to_jsonable(u.status),
            "filtered_counts": to_jsonable(u.filtered_counts),
            "p_world_sensor_mm": to_jsonable(u.p_world_sensor_mm),
            "o_world_sensor": to_jsonable(u.o_world_sensor),
            "p_world_obstacle_mm": to_jsonable(u.p_world_obstacle_mm),
            "T_world_disk": to_jsonable(u.T_world_disk), "compute_s": _enc_float(u.compute_s),
            "reasons": list(u.reasons)}


def update_from_dict(d: dict[str, Any]) -> MapUpdate:
    return MapUpdate(
        t_s=_dec_float(d["t_s"]), seq=int(d["seq"]),
        zones=np.asarray(d["zones"], dtype=np.int8), gap_mm=_fnd(d["gap_mm"], 1),
        # recordings made before the gap interval: the point estimate, unbounded beyond the band
        gap_min_mm=_fnd(d.get("gap_min_mm", d["gap_mm"]), 1),
        gap_max_mm=_fnd(d["gap_max_mm"], 1) if "gap_max_mm" in d else np.where(
            np.asarray(d["status"]) == 2, np.inf, _fnd(d["gap_mm"], 1)),
        status=np.asarray(d["status"], dtype=np.int8), filtered_counts=_fnd(d["filtered_counts"], 1),
        p_world_sensor_mm=_fnd(d["p_world_sensor_mm"], 2), o_world_sensor=_fnd(d["o_world_sensor"], 2),
        p_world_obstacle_mm=_fnd(d["p_world_obstacle_mm"], 2), T_world_disk=_fnd(d["T_world_disk"], 3),
        compute_s=_dec_float(d["compute_s"]), reasons=tuple(d.get("reasons", ())))


def frame_from_payload(payload: dict[str, Any] | bytes, where: str = "/circumsense/raw_frames") -> RawFrame:
    """A recorded raw frame (JSON in every format; a binary payload is not a frame any circumsense wrote)."""
    if isinstance(payload, bytes | bytearray | memoryview):
        raise RecordingError(f"{where}: a binary message: expected the JSON raw frame every format records")
    return frame_from_dict(payload)


def update_from_payload(payload: dict[str, Any] | bytes, where: str = "/circumsense/map_updates") -> MapUpdate:
    """A recorded map update: the binary form of format 3 (bytes) or the JSON form of formats 1 and 2 (a dict)."""
    if isinstance(payload, bytes | bytearray | memoryview):
        return recorded.decode_update(bytes(payload), where)
    return update_from_dict(payload)


def update_matches(update: MapUpdate, payload: dict[str, Any] | bytes, where: str = "/circumsense/map_updates"
                   ) -> bool:
    """``update`` is the recorded map update ``payload`` (:func:`updates_equal`). A binary payload is compared by
    its bytes first (the usual case: the same update encodes to the same bytes) and decoded only if they differ."""
    if isinstance(payload, bytes) and recorded.update_bytes_match(recorded.encode_update(update), payload):
        return True
    return updates_equal(update, update_from_payload(payload, where))


def updates_equal(a: MapUpdate, b: MapUpdate) -> bool:
    """Bit-identical map updates (NaN equal to NaN), ignoring ``compute_s`` (host timing)."""
    if a.t_s != b.t_s and not (math.isnan(a.t_s) and math.isnan(b.t_s)):
        return False
    if a.seq != b.seq or tuple(a.reasons) != tuple(b.reasons):
        return False
    for name in ("zones", "gap_mm", "gap_min_mm", "gap_max_mm", "status", "filtered_counts", "p_world_sensor_mm",
                 "o_world_sensor",
                 "p_world_obstacle_mm", "T_world_disk"):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if x.shape != y.shape:
            return False
        if x.dtype == y.dtype and x.tobytes() == y.tobytes():
            continue  # the same bits: the usual case, decided by one comparison of bytes
        # otherwise equal values may still differ in bits: NaNs of other payloads or signs, -0.0 and 0.0
        if not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return False
    return True


@dataclasses.dataclass(frozen=True)
class LinkReport:
    """A recorded link report (``/circumsense/link``): what the pipeline was told about the link.

    It has the two fields :class:`~circumsense.health.HealthMonitor` reads (``crc_errors``,
    ``connected``), so it can be handed to ``Pipeline.set_link_health`` as it is.

    Attributes
    ----------
    t_s : float
        Host-monotonic time it was handed to the pipeline, s.
    frame_index : int
        Index (0-based, in recording order) of the raw frame it preceded: it was handed to the
        pipeline after frame ``frame_index - 1`` was stepped and before frame ``frame_index``.
    crc_errors : int
        The link's running count of frames that failed their CRC.
    connected : bool
        Whether the port was open.
    health : dict
        Every field of the source's report as recorded (``LinkHealth``: ``seq_gaps``, ``mode``, ...).
    """

    t_s: float
    frame_index: int
    crc_errors: int
    connected: bool
    health: dict[str, Any] = dataclasses.field(default_factory=dict)


def truth_from_dict(d: Any) -> Truth | None:
    """Rebuild a recorded :class:`~circumsense.messages.Truth` (None if the message is not one)."""
    if not isinstance(d, dict):
        return None
    try:
        return Truth(t_s=_dec_float(d["t_s"]), gap_mm=_fnd(d["gap_mm"], 1), cos_incidence=_fnd(d["cos_incidence"], 1),
                     albedo=_fnd(d["albedo"], 1), cable_lengths_mm=_fnd(d["cable_lengths_mm"], 1),
                     T_world_disk=_fnd(d["T_world_disk"], 3), p_world_sensor_mm=_fnd(d["p_world_sensor_mm"], 2),
                     o_world_sensor=_fnd(d["o_world_sensor"], 2), mocap_t_s=_fnd(d["mocap_t_s"], 1),
                     mocap_gap_mm=_fnd(d["mocap_gap_mm"], 2))
    except (KeyError, TypeError, ValueError):
        return None


def link_report_from_dict(d: dict[str, Any]) -> LinkReport:
    health = d.get("health")
    return LinkReport(t_s=_dec_float(d["t_s"]), frame_index=int(d["frame_index"]), crc_errors=int(d["crc_errors"]),
                      connected=bool(d["connected"]), health=health if isinstance(health, dict) else {})


class EpochClock:
    """Message times in a real epoch: Unix ns (``log_time`` of every message, from format 2 on).

    A frame's ``t_s`` is on the source's clock (host-monotonic for a live port, simulated time for
    ``sim://``), which has no epoch. The first frame anchors it: its log time is the wall clock when
    it was written, and every later ``t_s`` keeps its offset from it, so
    ``log_time = round(t_s * 1e9) + offset_ns`` with one ``offset_ns`` per recording (written in the
    MCAP metadata record ``circumsense.clock``). For a live port that is the wall clock at the
    session start plus the host-monotonic offset. Messages not tied to a frame (configuration,
    calibration) take the wall clock at writing; a link report takes the last frame's time.
    """

    def __init__(self) -> None:
        self.wall_start_ns = time.time_ns()
        self._mono_start = time.monotonic()
        self.offset_ns: int | None = None
        self.last_ns: int | None = None

    def host_ns(self) -> int:
        """The wall clock now, as the host's monotonic clock advanced since the start."""
        return self.wall_start_ns + int((time.monotonic() - self._mono_start) * 1e9)

    def frame_ns(self, t_s: float) -> int:
        """The log time of data at ``t_s`` (frame clock); the first call anchors the offset."""
        if not math.isfinite(t_s):
            return self.last_ns if self.last_ns is not None else self.host_ns()
        t_ns = round(t_s * 1e9)
        if self.offset_ns is None:
            self.offset_ns = self.host_ns() - t_ns
        self.last_ns = max(0, t_ns + self.offset_ns)
        return self.last_ns

    def metadata(self) -> dict[str, str]:
        return {"wall_start_ns": str(self.wall_start_ns), "log_time_offset_ns": str(self.offset_ns),
                "rule": "log_time = round(t_s * 1e9) + log_time_offset_ns (Unix ns)"}


class SessionChannels:
    """A session's channels, encoded once for any output: the raw JSON channels that replay needs
    (:data:`SCHEMAS`), and the view channels for other tools (:mod:`circumsense.interop.channels`:
    Foxglove and ROS 2 messages). :class:`Recorder` writes them to MCAP; the Foxglove WebSocket
    server (:mod:`circumsense.interop.foxglove_live`) serves the same messages live.

    Subclasses implement ``_register(topic, schema_name, schema_encoding, schema_data,
    message_encoding) -> int``, ``_emit(channel_id, log_time_ns, data, sequence)``, ``_flush()``
    and ``_finish()``.

    Parameters
    ----------
    config : Config
    calibration : Calibration or None
    views : "auto", sequence of str, or None
        The view sets (``"foxglove"``, ``"ros2"``): ``"auto"`` every set whose extra is installed,
        a sequence exactly those (:class:`~circumsense.interop.InteropError` if an extra is
        missing), None or ``()`` none.
    """

    def __init__(self, config: Config, calibration: Any = None, *, views: Any = "auto") -> None:
        self.config = config
        self.unit_names = config.unit_names()
        self.clock = EpochClock()
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        self._last_q: np.ndarray | None = None
        self._last_link: tuple[int, bool, int] | None = None  # crc_errors, connected, frame_index
        self._last_frame: RawFrame | None = None
        self._clock_written = False
        for topic in TOPICS:
            if self.binary_raw and topic in BINARY_TOPICS:  # no schema: the layout is circumsense.codec.recorded's
                self._add_channel(PREFIX + topic, "", "", b"", recorded.MESSAGE_ENCODING, key=topic)
            else:
                self._add_channel(PREFIX + topic, SCHEMAS[topic]["title"], "jsonschema",
                                  json.dumps(SCHEMAS[topic]).encode(), "json", key=topic)
        self.views = self._make_views(config, calibration, views)
        if self.views is not None:
            for spec in self.views.channels():
                self._add_channel(spec.topic, spec.schema_name, spec.schema_encoding, spec.schema_data,
                                  spec.message_encoding)
        t0 = self.clock.host_ns()
        self._write_ns("config", t0, {"format_version": FORMAT_VERSION, "circumsense_version": __version__,
                                      "config": config_to_payload(config)})
        self._write_ns("calibration", t0, {"format_version": FORMAT_VERSION,
                                           "calibration": calibration_to_dict(calibration)})
        if self.views is not None:
            for topic, data in self.views.start(t0):
                self._emit_topic(topic, t0, data)

    @staticmethod
    def _make_views(config: Config, calibration: Any, views: Any) -> Any:
        if views is None or views == () or views == []:
            return None
        from circumsense.interop.channels import SessionViews, available_views

        names = available_views() if views == "auto" else tuple(views)
        if not names:
            log.info("no view extra installed (foxglove, ros2): the recording has only its raw channels")
            return None
        return SessionViews(config, calibration, names)

    # -- output hooks (subclasses) -------------------------------------------------------------------
    def _register(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str) -> int:
        raise NotImplementedError

    def _emit(self, channel_id: int, log_time_ns: int, data: bytes, sequence: int) -> None:
        raise NotImplementedError

    def _flush(self) -> None:
        return None

    def _finish(self) -> None:
        return None

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        return None

    # -- channels ------------------------------------------------------------------------------------
    def _add_channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                     message_encoding: str, key: str | None = None) -> None:
        key = topic if key is None else key
        self._channels[key] = self._register(topic, schema_name, schema_encoding, schema_data, message_encoding)
        self._seq[key] = 0
        self.counts[key] = 0

    @property
    def topics(self) -> list[str]:
        """Every channel's key: the raw channels' short names (``"raw_frames"``), the views' topics."""
        return list(self._channels)

    def _emit_topic(self, key: str, log_time_ns: int, data: bytes) -> None:
        if self._closed:
            raise RecordingError(f"{self._where()}: the recorder is closed")
        self._emit(self._channels[key], log_time_ns, data, self._seq[key])
        self._seq[key] += 1
        self.counts[key] += 1

    def _where(self) -> str:
        return type(self).__name__

    def _write_ns(self, topic: str, log_time_ns: int, payload: dict[str, Any]) -> None:
        data = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        self._emit_topic(topic, log_time_ns, data)

    def _write(self, topic: str, t_s: float, payload: dict[str, Any] | bytes) -> None:
        """Write a raw channel's message whose data time is ``t_s`` (frame clock): a JSON payload, or the
        bytes of a binary channel's."""
        if isinstance(payload, bytes):
            self._emit_topic(topic, self.clock.frame_ns(t_s), payload)
        else:
            self._write_ns(topic, self.clock.frame_ns(t_s), payload)
        if not self._clock_written and self.clock.offset_ns is not None:
            self._clock_written = True
            self._write_metadata("circumsense.clock", self.clock.metadata())

    def write_frame(self, frame: RawFrame) -> None:
        """Record a raw frame (and its actuation when it changed)."""
        self._write("raw_frames", frame.t_s, frame_to_dict(frame))
        self._last_frame = frame
        q = frame.cable_lengths_mm
        if self._last_q is None or q.shape != self._last_q.shape or not np.array_equal(q, self._last_q):
            self._last_q = np.array(q, copy=True)
            self._write("actuation", frame.t_s, {"t_s": _enc_float(frame.t_s),
                                                 "cable_lengths_mm": to_jsonable(q)})

    def write_link_health(self, health: Any, t_s: float | None = None) -> bool:
        """Record the link report just handed to the pipeline, before the next frame; True if written.

        Only ``crc_errors`` and ``connected`` reach the pipeline's state
        (:meth:`~circumsense.health.HealthMonitor.set_link_health`), and a report equal to the last
        one written leaves that state as it was, except a disconnected one after a frame (the frame
        consumed the "disconnected" flag, and the report raises it again). So a report is written
        when either field changes, and while disconnected once after each frame; a report without
        those fields (not a serial link's) is not written. ``t_s`` defaults to the host's monotonic
        clock now, the clock of a live frame's ``t_s``; the message's log time is the last frame's.
        """
        if health is None:
            return False
        crc, connected = getattr(health, "crc_errors", None), getattr(health, "connected", None)
        if crc is None or connected is None:
            return False
        key = (int(crc), bool(connected), self.counts["raw_frames"])
        last = self._last_link
        if last is not None and key[:2] == last[:2] and (key[1] or key[2] == last[2]):
            return False
        self._last_link = key
        t = time.monotonic() if t_s is None else t_s
        detail = to_jsonable(health) if dataclasses.is_dataclass(health) else None
        log_ns = self.clock.last_ns if self.clock.last_ns is not None else self.clock.host_ns()
        self._write_ns("link", log_ns, {"t_s": _enc_float(t), "frame_index": key[2], "crc_errors": key[0],
                                        "connected": key[1], "health": detail})
        return True

    wants_truth = True  #: as a session sink: record the simulator's truth when the source has it
    #: The map updates in the binary form (a recording, format 3), else as JSON (the live Foxglove
    #: server's, which Foxglove decodes and plots).
    binary_raw = False

    def on_step(self, step: Step) -> None:
        """Record one session step: the link reports handed before it, then the frame, its update and truth.

        Polls (no frame) record only their link reports: a recording holds one map update per raw
        frame, so it replays bit-identically.
        """
        for report in step.link_reports:
            self.write_link_health(report)
        if step.frame is None or step.update is None:
            return
        self.write_frame(step.frame)
        self.write_update(step.update)
        if step.truth is not None:
            self.write_truth(step.frame.t_s, step.truth, seq=step.frame.seq)

    def write_update(self, update: MapUpdate, ranges: Ranges | None = None) -> None:
        """Record a map update, its zones, and (if given) the ranges it came from; then the view
        messages of the update with the frame written last (when it is this update's frame)."""
        r = ranges if ranges is not None else Ranges(update.t_s, update.filtered_counts, update.gap_mm,
                                                        update.status)
        self._write("ranges", r.t_s, {"t_s": _enc_float(r.t_s), "filtered_counts": to_jsonable(r.filtered_counts),
                                      "gap_mm": to_jsonable(r.gap_mm), "status": to_jsonable(r.status)})
        self._write("zones", update.t_s, {"t_s": _enc_float(update.t_s), "seq": int(update.seq),
                                          "zones": to_jsonable(update.zones),
                                          "names": [Zone(int(z)).name for z in update.zones],
                                          "units": self.unit_names[: update.n_units]})
        self._write("map_updates", update.t_s,
                    recorded.encode_update(update) if self.binary_raw else update_to_dict(update))
        frame = self._last_frame if self._last_frame is not None and self._last_frame.seq == update.seq else None
        self.write_views(update, frame)

    def write_views(self, update: MapUpdate, frame: RawFrame | None) -> None:
        """The view messages of one update (frame None: a poll, no transforms); nothing without views.

        A failure in a view (a malformed pose) is logged once and turns the views off: the raw
        channels, which replay needs, go on being written.
        """
        if self.views is None:
            return
        t_ns = self.clock.frame_ns(update.t_s)
        try:
            messages = self.views.step(update, frame, t_ns)
        except Exception as exc:  # the raw recording must survive any view failure
            log.warning("%s: the view channels stop here (%r); the raw channels go on", self._where(), exc)
            self.views = None
            return
        for topic, data in messages:
            self._emit_topic(topic, t_ns, data)

    def write_truth(self, t_s: float, truth: Any, seq: int | None = None) -> None:
        """Record the simulator's truth for the frame ``seq`` at ``t_s``."""
        self._write("truth", t_s, {"seq": seq, "truth": to_jsonable(truth)})

    def flush(self) -> None:
        """Push buffered messages out (for a file: close the chunk in progress, the crash-safety point)."""
        self._flush()

    def close(self) -> None:
        """Finish the output; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._finish()

    def __enter__(self) -> SessionChannels:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Recorder(SessionChannels):
    """Write a session to an MCAP file, incrementally (see the module docstring), format 3: the raw frames and
    map updates in the binary form of :mod:`circumsense.codec.recorded`.

    Parameters
    ----------
    path : str or Path
        Output ``.mcap`` file (overwritten).
    config : Config
        Written first on ``/circumsense/config``.
    calibration : Calibration or None
        Written on ``/circumsense/calibration``.
    chunk_size : int
        Bytes of messages per chunk before it is closed.
    flush_interval_s : float
        Longest host time between flushes of the chunk in progress.
    views : "auto", sequence of str, or None
        The view channels for Foxglove, rerun and ROS 2 tools (:class:`SessionChannels`); by
        default every set whose extra is installed.
    """

    def __init__(self, path: str | Path, config: Config, calibration: Any = None, *,
                 chunk_size: int = 64 * 1024, flush_interval_s: float = 0.5, views: Any = "auto") -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the recording ({exc.strerror})") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        # profile "": the file mixes encodings (JSON, protobuf, CDR); a pure ROS 2 bag is `circumsense export`
        self._writer.start(profile="", library="circumsense")
        self._schema_ids: dict[tuple[str, str, bytes], int] = {}
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        try:
            super().__init__(config, calibration, views=views)
        except BaseException:
            self._file.close()
            raise
        self.flush()

    binary_raw = True

    def _where(self) -> str:
        return str(self.path)

    def _register(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str) -> int:
        key = (schema_name, schema_encoding, schema_data)
        sid = 0 if not schema_encoding else self._schema_ids.get(key)  # 0: no schema (a binary raw channel)
        if sid is None:
            sid = self._schema_ids[key] = self._writer.register_schema(name=schema_name, encoding=schema_encoding,
                                                                       data=schema_data)
        cid: int = self._writer.register_channel(topic=topic, message_encoding=message_encoding, schema_id=sid)
        return cid

    def _emit(self, channel_id: int, log_time_ns: int, data: bytes, sequence: int) -> None:
        self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, data=data,
                                 publish_time=self.clock.host_ns(), sequence=sequence)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self.flush()

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def _flush(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def _finish(self) -> None:
        self._writer.finish()
        self._file.close()

    def __enter__(self) -> Recorder:
        return self


class RecordingReader:
    """Read back a recording, tolerating a truncated end (a killed recorder).

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file written by :class:`Recorder`.

    Attributes
    ----------
    config : Config
    calibration : Calibration, dict or None
        Rebuilt with ``Calibration.from_dict`` when available.
    truncated : bool
        Set after a full pass if the file ended before its footer.
    topics : set of str
        The channels' topics seen so far (all of them once the config is read: the recorder
        registers every channel first), e.g. to tell a recording made before ``/circumsense/link``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: no such recording (a directory; expected an MCAP file, FILE.mcap)")
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: no such recording")
        try:
            with open(self.path, "rb") as f:
                magic = f.read(len(MCAP_MAGIC))
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open ({exc.strerror})") from None
        if magic != MCAP_MAGIC:
            what = "an empty file" if not magic else f"bytes 0-7 are {magic!r}"
            raise RecordingError(f"{self.path}: not an MCAP recording ({what}; expected the MCAP magic "
                                 f"{MCAP_MAGIC!r})")
        self.truncated = False
        self.topics: set[str] = set()
        cfg = next(self.messages("config"), None)
        if cfg is None and not self.topics:
            raise RecordingError(f"{self.path}: not an MCAP recording (the MCAP magic, then no readable "
                                 "record: damaged or not written by an MCAP writer)")
        if cfg is None:
            raise RecordingError(f"{self.path}: /circumsense/config: no configuration message; "
                                 "expected one at the start of a circumsense recording")
        version = cfg.get("format_version")
        if version not in READABLE_FORMAT_VERSIONS:
            raise RecordingError(f"{self.path}: /circumsense/config: format_version = {version!r}: expected one "
                                 f"of {', '.join(map(str, READABLE_FORMAT_VERSIONS))} (a newer circumsense wrote it?)")
        self.format_version = int(version)
        #: The circumsense version that recorded it (None: one from before versions were recorded).
        self.recorded_by: str | None = cfg.get("circumsense_version")
        self.config = config_from_payload(cfg["config"])
        cal = next(self.messages("calibration"), None)
        self.calibration_dict = None if cal is None else cal.get("calibration")
        self.calibration = calibration_from_dict(self.calibration_dict)

    def messages(self, topic: str | None = None) -> Iterator[Any]:
        """Decoded JSON payloads of one topic (short name, e.g. ``"raw_frames"``), or ``(topic, payload)``."""
        for name, _, payload in self._iter(None if topic is None else PREFIX + topic):
            yield payload if topic is not None else (name, payload)

    def timed_messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        """``(log_time_ns, payload)`` of one raw topic (short name): format 2 log times are Unix ns."""
        for _, log_time, payload in self._iter(PREFIX + topic):
            yield log_time, payload

    def stream(self, topics: Iterable[str]) -> RecordingStream:
        """One pass through the file for the raw frames and the messages of ``topics`` (short names)
        recorded with them (:class:`RecordingStream`)."""
        return RecordingStream(self, topics)

    def _iter(self, topic: str | Collection[str] | None) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, payload)`` of the JSON messages of one topic, a set of them, or every one,
        in file order; only those are decoded."""
        wanted = {topic} if isinstance(topic, str) else topic
        channels: dict[int, str] = {}
        json_channels: set[int] = set()
        binary_channels: set[int] = set()
        try:
            f = open(self.path, "rb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open ({exc.strerror})") from None
        footer_seen = False
        with f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Channel):
                        channels[record.id] = record.topic
                        if record.message_encoding == "json":
                            json_channels.add(record.id)
                        elif record.message_encoding == recorded.MESSAGE_ENCODING:
                            binary_channels.add(record.id)
                        self.topics.add(record.topic)
                    elif isinstance(record, Message):
                        name = channels.get(record.channel_id)
                        if name is not None and (wanted is None or name in wanted):
                            if record.channel_id in binary_channels:  # format 3's map updates
                                yield name, record.log_time, record.data
                                continue
                            if record.channel_id not in json_channels:
                                continue  # a view channel (protobuf, CDR): not for replay
                            try:
                                payload = json.loads(record.data)
                            except ValueError:
                                raise RecordingError(f"{self.path}: {name} message {record.sequence}: "
                                                     "not valid JSON") from None
                            yield name, record.log_time, payload
                    elif isinstance(record, Schema):
                        continue
                    elif type(record).__name__ == "Footer":
                        footer_seen = True
            except (McapError, EOFError, ValueError, OSError) as exc:
                if isinstance(exc, RecordingError):
                    raise
                log.info("%s: recording ends early (%s); read up to the last complete chunk", self.path, exc)
            except Exception as exc:  # a half-written chunk may fail inside decompression
                log.info("%s: recording ends early (%r)", self.path, exc)
        self.truncated = not footer_seen

    def frames(self) -> Iterator[RawFrame]:
        """Every recorded raw frame, in order."""
        for d in self.messages("raw_frames"):
            yield frame_from_payload(d)

    def map_updates(self) -> Iterator[MapUpdate]:
        """Every recorded map update, in order."""
        for d in self.messages("map_updates"):
            yield update_from_payload(d)

    def truth(self) -> Iterator[tuple[int | None, Any]]:
        """``(seq, truth dict)`` for every recorded truth message."""
        for d in self.messages("truth"):
            yield d.get("seq"), d.get("truth")

    def link_reports(self) -> Iterator[LinkReport]:
        """Every recorded link report, in order (none in a recording made before the channel existed)."""
        for d in self.messages("link"):
            yield link_report_from_dict(d)


class RecordingStream:
    """One pass through a recording: its raw frames, and the messages of a few other channels in step with them.

    A replay needs, for each raw frame, the link reports recorded before it and the map update and the
    truth recorded after it: the recorder writes a session step as its link reports, the frame, its map
    update, its truth (:meth:`SessionChannels.on_step`). This reads the file once, front to back, with
    mcap's stream reader, decodes only the channels asked for, and reads ahead no further than the next
    raw frame, so it holds one step's messages whatever the recording's length. The messages of a
    channel are taken in order; those of a channel nobody takes are dropped by the caller
    (:meth:`queued`).

    Parameters
    ----------
    reader : RecordingReader
    topics : iterable of str
        The channels besides ``"raw_frames"`` (short names, e.g. ``"map_updates"``, ``"link"``).
    """

    def __init__(self, reader: RecordingReader, topics: Iterable[str]) -> None:
        names = ("raw_frames", *topics)
        self._queues: dict[str, collections.deque[Any]] = {name: collections.deque() for name in names}
        self._frames = self._queues["raw_frames"]
        self._records = reader._iter({PREFIX + name for name in names})
        self._ended = False

    def _read_ahead(self, topic: str) -> None:
        """Read records until ``topic`` has a message queued, or a raw frame is queued, or the file ends."""
        queue = self._queues[topic]
        while not queue and not self._frames and not self._ended:
            item = next(self._records, None)
            if item is None:
                self._ended = True
                break
            name, _, payload = item
            self._queues[name[len(PREFIX):]].append(payload)

    def peek(self, topic: str) -> Any | None:
        """The next payload of ``topic`` before the next raw frame, not taken; None if there is none."""
        self._read_ahead(topic)
        queue = self._queues[topic]
        return queue[0] if queue else None

    def take(self, topic: str) -> Any | None:
        """The next payload of ``topic`` before the next raw frame (for ``"raw_frames"``: the next raw
        frame), taken; None if there is none."""
        self._read_ahead(topic)
        queue = self._queues[topic]
        return queue.popleft() if queue else None

    def queued(self, topic: str) -> collections.deque[Any]:
        """The payloads of ``topic`` read and not yet taken (nothing is read), for the caller to drop."""
        return self._queues[topic]


def _truth_before(payload: Any, seq: int) -> bool:
    """A recorded truth that belongs to a frame before ``seq`` (or to none)."""
    t_seq = payload.get("seq") if isinstance(payload, dict) else None
    return t_seq is None or t_seq < seq


@dataclasses.dataclass(frozen=True)
class ReplayHealth:
    """Health of a replay: how far it got, and the recorded link's state at the last frame read.

    ``crc_errors`` and ``connected`` are the fields ``Pipeline.set_link_health`` reads, so
    :func:`~circumsense.session.run` can run on a replay (bit-identical replay of the
    link's effect is :func:`~circumsense.apps.replay.replay_recording`'s job: it hands every report).
    """

    frames_ok: int
    connected: bool
    last_frame_age_s: float
    mode: str = "replay"
    truncated: bool = False
    crc_errors: int = 0


class ReplaySource(SourceDefaults):
    """A :class:`~circumsense.io.source.Source` yielding a recording's raw frames, and with each the
    link reports recorded before it (:meth:`link_reports`), its truth (:meth:`truth`) and, for a
    comparison, its recorded map update (:meth:`recorded_update`).

    All of them come from one pass through the file (:class:`RecordingStream`), read as the frames
    are, so a replay of any length holds one step's messages.

    Parameters
    ----------
    path : str or Path
        The recording.
    pace : {"recorded", "fast"}
        ``"recorded"`` reproduces the recorded inter-frame times on the host clock;
        ``"fast"`` yields frames as fast as they are read.
    updates : bool
        Also read the recorded map updates (:meth:`recorded_update`); without, they are not decoded.
    """

    def __init__(self, path: str | Path, pace: str = "fast", *, updates: bool = False) -> None:
        if pace not in ("recorded", "fast"):
            raise RecordingError(f"pace = {pace!r}: expected \"recorded\" or \"fast\"")
        self.reader = RecordingReader(path)
        self.config = self.reader.config
        self.calibration = self.reader.calibration
        self.pace = pace
        self._stream = self.reader.stream(("link", "truth", "map_updates") if updates else ("link", "truth"))
        self._updates = updates
        self._t_last = 0.0
        self._link_reports: list[LinkReport] = []
        self._link_crc, self._link_connected = 0, True  # the recorded link at the last frame read
        self._n = 0
        self._done = False
        self._t0_host: float | None = None
        self._t0_rec = 0.0
        self._last_host = -math.inf

    def recorded_update(self) -> MapUpdate | None:
        """The map update recorded with the frame :meth:`read` returned last (between it and the next
        frame), or None if there is none (or it was taken already).

        Raises
        ------
        RuntimeError
            The source was made without ``updates=True``.
        """
        payload = self._take_update("recorded_update")
        return None if payload is None else update_from_payload(payload, self._update_where())

    def recorded_matches(self, update: MapUpdate) -> bool | None:
        """Whether ``update`` is the map update recorded with the frame :meth:`read` returned last
        (:func:`update_matches`: by its bytes in a recording of format 3), or None if there is none (or it was
        taken already).

        Raises
        ------
        RuntimeError
            The source was made without ``updates=True``.
        """
        payload = self._take_update("recorded_matches")
        return None if payload is None else update_matches(update, payload, self._update_where())

    def _take_update(self, caller: str) -> Any | None:
        """The recorded map update's payload taken from the stream (None: none, or taken already)."""
        if not self._updates:
            raise RuntimeError(f"ReplaySource.{caller}() needs ReplaySource(..., updates=True)")
        return self._stream.take("map_updates")

    def _update_where(self) -> str:
        return f"{self.reader.path}: {PREFIX}map_updates message with raw frame {self._n - 1}"

    def read(self, timeout_s: float | None = None) -> RawFrame | None:
        """Next frame (``None`` at the end); with ``pace="recorded"`` waits for its time."""
        if self._done:
            return None
        stream = self._stream
        payload = stream.take("raw_frames")
        if payload is None:
            self._done = True
            self._link_reports = []
            return None
        frame = frame_from_payload(payload, f"{self.reader.path}: {PREFIX}raw_frames message {self._n}")
        if self._updates:
            stream.queued("map_updates").clear()  # recorded with earlier frames, and not asked for
        self._link_reports = self._links_up_to(self._n)
        if self._link_reports:
            self._link_crc = self._link_reports[-1].crc_errors
            self._link_connected = self._link_reports[-1].connected
        truths = stream.queued("truth")  # nobody asked for those of earlier frames: they go
        while truths and _truth_before(truths[0], frame.seq):
            truths.popleft()
        if self.pace == "recorded":
            now = time.monotonic()
            if self._t0_host is None:
                self._t0_host, self._t0_rec = now, frame.t_s
            wait = self._t0_host + (frame.t_s - self._t0_rec) - now
            if wait > 0:
                time.sleep(wait)
        self._n += 1
        self._last_host = time.monotonic()
        self._t_last = frame.t_s
        return frame

    def truth(self, seq: int) -> Truth | None:
        """The recorded truth of frame ``seq`` (the frame read last), or None."""
        stream = self._stream
        while (payload := stream.peek("truth")) is not None and _truth_before(payload, seq):
            stream.take("truth")
        if payload is None or payload.get("seq") != seq:
            return None
        stream.take("truth")
        return truth_from_dict(payload.get("truth"))

    def now_s(self) -> float:
        """The recorded time of the last frame read, s."""
        return self._t_last

    def _links_up_to(self, frame_index: int) -> list[LinkReport]:
        """The link reports recorded before raw frame ``frame_index`` (all read with it)."""
        links = self._stream.queued("link")
        out: list[LinkReport] = []
        while links and int(links[0]["frame_index"]) <= frame_index:
            out.append(link_report_from_dict(links.popleft()))
        return out

    def link_reports(self) -> list[LinkReport]:
        """The recorded link reports that preceded the frame :meth:`read` returned last, in order.

        Hand each to ``Pipeline.set_link_health`` before stepping that frame, as the live session
        did; empty for most frames, and always for a recording made before ``/circumsense/link``.
        """
        return list(self._link_reports)

    def __iter__(self) -> Iterator[RawFrame]:
        while True:
            frame = self.read()
            if frame is None:
                return
            yield frame

    @property
    def exhausted(self) -> bool:
        """True once every recorded frame has been yielded."""
        return self._done

    def health(self) -> ReplayHealth:
        return ReplayHealth(frames_ok=self._n, connected=self._link_connected and not self._done,
                            last_frame_age_s=time.monotonic() - self._last_host,
                            truncated=self.reader.truncated, crc_errors=self._link_crc)

    def close(self) -> None:
        self._done = True


@dataclasses.dataclass(frozen=True)
class RecoverResult:
    """What :func:`recover_recording` copied."""

    messages: int  #: complete messages copied
    channels: int
    truncated: bool  #: the input ended before its footer (else it was complete already)
    stopped_at: str  #: why reading stopped ("footer" or the error at the damaged record)


def recover_recording(src: str | Path, dst: str | Path, *, force: bool = False) -> RecoverResult:
    """Rewrite a recording cut short (a killed recorder) into a complete MCAP file.

    Every complete record of ``src`` up to its first damaged one — schemas, channels, messages (with
    their log and publish times and sequence numbers), metadata — is written to ``dst`` with a summary
    and footer, so readers that need the footer (``mcap.reader.make_reader(f).get_summary()``) open it.
    ``dst`` is written beside itself and renamed into place: never half a file.

    Raises
    ------
    RecordingError
        ``src`` is missing or not an MCAP recording, ``dst`` is ``src``, exists (without ``force``) or
        cannot be written.
    """
    from mcap.records import Header, Metadata

    src_p, dst_p = Path(src), Path(dst)
    if src_p.is_dir() or not src_p.is_file():
        raise RecordingError(f"{src_p}: no such recording")
    with open(src_p, "rb") as f:
        magic = f.read(len(MCAP_MAGIC))
    if magic != MCAP_MAGIC:
        raise RecordingError(f"{src_p}: not an MCAP recording (expected the MCAP magic {MCAP_MAGIC!r})")
    if dst_p.exists() and dst_p.resolve() == src_p.resolve():
        raise RecordingError(f"{dst_p}: the output is the input; expected another file name")
    if dst_p.is_dir():
        raise RecordingError(f"{dst_p}: is a directory; expected an output file name")
    if dst_p.exists() and not force:
        raise RecordingError(f"{dst_p}: exists; not overwriting it (give --force to replace it)")
    if dst_p.exists() and not dst_p.is_file():  # a device or a pipe: the rename would replace the node
        raise RecordingError(f"{dst_p}: not a regular file; expected an output file name")
    tmp = dst_p.with_name(f".{dst_p.name}.tmp")
    try:
        out: IO[bytes] = open(tmp, "wb")
    except OSError as exc:
        raise RecordingError(f"{dst_p}: cannot write the recording there ({exc.strerror or exc})") from None
    schemas: dict[int, int] = {0: 0}
    channels: dict[int, int] = {}
    n_messages, stopped_at, started = 0, "end of file before the footer", False
    writer = Writer(out, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
    try:
        with open(src_p, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Header):
                        writer.start(profile=record.profile, library=record.library)
                        started = True
                        continue
                    if not started:
                        writer.start(profile="", library="circumsense")
                        started = True
                    if isinstance(record, Schema):
                        if record.id not in schemas:
                            schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                    elif isinstance(record, Channel):
                        if record.id not in channels and record.schema_id in schemas:
                            channels[record.id] = writer.register_channel(
                                record.topic, record.message_encoding, schemas[record.schema_id],
                                dict(record.metadata))
                    elif isinstance(record, Message):
                        cid = channels.get(record.channel_id)
                        if cid is not None:
                            writer.add_message(cid, record.log_time, record.data, record.publish_time,
                                               record.sequence)
                            n_messages += 1
                    elif isinstance(record, Metadata):
                        writer.add_metadata(record.name, dict(record.metadata))
                    elif type(record).__name__ == "Footer":
                        stopped_at = "footer"
            except Exception as exc:
                stopped_at = f"{type(exc).__name__} at the first damaged record"
            if not started:
                writer.start(profile="", library="circumsense")
        writer.finish()
        out.close()
        tmp.replace(dst_p)
    except OSError as exc:
        out.close()
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"{dst_p}: cannot write the recording ({exc.strerror or exc})") from None
    except BaseException:
        out.close()
        tmp.unlink(missing_ok=True)
        raise
    if not channels:
        dst_p.unlink(missing_ok=True)
        raise RecordingError(f"{src_p}: not an MCAP recording (the MCAP magic, then no readable record)")
    return RecoverResult(messages=n_messages, channels=len(channels), truncated=stopped_at != "footer",
                         stopped_at=stopped_at)
