//! `scanservo replay`: an estimator on a recorded ROS 2 bag (docs/ros2.md), nothing
//! simulated.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use anyhow::Context;
use clap::Args;
use scanservo::sim::{CellModel, ReplayTopics, replay, write_estimates};

use crate::commands::run::load_scenario;
use crate::console::{ctrl_c_flag, finish_progress, progress_bar, write_json};

/// The arguments of `scanservo replay`.
#[derive(Args)]
pub(crate) struct ReplayArgs {
    /// The bag: a rosbag2 folder (metadata.yaml and its MCAP files) or a bare .mcap file.
    pub(crate) bag: PathBuf,
    /// The cell: scenario TOML on top of --preset (robot, poses.base, poses.sensor,
    /// workpiece, estimator, icp, scanner.beams).
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Preset the config's keys go on top of.
    #[arg(long, default_value = "precision")]
    pub(crate) preset: String,
    /// Output directory: replay.json, calibration.json and the bag `estimates`.
    #[arg(long, default_value = "out/replay")]
    pub(crate) out: PathBuf,
    /// Topic of the profiles (sensor_msgs/msg/PointCloud2).
    #[arg(long, default_value = "/scancontrol_pointcloud")]
    pub(crate) profiles_topic: String,
    /// Topic of the joint readings (sensor_msgs/msg/JointState).
    #[arg(long, default_value = "/joint_states")]
    pub(crate) joints_topic: String,
    /// Topic of a simulated run's ground truth (geometry_msgs/msg/PoseStamped), if any.
    #[arg(long, default_value = "/sim/ground_truth/workpiece")]
    pub(crate) truth_topic: String,
    /// The frame the profiles must be in (their header's frame_id); "" accepts any.
    #[arg(long, default_value = "scancontrol")]
    pub(crate) sensor_frame: String,
    /// Compare with the ground truth from this time on (s; default: the scenario's
    /// trajectory.t_init, as summary.json does).
    #[arg(long)]
    pub(crate) compare_from: Option<f64>,
}

/// Replays the bag of `args` and writes what came out.
pub(crate) fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let scenario = load_scenario(args.config.as_deref(), &args.preset)?;
    let cell = CellModel::new(&scenario)?;
    let topics = ReplayTopics {
        profiles: args.profiles_topic.clone(),
        joints: args.joints_topic.clone(),
        truth: args.truth_topic.clone(),
        sensor_frame: args.sensor_frame.clone(),
        compare_from: args.compare_from,
    };
    let bag_dir = args.out.join("estimates");
    if bag_dir.exists() {
        anyhow::bail!(
            "{} exists already: replay writes its estimates as a new bag",
            bag_dir.display()
        );
    }
    eprintln!("scanservo: replaying {} ...", args.bag.display());
    let interrupted = ctrl_c_flag()?;
    let result = replay(&cell, &args.bag, &topics, &mut |fraction| {
        progress_bar(fraction, "of the joint states");
        !interrupted.load(Ordering::Relaxed)
    });
    finish_progress();
    let result = result.with_context(|| format!("replaying {}", args.bag.display()))?;
    std::fs::create_dir_all(&args.out)?;
    write_estimates(&bag_dir, &result.estimates)?;
    let summary = write_json(&args.out, "replay.json", &result.summary)?;
    if let Some(c) = &result.calibration {
        write_json(&args.out, "calibration.json", c)?;
    }
    let s = &result.summary;
    eprintln!(
        "{} profiles: {} registered, {} rejected, {} outside the joint states, {} empty, \
         {} out of order, {} while the registrar was busy; {} points dropped (not finite); \
         {} dropouts; first lock-on {}",
        s.profiles_read,
        s.registered,
        s.rejected,
        s.outside_joint_states,
        s.empty,
        s.out_of_order,
        s.busy,
        s.points_dropped,
        s.dropouts,
        s.locked_at_s
            .map_or("none".to_string(), |t| format!("at {t:.3} s"))
    );
    for f in s.frames.iter().filter(|f| !f.agrees()) {
        eprintln!(
            "warning: the bag's /tf_static has `{}` in `{}` {:.3} mm / {:.4} deg from the \
             config's pose; the replay used the config's",
            f.child, f.parent, f.offset_mm, f.offset_deg
        );
    }
    if let (Some(mm), Some(deg)) = (s.max_error_mm, s.max_error_deg) {
        eprintln!(
            "against the bag's ground truth from {} s ({} stamps): {mm:.4} mm / {deg:.4} deg",
            args.compare_from.unwrap_or(cell.scenario.trajectory.t_init),
            s.truth_compared
        );
    }
    eprintln!(
        "written {}, {}{}",
        summary.display(),
        bag_dir.display(),
        if result.calibration.is_some() {
            ", calibration.json"
        } else {
            ""
        }
    );
    Ok(())
}
