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

#[test]
fn locks_on_from_a_random_model_error_the_thesis_estimator_misses() {
    // Drawn uniformly in ±2 mm and ±1 deg per joint (seed 13 of our draws): the thesis's
    // estimator rejects every registration of its first seconds here (12.1 mm max).
    let (mm, deg, model) = max_total(
        "[robot]\nmodel_error_d_y = [-0.000964, 0.000741, 0.000736, 0.001397, -0.001257, -0.001078, -0.001411]\nmodel_error_q_deg = [-0.5497, 0.468, -0.7396, 0.0626, -0.5722, -0.4107, -0.1368]\n",
    );
    assert!(model > 5.0, "{model} mm");
    assert!(mm < 0.8 && deg < 0.8, "{mm} mm, {deg} deg");
}
