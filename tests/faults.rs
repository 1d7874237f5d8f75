//! Faults and unmodelled errors (docs/faults.md): the `realistic` cell keeps 0.1 mm /
//! 0.1 deg outside the slip's recovery and detects the slip within 0.1 s; spurious points
//! and a dropout alone; random fault schedules, absurd ones included, never panic, never
//! go non-finite, and report what was injected.

use rand::{RngExt, SeedableRng};
use scanservo::estimation::{IcpRecord, ProfileMeasurement, Registrar, Split};
use scanservo::sim::{EventKind, RunResult, Scenario, Scene, SimError, simulate};

fn run(scenario: &Scenario) -> RunResult {
    let scene = Scene::new(scenario).unwrap();
    simulate(&scene, |_| true)
}

fn precision_with(keys: &str) -> Scenario {
    Scenario::from_toml(keys, "precision").unwrap()
}

const ROBUST: &str = "[icp.robust]\nkind = \"adaptive_tukey\"\nfactor = 4.685\nmin = 5e-5\n";

/// A registrar that keeps up, every result due after a fixed 2 ms (seed 1: 0.067 mm /
/// 0.063 deg); the preset's own run, one profile at a time, is pinned by
/// `tests/presets.rs` (`realistic`).
#[test]
fn realistic_keeps_0_1_mm_and_deg_outside_the_slip_which_is_detected_within_0_1_s() {
    let keys = "[loop]\nicp_latency_measured = false\nicp_one_at_a_time = false\n\
                icp_compute = \"measured\"\n";
    let r = run(&Scenario::from_toml(keys, "realistic").unwrap());
    assert!(r.error.is_none(), "{:?}", r.error);
    let f = &r.summary.faults;
    assert!(
        f.max_total_error_mm_outside_slips <= 0.1 && f.max_total_error_deg_outside_slips <= 0.1,
        "{} mm {} deg",
        f.max_total_error_mm_outside_slips,
        f.max_total_error_deg_outside_slips
    );
    assert_eq!(f.slips.len(), 1);
    let slip = &f.slips[0];
    let delay = slip.detection_delay_s.expect("the slip is detected");
    assert!(delay <= 0.1, "detected after {delay} s");
    // The first profile after the slip comes within a profile period plus the capture
    // jitter, unless a dropout hides the slip; detection counts from it.
    let first = slip.first_profile_s.expect("a profile after the slip");
    assert!(first >= slip.at_s && first <= slip.detected_s.unwrap());
    let since = slip.delay_since_first_profile_s.unwrap();
    assert!((delay - since - (first - slip.at_s)).abs() < 1e-12);
    // Every fault of the cell happened.
    assert!(f.spurious_points > 0 && f.bursts > 0 && f.partial_profiles > 0);
    assert!(f.dropped_profiles > 0 && f.masked_points > 0 && f.max_jitter_s > 0.0);
    // The slip itself is the summary's maximum: the real contact moved 0.5 mm at once.
    assert!(r.summary.max_total_error_mm > 0.3);
}

#[test]
fn five_percent_spurious_points_alone_keep_0_1_mm_and_deg() {
    let r = run(&precision_with(&format!(
        "{ROBUST}[faults.outliers]\nfraction = 0.05\n"
    )));
    assert!(r.error.is_none(), "{:?}", r.error);
    let s = &r.summary;
    assert!(
        s.max_total_error_mm <= 0.1 && s.max_total_error_deg <= 0.1,
        "{} mm {} deg",
        s.max_total_error_mm,
        s.max_total_error_deg
    );
    // 5 % of the valid points, within six binomial standard deviations.
    let valid = s.icp_mean_points * s.icp_runs as f64;
    let sd = (valid * 0.05 * 0.95).sqrt();
    let spurious = s.faults.spurious_points as f64;
    assert!(
        (spurious - 0.05 * valid).abs() <= 6.0 * sd,
        "{spurious} of {valid}"
    );
}

