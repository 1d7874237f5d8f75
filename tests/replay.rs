//! `replay` of a bag exported from a simulated run: the estimator on the bag's profiles and
//! joint states (float64 points, readings at the controller's rate) gives the loop's
//! estimates to the last bits and the loop's accuracy against the ground truth; a bag whose joints are not the URDF's, or without the profiles' topic, is an
//! error naming it.

use std::path::PathBuf;

use scanservo::ros2::BagReader;
use scanservo::ros2::msg::{PoseStamped, PoseWithCovarianceStamped};
use scanservo::sim::{
    CellModel, Recorder, ReplayTopics, Ros2BagRecorder, Scenario, Scene, replay, simulate_with,
};

fn short() -> Scenario {
    let mut s = Scenario::preset("precision").unwrap();
    s.trajectory.length = 0.02;
    s.run.settle_time = 0.5;
    s
}

fn exported(name: &str, rate: f64) -> PathBuf {
    exported_as(name, rate, false)
}

/// A short `precision` run exported with joint states at `rate`, its points as float64
/// where `float64`.
fn exported_as(name: &str, rate: f64, float64: bool) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("scanservo-replay-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scene = Scene::new(&short()).unwrap();
    let dt = scene.scenario().run.controller_dt;
    let mut bag = Ros2BagRecorder::create(&dir, rate, dt).unwrap();
    if float64 {
        bag = bag.with_float64_points();
    }
    let result = simulate_with(&scene, Some(&mut bag as &mut dyn Recorder), |_| true);
    assert!(result.error.is_none(), "{:?}", result.error);
    dir
}

fn position(p: &scanservo::ros2::msg::Pose) -> [f64; 3] {
    [p.position.x, p.position.y, p.position.z]
}

fn distance_mm(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt() * 1e3
}

/// The replay's `estimates` against the loop's in the bag at `bag`, at the loop's stamps
/// (every 10 ms, each a profile's): how many compared, of how many, and the largest
/// distance (mm).
fn against_the_loop(
    bag: &std::path::Path,
    estimates: &[(f64, nalgebra::Isometry3<f64>)],
) -> (usize, usize, f64) {
    let looped = BagReader::open(bag)
        .unwrap()
        .messages::<PoseWithCovarianceStamped>("/scanservo/estimate")
        .unwrap();
    let mut worst = 0.0f64;
    let mut compared = 0;
    for (t, m) in &looped {
        let i = estimates.partition_point(|(s, _)| *s <= *t as f64 * 1e-9);
        let (at, ours) = estimates[i - 1];
        if (at - *t as f64 * 1e-9).abs() > 1e-9 {
            continue;
        }
        compared += 1;
        let d = distance_mm(position(&m.pose.pose), ours.translation.vector.into());
        worst = worst.max(d);
    }
    (compared, looped.len(), worst)
}

