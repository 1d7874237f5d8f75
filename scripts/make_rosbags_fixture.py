#!/usr/bin/env python3
"""Writes crates/ros2/tests/data/rosbags_humble/: a small rosbag2 bag in MCAP written by
the `rosbags` package (its own writer, CDR serialiser and ROS 2 Humble type store), the
foreign-writer fixture of crates/ros2/tests/foreign.rs. Its content is fixed here and there:

  /scancontrol_pointcloud  sensor_msgs/msg/PointCloud2: 2 clouds of 3 points (float32 x, y,
                           z and an intensity), the second with a NaN point; frame scancontrol
  /joint_states            sensor_msgs/msg/JointState: 3 messages of joints a, b

  pip install rosbags && python3 scripts/make_rosbags_fixture.py
"""

import shutil
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

OUT = Path(__file__).resolve().parent.parent / "crates/ros2/tests/data/rosbags_humble"


def main():
    store = get_typestore(Stores.ROS2_HUMBLE)
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    PointField = store.types["sensor_msgs/msg/PointField"]
    PointCloud2 = store.types["sensor_msgs/msg/PointCloud2"]
    JointState = store.types["sensor_msgs/msg/JointState"]
    if OUT.exists():
        shutil.rmtree(OUT)
    with Writer(OUT, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        cloud = writer.add_connection("/scancontrol_pointcloud", PointCloud2.__msgtype__, typestore=store)
        joints = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=store)
        fields = [
            PointField(name=n, offset=o, datatype=7, count=1)
            for n, o in (("x", 0), ("y", 4), ("z", 8), ("intensity", 12))
        ]
        for k in range(2):
            pts = np.array(
                [[0.01 * k, 0.02, 0.3, 1.0], [0.04, np.nan if k else 0.05, 0.3, 2.0], [0.07, 0.08, 0.31, 3.0]],
                dtype="<f4",
            )
            t = 1_000_000_000 + k * 1_000_000
            msg = PointCloud2(
                header=Header(stamp=Time(sec=1, nanosec=k * 1_000_000), frame_id="scancontrol"),
                height=1, width=3, fields=fields, is_bigendian=False, point_step=16, row_step=48,
                data=np.frombuffer(pts.tobytes(), dtype=np.uint8), is_dense=False,
            )
            writer.write(cloud, t, store.serialize_cdr(msg, PointCloud2.__msgtype__))
        for k in range(3):
            t = 1_000_000_000 + k * 800_000
            msg = JointState(
                header=Header(stamp=Time(sec=1, nanosec=k * 800_000), frame_id=""),
                name=["a", "b"],
                position=np.array([0.5 + k, -1.0 * k]),
                velocity=np.array([0.1, 0.2]),
                effort=np.array([3.0, -4.0 * k]),
            )
            writer.write(joints, t, store.serialize_cdr(msg, JointState.__msgtype__))


if __name__ == "__main__":
    main()
