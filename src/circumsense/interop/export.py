"""``circumsense export REC.mcap --rosbag2 DIR``: a session recording as a ROS 2 bag.

The bag is a rosbag2 directory (``metadata.yaml`` + one MCAP storage file, profile ``ros2``,
rosbag2 format 8 — ROS 2 Jazzy's), written by rosbags, with only ROS 2 messages (CDR, ``ros2msg``
schemas): ``/tf_static`` (offered transient-local, so ``ros2 bag play`` latches it), ``/tf``, one
``sensor_msgs/msg/Range`` topic per unit and ``/circumsense/markers``
(:mod:`circumsense.interop.ros2_views`). They are rebuilt from the recording's raw frames and map
updates (so a format-1 recording, or one made without the view extras, exports too), stamped with
the recording's log times (Unix time from format 2 on; see :func:`export_rosbag2` for format 1).
"""

from __future__ import annotations

import logging
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from circumsense.interop import InteropError, require
from circumsense.interop.views import DEFAULT_FIELD_OF_VIEW_RAD

log = logging.getLogger(__name__)


@dataclass
class ExportResult:
    """What :func:`export_rosbag2` wrote."""

    out_dir: Path
    frames: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    note: str = ""


def _check_out_dir(out_dir: Path, force: bool) -> None:
    if not out_dir.exists():
        if not out_dir.parent.is_dir():
            raise InteropError(f"{out_dir}: its parent directory {out_dir.parent} does not exist")
        return
    if not force:
        raise InteropError(f"{out_dir}: already exists; give --force to replace it (a rosbag2 directory only)")
    if not out_dir.is_dir():
        raise InteropError(f"{out_dir}: exists and is not a directory; not replacing it")
    entries = list(out_dir.iterdir())
    if entries and not (out_dir / "metadata.yaml").is_file():
        raise InteropError(f"{out_dir}: exists and is not a rosbag2 directory (no metadata.yaml); not replacing "
                           "it, even with --force")
    shutil.rmtree(out_dir)


def export_rosbag2(recording: str | Path, out_dir: str | Path, *, force: bool = False,
                   field_of_view_rad: float = DEFAULT_FIELD_OF_VIEW_RAD) -> ExportResult:
    """Write a recording's map as a ROS 2 bag directory (see the module docstring).

    Parameters
    ----------
    recording : path
        A circumsense recording (``.mcap``).
    out_dir : path
        The bag directory to create. An existing one is replaced only with ``force``, and only if it
        is a rosbag2 directory (it holds ``metadata.yaml``) or empty.
    force : bool
    field_of_view_rad : float
        ``Range.field_of_view``.

    Returns
    -------
    ExportResult
        ``note`` says how a format-1 recording's times were placed: its log times were the frames'
        ``t_s`` (no epoch), so the bag's last message is put at the file's modification time.

    Raises
    ------
    RecordingError
        Not a readable circumsense recording.
    InteropError
        rosbags missing, or the output directory exists (see ``force``).
    """
    from circumsense.interop import ros2_views as rv
    from circumsense.interop.channels import SessionViews
    from circumsense.io.recording import RecordingReader, frame_from_payload, update_from_payload

    require("rosbags", "ros2")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.metadata import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    src = Path(recording)
    out = Path(out_dir)
    reader = RecordingReader(src)  # one clear line for a file that is not a recording
    _check_out_dir(out, force)
    views = SessionViews(reader.config, reader.calibration_dict, ("ros2",), field_of_view_rad=field_of_view_rad,
                         repeat_static_s=None)
    result = ExportResult(out_dir=out)
    offset = 0
    if reader.format_version < 2:
        last = 0
        for t, _ in reader.timed_messages("raw_frames"):
            last = max(last, t)
        offset = max(0, src.stat().st_mtime_ns - last)
        result.note = ("format-1 recording (log times without an epoch): times placed so that the last "
                       "frame is at the file's modification time")
    types = rv.topics(reader.config.unit_names())
    zero = QosTime(sec=0, nsec=0)

    def qos(latched: bool) -> Qos:
        return Qos(history=QosHistory.KEEP_LAST, depth=1 if latched else 10,
                   reliability=QosReliability.RELIABLE,
                   durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
                   deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
                   liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)

    ts = rv.typestore()
    frames = reader.timed_messages("raw_frames")
    updates = reader.timed_messages("map_updates")
    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conns: dict[str, Any] = {
            topic: writer.add_connection(topic, typename, typestore=ts,
                                         offered_qos_profiles=[qos(topic == rv.TF_STATIC)])
            for topic, typename in types.items()}
        counts = dict.fromkeys(types, 0)
        started = False
        for (t_ns, fd), (_, ud) in zip(frames, updates, strict=False):
            frame, update = frame_from_payload(fd), update_from_payload(ud)
            stamp = t_ns + offset
            if not math.isfinite(update.t_s):
                continue
            if not started:
                for topic, data in views.start(stamp):
                    writer.write(conns[topic], stamp, data)
                    counts[topic] += 1
                started = True
            for topic, data in views.step(update, frame, stamp):
                writer.write(conns[topic], stamp, data)
                counts[topic] += 1
            result.frames += 1
    result.messages = counts
    return result