#[test]
fn a_200_ms_dropout_alone_is_bridged_by_the_prediction_and_relocks_at_once() {
    let clean = run(&precision_with(""));
    let r = run(&precision_with(
        "[faults.dropouts]\nwindows = [[10.0, 10.2]]\n",
    ));
    assert!(r.error.is_none(), "{:?}", r.error);
    let f = &r.summary.faults;
    assert_eq!(f.dropped_profiles, 200, "a profile per ms");
    assert_eq!(f.dropouts.len(), 1);
    assert!((f.longest_dropout_s - 0.2).abs() < 1e-9);
    let relock = f.dropouts[0].relock_delay_s.expect("relocked");
    assert!(
        relock <= 0.05,
        "relocked {relock} s after the first profile back"
    );
    assert_eq!(r.summary.icp_runs + 200, clean.summary.icp_runs);
    // The model predicts the correction from the joint readings: 200 ms without a profile
    // cost next to nothing.
    assert!(
        r.summary.max_total_error_mm <= clean.summary.max_total_error_mm + 0.01,
        "{} mm against {} without the dropout",
        r.summary.max_total_error_mm,
        clean.summary.max_total_error_mm
    );
}

/// A slip inside a dropout can only be seen once profiles come back: its detection delay
/// counts from there (seed 7 of `realistic` with elastic joints met it by chance).
#[test]
fn a_slip_hidden_by_a_dropout_is_detected_from_the_first_profile_back() {
    let r = run(&precision_with(
        "[faults.dropouts]\nwindows = [[10.0, 10.15]]\n\
         [[faults.slips]]\nat = 10.05\ntranslation = [0.0, 0.0, -5e-4]\n",
    ));
    assert!(r.error.is_none(), "{:?}", r.error);
    let slip = &r.summary.faults.slips[0];
    let first = slip.first_profile_s.expect("profiles after the slip");
    assert!(
        (10.15..10.152).contains(&first),
        "first profile back at {first} s"
    );
    let since = slip.delay_since_first_profile_s.expect("detected");
    assert!(
        since <= 0.1,
        "detected {since} s after the first profile back"
    );
    let delay = slip.detection_delay_s.unwrap();
    assert!((delay - since - (first - 10.05)).abs() < 1e-9);
}

/// A slip after a confirmed lock is measured on the very profiles tracking rejects,
/// registered from the prediction: detected once 30 of them fit (30 ms at 1 kHz, plus 2 ms
/// of latency, for a registrar that keeps up; one profile at a time a slip's
/// registrations overrun their budget now and then and the profile after one is not
/// registered: within 50 ms), without losing the lock and acquiring again (which took 71
/// ms before), and the run ends within 0.1 mm / 0.1 deg of the truth once the slip's mean
/// has spanned its 300 profiles.
#[test]
fn a_slip_is_detected_on_the_profiles_tracking_rejects_without_losing_the_lock() {
    let r = run(&precision_with("[[faults.slips]]\nat = 5.0\n"));
    assert!(r.error.is_none(), "{:?}", r.error);
    let f = &r.summary.faults;
    let delay = f.slips[0].detection_delay_s.expect("detected");
    assert!((0.03..=0.05).contains(&delay), "detected after {delay} s");
    assert!(f.losses.is_empty(), "{:?}", f.losses);
    let mm = f.max_total_error_mm_outside_slips;
    let deg = f.max_total_error_deg_outside_slips;
    assert!(mm <= 0.1 && deg <= 0.1, "{mm} mm {deg} deg");
}

/// A short course of 5 mm with a profile every 10 ms, for many runs (a run whose estimator
/// never locks on acquires every profile afresh, at 0.1-0.3 s each).
fn short(keys: &str) -> Scenario {
    let base = "[trajectory]\nlength = 0.005\n[loop]\nsettle_time = 0.1\nscan_period = 0.01\n";
    Scenario::from_toml(&format!("{base}{keys}"), "precision").unwrap()
}

