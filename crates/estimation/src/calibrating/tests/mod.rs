//! The registrar's internals: its prior, its slip, its Jacobian.

use std::sync::Arc;

use nalgebra::{DVector, Isometry3, Matrix6, Vector3, Vector6};
use scanservo_icp::{IcpParams, Target};
use scanservo_kinematics::{Data, Model, forward_kinematics};
use scanservo_mesh::Mesh;

use super::keyframe::{ClosedKeyframe, Measurement};
use super::registrar::{Calibrator, Placements};
use super::solve::Equations;
use super::twist::{adjoint, log_small};
use super::*;

/// The iiwa's nominal model, a cube for the target, and a configuration of the
/// arm's workspace: what the registrar's internals need (no profile is registered).
struct Fixture {
    nominal: Arc<Model>,
    target: Arc<Target>,
    q0: Vec<f64>,
}

fn fixture() -> Fixture {
    Fixture {
        nominal: Arc::new(Model::iiwa14()),
        target: Arc::new(Target::new(Mesh::cuboid([0.1, 0.1, 0.1]).unwrap()).unwrap()),
        q0: vec![0.1, 0.6, -0.2, -1.2, 0.3, 0.9, -0.4],
    }
}

impl Fixture {
    fn cell(&self) -> Cell {
        Cell {
            nominal: self.nominal.clone(),
            flange: self.nominal.tip(),
            iso_e_o: Isometry3::identity(),
            target: self.target.clone(),
            profile_points: 640,
        }
    }

    fn calibrator(&self, params: CalibrationParams) -> Calibrator {
        Calibrator::new(&self.cell(), IcpParams::default(), params, None)
    }
}

/// Before any registration the estimator knows nothing: no error, the prior's spread,
/// one twist for the base and one per joint; a rotation about a joint's axis and a
/// translation along it are held in the twist after its motion.
#[test]
fn nothing_is_identified_before_a_registration() {
    let f = fixture();
    let (icp, p) = (IcpParams::default(), CalibrationParams::default());
    let est = CalibratingEstimator::new(&f.cell(), icp, p, None).unwrap();
    assert_eq!(est.locked_at(), None);
    let (twists, sd) = est.identified();
    assert_eq!(twists.len(), f.nominal.nq() + 1);
    let p = CalibrationParams::default();
    for (i, (t, s)) in twists.iter().zip(&sd).enumerate() {
        assert_eq!(t, &[0.0; 6]);
        let (r, v) = if i == f.nominal.nq() {
            (p.prior.object_rotation, p.prior.object_translation)
        } else {
            (p.prior.rotation, p.prior.translation)
        };
        // The iiwa's axes are the joint frames' z.
        let held = i > 0 && f.nominal.joints()[i - 1].axis().z.abs() == 1.0;
        for (k, got) in s.iter().enumerate() {
            let want = if k < 3 { r } else { v };
            if held && k % 3 == 2 {
                assert!(*got < 1.001e-6, "twist {i}[{k}]: {got}");
            } else {
                assert!((got - want).abs() < 1e-9 * want, "twist {i}[{k}]: {got}");
            }
        }
    }
}

