//! The estimator study: one row per estimator and scenario, each the run that
//! `scanservo run --preset P --config <keys>` gives; random draws reproducible from the
//! seed and of Table 5.1's size; bad settings refused before any run.

use scanservo::sim::{
    ESTIMATORS, EstimatorStudyConfig, Scenario, Scene, estimator_study, simulate, study_scenarios,
};

#[test]
fn each_row_is_the_run_of_its_keys() {
    let config = EstimatorStudyConfig {
        random_draws: 1,
        seed: 7,
        course_length: Some(0.004),
    };
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let rows = estimator_study(&config, |_, _| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(rows.len(), ESTIMATORS.len() * 5);
    assert_eq!(calls.into_inner(), rows.len());
    for r in &rows {
        assert!(
            r.error.is_none(),
            "{} / {}: {:?}",
            r.estimator,
            r.scenario,
            r.error
        );
        assert!(r.profiles > 0 && r.median_us_per_profile > 0.0);
        assert!(r.max_total_error_mm.is_finite() && r.max_total_error_mm > 0.0);
    }
    // Two rows replayed from their keys: the same numbers (the loop is deterministic).
    for r in [&rows[1], &rows[ESTIMATORS.len() * 5 - 1]] {
        let preset = ESTIMATORS.iter().find(|e| e.0 == r.estimator).unwrap().1;
        let scenario = Scenario::from_toml(&r.keys, preset).unwrap();
        let again = simulate(&Scene::new(&scenario).unwrap(), |_| true).summary;
        assert_eq!(
            again.max_total_error_mm, r.max_total_error_mm,
            "{}",
            r.scenario
        );
        assert_eq!(again.icp_runs, r.profiles);
    }
    // The thesis's estimator with its 50 ms profiles registers far fewer.
    assert!(rows[0].profiles * 10 < rows[5].profiles);
}

#[test]
fn random_draws_are_reproducible_and_of_table_5_1_size() {
    let config = EstimatorStudyConfig {
        random_draws: 4,
        ..Default::default()
    };
    let a = study_scenarios(&config);
    assert_eq!(a, study_scenarios(&config));
    let other = study_scenarios(&EstimatorStudyConfig { seed: 2, ..config });
    assert_ne!(a[4], other[4]);
    for (_, keys) in &a[4..] {
        let s = Scenario::from_toml(keys, "precision").unwrap();
        assert_eq!(s.robot.model_error_d_y.len(), 7);
        assert!(s.robot.model_error_d_y.iter().all(|d| d.abs() <= 2e-3));
        assert!(s.robot.model_error_q_deg.iter().all(|q| q.abs() <= 1.0));
    }
}

#[test]
fn a_bad_course_length_is_refused_before_any_run() {
    for bad in [0.0, -1.0, f64::NAN] {
        let config = EstimatorStudyConfig {
            course_length: Some(bad),
            ..Default::default()
        };
        let err = estimator_study(&config, |_, _| panic!("no run may start"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("course_length"), "{err}");
    }
}