/// Random faults and magnitudes, the absurd among them (every point an outlier, every
/// profile dropped, a 50 mm slip, every profile partial).
fn random_faults(seed: u64) -> String {
    let mut r = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut keys = String::new();
    let pick = |r: &mut rand::rngs::Xoshiro256PlusPlus, v: &[f64]| v[r.random_range(0..v.len())];
    if r.random_bool(0.5) {
        keys += ROBUST;
    }
    keys += &format!(
        "[faults.outliers]\nfraction = {}\nburst_probability = {}\nmax_distance = {}\n",
        pick(&mut r, &[0.0, 0.02, 0.3, 1.0]),
        pick(&mut r, &[0.0, 0.1, 1.0]),
        pick(&mut r, &[0.002, 0.03, 0.5]),
    );
    let window = match r.random_range(0..3) {
        0 => "",
        1 => "windows = [[0.3, 0.5], [0.45, 0.9]]\n",
        _ => "windows = [[0.0, 100.0]]\n",
    };
    keys += &format!(
        "[faults.dropouts]\n{window}rate = {}\npartial_probability = {}\npartial_max_beams = {}\n",
        pick(&mut r, &[0.0, 2.0, 50.0]),
        pick(&mut r, &[0.0, 0.2, 1.0]),
        pick(&mut r, &[1.0, 120.0, 640.0]),
    );
    keys += &format!(
        "[faults.occlusion]\ntool = {}\n[faults.timing]\njitter = {}\n",
        r.random_bool(0.5),
        pick(&mut r, &[0.0, 1e-4, 0.05]),
    );
    keys += &format!(
        "[faults.mounting]\ntranslation = [{}, 0.0, 0.0]\n",
        pick(&mut r, &[0.0, 2e-4, 0.05])
    );
    for _ in 0..r.random_range(0..3) {
        keys += &format!(
            "[[faults.slips]]\nat = {}\ntranslation = [0.0, {}, 0.0]\n",
            pick(&mut r, &[0.0, 0.5, 1.2]),
            pick(&mut r, &[0.0005, -0.002, 0.05]),
        );
    }
    keys
}

/// Every number of the summary is finite.
fn assert_finite(value: &serde_json::Value, path: &str, keys: &str) {
    match value {
        serde_json::Value::Number(n) => {
            assert!(
                n.as_f64().is_some_and(f64::is_finite),
                "{path}: {n}\n{keys}"
            )
        }
        serde_json::Value::Null => {}
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, v)| assert_finite(v, &format!("{path}[{i}]"), keys)),
        serde_json::Value::Object(o) => o
            .iter()
            .for_each(|(k, v)| assert_finite(v, &format!("{path}.{k}"), keys)),
        _ => {}
    }
}

/// The first `seconds` of `realistic` with `keys` on top (the run interrupted there).
fn realistic_until(keys: &str, seconds: f64) -> RunResult {
    let scenario = Scenario::from_toml(keys, "realistic").unwrap();
    let scene = Scene::new(&scenario).unwrap();
    let r = simulate(&scene, |done| done * scene.duration() < seconds);
    assert!(
        matches!(r.error, Some(SimError::Interrupted(_))),
        "{:?}",
        r.error
    );
    r
}

