"""`scanservo run --ros2-bag`, read by two foreign readers: `rosbags` (its own rosbag2 and
MCAP readers, and its own CDR deserialiser with ROS 2 Humble's type store, not our message
definitions) and the official `mcap` reader with `mcap-ros2-support` (which decodes with the
ros2msg schemas the file carries, ours). Both see every message as written: the topics and
counts of metadata.yaml, the joint readings of the run's own recording, each profile's
points as many as its registration had, stamps equal to log times."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import require_cli, require_module

rosbag2 = require_module("rosbags.rosbag2")
typesys = require_module("rosbags.typesys")
mcap_reader = require_module("mcap.reader")
mcap_ros2 = require_module("mcap_ros2.decoder")

# A short `precision` run: 0.02 m of course after 0.5 s at rest, joint states at 500 Hz.
SHORT = '[trajectory]\nlength = 0.02\n[loop]\nsettle_time = 0.5\n'
TOPICS = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/scanservo/course": "nav_msgs/msg/Path",
    "/scancontrol_pointcloud": "sensor_msgs/msg/PointCloud2",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/scanservo/estimate": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/sim/ground_truth/workpiece": "geometry_msgs/msg/PoseStamped",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cli = require_cli()
    tmp = tmp_path_factory.mktemp("bag")
    config = tmp / "short.toml"
    config.write_text(SHORT)
    bag = tmp / "cell"
    subprocess.run(
        [cli, "run", "--preset", "precision", "--config", str(config), "--quiet", "--no-mcap",
         "--out", str(tmp / "out"), "--ros2-bag", str(bag), "--joint-state-rate", "500"],
        check=True,
    )
    recording = json.loads((tmp / "out" / "recording.json").read_text())
    return bag, recording


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def read_rosbags(bag):
    """topic -> [(log time, message)], with rosbags' Humble type store."""
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    out = {}
    with rosbag2.Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        for connection, t, raw in reader.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((t, msg))
    return types, counts, out


def test_the_bag_reads_with_rosbags_as_written(run):
    bag, recording = run
    assert (bag / "metadata.yaml").exists() and not bag.with_name("cell.partial").exists()
    types, counts, topics = read_rosbags(bag)
    assert types == TOPICS
    assert {k: len(v) for k, v in topics.items()} == counts
    for topic, messages in topics.items():
        times = [t for t, _ in messages]
        assert times == sorted(times), topic
        for t, m in messages:
            header = getattr(m, "header", None)
            if header is not None and topic != "/scanservo/course":
                assert stamp_ns(header) == t, topic
    # Joint states at 500 Hz (every 16 periods at 8 kHz): the readings the run recorded.
    joints = topics["/joint_states"]
    assert joints[1][0] - joints[0][0] == 2_000_000
    assert list(joints[0][1].name) == [f"iiwa_joint_{i}" for i in range(1, 8)]
    by_time = {t: m for t, m in joints}
    matched = 0
    n = recording["joints"]
    q_rows = np.asarray(recording["q"]).reshape(-1, n)
    for t, q in zip(recording["time_s"], q_rows):
        m = by_time.get(round(t * 1e9))
        if m is not None:
            np.testing.assert_array_equal(m.position, q)
            assert len(m.velocity) == len(m.effort) == 7
            matched += 1
    assert matched >= len(recording["time_s"]) // 2
    # Every profile, its valid points in the sensor frame as float32 x, y, z.
    clouds = topics["/scancontrol_pointcloud"]
    assert len(clouds) == len(recording["icp"])
    for (t, cloud), record in zip(clouds, recording["icp"]):
        assert t == round(record["time_s"] * 1e9)
        assert cloud.header.frame_id == "scancontrol"
        assert [(f.name, f.offset, f.datatype, f.count) for f in cloud.fields] == [
            ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)]
        assert (cloud.height, cloud.point_step, cloud.is_bigendian) == (1, 12, False)
        assert cloud.width == record["points"] and len(cloud.data) == 12 * cloud.width
    points = np.frombuffer(clouds[-1][1].data.tobytes(), dtype="<f4").reshape(-1, 3)
    assert np.all(np.isfinite(points)) and 0.05 < np.linalg.norm(points, axis=1).mean() < 1.0
    # The static frames, and the estimate: a unit quaternion, a symmetric covariance.
    (_, tf), = topics["/tf_static"]
    assert {(x.header.frame_id, x.child_frame_id) for x in tf.transforms} >= {
        ("world", "base_link"), ("world", "scancontrol"), ("world", "tool")}
    for _, e in topics["/scanservo/estimate"]:
        q = e.pose.pose.orientation
        assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1) < 1e-12
        c = np.asarray(e.pose.covariance).reshape(6, 6)
        np.testing.assert_allclose(c, c.T, atol=1e-30)
    (_, course), = topics["/scanservo/course"]
    assert course.header.frame_id == "workpiece" and len(course.poses) >= 20


def test_the_bag_decodes_with_its_own_schemas_as_with_rosbags(run):
    """mcap-ros2-support parses the ros2msg text we wrote and decodes every message to the
    values rosbags' Humble definitions give."""
    bag, _ = run
    _, _, expected = read_rosbags(bag)
    seen = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_ros2.DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
            assert schema.name == TOPICS[channel.topic]
            seen.setdefault(channel.topic, []).append((message.log_time, decoded))
    assert {k: len(v) for k, v in seen.items()} == {k: len(v) for k, v in expected.items()}
    (_, a), (_, b) = seen["/joint_states"][3], expected["/joint_states"][3]
    assert list(a.position) == list(b.position) and list(a.effort) == list(b.effort)
    (_, a), (_, b) = seen["/scancontrol_pointcloud"][-1], expected["/scancontrol_pointcloud"][-1]
    assert bytes(a.data) == b.data.tobytes() and a.width == b.width
    (_, a), (_, b) = seen["/scanservo/estimate"][-1], expected["/scanservo/estimate"][-1]
    assert list(a.pose.covariance) == list(b.pose.covariance)
    assert a.pose.pose.position.x == b.pose.pose.position.x


def test_an_existing_folder_is_never_overwritten(run, tmp_path):
    bag, _ = run
    before = sorted(p.name for p in bag.iterdir())
    done = subprocess.run(
        [require_cli(), "run", "--preset", "precision", "--quiet", "--no-mcap",
         "--out", str(tmp_path), "--ros2-bag", str(bag)],
        capture_output=True, text=True,
    )
    assert done.returncode != 0 and "exists already" in done.stderr, done.stderr
    assert sorted(p.name for p in bag.iterdir()) == before


def test_simulate_writes_the_same_bag_from_python(tmp_path):
    """`scanservo.simulate(ros2_bag=...)` writes the bag the CLI does: the same topics and
    counts (the run is deterministic), and refuses a joint-state rate above the controller's."""
    import scanservo

    config = {"trajectory": {"length": 0.02}, "loop": {"settle_time": 0.5}}
    bag = tmp_path / "py_bag"
    scanservo.simulate(config, preset="precision", ros2_bag=bag, joint_state_rate=500)
    types, counts, _ = read_rosbags(bag)
    assert types == TOPICS and counts["/joint_states"] > 0
    with pytest.raises(ValueError, match="joint_state_rate"):
        scanservo.simulate(config, preset="precision", ros2_bag=tmp_path / "b", joint_state_rate=1e5)
