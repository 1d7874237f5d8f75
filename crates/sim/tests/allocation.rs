//! The closed loop's steps allocate nothing: a run allocates the same number of times
//! whatever its length (its buffers are sized before the first step), with pose estimation
//! (scans and ICP every 50 ms) and without, with the calibrating estimator (a profile every
//! millisecond, its keyframes and solves; also tracking along the beams, PrPzE's ray casts),
//! with the plant's sub-steps, and with elastic joints under a fed-forward process force.

use scanservo_icp::Variant;
use scanservo_sim::{Scenario, Scene, simulate};

/// Allocations (count, on the loop's thread) of a run of `length` m of course.
fn allocations(
    preset: &str,
    variant: Option<Variant>,
    length: f64,
    substeps: usize,
    elastic: bool,
) -> u64 {
    let mut scenario = Scenario::preset(preset).unwrap();
    if let Some(variant) = variant {
        scenario.icp.variant = variant;
    }
    if elastic {
        let f = &mut scenario.faults;
        f.elastic.enabled = true;
        f.elastic.compensation = true;
        f.process_force.force = [0.0, 0.0, -20.0];
        f.process_force.feedforward = true;
    }
    scenario.trajectory.length = length;
    scenario.run.settle_time = 0.05;
    scenario.run.plant_substeps = substeps;
    // The registrations in the loop's thread, where they are counted (pipelined, the same
    // code runs on a second thread; the channels there allocate once, when a side first
    // sleeps, which depends on timing).
    scenario.run.pipelined = Some(false);
    let scene = Scene::new(&scenario).unwrap();
    let mut steps = 0;
    let info = allocation_counter::measure(|| {
        let r = simulate(&scene, |_| true);
        assert!(r.error.is_none(), "{:?}", r.error);
        steps = r.summary.controller_steps;
    });
    assert!(steps > 8_000, "{steps} steps");
    info.count_total
}

#[test]
fn a_closed_loop_step_allocates_nothing() {
    // PrPzE tracks once the lock has held 1 s: in both runs.
    let along = Some(Variant::ProjectivePointToPlane);
    for (preset, variant, substeps, elastic) in [
        ("estimation", None, 1, false),
        ("no-estimation", None, 2, false),
        ("precision", None, 1, false),
        ("precision", along, 1, false),
        ("precision", None, 2, true),
    ] {
        // 1.0 s of rest + 1.4 s or 4.3 s of motion at 7 mm/s: twice the steps and scans.
        let short = allocations(preset, variant, 0.01, substeps, elastic);
        let long = allocations(preset, variant, 0.03, substeps, elastic);
        assert_eq!(short, long, "{preset}: {short} allocations vs {long}");
    }
}