/// A random scenario of docs/faults.md (`scripts/random_scenarios.py`, seed 1106: 7.3 mm/s
/// on the cube-sphere) whose lock-on lost itself again and again: a solve after a keyframe
/// closed moved the prediction 0.3 mm from the profile it had just fitted, the next
/// profiles' single ICP iteration did not reach the fit, all were rejected for their RMS
/// and the state never came back (5 losses, 0.245 mm at T_init). Iterated to convergence
/// after such an update: 1 loss, 0.039 mm / 0.026 deg over the whole course. The first
/// 2.5 s carry the lock-on.
#[test]
fn a_solve_that_moves_the_prediction_off_the_fit_does_not_lose_the_lock() {
    let keys = "seed = 1106\n[robot]\nmodel_error_d_y = [-0.00017194439744087128, \
        -0.0006689024847646788, 0.0019736939599657244, 0.0018535646042285173, \
        -0.0011366545675272764, 0.0015961455409338105, -0.0011299449767602607]\n\
        model_error_q_deg = [0.7040912819927057, 0.7992314867937222, -0.41697461869017993, \
        -0.7734838389292344, 0.09871785978552494, -0.01803859279857667, 0.7963430195879615]\n\
        [trajectory]\nspeed = 0.007309561577288684\n\
        [workpiece.generator]\ntessellation = \"cube_sphere\"\n\
        [loop]\nicp_latency_measured = false\nicp_one_at_a_time = false\n\
        icp_compute = \"measured\"\n";
    let r = realistic_until(keys, 2.5);
    let s = &r.summary;
    assert!(
        s.max_total_error_mm <= 0.1 && s.max_total_error_deg <= 0.1,
        "{} mm {} deg, losses {:?}",
        s.max_total_error_mm,
        s.max_total_error_deg,
        s.faults.losses
    );
    assert!(s.faults.losses.len() <= 2, "{:?}", s.faults.losses);
}

/// A random scenario of docs/faults.md (seed 1182: 34 mm/s on the cube-sphere) whose
/// random dropout of 196 ms came as its course started: the prediction drifted over it by
/// what the young model got wrong, the first profiles back were each registered with one
/// step, which did not reach the fit, all were rejected for their RMS, the lock was lost
/// and a slip "detected" (none was scheduled before 12 s). Registered to convergence after
/// the gap, the first profile back is used.
#[test]
fn a_dropout_as_the_arm_starts_moving_is_bridged_without_a_loss_or_a_false_slip() {
    let keys = "seed = 1182\n[robot]\nmodel_error_d_y = [0.0006981343007139277, \
        -0.0010343552010513867, -0.001811888493029639, -0.0016118733306306771, \
        -0.0009512838761478505, 0.00042845995742135266, 0.0007067071914215787]\n\
        model_error_q_deg = [-0.39249609695950993, 0.7610833489515059, 0.10177985291965519, \
        -0.5576038881919119, -0.715016408741179, 0.39955759446564487, 0.21979339595483283]\n\
        [trajectory]\nspeed = 0.033694773180854815\n\
        [workpiece.generator]\ntessellation = \"cube_sphere\"\n\
        [loop]\nicp_latency_measured = false\nicp_one_at_a_time = false\n\
        icp_compute = \"measured\"\n";
    let r = realistic_until(keys, 2.0);
    let f = &r.summary.faults;
    let dropout = f
        .dropouts
        .iter()
        .find(|d| d.from_s > 1.0 && d.to_s.is_some_and(|to| to - d.from_s > 0.15))
        .expect("the random dropout as the course starts");
    assert_eq!(dropout.relock_delay_s, Some(0.0), "{dropout:?}");
    let after_lock_on: Vec<_> = f.losses.iter().filter(|l| l.from_s > 1.0).collect();
    assert!(after_lock_on.is_empty(), "{after_lock_on:?}");
    let slips = f
        .events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::SlipDetected))
        .count();
    assert_eq!(slips, 0, "{:?}", f.events);
}

