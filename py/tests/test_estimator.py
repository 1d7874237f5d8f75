"""The estimators as Python objects, and `scanservo.replay`.

A short `precision` run is exported as a ROS 2 bag (joint states at the controller's 8 kHz).
`scanservo.replay` of it gives the loop's accuracy against the bag's ground truth. The same
bag read by a foreign reader (`rosbags`, its own CDR and Humble type store), the cell's
geometry taken from its `/tf_static`, and a `CalibratingEstimator` driven by hand from
those readings (numpy interpolation of the joint states, a tick at every joint stamp) gives
replay's estimates to the nanometre: the object is the estimator of the CLI, fed by what a
notebook reads of a real cell's recording."""

import numpy as np
import pytest

import scanservo
from conftest import require_module

rosbag2 = require_module("rosbags.rosbag2")
typesys = require_module("rosbags.typesys")
pd = require_module("pandas")

SHORT = {"trajectory": {"length": 0.02}, "loop": {"settle_time": 0.5}}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("estimator") / "cell"
    scanservo.simulate(SHORT, preset="precision", ros2_bag=path, joint_state_rate=8000.0)
    return path


def seconds(header):
    # As the Rust reader: sec + nanosec * 1e-9.
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def read(bag):
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    out = {}
    with rosbag2.Reader(bag) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype))
    return out


def matrix(translation, rotation):
    x, y, z, w = rotation.x, rotation.y, rotation.z, rotation.w
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [translation.x, translation.y, translation.z]
    return m


def workpiece():
    """The precision preset's workpiece in O: its generator's mesh, offset."""
    w = scanservo.default_config("precision")["workpiece"]
    g = w["generator"]
    mesh = scanservo.Mesh.workpiece(triangles=g["triangles"], tessellation=g["tessellation"])
    return scanservo.Mesh(mesh.vertices + np.asarray(w["offset"]), mesh.faces)


def test_replay_returns_the_estimates_as_a_dataframe(bag):
    df = scanservo.replay(bag, config=SHORT, compare_from=0.5)
    assert list(df.columns) == ["t", "x", "y", "z", "qx", "qy", "qz", "qw"]
    s = df.attrs["summary"]
    assert s["profiles_read"] > 2000 and s["registered"] + s["rejected"] == s["profiles_read"]
    assert len(df) == s["profiles_read"]
    assert np.all(np.diff(df["t"]) > 0)
    np.testing.assert_allclose(np.linalg.norm(df[["qx", "qy", "qz", "qw"]], axis=1), 1, atol=1e-12)
    # The loop's accuracy, against the ground truth the bag carries.
    assert s["truth_compared"] > 300 and s["max_error_mm"] < 0.05, s
    assert df.attrs["calibration"]["twists"], df.attrs["calibration"].keys()


