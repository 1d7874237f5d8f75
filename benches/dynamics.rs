//! Dynamics of the 7-axis iiwa 14, single thread: FK, FK + Jacobian, RNEA, CRBA, forward
//! dynamics, nonlinear effects, gravity. Inputs are drawn outside the timed loop.

use criterion::{Criterion, criterion_group, criterion_main};
use scanservo::kinematics::*;
use std::hint::black_box;

fn dynamics(c: &mut Criterion) {
    let model = Model::iiwa14();
    let mut data = Data::new(&model);
    let q = [0.3, -0.6, 0.4, -1.2, 0.5, 0.9, -0.2];
    let v = [0.5, -0.3, 0.8, 0.2, -0.6, 0.4, 1.0];
    let a = [1.0, 2.0, -1.5, 0.5, -2.0, 3.0, 0.7];
    let mut g = c.benchmark_group("iiwa14");
    g.bench_function("forward_kinematics", |b| {
        b.iter(|| {
            forward_kinematics(&model, &mut data, black_box(&q)).unwrap();
        })
    });
    g.bench_function("fk_jacobian", |b| {
        b.iter(|| {
            frame_jacobian(
                &model,
                &mut data,
                black_box(&q),
                model.tip(),
                Reference::BaseAligned,
            )
            .unwrap()
        })
    });
    g.bench_function("rnea", |b| {
        b.iter(|| {
            rnea(
                &model,
                &mut data,
                black_box(&q),
                black_box(&v),
                black_box(&a),
            )
            .map(|t| t[0])
            .unwrap()
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| {
            crba(&model, &mut data, black_box(&q))
                .map(|m| m[(0, 0)])
                .unwrap()
        })
    });
    g.bench_function("forward_dynamics", |b| {
        b.iter(|| {
            forward_dynamics(
                &model,
                &mut data,
                black_box(&q),
                black_box(&v),
                black_box(&a),
            )
            .map(|x| x[0])
            .unwrap()
        })
    });
    g.bench_function("nonlinear_effects", |b| {
        b.iter(|| {
            nonlinear_effects(&model, &mut data, black_box(&q), black_box(&v))
                .map(|x| x[0])
                .unwrap()
        })
    });
    g.bench_function("gravity", |b| {
        b.iter(|| {
            gravity(&model, &mut data, black_box(&q))
                .map(|x| x[0])
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