#[test]
fn random_fault_schedules_never_panic_never_go_non_finite_and_report_what_was_injected() {
    for seed in 0..12 {
        let keys = random_faults(seed);
        let scenario = short(&keys);
        let r = run(&scenario);
        // A run may end early (a 50 mm slip can drive the arm to its limits), never with
        // a non-finite state, and always with its summary.
        assert!(
            !matches!(r.error, Some(SimError::NonFinite { .. })),
            "seed {seed}: {:?}\n{keys}",
            r.error
        );
        let s = &r.summary;
        let json = serde_json::to_value(s).unwrap();
        // serde_json writes a non-finite number as null: none of the fields that are
        // numbers may be one.
        for key in ["max_total_error_mm", "max_total_error_deg", "sim_time_s"] {
            assert!(
                json[key].is_number(),
                "seed {seed}: {key} = {}\n{keys}",
                json[key]
            );
        }
        assert_finite(&json, "summary", &keys);
        let f = &s.faults;
        // Each profile instant of the steps that ran is either registered or dropped.
        let every = scenario.scan_every();
        let instants = s.controller_steps.div_ceil(every);
        let registered = r.recording.icp.len();
        // (A run that failed may have taken the profile of the step it failed in.)
        let taken = registered + f.dropped_profiles;
        assert!(
            taken == instants || (r.error.is_some() && taken == instants + 1),
            "seed {seed}: {taken} of {instants} ({registered} + {}, {} steps, {:?})\n{keys}",
            f.dropped_profiles,
            s.controller_steps,
            r.error
        );
        assert_eq!(s.icp_runs, registered);
        // The dropped ones are those inside the dropouts the summary lists.
        let dt = scenario.run.controller_dt;
        let inside = (0..instants)
            .map(|i| (i * every) as f64 * dt)
            .filter(|t| {
                f.dropouts
                    .iter()
                    .any(|d| *t >= d.from_s && d.to_s.is_none_or(|to| *t < to))
            })
            .count();
        assert_eq!(inside, f.dropped_profiles, "seed {seed}\n{keys}");
        if scenario.faults.dropouts.rate == 0.0 {
            // Without random ones, exactly the scheduled windows.
            let scheduled = (0..taken)
                .map(|i| (i * every) as f64 * dt)
                .filter(|t| {
                    let w = &scenario.faults.dropouts.windows;
                    w.iter().any(|[a, b]| *t >= *a && *t < *b)
                })
                .count();
            assert_eq!(scheduled, f.dropped_profiles, "seed {seed}\n{keys}");
        }
        // Every scheduled slip that fell within the run is reported, in its event too.
        let ran = s.sim_time_s;
        let scheduled = scenario.faults.slips.iter().filter(|x| x.at < ran).count();
        assert_eq!(f.slips.len(), scheduled, "seed {seed}\n{keys}");
        let slipped = f
            .events
            .iter()
            .filter(|e| matches!(e.kind, EventKind::Slipped { .. }))
            .count();
        assert_eq!(slipped, scheduled, "seed {seed}\n{keys}");
        // Partial profiles blank no more beams than they may.
        let most = scenario
            .faults
            .dropouts
            .partial_max_beams
            .min(scenario.scanner.beams);
        assert!(f.partial_profiles <= taken, "seed {seed}\n{keys}");
        assert!(f.missing_beams <= f.partial_profiles * most);
        // When every point is an outlier, every point registered was moved off the surface
        // (gaps come before, the mask after).
        if scenario.faults.outliers.fraction == 1.0 {
            let valid: usize = r.recording.icp.iter().map(|i| i.points).sum();
            assert!(f.spurious_points >= valid, "seed {seed}\n{keys}");
        }
        assert!(f.max_jitter_s <= 3.0 * scenario.faults.timing.jitter + 1e-15);
    }
}

#[test]
fn bad_fault_settings_name_the_key() {
    for (keys, culprit) in [
        (
            "[faults.outliers]\nfraction = 1.5\n",
            "faults.outliers.fraction",
        ),
        (
            "[faults.outliers]\nfraction = nan\n",
            "faults.outliers.fraction",
        ),
        (
            "[faults.dropouts]\nwindows = [[2.0, 1.0]]\n",
            "faults.dropouts.windows",
        ),
        ("[faults.dropouts]\nrate = -1.0\n", "faults.dropouts.rate"),
        ("[faults.timing]\njitter = 1.0\n", "faults.timing.jitter"),
        ("[[faults.slips]]\nat = inf\n", "faults.slips[0]"),
        (
            "[faults.mounting]\nrotation_deg = [90.0, 0.0, 0.0]\n",
            "faults.mounting",
        ),
        (
            "[faults.occlusion]\nradius = 0.0\n",
            "faults.occlusion.radius",
        ),
    ] {
        let err = Scenario::from_toml(keys, "precision")
            .unwrap_err()
            .to_string();
        assert!(err.contains(culprit), "{keys}: {err}");
    }
    let err = Scenario::from_toml("[faults.slips]\nat = 1.0\n", "precision")
        .unwrap_err()
        .to_string();
    assert!(err.contains("slips"), "{err}");
}