/// A slip d moves the current correction to d C, and the keyframes before it still see
/// what they measured: the first, before both slips, and the second, between them.
#[test]
fn a_slip_moves_the_correction_and_keeps_the_keyframes_before_it() {
    let f = fixture();
    let mut est = f.calibrator(CalibrationParams::default());
    let mut data = Data::new(&f.nominal);
    let torques = [0.0; 7];
    let mut keyframe_at = |est: &mut Calibrator, k: usize| {
        let q: Vec<f64> = (f.q0.iter().enumerate())
            .map(|(i, q)| q + 0.3 * ((i + k) as f64).sin())
            .collect();
        let fk = forward_kinematics(&f.nominal, &mut data, &q).unwrap();
        est.capture(&fk, &torques).unwrap();
        let object = est.captured_object;
        let c = est.predict_placements(&object, false, Placements::Captured);
        let keyframe = ClosedKeyframe {
            nominal_object: object,
            measurement: Measurement {
                reference: c,
                info: Matrix6::identity(),
                rhs: Vector6::zeros(),
            },
        };
        let captured = est.captured.clone();
        est.keyframes.push_closed(keyframe, &captured, &[]);
        c
    };
    let far = |a: &Isometry3<f64>, b: &Isometry3<f64>| log_small(&(a * b.inverse())).norm();
    let c_first = keyframe_at(&mut est, 0);
    let slips = [
        Isometry3::new(
            Vector3::new(2e-4, -1e-4, 5e-4),
            Vector3::new(0.005, 0.0, -0.002),
        ),
        Isometry3::new(
            Vector3::new(-3e-4, 1e-4, 0.0),
            Vector3::new(0.0, 0.004, 0.001),
        ),
    ];
    let info = Matrix6::from_diagonal(&Vector6::new(1e8, 2e8, 3e8, 1e10, 2e10, 3e10));
    let mut c_second = Isometry3::identity();
    for (n, d) in slips.iter().enumerate() {
        let object = est.captured_object;
        let before = est.predict_placements(&object, false, Placements::Captured);
        est.slipped(d, &info);
        let after = est.predict_placements(&object, false, Placements::Captured);
        assert!(far(&after, &(d * before)) < 1e-12, "slip {n}");
        assert_eq!(est.keyframes.slip_from, n + 1);
        assert_eq!(est.prior.slip, *d);
        let s0 = est.state.slip_row();
        let block = est.prior_info.fixed_view::<6, 6>(s0, s0).into_owned();
        assert!((block - adjoint(d).transpose() * info * adjoint(d)).norm() < 1e-3);
        // Every keyframe before it predicts what it measured.
        for k in 0..est.keyframes.len() {
            let (c, tail) = est.keyframe_prediction(k);
            let m = est.keyframes.closed[k].measurement;
            assert!(far(&m.reference, &c) < 1e-12, "slip {n}, keyframe {k}");
            assert_eq!(tail.end, s0 + 6);
        }
        if n == 0 {
            c_second = keyframe_at(&mut est, 1);
        }
    }
    // The first keyframe now holds the first slip (H' = d₁ H); the second sees d₂.
    let first = est.keyframes.closed[0].measurement.reference;
    assert!(far(&first, &(slips[0] * c_first)) < 1e-12);
    assert!(far(&est.keyframes.closed[1].measurement.reference, &c_second) < 1e-12);
}

