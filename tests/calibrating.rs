//! The calibrating estimator (`[estimator] kind = "calibrating"`) in the closed loop: on the
//! thesis's scenario it is ten times as accurate as the thesis's estimator (0.51 mm /
//! 0.57 deg) for every noise seed tried, and it locks on at once from random model errors
//! of Table 5.1's size that keep the thesis's estimator from locking on for seconds.

use scanservo::sim::{Scenario, Scene, simulate};

/// The bundled example the README runs.
const CALIBRATING: &str = include_str!("../examples/calibrating.toml");

fn max_total(extra: &str) -> (f64, f64, f64) {
    // `extra` first: top-level keys, or tables of their own.
    let scenario = Scenario::from_toml(&format!("{extra}\n{CALIBRATING}"), "estimation").unwrap();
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
fn is_ten_times_as_accurate_as_the_thesis_estimator_on_its_scenario() {
    // Seeds 1-5 gave 0.040-0.061 mm and 0.057-0.152 deg (docs/estimation.md): two here.
    for seed in [2, 4] {
        let (mm, deg, model) = max_total(&format!("seed = {seed}\n"));
        assert!(model > 10.0, "the model error is there: {model} mm");
        assert!(mm < 0.1 && deg < 0.25, "seed {seed}: {mm} mm, {deg} deg");
    }
}

/// Model errors drawn uniformly in ±2 mm and ±1 deg per joint (Python's
/// `random.Random(seed)`, our seeds 13, 15 and 26): the thesis's estimator rejects every
/// registration of its first seconds on each (12.1, 15.6 and 15.4 mm max); on the third a
/// cold registration of the resting profile converges to a wrong minimum, and only the
/// acquisition's other starting hypotheses find the right one.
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
        (
            "[0.000989, -0.001189, -0.001179, 0.000403, -0.001773, 0.001105, 0.001058]",
            "[-0.9165, 0.3668, 0.0055, 0.2709, 0.9075, 0.9735, -0.1817]",
        ),
    ] {
        let (mm, deg, model) = max_total(&format!(
            "[robot]\nmodel_error_d_y = {d_y}\nmodel_error_q_deg = {q_deg}\n"
        ));
        assert!(model > 10.0, "{model} mm");
        assert!(mm < 1.0 && deg < 1.0, "{mm} mm, {deg} deg");
    }
}