#[test]
fn a_replay_of_an_exported_run_gives_the_loops_estimates() {
    let bag = exported_as("loop", 8000.0, true);
    let cell = CellModel::new(&short()).unwrap();
    let topics = ReplayTopics {
        compare_from: Some(0.5),
        ..ReplayTopics::default()
    };
    let r = replay(&cell, &bag, &topics, &mut |_| true).unwrap();
    let s = &r.summary;
    assert!(s.profiles_read > 4000, "{s:?}");
    assert_eq!(s.registered + s.rejected, s.profiles_read);
    assert_eq!((s.outside_joint_states, s.empty, s.dropouts), (0, 0, 0));
    assert!(s.locked_at_s.is_some_and(|t| t < 0.05), "{s:?}");
    // The bag's /tf_static has the config's base, sensor and mounting, to the last bits.
    let children: Vec<_> = s
        .frames
        .iter()
        .map(|f| (f.parent.as_str(), f.child.as_str()))
        .collect();
    assert_eq!(
        children,
        [
            ("world", "base_link"),
            ("world", "scancontrol"),
            ("iiwa_link_ee", "workpiece")
        ]
    );
    assert!(
        s.frames
            .iter()
            .all(|f| f.offset_mm < 1e-9 && f.offset_deg < 1e-9),
        "{:?}",
        s.frames
    );
    // The precision preset's accuracy, against the truth the bag carries.
    assert!(
        s.truth_compared > 300 && s.max_error_mm.unwrap() < 0.05,
        "{s:?}"
    );
    // Against the loop's own estimates at its stamps (every 10 ms, each a profile's): the
    // same profiles (float64 points), the same joint readings (every controller period),
    // each result in effect 2 ms after its profile in both.
    let (compared, looped, worst) = against_the_loop(&bag, &r.estimates);
    eprintln!("{compared} of the loop's estimates compared: {worst:.3e} mm apart at most");
    assert!(compared > looped * 9 / 10, "{compared} of {looped}");
    // The same to the last bits: a result due at a period's start is taken in that period
    // in both, although a sixth of the stamps (nanoseconds) differ from the loop's own
    // times k·dt in the last bit.
    assert!(worst < 1e-9, "{worst} mm from the loop's estimates");
    let truth = BagReader::open(&bag)
        .unwrap()
        .messages::<PoseStamped>("/sim/ground_truth/workpiece")
        .unwrap();
    assert_eq!(truth.len(), looped);
    std::fs::remove_dir_all(&bag).unwrap();
}

#[test]
fn a_bag_that_does_not_fit_the_cell_is_an_error_or_a_frame_offset_naming_it() {
    let bag = exported("bad", 1000.0);
    let ur10 = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/ur10.toml"));
    let other = Scenario::from_toml(&ur10.unwrap(), "precision").unwrap();
    match CellModel::new(&other) {
        Ok(cell) => {
            let e = replay(&cell, &bag, &ReplayTopics::default(), &mut |_| true).unwrap_err();
            assert!(e.to_string().contains("not all among"), "{e}");
        }
        Err(e) => panic!("the UR10 cell: {e}"),
    }
    let cell = CellModel::new(&short()).unwrap();
    let topics = ReplayTopics {
        profiles: "/nothing".into(),
        ..ReplayTopics::default()
    };
    let e = replay(&cell, &bag, &topics, &mut |_| true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nothing") && e.contains("not in the bag"),
        "{e}"
    );
    let topics = ReplayTopics {
        sensor_frame: "laser".into(),
        ..ReplayTopics::default()
    };
    let e = replay(&cell, &bag, &topics, &mut |_| true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("profile 0") && e.contains("`scancontrol`, not the cell's sensor frame `laser`"),
        "{e}"
    );
    // A config whose sensor sits 2 mm off and turned 0.1 deg from where the bag's
    // /tf_static has it: the replay runs on the config's, and says how far they differ.
    let mut moved = short();
    let (c, s) = (0.1f64.to_radians().cos(), 0.1f64.to_radians().sin());
    let r = moved.poses.sensor.rotation;
    moved.poses.sensor.rotation = [0, 1, 2].map(|i| {
        [
            c * r[i][0] - s * r[i][1],
            s * r[i][0] + c * r[i][1],
            r[i][2],
        ]
    });
    moved.poses.sensor.translation[1] += 0.002;
    let r = replay(
        &CellModel::new(&moved).unwrap(),
        &bag,
        &ReplayTopics::default(),
        &mut |_| true,
    );
    let frames = r.unwrap().summary.frames;
    let sensor = frames.iter().find(|f| f.child == "scancontrol").unwrap();
    assert_eq!(sensor.parent, "world");
    assert!(!sensor.agrees(), "{sensor:?}");
    assert!((sensor.offset_deg - 0.1).abs() < 1e-6, "{sensor:?}");
    // The rotation about the sensor's origin moves it not: the 2 mm are the translation's.
    assert!((sensor.offset_mm - 2.0).abs() < 0.01, "{sensor:?}");
    let others: Vec<_> = frames.iter().filter(|f| f.child != "scancontrol").collect();
    assert!(
        others.len() == 2 && others.iter().all(|f| f.agrees()),
        "{frames:?}"
    );
    std::fs::remove_dir_all(&bag).unwrap();
}

