//! The MCAP recording reads back with the mcap crate: every topic, the configured message
//! counts and Foxglove's schema names; an interrupted run still leaves a readable file.

use std::collections::BTreeMap;

use scanservo::sim::{base64, simulate_with, McapRecorder, Scenario, Scene};

fn short_scenario() -> Scenario {
    let mut s = Scenario::preset("estimation").unwrap();
    s.trajectory.length = 0.02;
    s.run.settle_time = 0.5;
    s
}

fn read(path: &std::path::Path) -> BTreeMap<String, (String, usize)> {
    let bytes = std::fs::read(path).unwrap();
    let mut topics: BTreeMap<String, (String, usize)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        serde_json::from_slice::<serde_json::Value>(&m.data).expect("every message is JSON");
        topics.entry(m.channel.topic.clone()).or_insert((schema, 0)).1 += 1;
    }
    topics
}

#[test]
fn recording_has_every_topic_with_the_configured_counts() {
    let dir = std::env::temp_dir().join(format!("scanservo-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let scene = Scene::new(&short_scenario()).unwrap();
    let mut rec = McapRecorder::create(&path).unwrap();
    let r = simulate_with(&scene, Some(&mut rec), |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    assert!(!path.with_extension("mcap.tmp").exists());
    let topics = read(&path);
    let samples = r.recording.time_s.len();
    let scans = r.recording.icp.len();
    assert_eq!(topics["/tf"], ("foxglove.FrameTransforms".to_string(), samples));
    assert_eq!(topics["/robot"], ("foxglove.SceneUpdate".to_string(), samples));
    assert_eq!(topics["/metrics"].1, samples);
    assert_eq!(topics["/scan"], ("foxglove.PointCloud".to_string(), scans));
    assert_eq!(topics["/icp"].1, scans);
    assert_eq!(topics["/workpiece"], ("foxglove.SceneUpdate".to_string(), 1));
    assert_eq!(samples, (r.summary.controller_steps + 79) / 80);
}

#[test]
fn an_interrupted_run_leaves_a_readable_file() {
    let dir = std::env::temp_dir().join(format!("scanservo-mcap-int-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let scene = Scene::new(&short_scenario()).unwrap();
    let mut rec = McapRecorder::create(&path).unwrap();
    let r = simulate_with(&scene, Some(&mut rec), |f| f < 0.3);
    assert!(r.error.is_some());
    let topics = read(&path);
    assert_eq!(topics["/tf"].1, r.recording.time_s.len());
    assert!(topics["/scan"].1 > 0);
}

#[test]
fn base64_matches_rfc_4648_vectors() {
    for (plain, coded) in [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE="), ("foobar", "Zm9vYmFy")] {
        assert_eq!(base64(plain.as_bytes()), coded);
    }
}
