//! The line scanner against analytic oracles (plane, sphere, occluders, range limits) and
//! the thesis's brute-force beam-triangle method (2.38)-(2.42) on the default workpiece;
//! the noise model (2.43) statistically.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use scanservo_scanner::*;
use std::f64::consts::FRAC_PI_2;

type Rng = rand::rngs::Xoshiro256PlusPlus;

fn rng(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// A square of edge `size` in the x-y plane of its own frame, normal +z.
fn square(size: f64) -> Mesh {
    let h = size / 2.0;
    let v = vec![
        Point3::new(-h, -h, 0.0),
        Point3::new(h, -h, 0.0),
        Point3::new(h, h, 0.0),
        Point3::new(-h, h, 0.0),
    ];
    Mesh::new(v, vec![[0, 1, 2], [0, 2, 3]]).unwrap()
}

/// Pose in S of a frame whose origin is `distance` ahead along S's y axis, its z axis
/// pointing back at the sensor, then tilted by `tilt` about S's z and x.
fn facing(distance: f64, tilt_z: f64, tilt_x: f64) -> Isometry3<f64> {
    let face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2); // z -> -y
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tilt_z)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_x);
    Isometry3::from_parts(Translation3::new(0.0, distance, 0.0), tilt * face)
}

fn noise_free(scanner: &LineScanner, target: &Mesh, iso: &Isometry3<f64>) -> Profile {
    scanner.scan::<Rng>(target, iso, None).unwrap()
}

#[test]
fn beam_angles_at_the_ends_are_plus_minus_10_7_deg() {
    let p = ScannerParams::default();
    assert!((p.beam_angle(0).to_degrees() + 10.7).abs() < 1e-12);
    assert!((p.beam_angle(639).to_degrees() - 10.7).abs() < 1e-12);
    assert!((p.t_g() - 190.0 / 290.0).abs() < 1e-15);
}

#[test]
fn tilted_plane_gives_exact_beam_plane_intersections() {
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let plane = square(1.0);
    for (d, tz, tx) in [
        (0.24, 0.0, 0.0),
        (0.25, 0.3, 0.0),
        (0.22, -0.2, 0.4),
        (0.27, 0.1, -0.5),
    ] {
        let iso = facing(d, tz, tx);
        let prof = noise_free(&scanner, &plane, &iso);
        let n = iso.rotation * Vector3::z();
        let origin = iso.translation.vector;
        let mut valid = 0;
        for i in 0..640 {
            let u = scanner.params().beam_end(i);
            let t = n.dot(&origin) / n.dot(&u);
            let expected = u * t;
            if (0.19 / 0.29..=1.0).contains(&t) {
                let p = prof.points[i].expect("beam should be valid");
                assert!(
                    (p.coords - expected).norm() < 1e-12,
                    "beam {i}: {p} vs {expected}"
                );
                assert!((prof.distance[i] - expected.norm()).abs() < 1e-12);
                valid += 1;
            } else {
                assert_ne!(prof.status[i], BeamStatus::Valid);
            }
        }
        assert!(valid > 100);
    }
}

#[test]
fn plane_outside_the_measuring_range_gives_no_valid_point() {
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let plane = square(1.0);
    let far = noise_free(&scanner, &plane, &facing(0.30, 0.0, 0.0));
    assert_eq!(far.num_valid(), 0);
    assert!(far.status.iter().all(|s| *s == BeamStatus::NoHit));
    let near = noise_free(&scanner, &plane, &facing(0.15, 0.0, 0.0));
    assert_eq!(near.num_valid(), 0);
    assert!(near.status.iter().all(|s| *s == BeamStatus::Shadowed));
}

#[test]
fn occluder_nearer_than_l_min_shadows_exactly_the_beams_it_covers() {
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let plane = square(1.0);
    let occluder = square(0.02); // spans x in [-0.01, 0.01] at 0.1 m
    let scene = [
        (&plane, facing(0.24, 0.0, 0.0)),
        (&occluder, facing(0.10, 0.0, 0.0)),
    ];
    let mut prof = Profile::default();
    scanner.scan_into::<Rng>(&scene, None, &mut prof).unwrap();
    for i in 0..640 {
        let u = scanner.params().beam_end(i);
        let x_at_occluder = u.x * 0.10 / u.y;
        let expected = if x_at_occluder.abs() <= 0.01 {
            BeamStatus::Shadowed
        } else {
            BeamStatus::Valid
        };
        if (x_at_occluder.abs() - 0.01).abs() > 1e-9 {
            assert_eq!(prof.status[i], expected, "beam {i}");
        }
    }
    let shadowed = prof
        .status
        .iter()
        .filter(|s| **s == BeamStatus::Shadowed)
        .count();
    assert!(shadowed > 50 && shadowed < 640, "{shadowed}");
}

#[test]
fn sphere_points_lie_on_the_sphere() {
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let (r, n) = (0.05, 60);
    let sphere = Mesh::sphere(r, n).unwrap();
    let iso = Isometry3::translation(0.004, 0.25, 0.01);
    let prof = noise_free(&scanner, &sphere, &iso);
    // Facets deviate from the sphere by at most the sagitta of the longest edge.
    let max_edge = std::f64::consts::FRAC_PI_2 / n as f64 * r * 1.5;
    let sagitta = max_edge * max_edge / (8.0 * r);
    assert!(prof.num_valid() > 50);
    for p in prof.valid_points() {
        let d = (p.coords - iso.translation.vector).norm();
        assert!(d <= r + 1e-12 && d >= r - sagitta, "{d}");
    }
}

