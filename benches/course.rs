//! Setting up a course against its length: a raster on a flat 1 m plate, 1, 3 and 10 m of
//! course (passes of 0.5 m, 20 mm apart), sampled every 2 mm, laid onto the surface, the
//! spline solved on its rows' spans, the turns checked. Linear in the length.
//!
//!     cargo bench --bench course

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use scanservo::mesh::Mesh;
use scanservo::sim::{Course, Scenario};
use std::hint::black_box;

/// A flat square plate at z = 0, 1 m wide, of 2 x 50 x 50 triangles.
fn plate() -> Mesh {
    let n = 50;
    let at = |i: usize| -0.5 + i as f64 / n as f64;
    let vertices = (0..=n)
        .flat_map(|j| (0..=n).map(move |i| Point3::new(at(i), at(j), 0.0)))
        .collect();
    let v = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let triangles = (0..n)
        .flat_map(|j| {
            (0..n).flat_map(move |i| {
                [
                    [v(i, j), v(i + 1, j), v(i + 1, j + 1)],
                    [v(i, j), v(i + 1, j + 1), v(i, j + 1)],
                ]
            })
        })
        .collect();
    let mesh = Mesh::new(vertices, triangles).expect("a valid plate");
    mesh.prepare();
    mesh
}

fn course(c: &mut Criterion) {
    let mesh = plate();
    let mut group = c.benchmark_group("course set-up");
    group.sample_size(10);
    for passes in [2, 6, 20] {
        let toml = format!(
            "[path]\nkind = \"raster\"\nstart = [-0.25, -0.2, 0.01]\npass_length = 0.5\n\
             pass_step = [0.0, 0.02, 0.0]\npasses = {passes}"
        );
        let scenario = Scenario::from_toml(&toml, "precision").expect("a valid scenario");
        let length = Course::new(&scenario, &mesh)
            .expect("a valid course")
            .length;
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("{length:.1} m")),
            &scenario,
            |b, s| b.iter(|| black_box(Course::new(s, &mesh).expect("a valid course"))),
        );
    }
    group.finish();
}

criterion_group!(benches, course);
criterion_main!(benches);
