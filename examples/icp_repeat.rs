//! Runs one registration of the bench's 640-beam profile many times, for profilers:
//! `cargo run --release --example icp_repeat -- [count] [cold|warm] [approx|refined|exact]`
//! (defaults 200, cold, approx). Cold starts from the study's offset Tz(-5 mm) Ry(2 deg);
//! warm from the converged answer shifted by 0.3 mm. Instruction counts per registration:
//! `valgrind --tool=callgrind target/release/examples/icp_repeat 100 cold` and
//! `callgrind_annotate --inclusive=yes callgrind.out.* | grep 'register::register '`.

use anyhow::{Context, bail};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use scanservo::icp::{IcpParams, Target, Variant, Workspace, register};
use scanservo::scanner::{LineScanner, Mesh, ScannerParams};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let count: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()
        .context("count")?
        .unwrap_or(200);
    let warm = match args.next().as_deref() {
        None | Some("cold") => false,
        Some("warm") => true,
        Some(other) => bail!("start {other:?}: cold or warm"),
    };
    let variant = match args.next().as_deref() {
        None | Some("approx") => Variant::ApproxPointToPlane,
        Some("refined") => Variant::RefinedPointToPlane,
        Some("exact") => Variant::ExactPointToPlane,
        Some(other) => bail!("variant {other:?}: approx, refined or exact"),
    };
    let mesh = Mesh::workpiece();
    let target = Target::new(mesh)?;
    target.prepare_exact();
    let iso_s_o = scanservo::sim::sensor_poses(10)[3];
    let offset = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -0.005),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2f64.to_radians()),
    );
    let profile =
        LineScanner::new(ScannerParams::default())?.scan_exact(target.mesh(), &iso_s_o)?;
    let points: Vec<Point3<f64>> = profile
        .valid_points()
        .map(|p| iso_s_o.inverse() * (offset * p))
        .collect();
    let params = IcpParams::with_variant(variant);
    let mut ws = Workspace::with_capacity(points.len());
    let guess = if warm {
        register(&target, &points, &Isometry3::identity(), &params, &mut ws)?.transform
            * Isometry3::translation(0.0003, 0.0, 0.0)
    } else {
        Isometry3::identity()
    };
    let started = std::time::Instant::now();
    let mut iterations = 0;
    for _ in 0..count {
        iterations += register(&target, &points, &guess, &params, &mut ws)?.iterations;
    }
    let per_call = started.elapsed().as_secs_f64() / count.max(1) as f64;
    println!(
        "{} points, {:.1} µs per registration, {:.2} iterations",
        points.len(),
        per_call * 1e6,
        iterations as f64 / count.max(1) as f64
    );
    Ok(())
}
