//! `scanservo run`: the closed loop of a scenario, its summary, recording, plot and MCAP.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use scanservo::sim::{
    FoxgloveRecorder, LiveOptions, PRESETS, Recorder, Recorders, Ros2BagRecorder, RunResult,
    Scenario, Scene, simulate_with,
};

use crate::console::{
    ctrl_c_flag, duration_text, finish_progress, print_summary, progress_bar, write_json,
};

/// The arguments of `scanservo run`.
#[derive(Args)]
pub(crate) struct RunArgs {
    /// Scenario TOML (keys on top of the preset; see `scanservo config`).
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Preset: estimation, no-estimation, pd, ideal, noise-only, model-error-only, precision, realistic.
    #[arg(long, default_value = "estimation")]
    pub(crate) preset: String,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub(crate) out: PathBuf,
    /// No progress bar and no table.
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Do not write run.mcap.
    #[arg(long)]
    pub(crate) no_mcap: bool,
    /// Serve the run live to the Foxglove app (WebSocket on --host:--port), paced to
    /// --speed times real time; run.mcap is written as well unless --no-mcap.
    #[arg(long)]
    pub(crate) live: bool,
    /// Live view: simulated seconds per second (the run goes no faster).
    #[arg(long, default_value_t = 1.0, requires = "live")]
    pub(crate) speed: f64,
    /// Live view: port (0: any free port).
    #[arg(long, default_value_t = 8765, requires = "live")]
    pub(crate) port: u16,
    /// Live view: address to listen on (0.0.0.0 admits other machines).
    #[arg(long, default_value = "127.0.0.1", requires = "live")]
    pub(crate) host: String,
    /// Also write the run as a ROS 2 bag (rosbag2 folder with metadata.yaml and MCAP) in
    /// this new folder (docs/ros2.md).
    #[arg(long, value_name = "DIR")]
    pub(crate) ros2_bag: Option<PathBuf>,
    /// ROS 2 bag: joint states per second (at most the controller's rate).
    #[arg(long, default_value_t = 1000.0, requires = "ros2_bag")]
    pub(crate) joint_state_rate: f64,
    /// ROS 2 bag: the profiles' points as float64 (the simulated points to the bit) instead
    /// of a scanner driver's float32.
    #[arg(long, requires = "ros2_bag")]
    pub(crate) ros2_float64: bool,
}

impl RunArgs {
    /// The arguments of `scanservo` without a subcommand: `run` with its defaults.
    pub(crate) fn defaults() -> Self {
        Self {
            config: None,
            preset: "estimation".into(),
            out: "out".into(),
            quiet: false,
            no_mcap: false,
            live: false,
            speed: 1.0,
            port: 8765,
            host: "127.0.0.1".into(),
            ros2_bag: None,
            joint_state_rate: 1000.0,
            ros2_float64: false,
        }
    }
}

/// Runs the scenario of `args`, writes its files and prints its table.
pub(crate) fn run(args: RunArgs) -> anyhow::Result<()> {
    let scenario = scenario_of(&args)?;
    if !args.quiet {
        eprintln!(
            "scanservo: preset `{}`; building the scene ...",
            scenario.preset
        );
    }
    let scene = Scene::new(&scenario)?;
    let duration = scene.duration();
    if !args.quiet {
        eprintln!(
            "scanservo: {:.3} m of course in {} section(s), {duration:.1} s simulated",
            scene.course().length,
            scene.course().sections.len()
        );
    }
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // Ctrl-C stops the run at the next recorded step; the MCAP file is finished and
    // everything recorded so far is written.
    let interrupted = ctrl_c_flag()?;
    let mut foxglove = foxglove_for(&args)?;
    let mut bag = bag_for(&args, &scene)?;
    let started = Instant::now();
    let mut recorders = Recorders(Vec::new());
    if foxglove.has_sinks() {
        recorders.0.push(&mut foxglove);
    }
    if let Some(bag) = bag.as_mut() {
        recorders.0.push(bag);
    }
    let recorder = (!recorders.0.is_empty()).then_some(&mut recorders as &mut dyn Recorder);
    let result = simulate_with(&scene, recorder, |f| {
        if !args.quiet {
            show_progress(f, started, duration);
        }
        !interrupted.load(Ordering::Relaxed)
    });
    if !args.quiet {
        finish_progress();
    }
    write_outputs(&args, &scene, &result)?;
    if let Some(e) = result.error {
        if interrupted.load(Ordering::Relaxed) {
            // The shell's convention for a run ended by SIGINT.
            eprintln!(
                "scanservo: {e}; the records up to then are in {}",
                out.display()
            );
            std::process::exit(130);
        }
        anyhow::bail!("{e} (the records up to then are in {})", out.display());
    }
    Ok(())
}

