"""The Foxglove view, read by Foxglove's own tools and by a protocol client of ours.

The MCAP file reads with the official `mcap` reader and every message decodes with the
protobuf descriptors the file carries (mcap-protobuf-support); the /tf tree reproduces the
errors of /metrics, which equal the in-memory recording. The live view (`simulate(...,
live=True)` and `scanservo run --live`) speaks the Foxglove WebSocket protocol
(https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md): a client of ours,
written from the spec, subscribes, decodes with the advertised descriptors, sees the pace,
and two clients, one leaving early and one never reading, neither stop nor stall the run.
"""

import base64
import json
import math
import os
import signal
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import scanservo
from conftest import require_cli, require_module

mcap_reader = require_module("mcap.reader")
mcap_protobuf = require_module("mcap_protobuf.decoder")
ws_client = require_module("websockets.sync.client")
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402

# 0.02 m at the preset's speed after 0.5 s at rest: about 3.5 s simulated.
SHORT = {"trajectory": {"length": 0.02}, "loop": {"settle_time": 0.5}}
OUR_SCHEMAS = {"/metrics": "metrics.Metrics", "/icp": "icprun.IcpRun"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_mcap(path):
    """topic -> list of (log_time ns, schema name, decoded message)."""
    topics = {}
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_protobuf.DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
            topics.setdefault(channel.topic, []).append((message.log_time, schema.name, decoded))
    return topics


# --- poses from /tf, as 4x4 matrices -------------------------------------------------------


def matrix(tf) -> np.ndarray:
    x, y, z, w = tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
    return m


def in_world(transforms, frame: str) -> np.ndarray:
    """The pose of `frame` in W, walking the tree of one /tf message."""
    by_child = {t.child_frame_id: t for t in transforms}
    pose = np.eye(4)
    while frame != "W":
        t = by_child[frame]
        pose = matrix(t) @ pose
        frame = t.parent_frame_id
    return pose


def frame_error(a: np.ndarray, b: np.ndarray):
    mm = np.linalg.norm(a[:3, 3] - b[:3, 3]) * 1e3
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return mm, math.degrees(math.acos(min(1.0, max(-1.0, cos))))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("foxglove") / "run.mcap"
    # The precision preset: its estimator has a covariance (the /estimate ellipsoid).
    result = scanservo.simulate(SHORT, preset="precision", mcap=path)
    return result, read_mcap(path)


def test_every_channel_has_a_foxglove_or_our_own_protobuf_schema(recorded):
    result, topics = recorded
    assert set(topics) == {
        "/tf", "/scan", "/workpiece", "/path", "/estimate", "/robot", "/metrics", "/icp",
        "/events",
    }
    for topic, messages in topics.items():
        (name,) = {name for _, name, _ in messages}
        if topic in OUR_SCHEMAS:
            assert name == OUR_SCHEMAS[topic]
        else:
            assert name.startswith("foxglove."), (topic, name)
    n = len(result.time)
    assert [len(topics[t]) for t in ("/tf", "/metrics")] == [n, n]
    assert len(topics["/robot"]) == 1  # revolute joints: the skeleton once, moved by /tf
    assert len(topics["/icp"]) == len(result.icp)
    # /scan keeps a profile per sample period at most (the precision preset scans at 1 kHz).
    kept, last = [], -math.inf
    for r in result.icp:
        if r["time_s"] >= last + 0.01 * (1 - 1e-9):
            kept.append(r["time_s"])
            last = r["time_s"]
    assert len(result.icp) > 5 * len(kept) > 0
    np.testing.assert_allclose([t * 1e-9 for t, _, _ in topics["/scan"]], kept, atol=1e-9)
    assert len(topics["/workpiece"]) == 1
    assert len(topics["/path"]) == 1  # the whole course, once


def test_metrics_equal_the_recording(recorded):
    result, topics = recorded
    metrics = [m for _, _, m in topics["/metrics"]]
    for name in ("total_error_mm", "control_error_deg", "pose_estimation_error_mm",
                 "model_error_deg", "path_speed_mm_s"):
        np.testing.assert_array_equal([getattr(m, name) for m in metrics], getattr(result, name))
    np.testing.assert_array_equal([m.time_s for m in metrics], result.time)
    np.testing.assert_array_equal(np.array([list(m.torques_nm) for m in metrics]), result.torques)
    log_times = [t for t, _, _ in topics["/metrics"]]
    np.testing.assert_allclose(np.array(log_times) * 1e-9, result.time, atol=1e-9)
    icp = [m for _, _, m in topics["/icp"]]
    assert [m.points for m in icp] == [r["points"] for r in result.icp]
    assert [m.status for m in icp] == [r["status"] for r in result.icp]


def test_the_tf_tree_reproduces_the_recorded_errors(recorded):
    """K̃ = W→B→E→O_real→K, K = W→O·K, K̂ = W→O→O_est·K and T from /tf alone give the
    model, estimation and total errors that /metrics holds."""
    _, topics = recorded
    metrics = {t: m for t, _, m in topics["/metrics"]}
    checked = 0
    for t, _, tf in topics["/tf"][::37]:
        m = metrics[t]
        transforms = list(tf.transforms)
        assert all(t == tr.timestamp.seconds * 10**9 + tr.timestamp.nanos for tr in transforms)
        iso_o_k = matrix(next(tr for tr in transforms if tr.child_frame_id == "K"))
        real = in_world(transforms, "K")
        nominal = in_world(transforms, "O") @ iso_o_k
        estimated = in_world(transforms, "O_est") @ iso_o_k
        tool = in_world(transforms, "T")
        for (mm, deg), name in [
            (frame_error(real, nominal), "model_error"),
            (frame_error(real, estimated), "pose_estimation_error"),
            (frame_error(real, tool), "total_error"),
        ]:
            assert mm == pytest.approx(getattr(m, name + "_mm"), abs=1e-9), name
            assert deg == pytest.approx(getattr(m, name + "_deg"), abs=2e-6), name
        checked += 1
    assert checked > 5


def test_the_skeleton_joins_the_link_origins(recorded):
    """Each segment of /robot, fixed in its parent's frame, ends at the child's origin at
    every sampled time (the links' /tf poses)."""
    _, topics = recorded
    (_, _, skeleton), = topics["/robot"]
    assert len(skeleton.entities) == 8  # base → 7 links → flange
    for _, _, tf in topics["/tf"][::53]:
        transforms = list(tf.transforms)
        children = ["iiwa_link_%d" % k for k in range(1, 8)] + ["E"]
        for e, child in zip(skeleton.entities, children):
            assert e.frame_locked
            end = e.lines[0].points[1]
            at = in_world(transforms, e.frame_id) @ np.array([end.x, end.y, end.z, 1.0])
            np.testing.assert_allclose(at[:3], in_world(transforms, child)[:3, 3], atol=1e-12)


def test_the_estimate_ellipsoid_matches_its_sigma(recorded):
    """The 3σ ellipsoid's longest axis is 6 σ_max times the magnification; σ_max is what
    /metrics reports (both from the estimator's covariance)."""
    _, topics = recorded
    metrics = {t: m for t, _, m in topics["/metrics"]}
    ellipsoids = [(t, u) for t, _, u in topics["/estimate"] if u.entities[0].spheres]
    outlines = [u.entities[0] for _, _, u in topics["/estimate"] if u.entities[0].lines]
    assert len(outlines) == 1 and outlines[0].frame_id == "O_est"
    assert len(outlines[0].lines[0].points) == 24  # the 12 edges of the workpiece's box
    assert len(ellipsoids) > len(topics["/metrics"]) // 2
    for t, update in ellipsoids:
        size = update.entities[0].spheres[0].size
        longest = max(size.x, size.y, size.z)
        sigma_mm = metrics[t].estimate_sigma_mm
        assert longest == pytest.approx(6 * sigma_mm * 1e-3 * scanservo.ELLIPSOID_MAGNIFICATION,
                                        rel=1e-9)
    assert all(math.isfinite(metrics[t].estimate_sigma_deg) for t, _ in ellipsoids)


def test_events_are_log_messages():
    config = {**SHORT, "faults": {"dropouts": {"windows": [[0.6, 0.9]]}}}
    path_dir = os.environ.get("TMPDIR", "/tmp")
    path = os.path.join(path_dir, f"scanservo-events-{os.getpid()}.mcap")
    result = scanservo.simulate(config, preset="precision", mcap=path)
    logs = [m for _, _, m in read_mcap(path)["/events"]]
    os.remove(path)
    events = result.summary["faults"]["events"]
    assert len(logs) == len(events) >= 2
    assert any("dropout" in m.message for m in logs)
    # Foxglove's Log levels: INFO 2, WARNING 3.
    assert {m.level for m in logs} <= {2, 3}
    assert all(m.name == "scanservo" for m in logs)


# --- the live view ---------------------------------------------------------------------------


def message_class(name: str, schema_b64: str):
    """The protobuf class of `name` from an advertised FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file
    pool, pending = descriptor_pool.DescriptorPool(), list(files)
    while pending:  # dependencies first, in whatever order the set lists them
        left = []
        for fd in pending:
            try:
                pool.Add(fd)
            except TypeError:
                left.append(fd)
        assert len(left) < len(pending), "unresolvable descriptors"
        pending = left
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


class Client:
    """A Foxglove WebSocket client: subscribes to `topics`, decodes what arrives."""

    def __init__(self, port: int, topics, read: bool = True, leave_after: int = 0):
        self.port, self.topics, self.read, self.leave_after = port, topics, read, leave_after
        self.messages = []  # (wall time, topic, log time ns, decoded)
        self.times = []  # (wall time, broadcast server time ns)
        self.subscribed = threading.Event()
        self.error = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _connect(self):
        for _ in range(3000):
            try:
                return ws_client.connect(f"ws://127.0.0.1:{self.port}", max_size=None,
                                         subprotocols=["foxglove.sdk.v1"])
            except OSError:
                time.sleep(0.02)
        raise RuntimeError(f"nothing listens on port {self.port}")

    def _run(self):
        try:
            with self._connect() as ws:
                assert ws.subprotocol == "foxglove.sdk.v1"
                channels = {}
                while len(channels) < 8:
                    frame = ws.recv(timeout=10)
                    if isinstance(frame, bytes):
                        continue  # a Time broadcast of a run already going
                    op = json.loads(frame)
                    if op["op"] == "advertise":
                        channels.update({c["id"]: c for c in op["channels"]})
                subs = {}
                for k, c in enumerate(c for c in channels.values() if c["topic"] in self.topics):
                    assert c["encoding"] == c["schemaEncoding"] == "protobuf"
                    subs[k + 1] = (c["topic"], message_class(c["schemaName"], c["schema"]))
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": k, "channelId": c["id"]} for k, c in
                    zip(subs, (c for c in channels.values() if c["topic"] in self.topics))
                ]}))
                self.subscribed.set()
                if not self.read:
                    time.sleep(3600)
                while True:
                    frame = ws.recv(timeout=10)
                    now = time.monotonic()
                    if isinstance(frame, str):
                        continue
                    if frame[0] == 1:  # MessageData: subscription u32, log time u64, payload
                        sub, log_time = struct.unpack_from("<IQ", frame, 1)
                        topic, cls = subs[sub]
                        self.messages.append((now, topic, log_time, cls.FromString(frame[13:])))
                    elif frame[0] == 2:  # Time: u64 ns
                        self.times.append((now, struct.unpack_from("<Q", frame, 1)[0]))
                    if self.leave_after and len(self.messages) >= self.leave_after:
                        return
        except Exception as e:  # noqa: BLE001 - the end of the run closes the connection
            self.error = e


def last_metrics_time(client) -> float:
    return max(m.time_s for _, topic, _, m in client.messages if topic == "/metrics")


def test_live_view_serves_two_clients_at_the_paced_rate():
    port, speed = free_port(), 2.0
    done = {}

    def run():
        done["started"] = time.monotonic()
        done["result"] = scanservo.simulate(SHORT, live=True, port=port, speed=speed)

    sim = threading.Thread(target=run)
    sim.start()
    a = Client(port, {"/tf", "/metrics"})
    leaver = Client(port, {"/tf", "/metrics", "/scan"}, leave_after=40)
    deaf = Client(port, {"/tf", "/metrics", "/scan", "/workpiece"}, read=False)
    for c in (a, leaver, deaf):
        assert c.subscribed.wait(30), c.error
    sim.join(timeout=300)
    assert not sim.is_alive(), "the run stalled"
    a.thread.join(timeout=30)
    result = done["result"]
    # The reading client got decodable /tf and /metrics to the end of the run.
    tf = [m for _, topic, _, m in a.messages if topic == "/tf"]
    assert len(tf) > 50 and all(len(m.transforms) == 15 for m in tf)
    assert last_metrics_time(a) >= result.time[-1] - 0.1
    # The one that left got its share and nothing stopped.
    assert len(leaver.messages) >= 40
    # Paced: a sample of simulated time t is sent no sooner than t / speed after the run
    # began (a slow machine or a late client can only make it later; unpaced, this run
    # would be over in a fraction of that).
    w1, t1 = a.times[-1]
    assert t1 * 1e-9 >= 3.0 and t1 * 1e-9 <= speed * (w1 - done["started"])
    # Times broadcast are the messages' clock.
    metrics_ns = {log_time for _, topic, log_time, _ in a.messages if topic == "/metrics"}
    broadcast = {ns for _, ns in a.times if ns >= min(metrics_ns)}  # once subscribed
    assert len(broadcast) > 50 and broadcast <= metrics_ns


def test_cli_live_view_stops_cleanly_on_ctrl_c(tmp_path):
    cli = require_cli()
    port = free_port()
    proc = subprocess.Popen(
        [cli, "run", "--live", "--port", str(port), "--speed", "1", "--quiet", "--out",
         str(tmp_path)],
        stderr=subprocess.PIPE, text=True,
    )
    client = Client(port, {"/tf", "/metrics"})
    assert client.subscribed.wait(60), client.error
    deadline = time.monotonic() + 60
    while not client.messages and time.monotonic() < deadline:
        time.sleep(0.05)
    assert client.messages, client.error
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    # The MCAP written alongside is finished and holds what ran.
    topics = read_mcap(tmp_path / "run.mcap")
    assert len(topics["/tf"]) > 0 and not (tmp_path / "run.mcap.tmp").exists()
    assert "interrupted" in err


def test_live_arguments_are_checked():
    with pytest.raises(ValueError, match="speed"):
        scanservo.simulate(SHORT, live=True, port=free_port(), speed=0.0)
    with pytest.raises(ValueError, match="port"):
        scanservo.simulate(SHORT, live=True, port=70000)
    with pytest.raises(ValueError, match="live=True"):
        scanservo.simulate(SHORT, speed=3.0)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(OSError, match="cannot serve"):
            scanservo.simulate(SHORT, live=True, port=taken.getsockname()[1])


def test_the_layout_shows_recorded_topics_fields_and_frames(recorded):
    """docs/foxglove-layout.json: every plotted path is a /metrics field, every 3D topic
    and the followed frame are recorded, every panel is placed once."""
    root = Path(__file__).resolve().parents[2]
    layout = json.loads((root / "docs" / "foxglove-layout.json").read_text())
    _, topics = recorded
    fields = set(topics["/metrics"][0][2].DESCRIPTOR.fields_by_name)
    panels = layout["configById"]
    paths = [p["value"] for k, c in panels.items() if k.startswith("Plot!") for p in c["paths"]]
    assert len(paths) >= 6
    for path in paths:
        topic, field = path.split(".", 1)
        assert topic == "/metrics" and field in fields, path
    scene = panels["3D!scene"]
    assert set(scene["topics"]) <= set(topics)
    frames = {tr.child_frame_id for tr in topics["/tf"][0][2].transforms} | {"W"}
    assert scene["followTf"] in frames and scene["layers"]["grid"]["frameId"] in frames

    def placed(node):
        if isinstance(node, str):
            return [node]
        return placed(node["first"]) + placed(node["second"])

    assert sorted(placed(layout["layout"])) == sorted(panels)