/// The thesis's method: (2.39) for every beam and every triangle, in S.
fn brute_force(
    scanner: &LineScanner,
    mesh: &Mesh,
    iso_s_o: &Isometry3<f64>,
) -> Vec<Option<Vector3<f64>>> {
    let tris: Vec<[Vector3<f64>; 3]> = (0..mesh.triangles().len())
        .map(|j| mesh.triangle(j).map(|p| (iso_s_o * p).coords))
        .collect();
    let t_g = scanner.params().t_g();
    (0..scanner.params().beams)
        .map(|i| {
            let l2 = scanner.params().beam_end(i);
            let mut t_min = f64::INFINITY;
            for [d1, d2, d3] in &tris {
                // A = [l1 - l2, d1 - d3, d2 - d3], b = l1 - d3, x = [t, a, b] (2.39)
                let a = Matrix3::from_columns(&[-l2, d1 - d3, d2 - d3]);
                let Some(inv) = a.try_inverse() else { continue };
                let x = inv * (-d3);
                let (t, a, b) = (x[0], x[1], x[2]);
                if (0.0..=1.0).contains(&t) && a >= 0.0 && b >= 0.0 && 1.0 - a - b >= 0.0 {
                    t_min = t_min.min(t);
                }
            }
            (t_min >= t_g && t_min <= 1.0).then(|| l2 * t_min) // (2.41), (2.42)
        })
        .collect()
}

/// Sensor poses looking down at the workpiece top from about 240 mm, varied.
fn workpiece_poses() -> Vec<Isometry3<f64>> {
    (0..10)
        .map(|k| {
            let k = k as f64;
            let pos = Vector3::new(
                -0.045 + 0.01 * k,
                0.02 * (k * 1.3).sin(),
                0.112 + 0.225 + 0.003 * k,
            );
            let look = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2);
            let tilt = UnitQuaternion::from_euler_angles(
                0.08 * (k * 0.7).cos(),
                0.1 * (k * 0.9).sin(),
                0.5 * k,
            );
            Isometry3::from_parts(Translation3::from(pos), tilt * look).inverse()
        })
        .collect()
}

#[test]
fn scan_matches_the_thesis_brute_force_method_on_the_workpiece() {
    let mesh = Mesh::workpiece();
    mesh.prepare(); // one BVH for all threads, not built by whichever scans first
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let poses = workpiece_poses();
    std::thread::scope(|s| {
        let handles: Vec<_> = poses
            .chunks(5)
            .map(|chunk| {
                let (scanner, mesh) = (&scanner, &mesh);
                s.spawn(move || {
                    for iso in chunk {
                        let ours = noise_free(scanner, mesh, iso);
                        let oracle = brute_force(scanner, mesh, iso);
                        let mut valid = 0;
                        for (i, o) in oracle.iter().enumerate() {
                            match (ours.points[i], o) {
                                (Some(p), Some(q)) => {
                                    assert!((p.coords - q).norm() < 1e-9, "beam {i}: {p} vs {q}");
                                    valid += 1;
                                }
                                (None, None) => {}
                                (a, b) => panic!("beam {i}: ours {a:?}, oracle {b:?}"),
                            }
                        }
                        assert!(
                            valid > 200,
                            "only {valid} valid beams: pose does not look at the workpiece"
                        );
                    }
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap();
        }
    });
}

#[test]
fn noise_lies_along_the_beam_with_the_stated_statistics() {
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let plane = square(1.0);
    let iso = facing(0.24, 0.1, 0.2);
    let clean = noise_free(&scanner, &plane, &iso);
    let mut r = rng(11);
    let mut errors = Vec::new();
    for _ in 0..100 {
        let noisy = scanner.scan(&plane, &iso, Some(&mut r)).unwrap();
        for (a, b) in noisy.points.iter().zip(&clean.points) {
            if let (Some(a), Some(b)) = (a, b) {
                let e = a - b;
                let dir = b.coords.normalize();
                assert!(e.cross(&dir).norm() < 1e-15, "error not along the beam");
                errors.push(e.dot(&dir));
            }
        }
    }
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let std = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let sigma = 65e-6;
    assert!(mean.abs() < 5.0 * sigma / n.sqrt(), "mean {mean}");
    assert!(
        (std / sigma - 1.0).abs() < 5.0 / (2.0 * n).sqrt(),
        "std {std}"
    );
    // The same seed gives the same scan.
    let a = scanner.scan(&plane, &iso, Some(&mut rng(5))).unwrap();
    let b = scanner.scan(&plane, &iso, Some(&mut rng(5))).unwrap();
    assert_eq!(a, b);
}

#[test]
fn bad_parameters_and_poses_are_errors() {
    assert!(
        LineScanner::new(ScannerParams {
            beams: 1,
            ..Default::default()
        })
        .is_err()
    );
    assert!(
        LineScanner::new(ScannerParams {
            l_min: 0.3,
            ..Default::default()
        })
        .is_err()
    );
    assert!(
        LineScanner::new(ScannerParams {
            noise_sigma: -1.0,
            ..Default::default()
        })
        .is_err()
    );
    assert!(
        LineScanner::new(ScannerParams {
            opening_angle_deg: f64::NAN,
            ..Default::default()
        })
        .is_err()
    );
    let scanner = LineScanner::new(ScannerParams::default()).unwrap();
    let bad = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        scanner.scan::<Rng>(&square(1.0), &bad, None),
        Err(ScannerError::NonFinitePose(_))
    ));
}