/// A run whose registrar takes one profile at a time (its compute modelled, on a computer
/// four times slower), exported with every profile the scanner delivered and replayed with
/// the same `[loop]`: the replay skips the profiles the loop's busy registrar skipped and
/// gives the loop's estimates to 1e-9 m.
#[test]
fn a_replay_skips_the_profiles_a_busy_registrar_skipped_in_the_loop() {
    let s = Scenario::from_toml(
        "[trajectory]\nlength = 0.02\n[loop]\nsettle_time = 0.5\nicp_latency_measured = true\n\
         icp_one_at_a_time = true\nicp_compute = \"modelled\"\n[estimator.cost]\nscale = 4.0\n",
        "precision",
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("scanservo-replay-busy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scene = Scene::new(&s).unwrap();
    let dt = scene.scenario().run.controller_dt;
    let mut bag = Ros2BagRecorder::create(&dir, 8000.0, dt)
        .unwrap()
        .with_float64_points();
    let run = simulate_with(&scene, Some(&mut bag as &mut dyn Recorder), |_| true);
    assert!(run.error.is_none(), "{:?}", run.error);
    drop(bag);
    let busy = run.summary.faults.busy_profiles;
    assert!(busy > 0, "the loop's registrar was never busy");
    let r = replay(
        &CellModel::new(&s).unwrap(),
        &dir,
        &ReplayTopics::default(),
        &mut |_| true,
    )
    .unwrap();
    // The bag has every profile the scanner delivered; the replay's registrar, on the
    // loop's schedule, is busy for the same ones.
    let sr = &r.summary;
    assert_eq!(sr.busy, busy, "{sr:?}");
    assert_eq!(
        sr.registered + sr.rejected + busy,
        sr.profiles_read,
        "{sr:?}"
    );
    let (compared, looped, worst) = against_the_loop(&dir, &r.estimates);
    eprintln!("{busy} skipped in the loop; {compared} of {looped} compared: {worst:.3e} mm");
    assert!(
        compared > looped * 9 / 10 && worst < 1e-6,
        "{compared} of {looped}: {worst} mm"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The joint state of an arm at rest at 0.3 rad in every joint `names`, stamped `t`.
fn resting(names: &[String], t: f64) -> scanservo::ros2::msg::JointState {
    use scanservo::ros2::msg::{Header, JointState, Time};
    JointState {
        header: Header {
            stamp: Time::from_seconds(t),
            frame_id: String::new(),
        },
        name: names.to_vec(),
        position: vec![0.3; names.len()],
        velocity: vec![],
        effort: vec![],
    }
}

/// A hand-made bag: a profile before the joint states, one empty, one with a NaN point
/// among valid ones, one stamped before the one before it: counted, not registered or with
/// the NaN dropped, the bag unchanged; joint stamps that go back, a truncated file and a
/// cloud without z are errors naming the message, the file or the field.
#[test]
fn profiles_outside_the_joint_states_empty_out_of_order_or_with_nan_are_counted() {
    use scanservo::ros2::BagWriter;
    use scanservo::ros2::msg::{Header, JointState, PointCloud2, Time};

    let cell = CellModel::new(&short()).unwrap();
    let names: Vec<String> = cell
        .nominal
        .joints()
        .iter()
        .map(|j| j.name.clone())
        .collect();
    let write = |name: &str, stamps: &[f64]| {
        let dir =
            std::env::temp_dir().join(format!("scanservo-hand-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut bag = BagWriter::create(&dir).unwrap();
        let clouds = bag.topic::<PointCloud2>("/scancontrol_pointcloud").unwrap();
        let joints = bag.topic::<JointState>("/joint_states").unwrap();
        for &t in stamps {
            bag.write(joints, (t * 1e9) as u64, &resting(&names, t))
                .unwrap();
        }
        let header = |t: f64| Header {
            stamp: Time::from_seconds(t),
            frame_id: "scancontrol".into(),
        };
        let profiles = [
            (0.5, vec![[0.0, 0.0, 0.3f32]]),
            (1.002, vec![]),
            (
                1.004,
                vec![[0.0, 0.01, 0.3], [f32::NAN, 0.0, 0.3], [0.0, -0.01, 0.3]],
            ),
            (1.003, vec![[0.0, 0.01, 0.3]]),
        ];
        for (t, points) in profiles {
            let cloud = PointCloud2::xyz(header(t), points);
            bag.write(clouds, (t * 1e9) as u64, &cloud).unwrap();
        }
        bag.finish().unwrap()
    };
    let good = write("good", &[1.0, 1.001, 1.002, 1.003, 1.004, 1.005]);
    let mcap = std::fs::read_dir(&good)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap();
    let before = std::fs::read(&mcap).unwrap();
    let r = replay(&cell, &good, &ReplayTopics::default(), &mut |_| true).unwrap();
    // Nothing of the input is modified.
    assert_eq!(std::fs::read(&mcap).unwrap(), before);
    let s = &r.summary;
    assert_eq!(
        (s.profiles_read, s.outside_joint_states, s.empty),
        (4, 1, 1),
        "{s:?}"
    );
    assert_eq!(s.out_of_order, 1, "{s:?}");
    assert_eq!(
        (s.points_dropped, s.registered + s.rejected),
        (1, 1),
        "{s:?}"
    );
    assert_eq!(r.estimates.len(), 1);
    let back = write("back", &[1.0, 1.002, 1.001]);
    let e = replay(&cell, &back, &ReplayTopics::default(), &mut |_| true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("joint state 2") && e.contains("not after"),
        "{e}"
    );
    // A truncated file (a recording killed), as a bare .mcap: an error naming it.
    let cut = good.with_extension("cut.mcap");
    std::fs::write(&cut, &before[..before.len() / 2]).unwrap();
    let e = replay(&cell, &cut, &ReplayTopics::default(), &mut |_| true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.mcap"), "{e}");
    // A cloud without z: an error naming the profile and the field.
    let dir = std::env::temp_dir().join(format!("scanservo-hand-noz-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut bag = BagWriter::create(&dir).unwrap();
    let clouds = bag.topic::<PointCloud2>("/scancontrol_pointcloud").unwrap();
    let joints = bag.topic::<JointState>("/joint_states").unwrap();
    let mut cloud = PointCloud2::xyz(
        Header {
            stamp: Time::from_seconds(1.0005),
            frame_id: "scancontrol".into(),
        },
        [[0.0, 0.01, 0.3f32]],
    );
    cloud.fields.pop();
    for t in [1.0, 1.001] {
        bag.write(joints, (t * 1e9) as u64, &resting(&names, t))
            .unwrap();
    }
    bag.write(clouds, 1_000_500_000, &cloud).unwrap();
    let noz = bag.finish().unwrap();
    let e = replay(&cell, &noz, &ReplayTopics::default(), &mut |_| true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("profile 0") && e.contains("no field `z`"), "{e}");
    std::fs::remove_dir_all(&good).unwrap();
    std::fs::remove_dir_all(&back).unwrap();
    std::fs::remove_dir_all(&noz).unwrap();
    std::fs::remove_file(&cut).unwrap();
}

/// Joint states at 125 Hz, 500 Hz and 1 kHz, each stamp jittered by up to 30 % of its
/// period (an arm's driver publishes at its own rate, not in step with the scanner), the
/// readings those of their stamps: what the estimator learns is within 0.01 mm and 0.001 deg
/// of what it learns from the readings of every controller period, over the course's
/// configurations, and so are its estimates (the estimator's output ticked only as often as
/// the profiles come, or less often).
#[test]
fn joint_states_at_lower_rates_with_jitter_give_the_synchronous_calibration() {
    use scanservo::estimation::CalibratingEstimator;
    use scanservo::kinematics::{Data, forward_kinematics};
    use scanservo::ros2::BagWriter;
    use scanservo::ros2::msg::{JointState, PointCloud2};

    let sync = exported("sync", 8000.0);
    let cell = CellModel::new(&short()).unwrap();
    let topics = ReplayTopics::default();
    let reference = replay(&cell, &sync, &topics, &mut |_| true).unwrap();
    let reader = BagReader::open(&sync).unwrap();
    let joints = reader.messages::<JointState>("/joint_states").unwrap();
    let clouds = reader
        .messages::<PointCloud2>("/scancontrol_pointcloud")
        .unwrap();
    let dt = 1.0 / 8000.0;
    let s = &cell.scenario;
    let predictor = |calibration: &scanservo::estimation::Calibration| {
        CalibratingEstimator::new(
            &cell.cell(),
            s.icp,
            s.estimator.calibration,
            Some(calibration),
        )
        .unwrap()
    };
    let synchronous = predictor(reference.calibration.as_ref().unwrap());
    let mut data = Data::new(&cell.nominal);
    for rate in [125.0, 500.0, 1000.0] {
        let dir = std::env::temp_dir().join(format!(
            "scanservo-replay-rate{rate}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let mut bag = BagWriter::create(&dir).unwrap();
        let cloud_topic = bag.topic::<PointCloud2>("/scancontrol_pointcloud").unwrap();
        let joint_topic = bag.topic::<JointState>("/joint_states").unwrap();
        let end = joints.last().unwrap().1.header.stamp.seconds();
        let mut picked = Vec::new();
        for k in 0.. {
            // A deterministic jitter within ±30 % of the period (a golden-ratio sequence).
            let jitter = ((k as f64 * 0.618_034).fract() - 0.5) * 0.6 / rate;
            let t = (k as f64 / rate + jitter).max(0.0);
            if t > end {
                break;
            }
            // The reading of the controller period nearest that time, at its own stamp.
            let i = ((t / dt).round() as usize).min(joints.len() - 1);
            if picked.last() != Some(&i) {
                picked.push(i);
            }
        }
        // Profiles and joint states in stamp order, as a recorder receives them.
        let (mut c, mut j) = (clouds.iter().peekable(), picked.iter().peekable());
        loop {
            let next_joint = j.peek().map(|&&i| joints[i].0);
            let cloud_first = match (c.peek(), next_joint) {
                (Some((tc, _)), Some(tj)) => *tc <= tj,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (None, None) => break,
            };
            if cloud_first {
                let (tc, cloud) = c.next().unwrap();
                bag.write(cloud_topic, *tc, cloud).unwrap();
            } else {
                let i = *j.next().unwrap();
                bag.write(joint_topic, joints[i].0, &joints[i].1).unwrap();
            }
        }
        let dir = bag.finish().unwrap();
        let r = replay(&cell, &dir, &topics, &mut |_| true).unwrap();
        let sr = &r.summary;
        // Only the profiles after the last joint state (within two periods) lack
        // readings to pair with.
        assert_eq!(
            sr.registered + sr.rejected + sr.outside_joint_states,
            sr.profiles_read,
            "{rate} Hz: {sr:?}"
        );
        assert!(
            sr.outside_joint_states as f64 <= 2e3 / rate + 1.0,
            "{rate} Hz: {sr:?}"
        );
        assert!(sr.locked_at_s.is_some(), "{rate} Hz: {sr:?}");
        let learnt = predictor(r.calibration.as_ref().unwrap());
        let (mut mm, mut deg) = (0.0f64, 0.0f64);
        for (_, m) in joints.iter().step_by(80) {
            let fk = forward_kinematics(&cell.nominal, &mut data, &m.position).unwrap();
            let a = synchronous.geometric_correction(&fk).unwrap();
            let b = learnt.geometric_correction(&fk).unwrap();
            let d = a.inverse() * b;
            mm = mm.max(d.translation.vector.norm() * 1e3);
            deg = deg.max(d.rotation.angle().to_degrees());
        }
        eprintln!(
            "{rate} Hz: {} joint states, {mm:.2e} mm, {deg:.2e} deg",
            picked.len()
        );
        assert!(mm < 0.01 && deg < 1e-3, "{rate} Hz: {mm} mm, {deg} deg");
        // The estimates themselves, after the first half second: against the synchronous
        // replay's (a millisecond apart), interpolated to each estimate's time.
        let sync_estimates = &reference.estimates;
        let mut worst = 0.0f64;
        for (t, pose) in r.estimates.iter().filter(|(t, _)| *t >= 0.5) {
            let i = sync_estimates.partition_point(|(s, _)| s <= t);
            let Some(((ta, a), (tb, b))) = sync_estimates
                .get(i.wrapping_sub(1))
                .zip(sync_estimates.get(i))
            else {
                continue;
            };
            let w = (t - ta) / (tb - ta);
            let at_t = a.translation.vector.lerp(&b.translation.vector, w);
            worst = worst.max((pose.translation.vector - at_t).norm() * 1e3);
        }
        eprintln!("{rate} Hz: estimates within {worst:.2e} mm of the synchronous ones");
        assert!(
            worst < 0.01,
            "{rate} Hz: the estimates {worst} mm from the synchronous ones"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
    std::fs::remove_dir_all(&sync).unwrap();
}

/// examples/cell.toml, the template of a cell's config, is the UR10 cell of
/// examples/ur10.toml without its simulation: a bag of that run replays with it to the
/// run's accuracy, every frame of the bag's /tf_static as the template has it.
#[test]
fn the_cell_template_replays_a_bag_of_its_cell() {
    let root = env!("CARGO_MANIFEST_DIR");
    let read = |name: &str| std::fs::read_to_string(format!("{root}/examples/{name}")).unwrap();
    let short = "\n[trajectory]\nlength = 0.02\n";
    let mut run = Scenario::from_toml(&(read("ur10.toml") + short), "precision").unwrap();
    let mut cell = Scenario::from_toml(&(read("cell.toml") + short), "precision").unwrap();
    for s in [&mut run, &mut cell] {
        s.robot.urdf = format!("{root}/{}", s.robot.urdf);
        s.run.settle_time = 0.5;
    }
    let dir = std::env::temp_dir().join(format!("scanservo-replay-cell-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scene = Scene::new(&run).unwrap();
    let mut bag = Ros2BagRecorder::create(&dir, 1000.0, run.run.controller_dt).unwrap();
    let result = simulate_with(&scene, Some(&mut bag as &mut dyn Recorder), |_| true);
    assert!(result.error.is_none(), "{:?}", result.error);
    let r = replay(
        &CellModel::new(&cell).unwrap(),
        &dir,
        &ReplayTopics::default(),
        &mut |_| true,
    );
    let s = r.unwrap().summary;
    let frames: Vec<_> = s
        .frames
        .iter()
        .map(|f| (f.parent.as_str(), f.child.as_str()))
        .collect();
    assert_eq!(
        frames,
        [
            ("world", "base_link"),
            ("world", "scancontrol"),
            ("tool0", "workpiece")
        ]
    );
    assert!(s.frames.iter().all(|f| f.agrees()), "{:?}", s.frames);
    assert!(s.locked_at_s.is_some() && s.truth_compared > 100, "{s:?}");
    assert!(
        s.max_error_mm.unwrap() < 0.05 && s.max_error_deg.unwrap() < 0.05,
        "{s:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