/// The Jacobian of the correction with respect to the error twists, the joints'
/// compliances and the slip agrees with central differences of the prediction, now and
/// before the slip, at a random configuration, random errors, compliances, torques and
/// slip.
#[test]
fn jacobian_matches_finite_differences() {
    let f = fixture();
    let mut p = CalibrationParams::default();
    p.compliance.prior = 1e-5;
    let mut est = f.calibrator(p);
    let torques = [40.0, -120.0, 25.0, 60.0, -8.0, 5.0, -2.0];
    let q: Vec<f64> =
        f.q0.iter()
            .enumerate()
            .map(|(i, q)| q + 0.1 * (i as f64).sin())
            .collect();
    let mut data = Data::new(&f.nominal);
    let fk = forward_kinematics(&f.nominal, &mut data, &q).unwrap();
    est.capture(&fk, &torques).unwrap();
    let object = est.captured_object;
    // Before a slip the correction is seen through it (d⁻¹ C).
    let predict = |est: &mut Calibrator, jacobian, before: bool| {
        let c = est.predict_placements(&object, jacobian, Placements::Captured);
        if before {
            let slip = est.state.slip;
            est.before_slip(&c, &slip)
        } else {
            c
        }
    };
    // Errors of a real arm's size (mm, about a degree) at every twist, and a slip.
    for (i, e) in est.state.errors.iter_mut().enumerate() {
        let f = i as f64;
        *e = Isometry3::new(
            Vector3::new(1e-3 * f.sin(), -2e-3 * f.cos(), 1.5e-3),
            Vector3::new(0.01 * f.cos(), 0.015, -0.012 * f.sin()),
        );
    }
    for (j, c) in est.state.compliance.iter_mut().enumerate() {
        *c = 1e-5 * (1.0 + (j as f64).cos());
    }
    est.state.slip = Isometry3::new(
        Vector3::new(4e-4, -3e-4, 2e-4),
        Vector3::new(0.004, 0.002, -0.005),
    );
    let s0 = 6 * 8 + 7;
    assert_eq!(est.state.slip_row(), s0);
    let h = 1e-6;
    let saved = est.state.clone();
    for before in [false, true] {
        let c0 = predict(&mut est, true, before);
        let jac = est.predictor.jac.clone();
        assert_eq!(jac.ncols(), s0 + 6);
        // A step of `sign h` along the chart's entry `k` (a right twist of an error or
        // of the slip, `ArmState::step`).
        let moved_twist = |est: &mut Calibrator, k: usize, sign: f64| {
            let mut d = DVector::zeros(s0 + 6);
            d[k] = sign * h;
            est.state.step(&d, 1.0);
            let c = predict(est, false, before);
            est.state.copy_from(&saved);
            log_small(&(c * c0.inverse()))
        };
        for (j, tau) in torques.iter().enumerate() {
            // A compliance's step of h / τ moves the joint by h.
            let k = 6 * 8 + j;
            let step = h / tau.abs();
            let base = est.state.compliance[j];
            let mut moved = |sign: f64| {
                est.state.compliance[j] = base + sign * step;
                let c = predict(&mut est, false, before);
                est.state.compliance[j] = base;
                log_small(&(c * c0.inverse()))
            };
            let d = (moved(1.0) - moved(-1.0)) / (2.0 * step);
            let col = jac.column(k);
            assert!(col.norm() > 0.0, "compliance {j}");
            assert!(
                (d - col).norm() <= 1e-6 * col.norm(),
                "compliance {j} (before the slip: {before}): {d} vs {col}"
            );
        }
        for k in (0..6 * 8).chain(s0..s0 + 6) {
            let d = (moved_twist(&mut est, k, 1.0) - moved_twist(&mut est, k, -1.0)) / (2.0 * h);
            let col = jac.column(k);
            // Exact at the current errors (a right perturbation): only the differences'
            // truncation and the small-angle log remain. The slip moves only the
            // correction before it.
            assert!(
                (d - col).norm() <= 1e-6 * col.norm().max(1e-3),
                "column {k} (before the slip: {before}): {d} vs {col}"
            );
            if k >= s0 {
                assert_eq!(col.norm() > 0.5, before, "column {k}");
            }
        }
    }
}

