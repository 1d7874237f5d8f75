//! A bag written by a foreign writer, the `rosbags` package (its own rosbag2 writer, MCAP
//! and CDR, ROS 2 Humble's types; `scripts/make_rosbags_fixture.py` made
//! `tests/data/rosbags_humble`), reads as that script wrote it.

use std::path::Path;

use scanservo_ros2::msg::{JointState, PointCloud2};
use scanservo_ros2::{BagReader, cloud_points};

fn bag() -> BagReader {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rosbags_humble");
    BagReader::open(&dir).unwrap()
}

#[test]
fn a_rosbags_bag_has_its_topics_and_counts() {
    let topics = bag().topics().unwrap();
    let got: Vec<(&str, &str, usize)> = topics
        .iter()
        .map(|t| (t.name.as_str(), t.type_name.as_str(), t.count))
        .collect();
    assert_eq!(
        got,
        vec![
            ("/scancontrol_pointcloud", "sensor_msgs/msg/PointCloud2", 2),
            ("/joint_states", "sensor_msgs/msg/JointState", 3),
        ]
    );
}

#[test]
fn a_rosbags_bag_decodes_as_written() {
    let bag = bag();
    let joints = bag.messages::<JointState>("/joint_states").unwrap();
    for (k, (t, m)) in joints.iter().enumerate() {
        let k32 = k as u32;
        assert_eq!(*t, 1_000_000_000 + u64::from(k32) * 800_000);
        assert_eq!(
            (m.header.stamp.sec, m.header.stamp.nanosec),
            (1, k32 * 800_000)
        );
        assert_eq!(m.name, vec!["a", "b"]);
        assert_eq!(m.position, vec![0.5 + k as f64, -(k as f64)]);
        assert_eq!(m.velocity, vec![0.1, 0.2]);
        assert_eq!(m.effort, vec![3.0, -4.0 * k as f64]);
    }
    let clouds = bag
        .messages::<PointCloud2>("/scancontrol_pointcloud")
        .unwrap();
    assert_eq!(clouds.len(), 2);
    let f = |v: f32| f64::from(v);
    for (k, (_, cloud)) in clouds.iter().enumerate() {
        assert_eq!(cloud.header.frame_id, "scancontrol");
        assert_eq!(
            (cloud.width, cloud.point_step, cloud.fields.len()),
            (3, 16, 4)
        );
        let read = cloud_points(cloud).unwrap();
        let first = [f(0.01 * k as f32), f(0.02), f(0.3)];
        let last = [f(0.07), f(0.08), f(0.31)];
        if k == 0 {
            assert_eq!(read.points, vec![first, [f(0.04), f(0.05), f(0.3)], last]);
            assert_eq!(read.dropped, 0);
        } else {
            assert_eq!(read.points, vec![first, last]);
            assert_eq!(read.dropped, 1);
        }
    }
}