def test_a_bag_written_by_rosbags_replays_to_the_same_estimates(bag, tmp_path):
    """The same recording written by a foreign writer (rosbags: its own rosbag2 folder,
    MCAP writer and CDR serialiser), the profiles re-laid as a scanCONTROL driver lays
    them (x, y, z and an intensity, 16 bytes a point): the same estimates, to the bit."""
    writer_mod = require_module("rosbags.rosbag2")
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    PointField = store.types["sensor_msgs/msg/PointField"]
    PointCloud2 = store.types["sensor_msgs/msg/PointCloud2"]
    foreign = tmp_path / "foreign"
    with rosbag2.Reader(bag) as reader, writer_mod.Writer(
        foreign, version=8, storage_plugin=writer_mod.StoragePlugin.MCAP
    ) as writer:
        out = {}
        for c in reader.connections:
            if c.topic in ("/scancontrol_pointcloud", "/joint_states"):
                out[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        fields = [PointField(name=n, offset=o, datatype=7, count=1)
                  for n, o in (("x", 0), ("y", 4), ("z", 8), ("intensity", 12))]
        for connection, t, raw in reader.messages():
            if connection.id not in out:
                continue
            msg = store.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == "/scancontrol_pointcloud":
                xyz = np.frombuffer(msg.data.tobytes(), "<f4").reshape(-1, 3)
                points = np.hstack([xyz, np.full((len(xyz), 1), 7.0, "<f4")])
                msg = PointCloud2(
                    header=msg.header, height=1, width=len(points), fields=fields,
                    is_bigendian=False, point_step=16, row_step=16 * len(points),
                    data=np.frombuffer(points.tobytes(), np.uint8), is_dense=True)
            writer.write(out[connection.id], t, store.serialize_cdr(msg, connection.msgtype))
    ours = scanservo.replay(bag, config=SHORT)
    theirs = scanservo.replay(foreign, config=SHORT)
    pd.testing.assert_frame_equal(ours, theirs, check_exact=True)
    s, f = ours.attrs["summary"], theirs.attrs["summary"]
    assert f["truth_compared"] == 0 and s["registered"] == f["registered"]


def test_replay_names_what_is_wrong(bag, tmp_path):
    with pytest.raises(OSError, match="does not exist"):
        scanservo.replay(tmp_path / "nothing")
    with pytest.raises(ValueError, match="not in the bag"):
        scanservo.replay(bag, config=SHORT, profiles_topic="/nope")
    with pytest.raises(ValueError, match="nope"):
        scanservo.replay(bag, config={"estimator": {"nope": 1}})


def cell_from_tf(topics, as_matrix=False):
    """The base, sensor and workpiece frames of the bag's /tf_static: [x, y, z, qx, qy, qz,
    qw] as the message has them, or 4x4."""
    (tf,) = topics["/tf_static"]
    def pose(t):
        p, r = t.transform.translation, t.transform.rotation
        return matrix(p, r) if as_matrix else np.array([p.x, p.y, p.z, r.x, r.y, r.z, r.w])
    by_child = {t.child_frame_id: pose(t) for t in tf.transforms}
    return by_child["base_link"], by_child["scancontrol"], by_child["workpiece"]


def test_an_estimator_driven_by_hand_gives_replays_estimates(bag):
    topics = read(bag)
    base, sensor, held = cell_from_tf(topics)
    robot = scanservo.Robot.iiwa14()
    est = scanservo.CalibratingEstimator(
        robot, workpiece(), sensor_pose=sensor, base_pose=base, object_pose=held)
    assert isinstance(est, scanservo.Estimator) and "profiles=0" in repr(est)
    joints = topics["/joint_states"]
    assert list(joints[0].name) == [f"iiwa_joint_{i}" for i in range(1, 8)]
    jt = np.array([seconds(m.header) for m in joints])
    jq = np.array([m.position for m in joints])
    jtau = np.array([m.effort for m in joints])
    clouds = [(seconds(c.header), np.frombuffer(c.data.tobytes(), "<f4").reshape(-1, 3))
              for c in topics["/scancontrol_pointcloud"]]

    def at(t):
        i = np.searchsorted(jt, t, side="right")
        a, b = (i - 1, i) if i < len(jt) else (i - 1, i - 1)
        w = 0.0 if a == b else (t - jt[a]) / (jt[b] - jt[a])
        return jq[a] + w * (jq[b] - jq[a]), jtau[a] + w * (jtau[b] - jtau[a])

    estimates, events, next_cloud = [], [], 0
    for k, t in enumerate(jt):
        pending = False
        while next_cloud < len(clouds) and clouds[next_cloud][0] <= t:
            stamp, points = clouds[next_cloud]
            q, tau = at(stamp)
            record = est.add_profile(stamp, points.astype(np.float64), q, tau, frame=next_cloud)
            if record["event"] is not None:
                events.append(record["event"]["kind"])
            next_cloud += 1
            pending = True
        out = est.tick(t, jq[k], jtau[k])
        if pending:
            estimates.append((t, out["workpiece"]))
    assert est.profiles == len(clouds) and "locked_on" in events
    assert est.locked_at is not None and est.locked_at < 0.05

    # Each result in effect at once and every profile registered, as the object applies
    # them (the loop's, and so replay's, 2 ms `icp_latency` set to 0, its registrar
    # keeping up), within the object's budget: the preset's, one scan period.
    keeping_up = {"icp_latency": 0.0, "icp_latency_measured": False,
                  "icp_one_at_a_time": False, "icp_compute": "measured"}
    at_once = {**SHORT, "loop": {**SHORT["loop"], **keeping_up},
               "estimator": {"budget_us": 1000.0}}
    df = scanservo.replay(bag, config=at_once)
    assert len(df) == len(estimates)
    np.testing.assert_array_equal(df["t"], [t for t, _ in estimates])
    ours = np.array([m[:3, 3] for _, m in estimates])
    # The same estimator on the same numbers: the same to the last bit or two.
    np.testing.assert_allclose(ours, df[["x", "y", "z"]], rtol=0, atol=1e-12)
    assert est.accepted == df.attrs["summary"]["registered"]
    # What it learnt is replay's, and starts a later estimator.
    c = est.calibration()
    np.testing.assert_allclose(c["twists"], df.attrs["calibration"]["twists"], atol=1e-12)
    later = scanservo.CalibratingEstimator(robot, workpiece(), sensor, base, held, start=c)
    twists, sd = later.identified()
    assert twists.shape == sd.shape == (8, 6)
    np.testing.assert_allclose(twists, np.asarray(c["twists"]).reshape(8, 6), atol=1e-15)


def test_a_filtering_estimator_locks_on_and_corrects(bag):
    topics = read(bag)
    base, sensor, held = cell_from_tf(topics, as_matrix=True)
    est = scanservo.FilteringEstimator(
        scanservo.Robot.iiwa14(), scanservo.IcpTarget(workpiece()), sensor, base, held,
        dt=1e-3)
    joints = topics["/joint_states"][::8]
    truth = {seconds(m.header): m.pose for m in topics["/sim/ground_truth/workpiece"]}
    clouds = iter(topics["/scancontrol_pointcloud"])
    cloud = next(clouds)
    for m in joints:
        t = seconds(m.header)
        while cloud is not None and seconds(cloud.header) <= t:
            points = np.frombuffer(cloud.data.tobytes(), "<f4").reshape(-1, 3)
            est.add_profile(seconds(cloud.header), points, m.position, m.effort)
            cloud = next(clouds, None)
        out = est.tick(t, m.position, m.effort)
        if t in truth:
            last = (out, truth[t])
    out, real = last
    error_mm = np.linalg.norm(out["workpiece"][:3, 3] - [
        real.position.x, real.position.y, real.position.z]) * 1e3
    nominal_mm = np.linalg.norm(out["nominal"][:3, 3] - out["workpiece"][:3, 3]) * 1e3
    # The thesis's estimator: about a tenth of a millimetre against the millimetres of model
    # error it corrects.
    assert error_mm < 0.3 < nominal_mm, (error_mm, nominal_mm)
    # One more period at the last tick's time: the filter's one step further.
    final = est.tick(t, m.position, m.effort)["correction"]
    c = est.correction(m.position)
    np.testing.assert_allclose(c[:3, :3] @ c[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(c, final, atol=1e-5)


def test_bad_input_names_the_argument(bag):
    robot = scanservo.Robot.iiwa14()
    target = scanservo.IcpTarget(workpiece())
    eye = np.eye(4)
    with pytest.raises(TypeError, match="target"):
        scanservo.CalibratingEstimator(robot, "part.stl", eye)
    with pytest.raises(ValueError, match="sensor_pose"):
        scanservo.CalibratingEstimator(robot, target, np.zeros((4, 4)))
    with pytest.raises(ValueError, match="base_pose.*norm 0"):
        scanservo.CalibratingEstimator(robot, target, eye, base_pose=np.zeros(7))
    with pytest.raises(TypeError, match="object_pose"):
        scanservo.CalibratingEstimator(robot, target, eye, object_pose="identity")
    with pytest.raises(TypeError, match="prior.*unknown key nope"):
        scanservo.CalibratingEstimator(robot, target, eye, prior={"nope": 1.0})
    with pytest.raises(TypeError, match="unknown key tolerance"):
        scanservo.CalibratingEstimator(robot, target, eye, icp={"tolerance": 1.0})
    with pytest.raises(ValueError, match="budget_us"):
        scanservo.CalibratingEstimator(robot, target, eye, budget_us=-1.0)
    with pytest.raises(ValueError, match="start"):
        scanservo.CalibratingEstimator(robot, target, eye, start={"twists": "no"})
    with pytest.raises(ValueError, match="b0"):
        scanservo.FilteringEstimator(robot, target, eye, b0=0.0)
    est = scanservo.CalibratingEstimator(robot, target, eye)
    q = np.zeros(7)
    with pytest.raises(ValueError, match="`q` must have length 7"):
        est.add_profile(0.0, np.zeros((3, 3)), np.zeros(6))
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        est.add_profile(0.0, np.zeros((3, 2)), q)
    with pytest.raises(ValueError, match="`tau` must have length 7"):
        est.tick(0.0, q, np.zeros(3))
    # A profile of NaN beams only: no points, not registered, and no error.
    record = est.add_profile(0.0, np.full((5, 3), np.nan), q)
    assert record["points"] == 0 and not record["accepted"]
    with pytest.raises(ValueError, match="after the last one"):
        est.add_profile(0.0, np.zeros((3, 3)), q)
    with pytest.raises(ValueError, match="frame counter"):
        est.add_profile(0.1, np.zeros((3, 3)), q, frame=0)
    est.tick(0.2, q)
    with pytest.raises(ValueError, match="not before the last"):
        est.tick(0.1, q)


def test_a_float64_export_holds_the_float32_ones_to_the_bit(bag, tmp_path):
    """`ros2_float64=True`: the same run's profiles as float64 fields (24 bytes a point),
    whose float32 roundings are the default export's points."""
    path = tmp_path / "f64"
    scanservo.simulate(SHORT, preset="precision", ros2_bag=path, joint_state_rate=8000.0,
                       ros2_float64=True)
    wide = read(path)["/scancontrol_pointcloud"]
    narrow = read(bag)["/scancontrol_pointcloud"]
    assert len(wide) == len(narrow)
    for a, b in zip(wide[::500], narrow[::500]):
        assert [(f.name, f.offset, f.datatype) for f in a.fields] == [
            ("x", 0, 8), ("y", 8, 8), ("z", 16, 8)]
        assert a.point_step == 24 and a.width == b.width
        x64 = np.frombuffer(a.data.tobytes(), "<f8").reshape(-1, 3)
        x32 = np.frombuffer(b.data.tobytes(), "<f4").reshape(-1, 3)
        np.testing.assert_array_equal(x64.astype(np.float32), x32)