/// A profile whose torque readings are fewer than the compliances identified is refused
/// with an error naming both counts, not a panic; so is a prediction asked with them.
#[test]
fn too_few_torque_readings_are_an_error() {
    use crate::{EstimationError, Estimator, ProfileMeasurement};
    let f = fixture();
    let mut p = CalibrationParams::default();
    p.compliance.prior = 1e-5;
    let mut est = CalibratingEstimator::new(&f.cell(), IcpParams::default(), p, None).unwrap();
    let mut data = Data::new(&f.nominal);
    let fk = forward_kinematics(&f.nominal, &mut data, &f.q0).unwrap();
    let profile = scanservo_scanner::Profile::default();
    let m = ProfileMeasurement {
        time: 0.5,
        frame: 0,
        skipped: 0,
        profile: &profile,
        iso_o_s: Isometry3::identity(),
        nominal: &fk,
        joint_torques: &[0.0; 3],
    };
    let e = est.measure(&m).unwrap_err();
    assert!(
        matches!(
            e,
            EstimationError::JointTorques {
                got: 3,
                expected: 7,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("3 joint torque readings"), "{e}");
    assert!(est.correction_at(&fk, &[0.0; 3]).is_err());
    assert!(est.correction_at(&fk, &[0.0; 7]).is_ok());
}

/// A keyframe at the `k`-th configuration of a sweep around `q0`: its reference the
/// prediction there moved by a few micrometres, its information of a registration's
/// size and shape (both different for every k).
fn push_keyframe(f: &Fixture, est: &mut Calibrator, data: &mut Data, k: usize) {
    let q: Vec<f64> = (f.q0.iter().enumerate())
        .map(|(i, q)| q + 0.3 * ((i + k) as f64).sin())
        .collect();
    let fk = forward_kinematics(&f.nominal, data, &q).unwrap();
    est.capture(&fk, &[0.0; 7]).unwrap();
    let object = est.captured_object;
    let c = est.predict_placements(&object, false, Placements::Captured);
    let kf = k as f64;
    let offset = Isometry3::new(
        Vector3::new(3e-6 * kf.sin(), -2e-6 * kf.cos(), 4e-6),
        Vector3::new(1e-5 * (2.0 * kf).cos(), 2e-5, -1e-5 * kf.sin()),
    );
    let a = Matrix6::from_fn(|i, j| ((i * 7 + j * 3 + k) as f64).sin());
    let scale = Matrix6::from_diagonal(&Vector6::new(1e4, 1e4, 1e4, 1e5, 1e5, 1e5));
    let info = scale * (a * a.transpose() + Matrix6::identity()) * scale;
    let keyframe = ClosedKeyframe {
        nominal_object: object,
        measurement: Measurement {
            reference: offset * c,
            info,
            rhs: info * Vector6::new(1e-6, 0.0, -1e-6, 2e-6, 0.0, 1e-6),
        },
    };
    let captured = est.captured.clone();
    est.keyframes.push_closed(keyframe, &captured, &[]);
}

/// A state `step` (rad, m) from the prior along a fixed direction of every entry, the
/// slip's too.
fn moved_state(est: &Calibrator, step: f64, phase: f64) -> super::state::ArmState {
    let mut state = est.state.clone();
    let n = est.rhs.len();
    let d = DVector::from_fn(n, |i, _| step * (phase + 1.3 * i as f64).sin());
    state.step(&d, 1.0);
    state
}

/// The right-hand side and normal matrix of every closed keyframe at the estimate: the
/// folded quadratic's and the window's.
fn keyframe_equations(est: &mut Calibrator) -> (DVector<f64>, nalgebra::DMatrix<f64>) {
    est.relinearise();
    let mut rhs = est.lin_rhs.clone();
    let mut matrix = est.lin_matrix.clone();
    if est.keyframes.folded > 0 {
        let mut shift = DVector::zeros(rhs.len());
        est.state.difference(&est.folded.at, &mut shift);
        rhs += &est.folded.rhs - &est.folded.matrix * shift;
        matrix += &est.folded.matrix;
    }
    (rhs, matrix)
}

/// Two slips of a few tenths of a millimetre and degree, and the information of their
/// measurement.
fn two_slips() -> ([Isometry3<f64>; 2], Matrix6<f64>) {
    let slips = [
        Isometry3::new(
            Vector3::new(2e-4, -1e-4, 5e-4),
            Vector3::new(5e-3, 0.0, -2e-3),
        ),
        Isometry3::new(
            Vector3::new(-3e-4, 1e-4, 0.0),
            Vector3::new(0.0, 4e-3, 1e-3),
        ),
    ];
    let info = Matrix6::from_diagonal(&Vector6::new(1e8, 2e8, 3e8, 1e10, 2e10, 3e10));
    (slips, info)
}

/// Folded keyframes keep their normal equations: each folded at a different estimate,
/// the folded quadratic and the window's, evaluated a little away, agree with all of them
/// relinearised there to second order in the distance, also across a slip before the
/// folded ones and one after (the quadratic's change of variables).
#[test]
fn folded_keyframes_keep_their_normal_equations() {
    let f = fixture();
    let mut p = CalibrationParams::default();
    p.keyframes.window = 8;
    let mut folding = f.calibrator(p);
    let mut all = f.calibrator(CalibrationParams::default());
    let mut data = Data::new(&f.nominal);
    let (slips, info) = two_slips();
    let step = 1e-4;
    let mut k = 0;
    for (n, d) in slips.iter().enumerate() {
        for _ in 0..12 {
            push_keyframe(&f, &mut folding, &mut data, k);
            push_keyframe(&f, &mut all, &mut data, k);
            k += 1;
            // Each fold at another estimate.
            let state = moved_state(&folding, step, k as f64);
            folding.state.copy_from(&state);
            all.state.copy_from(&state);
            folding.fold_oldest();
            // A pass at this estimate, over two profiles.
            folding.advance_pass(5);
            folding.advance_pass(usize::MAX);
            assert!(!folding.pass.running());
        }
        assert!(folding.keyframes.folded > 0, "slip {n}");
        assert_eq!(all.keyframes.folded, 0);
        folding.slipped(d, &info);
        all.slipped(d, &info);
        assert_eq!(folding.state, all.state);
    }
    let state = moved_state(&folding, step, 0.5);
    folding.state.copy_from(&state);
    all.state.copy_from(&state);
    let (rhs, matrix) = keyframe_equations(&mut folding);
    let (want_rhs, want_matrix) = keyframe_equations(&mut all);
    // A first-order error (a missing or wrong shift, a wrong change of variables) would
    // be of the size of the matrix times the step.
    let first_order = want_matrix.norm() * step;
    let rhs_error = (&rhs - &want_rhs).norm();
    assert!(
        rhs_error < 1e-3 * first_order,
        "rhs {rhs_error:e} vs {first_order:e}"
    );
    let matrix_error = (&matrix - &want_matrix).norm() / want_matrix.norm();
    assert!(matrix_error < 1e-2, "matrix {matrix_error:e}");
}

/// A relinearisation spread over profiles gives the window's normal equations of one
/// rebuilt at once at the pass's estimate, with a keyframe closed and the estimate moved
/// while it runs; the estimate is left as it was.
#[test]
fn a_pass_over_profiles_equals_a_relinearisation_at_once() {
    let f = fixture();
    let mut p = CalibrationParams::default();
    p.solve.relinearise_per_profile = 2;
    let mut est = f.calibrator(p);
    let mut data = Data::new(&f.nominal);
    for k in 0..6 {
        push_keyframe(&f, &mut est, &mut data, k);
    }
    let at = moved_state(&est, 1e-4, 1.0);
    est.state.copy_from(&at);
    est.start_pass();
    est.advance_pass(2);
    push_keyframe(&f, &mut est, &mut data, 6);
    let later = moved_state(&est, 1e-4, 2.0);
    est.state.copy_from(&later);
    while est.pass.running() {
        est.advance_pass(2);
    }
    assert_eq!(est.state, later);
    assert_eq!(est.linearised_at, at);
    let (matrix, rhs) = (est.lin_matrix.clone(), est.lin_rhs.clone());
    assert!(matrix.norm() > 0.0);
    est.state.copy_from(&at);
    est.relinearise();
    assert_eq!(matrix, est.lin_matrix);
    assert_eq!(rhs, est.lin_rhs);
}

/// Under a finite budget a forgotten lock's window is rebuilt in a pass over profiles: done,
/// its equations are those rebuilt at once at the estimate before the lock, without the
/// lock's keyframes.
#[test]
fn a_forgotten_lock_is_rebuilt_over_profiles_as_at_once() {
    let f = fixture();
    let mut p = CalibrationParams::default();
    p.solve.relinearise_per_profile = 2;
    let (mut est, before) = young_lock_after_keyframes(&f, p);
    est.lose_lock(1e-3);
    assert_eq!(est.keyframes.len(), 3);
    assert_eq!(est.state, before);
    assert!(est.pass.replaces && est.pass.running());
    est.advance_pass(2);
    assert!(est.pass.replaces, "two of three keyframes");
    est.advance_pass(2);
    assert!(!est.pass.replaces && !est.pass.running());
    assert_eq!(est.linearised_at, before);
    let (matrix, rhs) = (est.lin_matrix.clone(), est.lin_rhs.clone());
    assert!(matrix.norm() > 0.0);
    est.relinearise();
    assert_eq!(matrix, est.lin_matrix);
    assert_eq!(rhs, est.lin_rhs);
}

/// Under a finite budget a fold is a pass over profiles: until it is done the window
/// keeps its keyframes and nothing is folded; done, the folded quadratic and the window's
/// normal equations are those of a fold at once at the pass's estimate, with a keyframe
/// closed while it runs, and the estimate is left as it was.
#[test]
fn a_fold_over_profiles_equals_a_fold_at_once() {
    let f = fixture();
    let mut p = CalibrationParams::default();
    p.keyframes.window = 8;
    let mut spread = f.calibrator(p);
    spread.budget = crate::Budget {
        us: 1000.0,
        ..crate::Budget::default()
    };
    let mut at_once = f.calibrator(p);
    let mut data = Data::new(&f.nominal);
    for k in 0..10 {
        push_keyframe(&f, &mut spread, &mut data, k);
        push_keyframe(&f, &mut at_once, &mut data, k);
    }
    let at = moved_state(&spread, 1e-4, 1.0);
    for est in [&mut spread, &mut at_once] {
        est.state.copy_from(&at);
        est.fold_oldest();
    }
    assert_eq!(at_once.keyframes.folded, 2);
    assert!(spread.pass.folding());
    spread.advance_pass(3);
    assert_eq!(
        (spread.keyframes.folded, spread.keyframes.closed.len()),
        (0, 10)
    );
    push_keyframe(&f, &mut spread, &mut data, 10);
    push_keyframe(&f, &mut at_once, &mut data, 10);
    at_once.linearise(at_once.keyframes.closed.len() - 1, Equations::Window);
    let later = moved_state(&spread, 1e-4, 2.0);
    spread.state.copy_from(&later);
    // A second fold due meanwhile waits for this one.
    spread.fold_oldest();
    while spread.pass.running() {
        spread.advance_pass(3);
    }
    assert_eq!(spread.state, later);
    assert_eq!(
        (spread.keyframes.folded, spread.keyframes.closed.len()),
        (2, 9)
    );
    assert_eq!(spread.linearised_at, at);
    assert_eq!(spread.folded.at, at_once.folded.at);
    assert!(spread.folded.matrix.norm() > 0.0);
    assert_eq!(spread.folded.matrix, at_once.folded.matrix);
    assert_eq!(spread.folded.rhs, at_once.folded.rhs);
    assert_eq!(spread.lin_matrix, at_once.lin_matrix);
    assert_eq!(spread.lin_rhs, at_once.lin_rhs);
}

/// The window's normal equations as kept (not rebuilt), at the estimate: their
/// right-hand side moved by the estimate's distance from their point, their matrix.
fn kept_window_equations(est: &Calibrator) -> (DVector<f64>, nalgebra::DMatrix<f64>) {
    let mut shift = DVector::zeros(est.rhs.len());
    est.state.difference(&est.linearised_at, &mut shift);
    (
        &est.lin_rhs - &est.lin_matrix * shift,
        est.lin_matrix.clone(),
    )
}

/// Under a finite budget a slip changes the window's variables instead of rebuilding it
/// at once: evaluated a little away, its normal equations agree with the rebuilt ones
/// to second order in the distance, across a first slip and a second (whose keyframes
/// before the first hold it at its estimate); the estimate is the same, and a pass runs
/// to refresh them.
#[test]
fn a_slip_changes_the_windows_variables_as_a_rebuild_would() {
    let f = fixture();
    let mut spread = f.calibrator(CalibrationParams::default());
    spread.budget = crate::Budget {
        us: 1000.0,
        ..crate::Budget::default()
    };
    let mut at_once = f.calibrator(CalibrationParams::default());
    let mut data = Data::new(&f.nominal);
    let (slips, info) = two_slips();
    let step = 1e-4;
    for (n, d) in slips.iter().enumerate() {
        for k in 0..6 {
            push_keyframe(&f, &mut spread, &mut data, 6 * n + k);
            push_keyframe(&f, &mut at_once, &mut data, 6 * n + k);
        }
        let state = moved_state(&spread, step, n as f64);
        for est in [&mut spread, &mut at_once] {
            est.state.copy_from(&state);
            est.relinearise();
            est.slipped(d, &info);
        }
        assert_eq!(spread.state, at_once.state, "slip {n}");
        assert!(spread.pass.running() && !at_once.pass.running(), "slip {n}");
        let near = moved_state(&spread, step, 0.5 + n as f64);
        spread.state.copy_from(&near);
        at_once.state.copy_from(&near);
        let (rhs, matrix) = kept_window_equations(&spread);
        let (want_rhs, want_matrix) = keyframe_equations(&mut at_once);
        // A first-order error (a wrong change of variables, none) would be of the size of
        // the matrix times the step.
        let first_order = want_matrix.norm() * step;
        let rhs_error = (&rhs - &want_rhs).norm();
        assert!(
            rhs_error < 1e-3 * first_order,
            "slip {n}: rhs {rhs_error:e} vs {first_order:e}"
        );
        let matrix_error = (&matrix - &want_matrix).norm() / want_matrix.norm();
        assert!(matrix_error < 1e-2, "slip {n}: matrix {matrix_error:e}");
        // The pass done, the two are one.
        spread.advance_pass(usize::MAX);
        spread.state.copy_from(&at_once.state);
    }
}

/// Under a finite budget the acquisition's grid is tried in the order of its starts'
/// scores: with the profile's points on the surface from one of the grid's starts (on the
/// three faces at a corner of the cube, so that no other start leaves them all on it), that
/// start comes first, the scores rise along the order, and the order is the grid's,
/// permuted.
#[test]
fn the_grid_start_that_puts_the_profile_on_the_surface_is_tried_first() {
    let f = fixture();
    let mut est = f.calibrator(CalibrationParams::default());
    est.budget = crate::Budget {
        us: 1000.0,
        ..crate::Budget::default()
    };
    // Four points on each face x = 0.05, y = 0.05, z = 0.05 of the cube, within 30 mm of
    // its corner, the faces in turn (the ranking scores every few points).
    est.points = (0..12)
        .map(|i| {
            let (a, b) = (
                0.02 + 0.007 * (i / 3) as f64,
                0.045 - 0.006 * (i / 3) as f64,
            );
            let p = match i % 3 {
                0 => [0.05, a, b],
                1 => [b, 0.05, a],
                _ => [a, b, 0.05],
            };
            nalgebra::Point3::from(p)
        })
        .collect();
    let grid = super::acquire::GRID_HYPOTHESES;
    for k in [0, 17, 60, grid.len() - 1] {
        let [x, y, z] = grid[k];
        // A profile's budget, all of it left: every point scored.
        est.spent = crate::Work::default();
        est.rank_grid(&Isometry3::translation(-x, -y, -z));
        assert_eq!(est.spent.exact, 12 * grid.len() as u64);
        let g = &est.grid.scores;
        assert_eq!(est.grid.order[0], k);
        assert!(g[k] < 1e-24, "{}", g[k]);
        let second = g[est.grid.order[1]];
        assert!(second > 1e-6, "start {k}: the next scores {second:e}");
        assert!(est.grid.order.windows(2).all(|w| g[w[0]] <= g[w[1]]));
        let mut order = est.grid.order.clone();
        order.sort_unstable();
        assert_eq!(order, (0..grid.len()).collect::<Vec<_>>());
    }
}

/// A young lock in tracking at the fixture's configuration (its lock-on after `keyframes`
/// closed keyframes), the prediction of that capture, and a registration of it `dx` (m)
/// along x from the prediction, converged with an RMS of 30 µm.
fn young_lock(
    f: &Fixture,
    est: &mut Calibrator,
    keyframes: usize,
    dx: f64,
) -> (Isometry3<f64>, scanservo_icp::Registration) {
    use super::lock::{LockStart, Misses, Tracking};
    est.mode = super::lock::Mode::Tracking(Tracking {
        lock: LockStart {
            time: 0.0,
            keyframes,
            locked_at: None,
        },
        misses: Misses::default(),
        prediction_moved: false,
        slip_refining: None,
    });
    let mut data = Data::new(&f.nominal);
    let fk = forward_kinematics(&f.nominal, &mut data, &f.q0).unwrap();
    est.capture(&fk, &[0.0; 7]).unwrap();
    let object = est.captured_object;
    let predicted = est.predict_placements(&object, true, Placements::Captured);
    let transform = Isometry3::translation(dx, 0.0, 0.0) * predicted;
    let reg = scanservo_icp::Registration {
        transform,
        iterations: 6,
        status: scanservo_icp::Status::Converged,
        rms: 3e-5,
        num_correspondences: 600,
        cast_beams: 0,
        eigenvalues: [1.0; 6],
        eigenvectors: Matrix6::identity(),
        weak: [false; 6],
        length_scale: 0.01,
        normal_matrix: Matrix6::from_diagonal(&Vector6::new(1e2, 1e2, 1e2, 1e6, 1e6, 1e6)),
        centroid: transform * nalgebra::Point3::new(0.0, 0.0, 0.05),
    };
    (predicted, reg)
}

/// A young lock is superseded by a registration that passes the lock-on test and lies
/// farther from the prediction than one iteration closes; not by one within that reach,
/// one not converged, one whose RMS fails the lock-on test, nor where the keyframes
/// before the lock are more than one profile relinearises.
#[test]
fn a_young_lock_is_superseded_only_by_a_lock_on_fit_beyond_one_step() {
    use super::lock::RECONVERGE_OFFSET;
    let f = fixture();
    let p = CalibrationParams::default();
    let mut est = f.calibrator(p);
    let (predicted, far) = young_lock(&f, &mut est, 0, 3.0 * RECONVERGE_OFFSET);
    assert!(est.supersedes_lock(&far, &predicted));
    let (predicted, near) = young_lock(&f, &mut est, 0, 0.5 * RECONVERGE_OFFSET);
    assert!(!est.supersedes_lock(&near, &predicted));
    let not_converged = scanservo_icp::Registration {
        status: scanservo_icp::Status::MaxIterations,
        ..far
    };
    assert!(!est.supersedes_lock(&not_converged, &predicted));
    let loose = scanservo_icp::Registration {
        rms: 1.01 * p.acquisition.lock_rms,
        ..far
    };
    assert!(!est.supersedes_lock(&loose, &predicted));
    let many = p.solve.relinearise_per_profile + 1;
    let (predicted, far) = young_lock(&f, &mut est, many, 3.0 * RECONVERGE_OFFSET);
    assert!(!est.supersedes_lock(&far, &predicted));
}

/// A superseded young lock is forgotten and locked on again from the registration: the
/// same keyframes, equations and estimate as losing the lock and locking on from it, under
/// a finite budget, and a lock-on of its own (confirmed `tracking.confirm_lock` after it).
#[test]
fn a_superseded_young_lock_is_locked_on_again_from_its_fit() {
    let f = fixture();
    let build = || {
        let (mut est, before) = young_lock_after_keyframes(&f, CalibrationParams::default());
        let (_, reg) = young_lock(&f, &mut est, 3, 3e-4);
        (est, before, reg)
    };
    let (mut relocked, before, reg) = build();
    relocked.relock(&reg, 0.5).unwrap();
    let (mut reacquired, _, _) = build();
    reacquired.lose_lock(0.5);
    assert_eq!(reacquired.state, before);
    let object = reacquired.captured_object;
    let predicted = reacquired.predict_placements(&object, true, Placements::Captured);
    reacquired
        .start_tracking(Some((&reg, &predicted)), 0.5)
        .unwrap();
    assert_eq!(relocked.keyframes.len(), 3);
    assert!(relocked.keyframes.open.is_some());
    assert_eq!(relocked.state, reacquired.state);
    assert_ne!(relocked.state, before, "the lock-on's update moved it");
    assert_eq!(relocked.lin_matrix, reacquired.lin_matrix);
    assert!(relocked.lock_confirmed(1.5) && !relocked.lock_confirmed(1.4));
}

/// Under a finite budget, a young lock after three closed keyframes (the estimate before
/// its lock-on returned), four keyframes of its own, the estimate moved since and the
/// window relinearised there.
fn young_lock_after_keyframes(
    f: &Fixture,
    p: CalibrationParams,
) -> (Calibrator, super::state::ArmState) {
    let mut est = f.calibrator(p);
    est.budget = crate::cost::Budget {
        us: 1000.0,
        ..crate::cost::Budget::default()
    };
    let mut data = Data::new(&f.nominal);
    for k in 0..3 {
        push_keyframe(f, &mut est, &mut data, k);
    }
    let before = moved_state(&est, 1e-4, 1.0);
    est.state.copy_from(&before);
    est.state_at_lock.copy_from(&before);
    let _ = young_lock(f, &mut est, 3, 0.0);
    for k in 3..7 {
        push_keyframe(f, &mut est, &mut data, k);
    }
    est.state.copy_from(&moved_state(&est, 3e-4, 2.0));
    est.relinearise();
    (est, before)
}
