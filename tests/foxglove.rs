//! The Foxglove recording reads back with the mcap crate and decodes with the SDK's own
//! message types: every topic, the configured message counts and Foxglove's schema names;
//! an interrupted run still leaves a readable file. (py/tests/test_foxglove.py reads it with
//! the official Python reader, decodes our own schemas from the file's descriptors and
//! checks the live view.)

use std::collections::BTreeMap;

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, Log, PointCloud, SceneUpdate};
use scanservo::sim::{FoxgloveRecorder, Scenario, Scene, simulate_with};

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
        let schema = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        assert_eq!(m.channel.message_encoding, "protobuf");
        assert_eq!(
            m.channel.schema.as_ref().map(|s| s.encoding.as_str()),
            Some("protobuf")
        );
        topics
            .entry(m.channel.topic.clone())
            .or_insert((schema, 0))
            .1 += 1;
    }
    topics
}

/// A short run recorded to a fresh `run.mcap` in a directory named after `name`.
fn recorded_run(
    name: &str,
    progress: impl FnMut(f64) -> bool,
) -> (std::path::PathBuf, scanservo::sim::RunResult) {
    let dir = std::env::temp_dir().join(format!("scanservo-mcap-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let scene = Scene::new(&short_scenario()).unwrap();
    let mut rec = FoxgloveRecorder::mcap(&path).unwrap();
    let r = simulate_with(&scene, Some(&mut rec), progress);
    (path, r)
}

#[test]
fn recording_has_every_topic_with_the_configured_counts() {
    let (path, r) = recorded_run("counts", |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    assert!(!path.with_extension("mcap.tmp").exists());
    let topics = read(&path);
    let samples = r.recording.time_s.len();
    let scans = r.recording.icp.len();
    assert_eq!(
        topics["/tf"],
        ("foxglove.FrameTransforms".to_string(), samples)
    );
    // The iiwa's joints are all revolute: its skeleton is sent once, fixed in the links.
    assert_eq!(topics["/robot"], ("foxglove.SceneUpdate".to_string(), 1));
    assert_eq!(topics["/metrics"].1, samples);
    assert_eq!(topics["/scan"], ("foxglove.PointCloud".to_string(), scans));
    assert_eq!(topics["/icp"].1, scans);
    assert_eq!(
        topics["/workpiece"],
        ("foxglove.SceneUpdate".to_string(), 1)
    );
    assert_eq!(samples, r.summary.controller_steps.div_ceil(80));
}

#[test]
fn an_interrupted_run_leaves_a_readable_file() {
    let (path, r) = recorded_run("interrupted", |f| f < 0.3);
    assert!(r.error.is_some());
    let topics = read(&path);
    assert_eq!(topics["/tf"].1, r.recording.time_s.len());
    assert!(topics["/scan"].1 > 0);
}

#[test]
fn messages_carry_the_recorded_values() {
    let (path, r) = recorded_run("values", |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let scene = Scene::new(&short_scenario()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (mut tfs, mut scans, mut meshes, mut outlines, mut courses) = (0, 0, 0, 0, 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/tf" => {
                let list = FrameTransforms::decode(&m.data[..]).unwrap().transforms;
                assert_eq!(list.len(), 15);
                let children: std::collections::BTreeSet<&str> =
                    list.iter().map(|t| t.child_frame_id.as_str()).collect();
                assert_eq!(children.len(), 15, "{children:?}");
                for t in &list {
                    let stamp = t.timestamp.unwrap();
                    let ns = u64::from(stamp.sec()) * 1_000_000_000 + u64::from(stamp.nsec());
                    assert_eq!(ns, m.log_time);
                    let q = t.rotation.unwrap();
                    let norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
                    assert!((norm - 1.0).abs() < 1e-12, "{norm}");
                }
                tfs += 1;
            }
            "/scan" => {
                let cloud = PointCloud::decode(&m.data[..]).unwrap();
                assert_eq!((cloud.frame_id.as_str(), cloud.point_stride), ("S", 12));
                assert_eq!(cloud.fields.len(), 3);
                let n = cloud.data.len();
                assert!(n > 0 && n.is_multiple_of(12), "{n} bytes of points");
                // The points are the profile's: in the scanner's fan plane (z = 0 in S).
                for p in cloud.data.chunks_exact(12) {
                    let z = f32::from_le_bytes(p[8..12].try_into().unwrap());
                    assert!(z.abs() < 1e-6, "{z}");
                }
                scans += 1;
            }
            "/workpiece" => {
                let update = SceneUpdate::decode(&m.data[..]).unwrap();
                let (entity, model) = (&update.entities[0], &update.entities[0].models[0]);
                assert_eq!(
                    (model.media_type.as_str(), entity.frame_id.as_str()),
                    ("model/stl", "O_real")
                );
                // Binary STL: 84 header bytes, then 50 per triangle.
                let n = model.data.len();
                assert!(n > 84 && (n - 84).is_multiple_of(50), "{n} bytes of STL");
                meshes += 1;
            }
            "/path" => {
                // The whole course, a point every millimetre, from its start to its end.
                let update = SceneUpdate::decode(&m.data[..]).unwrap();
                let (e, strip) = (&update.entities[0], &update.entities[0].lines[0]);
                assert_eq!(e.frame_id, "O_real");
                let course = scene.course();
                let samples = (course.length / 1e-3).ceil() as usize + 1;
                assert_eq!(strip.points.len(), samples);
                let ends = [(0, 0.0), (samples - 1, course.length)];
                for (i, p) in ends {
                    let want = course.path.frame(p).position;
                    let got = &strip.points[i];
                    let got = nalgebra::Vector3::new(got.x, got.y, got.z);
                    assert!((got - want).norm() < 1e-12, "point {i}");
                }
                courses += 1;
            }
            "/estimate" => {
                // The thesis's estimator has no covariance: the outline only, once.
                let update = SceneUpdate::decode(&m.data[..]).unwrap();
                let e = &update.entities[0];
                assert_eq!(
                    (e.frame_id.as_str(), e.lines[0].points.len()),
                    ("O_est", 24)
                );
                outlines += 1;
            }
            _ => {}
        }
    }
    assert_eq!(tfs, r.recording.time_s.len());
    // Profiles at 20 Hz, samples at 100 Hz: every profile is on /scan.
    assert_eq!(scans, r.recording.icp.len());
    assert_eq!((meshes, outlines, courses), (1, 1, 1));
}

#[test]
fn events_of_faults_and_the_estimator_are_recorded() {
    let dir = std::env::temp_dir().join(format!("scanservo-mcap-events-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let mut scenario = short_scenario();
    scenario.faults.dropouts.windows = vec![[0.5, 0.7], [1.2, 1.4]];
    scenario.faults.slips = vec![scanservo::sim::SlipConfig {
        at: 1.5,
        translation: [0.0, 0.0, -5e-4],
        rotation_deg: [0.0; 3],
    }];
    let scene = Scene::new(&scenario).unwrap();
    let mut rec = FoxgloveRecorder::mcap(&path).unwrap();
    let r = simulate_with(&scene, Some(&mut rec), |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let events = &r.summary.faults.events;
    // Two dropouts (began, ended) and the slip (the thesis's estimator has no lock to
    // report).
    assert_eq!(events.len(), 5, "{events:?}");
    assert_eq!(
        read(&path)["/events"],
        ("foxglove.Log".to_string(), events.len())
    );
    let bytes = std::fs::read(&path).unwrap();
    let kinds: Vec<String> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/events")
        .map(|m| Log::decode(&m.data[..]).unwrap().message)
        .collect();
    for kind in ["dropout: profiles stopped", "dropout over", "slipped"] {
        assert!(
            kinds.iter().any(|k| k.contains(kind)),
            "{kind} missing from {kinds:?}"
        );
    }
    assert_eq!(r.summary.faults.dropouts.len(), 2);
}

/// The bundled iiwa URDF with visuals added: a box on the base, a cylinder with a named
/// material, a capsule, an STL mesh under `package://` on the flange link (merged into
/// link 7 by its fixed joint), a missing mesh and a format Foxglove does not draw.
fn urdf_with_visuals(dir: &std::path::Path) -> (std::path::PathBuf, Vec<u8>) {
    let visual = |origin: &str, geometry: &str, material: &str| {
        format!("<visual><origin {origin}/><geometry>{geometry}</geometry>{material}</visual>")
    };
    let mut text = scanservo::kinematics::IIWA14_URDF.to_string();
    let add = |text: &mut String, link: &str, visual: String| {
        let open = format!("<link name=\"{link}\">");
        assert!(text.contains(&open), "{link}");
        *text = text.replacen(&open, &format!("{open}{visual}"), 1);
    };
    add(
        &mut text,
        "iiwa_link_0",
        visual(
            "xyz=\"0.1 0 0.05\" rpy=\"0 0 0.5\"",
            "<box size=\"0.2 0.1 0.05\"/>",
            "<material name=\"blue\"><color rgba=\"0 0 1 1\"/></material>",
        ),
    );
    add(
        &mut text,
        "iiwa_link_3",
        visual(
            "xyz=\"0 0 0.1\" rpy=\"0.3 0 0\"",
            "<cylinder radius=\"0.05\" length=\"0.2\"/>",
            "<material name=\"red\"/>",
        ),
    );
    add(
        &mut text,
        "iiwa_link_4",
        visual(
            "xyz=\"0 0 0\"",
            "<capsule radius=\"0.04\" length=\"0.1\"/>",
            "",
        ),
    );
    add(
        &mut text,
        "iiwa_link_5",
        visual("xyz=\"0 0 0\"", "<mesh filename=\"missing.dae\"/>", ""),
    );
    add(
        &mut text,
        "iiwa_link_6",
        visual("xyz=\"0 0 0\"", "<mesh filename=\"link6.ply\"/>", ""),
    );
    text = text.replacen(
        "<link name=\"iiwa_link_ee\"/>",
        &format!(
            "<link name=\"iiwa_link_ee\">{}</link><material name=\"red\"><color rgba=\"1 0 0 1\"/></material>",
            visual(
                "xyz=\"0 0 0.01\"",
                "<mesh filename=\"package://toolpkg/meshes/tool.stl\" scale=\"0.001 0.001 0.001\"/>",
                ""
            )
        ),
        1,
    );
    let package = dir.join("toolpkg");
    std::fs::create_dir_all(package.join("meshes")).unwrap();
    std::fs::create_dir_all(package.join("urdf")).unwrap();
    let mut stl = Vec::new();
    scanservo::mesh::Mesh::sphere(10.0, 2)
        .unwrap()
        .write_stl(&mut stl, 1.0)
        .unwrap();
    std::fs::write(package.join("meshes/tool.stl"), &stl).unwrap();
    let urdf = package.join("urdf/robot.urdf");
    std::fs::write(&urdf, text).unwrap();
    (urdf, stl)
}

#[test]
fn the_urdf_visuals_are_drawn_in_their_link_frames() {
    let dir = std::env::temp_dir().join(format!("scanservo-visuals-{}", std::process::id()));
    let (urdf, stl) = urdf_with_visuals(&dir);
    let mut scenario = short_scenario();
    scenario.robot.urdf = urdf.display().to_string();
    let path = dir.join("run.mcap");
    let scene = Scene::new(&scenario).unwrap();
    let mut rec = FoxgloveRecorder::mcap(&path).unwrap();
    let r = simulate_with(&scene, Some(&mut rec), |_| true);
    assert!(r.error.is_none(), "{:?}", r.error);
    let bytes = std::fs::read(&path).unwrap();
    let mut visuals = BTreeMap::new();
    let mut warnings = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/robot" => {
                for e in SceneUpdate::decode(&m.data[..]).unwrap().entities {
                    if e.id.starts_with("visual/") {
                        assert!(e.frame_locked);
                        visuals.insert(e.id.clone(), e);
                    }
                }
            }
            "/events" => warnings.push(Log::decode(&m.data[..]).unwrap().message),
            _ => {}
        }
    }
    let position = |p: &Option<foxglove::messages::Pose>| {
        let v = p.as_ref().unwrap().position.unwrap();
        [v.x, v.y, v.z]
    };
    let base = &visuals["visual/iiwa_link_0"];
    assert_eq!(base.frame_id, "B");
    assert_eq!(position(&base.cubes[0].pose), [0.1, 0.0, 0.05]);
    let q = base.cubes[0].pose.unwrap().orientation.unwrap();
    assert!((q.z - (0.25f64).sin()).abs() < 1e-15 && (q.w - (0.25f64).cos()).abs() < 1e-15);
    let s = base.cubes[0].size.unwrap();
    assert_eq!([s.x, s.y, s.z], [0.2, 0.1, 0.05]);
    let c = base.cubes[0].color.unwrap();
    assert_eq!([c.r, c.g, c.b, c.a], [0.0, 0.0, 1.0, 1.0]);
    // The named material of link 3 is the robot-level one.
    let link3 = &visuals["visual/iiwa_link_3"];
    assert_eq!(link3.frame_id, "iiwa_link_3");
    let c = link3.cylinders[0].color.unwrap();
    assert_eq!([c.r, c.g, c.b], [1.0, 0.0, 0.0]);
    let s = link3.cylinders[0].size.unwrap();
    assert_eq!([s.x, s.y, s.z], [0.1, 0.1, 0.2]);
    // A capsule: a cylinder and its two end spheres.
    let link4 = &visuals["visual/iiwa_link_4"];
    assert_eq!((link4.cylinders.len(), link4.spheres.len()), (1, 2));
    assert_eq!(position(&link4.spheres[1].pose), [0.0, 0.0, 0.05]);
    // The flange link hangs off link 7 by its fixed joint (0.0724 m along z).
    let tool = &visuals["visual/iiwa_link_ee"];
    assert_eq!(tool.frame_id, "iiwa_link_7");
    let z = position(&tool.models[0].pose)[2];
    assert!((z - 0.0824).abs() < 1e-15, "{z}");
    assert_eq!(
        (tool.models[0].media_type.as_str(), &tool.models[0].data[..]),
        ("model/stl", &stl[..])
    );
    assert_eq!(tool.models[0].scale.unwrap().x, 0.001);
    // The missing mesh is left to the app by its URL; the unknown format is not drawn.
    let link5 = &visuals["visual/iiwa_link_5"].models[0];
    assert!(link5.data.is_empty() && link5.url == "missing.dae");
    assert!(!visuals.contains_key("visual/iiwa_link_6"));
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("1 mesh file(s) not found")),
        "{warnings:?}"
    );
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("iiwa_link_6") && w.contains("link6.ply")),
        "{warnings:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
