//! The whole default run (preset `estimation`: 28.7 s simulated at 8 kHz, 575 scans and ICP
//! registrations), with the MCAP recording and without. The scene (models, workpiece, ICP
//! target, path, IK) is built once outside the timed loop; `cargo run --release` pays it
//! once more (about 0.3 s). Realtime factor = 28.7 s / median.

use criterion::{Criterion, criterion_group, criterion_main};
use scanservo::sim::{FoxgloveRecorder, Scenario, Scene, simulate, simulate_with};
use std::time::Duration;

fn closed_loop(c: &mut Criterion) {
    let scene = Scene::new(&Scenario::preset("estimation").unwrap()).unwrap();
    let dir = std::env::temp_dir().join(format!("scanservo-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let mut g = c.benchmark_group("closed_loop");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(40))
        .warm_up_time(Duration::from_secs(1));
    g.bench_function("default_run_no_mcap", |b| {
        b.iter(|| {
            let r = simulate(&scene, |_| true);
            assert!(r.error.is_none());
            r.summary.max_total_error_mm
        })
    });
    g.bench_function("default_run_with_mcap", |b| {
        b.iter(|| {
            let mut rec = FoxgloveRecorder::mcap(&path).unwrap();
            let r = simulate_with(&scene, Some(&mut rec), |_| true);
            assert!(r.error.is_none());
            r.summary.max_total_error_mm
        })
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, closed_loop);
criterion_main!(benches);
