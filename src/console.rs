//! What the command line shows and writes: the results table, progress bars, JSON files
//! written whole, Ctrl-C, the number of runs at a time.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use scanservo::sim::Summary;

pub(crate) fn write_json(
    dir: &std::path::Path,
    name: &str,
    value: &impl serde::Serialize,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(name);
    let tmp = dir.join(format!(".{name}.tmp"));
    std::fs::write(&tmp, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(path)
}

pub(crate) fn print_summary(s: &Summary) {
    println!(
        "preset {}  seed {}  simulated {:.2} s in {:.2} s ({:.1}x real time)",
        s.preset, s.seed, s.sim_time_s, s.wall_time_s, s.realtime_factor
    );
    println!(
        "{:<24} {:>10} {:>10} {:>10}",
        "error", "max mm", "max deg", "rms mm"
    );
    for (name, mm, deg, rms) in [
        (
            "model (K~ vs K)",
            s.max_model_error_mm,
            s.max_model_error_deg,
            s.rms_model_error_mm,
        ),
        (
            "pose estimation (K~ vs K^)",
            s.max_pose_estimation_error_mm,
            s.max_pose_estimation_error_deg,
            s.rms_pose_estimation_error_mm,
        ),
        (
            "control (K^ vs T)",
            s.max_control_error_mm,
            s.max_control_error_deg,
            s.rms_control_error_mm,
        ),
        (
            "total (K~ vs T)",
            s.max_total_error_mm,
            s.max_total_error_deg,
            s.rms_total_error_mm,
        ),
    ] {
        println!("{name:<24} {mm:>10.4} {deg:>10.4} {rms:>10.4}");
    }
    println!("path accuracy AP_p {:.4} mm", s.path_accuracy_mm);
    match s.lock_time_s {
        Some(t) => println!("locked on (pose estimation within 1 mm from then on) at {t:.3} s"),
        None if s.max_pose_estimation_error_mm > 0.0 => {
            println!("not locked on: the pose estimation error exceeds 1 mm at the end")
        }
        None => {}
    }
    if let Some(c) = &s.calibration {
        println!(
            "calibration: {} error twists; the final model predicts the real contact frame to {:.4} mm / {:.4} deg over the whole run",
            c.twists.len(),
            c.course_error_mm,
            c.course_error_deg
        );
    }
    println!(
        "ICP: {} runs, {} rejected, {:.2} iterations, {:.0} points, median {:.0} us; torque clamped in {} of {} steps",
        s.icp_runs,
        s.icp_rejected,
        s.icp_mean_iterations,
        s.icp_mean_points,
        s.icp_median_latency_us,
        s.torque_clamped_steps,
        s.controller_steps
    );
    print_compute(&s.compute);
    print_faults(&s.faults);
    if let Some(stop) = &s.stopped {
        println!(
            "STOPPED at {:.3} s: no registration used for {:.3} s (`estimator.max_blind_s`); \
             the motion came to rest at {:.1} mm along the course",
            stop.at_s,
            stop.blind_s,
            stop.rest_at_m * 1e3
        );
    }
}

/// The registrations' compute time by mode (wall clock, this machine).
fn print_compute(c: &scanservo::sim::ComputeReport) {
    let modes = [
        ("tracking", &c.tracking),
        ("acquisition", &c.acquisition),
        ("slip", &c.slip),
    ];
    let parts: Vec<String> = modes
        .iter()
        .filter(|(_, m)| m.profiles > 0)
        .map(|(name, m)| {
            format!(
                "{name} {}: median {:.0} us, p99 {:.0} us, max {:.0} us, {} over",
                m.profiles, m.median_us, m.p99_us, m.max_us, m.over_budget
            )
        })
        .collect();
    if !parts.is_empty() {
        println!(
            "compute per profile (budget {:.0} us): {}{}",
            c.budget_us,
            parts.join("; "),
            if c.not_registered > 0 {
                format!("; {} not registered (busy)", c.not_registered)
            } else {
                String::new()
            }
        );
    }
}

/// The faults block of the table, when the run had any or the estimator lost its lock.
pub(crate) fn print_faults(f: &scanservo::sim::FaultReport) {
    let injected = f.spurious_points + f.dropped_profiles + f.partial_profiles + f.masked_points;
    let deformed = f.max_deflection_mm > 0.0 || f.max_process_force_n > 0.0;
    if injected == 0
        && f.slips.is_empty()
        && f.losses.is_empty()
        && f.mounting_error_mm == 0.0
        && f.busy_profiles == 0
        && !deformed
    {
        return;
    }
    println!(
        "faults: {} spurious points ({} bursts), {} profiles dropped in {} dropouts (longest {:.0} ms), {} partial, {} tool points masked; {} registrations unused",
        f.spurious_points,
        f.bursts,
        f.dropped_profiles,
        f.dropouts.len(),
        f.longest_dropout_s * 1e3,
        f.partial_profiles,
        f.masked_points,
        f.unused_registrations
    );
    for slip in &f.slips {
        match slip.detection_delay_s {
            Some(d) => println!(
                "  slip at {:.3} s ({:.2} mm, {:.2} deg): detected after {:.0} ms ({:.0} ms after the first profile since)",
                slip.at_s,
                slip.translation_mm,
                slip.rotation_deg,
                d * 1e3,
                slip.delay_since_first_profile_s.unwrap_or(d) * 1e3
            ),
            None => println!(
                "  slip at {:.3} s ({:.2} mm, {:.2} deg): not detected",
                slip.at_s, slip.translation_mm, slip.rotation_deg
            ),
        }
    }
    for loss in &f.losses {
        let to = loss
            .to_s
            .map_or("the end".to_string(), |t| format!("{t:.3} s"));
        println!(
            "  estimate lost from {:.3} s to {to}: {}",
            loss.from_s,
            loss.why()
        );
    }
    if f.busy_profiles > 0 {
        println!(
            "  {} profiles arrived while the registrar still computed an earlier one (`icp_one_at_a_time`): not registered",
            f.busy_profiles
        );
    }
    if deformed {
        println!(
            "  elastic joints put the flange up to {:.3} mm / {:.3} deg from the readings' pose; process force up to {:.1} N",
            f.max_deflection_mm, f.max_deflection_deg, f.max_process_force_n
        );
    }
    if f.mounting_error_mm > 0.0 || f.mounting_error_deg > 0.0 {
        println!(
            "  sensor mounting error {:.3} mm / {:.3} deg (the scanner cannot see it)",
            f.mounting_error_mm, f.mounting_error_deg
        );
    }
    if !f.slips.is_empty() {
        println!(
            "  max total error outside {:.1} s after each slip: {:.4} mm / {:.4} deg",
            scanservo::sim::SLIP_RECOVERY,
            f.max_total_error_mm_outside_slips,
            f.max_total_error_deg_outside_slips
        );
    }
}

/// Redraws the progress bar on a terminal (at most once per percent); elsewhere (a log)
/// prints a line at every tenth.
pub(crate) fn progress_bar(fraction: f64, text: &str) {
    static LAST: std::sync::atomic::AtomicI64 = std::sync::atomic::AtomicI64::new(-1);
    let pct = (fraction.clamp(0.0, 1.0) * 100.0) as i64;
    let terminal = std::io::stderr().is_terminal();
    let step = if terminal { 1 } else { 10 };
    let last = LAST.load(Ordering::Relaxed);
    if pct / step == last / step && last >= 0 {
        return;
    }
    LAST.store(pct, Ordering::Relaxed);
    let n = (pct / 2) as usize;
    let bar = format!(
        "[{}{}] {pct:3}%  {text}",
        "#".repeat(n),
        " ".repeat(50 - n.min(50))
    );
    if terminal {
        eprint!("\r{bar}   ");
        let _ = std::io::stderr().flush();
    } else {
        eprintln!("{bar}");
    }
}

/// Ends a progress bar: the next output starts on a new line.
pub(crate) fn finish_progress() {
    if std::io::stderr().is_terminal() {
        eprintln!();
    }
}

/// Seconds as `12 s`, `3.4 min` or `1.2 h`.
pub(crate) fn duration_text(s: f64) -> String {
    match s {
        s if !s.is_finite() => "?".into(),
        s if s < 90.0 => format!("{s:.0} s"),
        s if s < 5400.0 => format!("{:.1} min", s / 60.0),
        s => format!("{:.1} h", s / 3600.0),
    }
}

/// Ctrl-C sets the returned flag; the caller stops at its next check and writes what it has.
pub(crate) fn ctrl_c_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    Ok(interrupted)
}

/// Runs at a time: as asked, else the machine's cores.
pub(crate) fn default_jobs(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    })
}
