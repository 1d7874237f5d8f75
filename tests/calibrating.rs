//! The calibrating estimator (`[estimator] kind = "calibrating"`) in the closed loop: it
//! locks on at once from a random model error of Table 5.1's size that keeps the thesis's
//! estimator from locking on for seconds. Its accuracy is not asserted yet: it is not robust
//! (docs/estimation.md).

use scanservo::sim::{Scenario, Scene, simulate};

/// The bundled example the README runs.
const CALIBRATING: &str = include_str!("../examples/calibrating.toml");

fn max_total(extra: &str) -> (f64, f64, f64) {
    let scenario = Scenario::from_toml(&format!("{CALIBRATING}{extra}"), "estimation").unwrap();
    let run = simulate(&Scene::new(&scenario).unwrap(), |_| true);
    assert!(run.error.is_none(), "{:?}", run.error);
    let s = run.summary;
    (
        s.max_total_error_mm,
        s.max_total_error_deg,
        s.max_model_error_mm,
    )
}

/// Model errors drawn uniformly in ±2 mm and ±1 deg per joint (Python's
/// `random.Random(seed)`, our seeds 13 and 15): the thesis's estimator rejects every
/// registration of its first seconds on both (12.1 mm and 15.6 mm max).
#[test]
fn locks_on_from_random_model_errors_the_thesis_estimator_misses() {
    for (d_y, q_deg) in [
        (
            "[-0.000964, 0.000741, 0.000736, 0.001397, -0.001257, -0.001078, -0.001411]",
            "[-0.5497, 0.468, -0.7396, 0.0626, -0.5722, -0.4107, -0.1368]",
        ),
        (
            "[0.001861, -0.001953, 0.000944, -0.001368, 0.001945, -0.001932, 0.001518]",
            "[0.3627, 0.7147, 0.9996, -0.5206, -0.3238, 0.4164, -0.4388]",
        ),
    ] {
        let (mm, deg, model) = max_total(&format!(
            "[robot]\nmodel_error_d_y = {d_y}\nmodel_error_q_deg = {q_deg}\n"
        ));
        assert!(model > 10.0, "{model} mm");
        assert!(mm < 1.0 && deg < 1.0, "{mm} mm, {deg} deg");
    }
}