/// A random scenario (seed 966 of docs/faults.md) where the tool cuts the line short: with a
/// lock-on RMS of 0.1 mm a wrong minimum at 98 µm passed the lock-on test and drove the
/// controller off within 0.05 s; `realistic`'s 0.07 mm refuses it. Timing not measured, so
/// the run is the same on every machine.
#[test]
fn a_line_cut_short_by_the_tool_does_not_lock_on_a_wrong_minimum() {
    let keys = "seed = 966\n[robot]\n\
        model_error_d_y = [-0.0018678465088294827, 0.0006337656251250174, \
        -4.8150052942376453e-05, -0.00013241826355655617, -0.0006711914945114704, \
        0.0004446535798914245, -0.0017843228725738713]\n\
        model_error_q_deg = [-0.8678871499616791, 0.6875392221939336, -0.1975594906188134, \
        -0.7330139679197474, 0.14707121037491366, 0.47412978314525245, -0.6834089521419395]\n\
        [trajectory]\nspeed = 0.014718740102938523\n\
        [loop]\nicp_latency_measured = false\nicp_one_at_a_time = false\n\
        icp_compute = \"measured\"\n";
    let r = run(&Scenario::from_toml(keys, "realistic").unwrap());
    assert!(r.error.is_none(), "{:?}", r.error);
    let f = &r.summary.faults;
    assert!(f.masked_points > 0);
    assert!(
        f.max_total_error_mm_outside_slips <= 0.1 && f.max_total_error_deg_outside_slips <= 0.1,
        "{} mm {} deg",
        f.max_total_error_mm_outside_slips,
        f.max_total_error_deg_outside_slips
    );
    assert!(f.slips[0].detection_delay_s.is_some_and(|d| d <= 0.1));
}

/// A registrar whose every registration is reported as taking `compute_us`, counting the
/// profiles it is given.
struct Slow<'r, U> {
    inner: &'r mut dyn Registrar<U>,
    compute_us: f64,
    measured: usize,
}

impl<U> Registrar<U> for Slow<'_, U> {
    fn register(
        &mut self,
        m: &ProfileMeasurement<'_>,
        update: &mut U,
    ) -> scanservo::estimation::Result<IcpRecord> {
        self.measured += 1;
        let mut record = self.inner.register(m, update)?;
        record.latency_us = self.compute_us;
        Ok(record)
    }
}

/// `[loop] icp_one_at_a_time`: with profiles every 1 ms and each registration taking 2.5
/// ms, the registrar takes the profile at 0 ms, is busy until 2.5 ms, takes the one at 3
/// ms, and so on: every third profile is registered, the others are counted as busy; on a
/// computer twice as fast (`icp_compute_scale = 0.5`) every second. Without it every
/// profile is registered; with a fixed latency alone it is refused.
#[test]
fn a_registrar_one_profile_at_a_time_skips_the_profiles_that_arrive_while_it_computes() {
    let keys = |one: bool, scale: f64| {
        format!(
            "[trajectory]\nlength = 0.005\n[loop]\nsettle_time = 0.05\nscan_period = 0.001\n\
             icp_latency_measured = true\nicp_one_at_a_time = {one}\nicp_compute_scale = {scale}\n"
        )
    };
    let mut runs = Vec::new();
    for (one, scale) in [(true, 1.0), (false, 1.0), (true, 0.5)] {
        let scenario = Scenario::from_toml(&keys(one, scale), "estimation").unwrap();
        let scene = Scene::new(&scenario).unwrap();
        let mut estimator = scene.filtering_estimator();
        let (registrar, output) = estimator.halves();
        let mut slow = Slow {
            inner: registrar,
            compute_us: 2500.0,
            measured: 0,
        };
        let r = scanservo::sim::run_halves(&scene, &mut slow, output, None, |_| true);
        assert!(r.error.is_none(), "{:?}", r.error);
        assert_eq!(r.summary.icp_runs, slow.measured);
        runs.push((r.summary.icp_runs, r.summary.faults.busy_profiles));
    }
    let (profiles, _) = runs[1];
    assert!(profiles > 1000, "{profiles}");
    assert_eq!(runs[1].1, 0);
    let (registered, busy) = runs[0];
    assert_eq!(registered + busy, profiles);
    assert_eq!(registered, profiles.div_ceil(3));
    assert_eq!(runs[2], (profiles.div_ceil(2), profiles / 2));
    for (keys, culprit) in [
        (
            "icp_latency_measured = false\nicp_one_at_a_time = true\n",
            "loop.icp_one_at_a_time",
        ),
        (
            "icp_latency_measured = false\nicp_compute_scale = 2.0\n",
            "loop.icp_compute_scale",
        ),
        ("icp_compute_scale = 0.0\n", "loop.icp_compute_scale"),
        ("icp_compute_scale = nan\n", "loop.icp_compute_scale"),
    ] {
        let err = Scenario::from_toml(&format!("[loop]\n{keys}"), "realistic")
            .unwrap_err()
            .to_string();
        assert!(err.contains(culprit), "{keys}: {err}");
    }
}

