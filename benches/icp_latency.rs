//! ICP latency per registration against beam count (80, 160, 320, 640; thesis Table 5.2) on
//! the 1e5-triangle workpiece, for ApPzE, the refined variant and ExPzE, single thread and
//! all threads: cold from the 5 mm / 2 deg offset (3.29), and warm-started from the answer
//! of a profile taken 50 ms earlier along the path (0.35 mm at 7 mm/s). Target prebuilt.
//! Then the calibrating estimator's tracking step (one undamped iteration from the warm
//! start, as `realistic` tracks) with closest points (RePzE) and along the beams (PrPzE).

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use scanservo::icp::*;
use scanservo::scanner::*;
use std::hint::black_box;

fn icp(c: &mut Criterion) {
    let mesh = Mesh::workpiece();
    let target = Target::new(mesh.clone()).unwrap();
    target.prepare_exact();
    let iso_s_o = scanservo::sim::sensor_poses(10)[3];
    let h_v = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -0.005),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2f64.to_radians()),
    );
    let warm_offset = Isometry3::translation(0.00035, 0.0, 0.0);
    for beams in [80usize, 160, 320, 640] {
        let scanner = LineScanner::new(ScannerParams {
            beams,
            ..Default::default()
        })
        .unwrap();
        let profile = scanner.scan_exact(target.mesh(), &iso_s_o).unwrap();
        let cold: Vec<Point3<f64>> = profile
            .valid_points()
            .map(|p| iso_s_o.inverse() * (h_v * p))
            .collect();
        // The answer of the profile before, 0.35 mm away: the warm start.
        let earlier = scanner
            .scan_exact(target.mesh(), &(iso_s_o * warm_offset))
            .unwrap();
        let earlier_pts: Vec<Point3<f64>> = earlier
            .valid_points()
            .map(|p| iso_s_o.inverse() * (h_v * p))
            .collect();
        // The sensor origin in the points' frame, for the correspondences along the beams.
        let origin = iso_s_o.inverse() * (h_v * Point3::origin());
        tracking_step(c, &target, &cold, &earlier_pts, &origin, beams);
        for variant in [
            Variant::ApproxPointToPlane,
            Variant::RefinedPointToPlane,
            Variant::ExactPointToPlane,
        ] {
            let mut g = c.benchmark_group(format!("icp_{}", variant.short_name()));
            for (threads, min_par) in [("1_thread", usize::MAX), ("all_threads", 1)] {
                let params = IcpParams {
                    parallel_min_points: min_par,
                    ..IcpParams::with_variant(variant)
                };
                let mut ws = Workspace::with_capacity(beams);
                let prev = register(
                    &target,
                    &earlier_pts,
                    &Isometry3::identity(),
                    &params,
                    &mut ws,
                )
                .unwrap();
                let r_cold =
                    register(&target, &cold, &Isometry3::identity(), &params, &mut ws).unwrap();
                let r_warm = register(&target, &cold, &prev.transform, &params, &mut ws).unwrap();
                eprintln!(
                    "{} {beams} beams {threads}: {} points, cold {} it ({}), warm {} it ({})",
                    variant.short_name(),
                    cold.len(),
                    r_cold.iterations,
                    r_cold.status.name(),
                    r_warm.iterations,
                    r_warm.status.name()
                );
                g.bench_with_input(
                    BenchmarkId::new(format!("cold_{threads}"), beams),
                    &beams,
                    |b, _| {
                        b.iter(|| {
                            register(
                                &target,
                                black_box(&cold),
                                &Isometry3::identity(),
                                &params,
                                &mut ws,
                            )
                            .unwrap()
                        })
                    },
                );
                g.bench_with_input(
                    BenchmarkId::new(format!("warm_{threads}"), beams),
                    &beams,
                    |b, _| {
                        b.iter(|| {
                            register(&target, black_box(&cold), &prev.transform, &params, &mut ws)
                                .unwrap()
                        })
                    },
                );
            }
            g.finish();
        }
    }
    let mut g = c.benchmark_group("target_build");
    g.sample_size(10);
    // From a validated mesh without topology or BVH (a fresh `Mesh::new`, not timed).
    let fresh = || Mesh::new(mesh.vertices().to_vec(), mesh.triangles().to_vec()).unwrap();
    g.bench_function("1e5_triangles", |b| {
        b.iter_batched(
            fresh,
            |m| Target::new(black_box(m)).unwrap(),
            BatchSize::LargeInput,
        )
    });
    g.bench_function("1e5_triangles_with_bvh", |b| {
        b.iter_batched(
            fresh,
            |m| {
                let target = Target::new(black_box(m)).unwrap();
                target.prepare_exact();
                target
            },
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

/// One tracking step from the answer of the profile before, single thread: RePzE against
/// PrPzE (a BVH ray cast per point instead of a closest-point query).
fn tracking_step(
    c: &mut Criterion,
    target: &Target,
    points: &[Point3<f64>],
    earlier: &[Point3<f64>],
    origin: &Point3<f64>,
    beams: usize,
) {
    let mut g = c.benchmark_group("icp_tracking_step");
    for variant in [
        Variant::RefinedPointToPlane,
        Variant::ProjectivePointToPlane,
    ] {
        let params = IcpParams {
            max_iterations: 1,
            damping: 0.0,
            parallel_min_points: usize::MAX,
            ..IcpParams::with_variant(variant)
        };
        let mut ws = Workspace::with_capacity(beams);
        let converged = IcpParams::with_variant(variant.with_closest_points());
        let prev = register(target, earlier, &Isometry3::identity(), &converged, &mut ws).unwrap();
        g.bench_with_input(
            BenchmarkId::new(variant.short_name(), beams),
            &beams,
            |b, _| {
                b.iter(|| {
                    register_from(
                        target,
                        black_box(points),
                        origin,
                        &prev.transform,
                        &params,
                        &mut ws,
                    )
                    .unwrap()
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, icp);
criterion_main!(benches);
