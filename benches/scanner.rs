//! One 640-beam profile of the generated workpiece, single thread, from pose to points;
//! BVH build time and scan time against mesh size (1e4, 1e5, 1e6 triangles).

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Vector3};
use scanservo::scanner::*;
use std::hint::black_box;

/// Sensor 240 mm above the top, looking down (S's y axis = -z of O), slightly tilted.
fn iso_s_o() -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(0.01, -0.005, 0.112 + 0.235),
        Vector3::new(-std::f64::consts::FRAC_PI_2, 0.05, 0.3),
    )
    .inverse()
}

fn scanner(c: &mut Criterion) {
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let mut profile = Profile::default();
    let mut g = c.benchmark_group("scan_640_beams");
    for tris in [10_000usize, 100_000, 1_000_000] {
        let mesh = Mesh::workpiece_with(&WorkpieceParams {
            triangles: tris,
            ..Default::default()
        })
        .unwrap();
        mesh.prepare();
        let pose = iso_s_o();
        let scene = [(&mesh, pose)];
        scanner
            .scan_into::<rand::rngs::Xoshiro256PlusPlus>(&scene, None, &mut profile)
            .unwrap();
        eprintln!("{tris} triangles: {} valid points", profile.num_valid());
        g.bench_with_input(BenchmarkId::from_parameter(tris), &tris, |b, _| {
            b.iter(|| {
                scanner
                    .scan_into::<rand::rngs::Xoshiro256PlusPlus>(
                        black_box(&scene),
                        None,
                        &mut profile,
                    )
                    .unwrap()
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("bvh_build");
    g.sample_size(10);
    for tris in [10_000usize, 100_000, 1_000_000] {
        let mesh = Mesh::workpiece_with(&WorkpieceParams {
            triangles: tris,
            ..Default::default()
        })
        .unwrap();
        g.bench_with_input(BenchmarkId::from_parameter(tris), &tris, |b, _| {
            // A copy without its BVH (not timed), then the build.
            b.iter_batched(
                || mesh.transformed(&Isometry3::identity()),
                |m| {
                    black_box(m.bvh());
                    m
                },
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, scanner);
criterion_main!(benches);