/// The scenario of `--config` on top of `--preset`, or the preset alone.
fn scenario_of(args: &RunArgs) -> anyhow::Result<Scenario> {
    load_scenario(args.config.as_deref(), &args.preset)
}

/// The scenario of the TOML file `config` on top of the preset `preset`, or the preset
/// alone (`run`'s and `replay`'s `--config`, `--preset`).
pub(crate) fn load_scenario(
    config: Option<&std::path::Path>,
    preset: &str,
) -> anyhow::Result<Scenario> {
    Ok(match config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            Scenario::from_toml(&text, preset).with_context(|| format!("in {}", path.display()))?
        }
        None => {
            Scenario::preset(preset).with_context(|| format!("presets: {}", PRESETS.join(", ")))?
        }
    })
}

/// The Foxglove recorder of `args`: run.mcap unless `--no-mcap`, the live view with
/// `--live`.
fn foxglove_for(args: &RunArgs) -> anyhow::Result<FoxgloveRecorder> {
    let mut foxglove = FoxgloveRecorder::new();
    if !args.no_mcap {
        foxglove = foxglove.with_mcap(&args.out.join("run.mcap"))?;
    }
    if args.live {
        let (host, port, speed) = (args.host.clone(), args.port, args.speed);
        let options = LiveOptions { host, port, speed };
        foxglove = foxglove.with_live(&options)?;
        let port = foxglove.live_port().unwrap_or(port);
        eprintln!(
            "scanservo: live on ws://{}:{port} at {speed}x real time: in Foxglove, \
             Open connection > Foxglove WebSocket (docs/foxglove.md); Ctrl-C stops",
            options.host
        );
    }
    Ok(foxglove)
}

/// The ROS 2 bag recorder of `--ros2-bag`, its joint states at `--joint-state-rate`.
fn bag_for(args: &RunArgs, scene: &Scene) -> anyhow::Result<Option<Ros2BagRecorder>> {
    let Some(dir) = &args.ros2_bag else {
        return Ok(None);
    };
    let dt = scene.scenario().run.controller_dt;
    let bag = Ros2BagRecorder::create(dir, args.joint_state_rate, dt)
        .with_context(|| format!("--ros2-bag {}", dir.display()))?;
    Ok(Some(if args.ros2_float64 {
        bag.with_float64_points()
    } else {
        bag
    }))
}

/// The progress bar at the simulated fraction `f` of a run of `duration` (s) started at
/// `started`, with the time left.
fn show_progress(f: f64, started: Instant, duration: f64) {
    let elapsed = started.elapsed().as_secs_f64();
    let left = if f > 0.01 {
        format!(", {} left", duration_text(elapsed * (1.0 - f) / f))
    } else {
        String::new()
    };
    let text = format!("{:.1} s simulated in {elapsed:.1} s{left}", f * duration);
    progress_bar(f, &text);
}

/// summary.json, recording.json, calibration.json (where the estimator learnt one) and
/// errors.png into `--out`, and the table unless `--quiet`.
fn write_outputs(args: &RunArgs, scene: &Scene, result: &RunResult) -> anyhow::Result<()> {
    let out = &args.out;
    let scenario = scene.scenario();
    let summary_path = write_json(out, "summary.json", &result.summary)?;
    write_json(out, "recording.json", &result.recording)?;
    if let Some(calibration) = &result.calibration {
        write_json(out, "calibration.json", calibration)?;
    }
    let title = format!(
        "scanservo: preset {}, seed {}",
        scenario.preset, scenario.seed
    );
    scanservo::sim::write_errors_plot(&result.recording, &title, &out.join("errors.png"))?;
    scanservo::sim::write_course_plot(
        scene.course(),
        scene.mesh(),
        &result.recording,
        scenario.trajectory.t_init,
        &title,
        &out.join("course.png"),
    )?;
    if !args.quiet {
        print_summary(&result.summary);
        let calibration = if result.calibration.is_some() {
            ", calibration.json"
        } else {
            ""
        };
        let mcap = if args.no_mcap {
            ""
        } else {
            " and run.mcap (open it in Foxglove)"
        };
        eprintln!(
            "written {}, recording.json, errors.png, course.png{calibration}{mcap}",
            summary_path.display()
        );
        if let Some(dir) = &args.ros2_bag {
            eprintln!("written the ROS 2 bag {} (docs/ros2.md)", dir.display());
        }
    }
    Ok(())
}
