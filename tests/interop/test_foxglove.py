"""Foxglove: the recording's view channels decode by their exact schemas (with protobuf, independently
of the SDK that wrote them), and the live WebSocket server serves the same channels to a client."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("foxglove_schemas_protobuf")

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from circumsense.codec import recorded
from circumsense.interop.foxglove_live import FoxgloveServerSink, parse_host_port
from circumsense.io.recording import BINARY_TOPICS, PREFIX, TOPICS, RecordingReader
from circumsense.messages import ZONE_COLORS, Zone
from circumsense.session import Step


def _view_messages(path, topic):
    with open(path, "rb") as f:
        yield from make_reader(f).iter_messages(topics=[topic])


def test_the_view_channels_carry_foxglove_schemas_by_exact_name(sim_recording) -> None:
    with open(sim_recording, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    by_topic = {c.topic: (c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()}
    for topic, name in {"/circumsense/tf": "foxglove.FrameTransforms", "/circumsense/tf_static":
                        "foxglove.FrameTransforms", "/circumsense/scene": "foxglove.SceneUpdate",
                        "/circumsense/robot": "foxglove.SceneUpdate", "/circumsense/events": "foxglove.Log"}.items():
        ch, schema = by_topic[topic]
        assert (schema.name, schema.encoding, ch.message_encoding) == (name, "protobuf", "protobuf")
    ch, schema = by_topic["/circumsense/ring0/u0/range"]
    assert (schema.name, schema.encoding, ch.message_encoding) == ("sensor_msgs/msg/Range", "ros2msg", "cdr")
    for t in TOPICS:  # the raw channels replay needs are all still there (format 3: frames and updates binary)
        assert by_topic[PREFIX + t][0].message_encoding == (
            recorded.MESSAGE_ENCODING if t in BINARY_TOPICS else "json")


def test_scene_entities_have_zone_colours_and_the_stale_lifetime(cases_recording) -> None:
    rd = RecordingReader(cases_recording)
    updates = list(rd.map_updates())
    stale = rd.config.zones.stale_s
    scenes = [SceneUpdate.FromString(m.data) for _, _, m in _view_messages(cases_recording, "/circumsense/scene")]
    assert len(scenes) == len(updates)
    for scene, up in zip(scenes, updates, strict=True):
        ents = {e.id: e for e in scene.entities}
        assert set(ents) == {f"map/{n}" for n in rd.config.unit_names()}
        for i, name in enumerate(rd.config.unit_names()):
            e = ents[f"map/{name}"]
            assert e.frame_id == "world"
            assert e.lifetime.seconds + e.lifetime.nanos * 1e-9 == pytest.approx(stale)
            rgb = tuple(round(255 * c) for c in (e.arrows[0].color.r, e.arrows[0].color.g, e.arrows[0].color.b))
            assert rgb == ZONE_COLORS[Zone(int(up.zones[i]))]
            # the ray starts at the unit (m) and an obstacle point is drawn exactly where the map has one
            p = e.arrows[0].pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], up.p_world_sensor_mm[i] * 1e-3, atol=1e-12)
            has_point = bool(np.isfinite(up.p_world_obstacle_mm[i]).all())
            assert len(e.spheres) == len(e.cubes) == int(has_point)
            if has_point:
                s = e.spheres[0].pose.position
                np.testing.assert_allclose([s.x, s.y, s.z], up.p_world_obstacle_mm[i] * 1e-3, atol=1e-12)


def test_events_log_zone_changes_and_units_turning_unknown_with_the_reason(cases_recording) -> None:
    logs = [Log.FromString(m.data) for _, _, m in _view_messages(cases_recording, "/circumsense/events")]
    texts = [lg.message for lg in logs]
    assert any("ring0/u2:" in t and "-> UNKNOWN (stuck: 20 identical readings)" in t for t in texts), texts
    intr = [lg for lg in logs if "-> INTRUSION" in lg.message]
    assert intr and all(lg.level == Log.Level.ERROR for lg in intr)
    # times are Unix time, as every message's
    assert all(lg.timestamp.seconds > 1_600_000_000 for lg in logs)


def test_static_transforms_put_each_unit_frame_x_along_its_ray(sim_recording) -> None:
    from scipy.spatial.transform import Rotation

    rd = RecordingReader(sim_recording)
    up = next(rd.map_updates())
    _, _, m = next(_view_messages(sim_recording, "/circumsense/tf_static"))
    static = {t.child_frame_id: t for t in FrameTransforms.FromString(m.data).transforms}
    _, _, m = next(_view_messages(sim_recording, "/circumsense/tf"))
    dyn = {t.child_frame_id: t for t in FrameTransforms.FromString(m.data).transforms}
    edges = {**static, **dyn}
    for i, unit in enumerate(rd.config.unit_names()):
        M, frame = np.eye(4), unit
        while frame != "world":
            t = edges[frame]
            E = np.eye(4)
            E[:3, :3] = Rotation.from_quat([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w]).as_matrix()
            E[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
            M, frame = E @ M, t.parent_frame_id
        np.testing.assert_allclose(M[:3, 0], up.o_world_sensor[i], atol=1e-9)
        np.testing.assert_allclose(M[:3, 3], up.p_world_sensor_mm[i] * 1e-3, atol=1e-9)


def test_host_port_parsing() -> None:
    assert parse_host_port("127.0.0.1:0", 8765) == ("127.0.0.1", 0)
    with pytest.raises(Exception, match="HOST:PORT"):
        parse_host_port("host:notaport", 8765)


def test_a_websocket_client_subscribes_and_decodes_the_live_channels(sim_recording) -> None:
    websockets = pytest.importorskip("websockets")
    rd = RecordingReader(sim_recording)
    frames, updates = list(rd.frames()), list(rd.map_updates())
    sink = FoxgloveServerSink(rd.config, rd.calibration, host="127.0.0.1", port=0)
    want = {"/circumsense/scene", "/circumsense/zones", "/circumsense/ring0/u0/range", "/circumsense/tf"}
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in want}
    advertised: dict[str, dict] = {}
    subscribed = threading.Event()
    done = threading.Event()
    errors: list[BaseException] = []

    async def client() -> None:
        async with websockets.connect(f"ws://127.0.0.1:{sink.port}", subprotocols=["foxglove.sdk.v1"],
                                      max_size=None) as ws:
            subs: dict[int, str] = {}
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end and not done.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(msg, str):
                    d = json.loads(msg)
                    if d.get("op") == "advertise":
                        for ch in d["channels"]:
                            advertised[ch["topic"]] = ch
                        todo = [ch for ch in d["channels"] if ch["topic"] in want]
                        if todo:
                            ids = [{"id": len(subs) + k + 1, "channelId": ch["id"]} for k, ch in enumerate(todo)]
                            for s, ch in zip(ids, todo, strict=True):
                                subs[s["id"]] = ch["topic"]
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": ids}))
                        if set(subs.values()) >= want:
                            subscribed.set()
                else:
                    op, sub_id, log_time = struct.unpack_from("<BIQ", msg)
                    if op == 1 and sub_id in subs:
                        got[subs[sub_id]].append((log_time, bytes(msg[13:])))
                        if all(len(v) >= 5 for v in got.values()):
                            done.set()

    def run_client() -> None:
        try:
            asyncio.run(client())
        except BaseException as exc:
            errors.append(exc)
            subscribed.set()

    sink.on_step(Step(update=updates[0], frame=frames[0]))  # the channels are made at the first step
    th = threading.Thread(target=run_client, daemon=True)
    th.start()
    try:
        assert subscribed.wait(20), "no advertise/subscribe"
        i = 1
        t_end = time.monotonic() + 20
        while not done.is_set() and time.monotonic() < t_end:
            k = i % len(frames)
            sink.on_step(Step(update=updates[k], frame=frames[k]))
            i += 1
            time.sleep(0.01)
    finally:
        done.set()
        th.join(10)
        sink.close()
    assert not errors, errors
    assert advertised["/circumsense/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert advertised["/circumsense/scene"]["encoding"] == "protobuf"
    assert advertised["/circumsense/zones"]["encoding"] == "json"
    assert all(len(v) >= 5 for v in got.values()), {k: len(v) for k, v in got.items()}
    names = rd.config.unit_names()
    for _, data in got["/circumsense/scene"]:
        assert {e.id for e in SceneUpdate.FromString(data).entities} == {f"map/{n}" for n in names}
    zones = [json.loads(d) for _, d in got["/circumsense/zones"]]
    by_seq = {u.seq: u for u in updates}
    for z in zones:
        assert z["names"] == [Zone(int(v)).name for v in by_seq[z["seq"]].zones]
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    for _, data in got["/circumsense/ring0/u0/range"]:
        r = ts.deserialize_cdr(data, "sensor_msgs/msg/Range")
        assert r.header.frame_id == "ring0/u0" and r.radiation_type == 1
    assert all(len(FrameTransforms.FromString(d).transforms) == 10 for _, d in got["/circumsense/tf"])
    assert all(t > 1_600_000_000 * 10**9 for t, _ in got["/circumsense/scene"])