/// A workpiece the estimator cannot find again (a 50 mm slip moves it out of the fan's
/// reach) stops the run: no registration is used for `estimator.max_blind_s`, the desired
/// motion decelerates to rest there, the event says why and the summary marks the run as
/// stopped, long before the course's end. A sensor silent for longer (a dropout of 0.8 s)
/// stops it the same way; one of 0.3 s with a blind time of 0.5 s does not.
#[test]
fn a_lost_workpiece_stops_the_motion_after_the_blind_time() {
    let scene = Scene::new(&precision_with("")).unwrap();
    let planned = scene.duration();
    for (keys, slip) in [
        (
            "[[faults.slips]]\nat = 4.0\ntranslation = [0.0, 0.05, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\n",
            true,
        ),
        ("[faults.dropouts]\nwindows = [[4.0, 4.8]]\n", false),
    ] {
        let r = run(&precision_with(keys));
        assert!(r.error.is_none(), "{keys}: {:?}", r.error);
        let s = &r.summary;
        let stop = s.stopped.unwrap_or_else(|| panic!("{keys}: not stopped"));
        // Blind from the last profile used before 4.0 s (one period, plus the latency of
        // its result) for 0.5 s.
        assert!(
            stop.at_s > 4.49 && stop.at_s < 4.52,
            "{keys}: stopped at {} s",
            stop.at_s
        );
        assert!(
            stop.blind_s > 0.5 && stop.blind_s < 0.503,
            "{}",
            stop.blind_s
        );
        // At rest within 2 s, where the unfiltered parameter was held.
        assert!(s.sim_time_s < stop.at_s + 2.0 && s.sim_time_s < planned - 1.0);
        let speed = 0.007;
        assert!((stop.rest_at_m - speed * (stop.at_s - 1.0)).abs() < 1e-3 * speed + 1e-9);
        let stops: Vec<_> = (s.faults.events.iter())
            .filter(|e| matches!(e.kind, EventKind::Stopped { .. }))
            .collect();
        assert_eq!(stops.len(), 1, "{keys}");
        assert_eq!(
            stops[0].kind,
            EventKind::Stopped {
                blind_s: stop.blind_s
            }
        );
        assert_eq!(stops[0].time_s, stop.at_s);
        assert_eq!(s.faults.slips.len(), usize::from(slip));
    }
    let r = run(&precision_with(
        "[estimator]\nmax_blind_s = 0.5\n[faults.dropouts]\nwindows = [[4.0, 4.3]]\n",
    ));
    assert!(r.error.is_none(), "{:?}", r.error);
    assert!(r.summary.stopped.is_none());
    assert_eq!(r.summary.controller_steps, scene.controller_steps());
    assert!(Scenario::from_toml("[estimator]\nmax_blind_s = 0.0\n", "precision").is_err());
}
