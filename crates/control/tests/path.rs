//! The path: unit speed, orthonormal right-handed contact frames, derivatives against
//! finite differences, and continuity of the third derivative across knots; the trajectory
//! starts and ends at rest and reaches v_d in between.

use nalgebra::{Point3, Vector3};
use scanservo_control::*;

/// A wavy course over a curved surface z = f(x, y), sampled every 2 mm.
fn surface(x: f64, y: f64) -> (f64, Vector3<f64>) {
    let z = 0.01 * (30.0 * x).sin() + 0.005 * (20.0 * y + 10.0 * x).cos() - 0.5 * x * x;
    let dzdx = 0.3 * (30.0 * x).cos() - 0.05 * (20.0 * y + 10.0 * x).sin() - x;
    let dzdy = -0.1 * (20.0 * y + 10.0 * x).sin();
    (z, Vector3::new(-dzdx, -dzdy, 1.0).normalize())
}

fn test_path() -> Path {
    let (mut pts, mut nrm) = (Vec::new(), Vec::new());
    for i in 0..=100 {
        let x = i as f64 * 0.002;
        let y = 0.01 * (8.0 * x).sin();
        let (z, n) = surface(x, y);
        pts.push(Point3::new(x, y, z));
        nrm.push(n);
    }
    Path::new(&pts, &nrm).unwrap()
}

#[test]
fn unit_speed_and_orthonormal_right_handed_frames() {
    let path = test_path();
    let l = path.length();
    assert!(l > 0.2 && l < 0.25, "{l}");
    for k in 0..=1000 {
        let f = path.frame(l * k as f64 / 1000.0);
        assert!(
            (f.d_position.norm() - 1.0).abs() < 1e-9,
            "speed {}",
            f.d_position.norm()
        );
        let r = f.rotation;
        assert!((r.transpose() * r - nalgebra::Matrix3::identity()).amax() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((r.column(0) - f.d_position).norm() < 1e-12);
    }
    // Arc length by brute force: a fine polyline of the positions.
    let mut poly = 0.0;
    let n = 20000;
    for k in 0..n {
        poly += (path.frame(l * (k + 1) as f64 / n as f64).position
            - path.frame(l * k as f64 / n as f64).position)
            .norm();
    }
    assert!((poly / l - 1.0).abs() < 1e-6, "polyline {poly} vs {l}");
}

#[test]
fn arc_length_parametrisation_is_exact_on_uneven_samples() {
    // Samples alternately 2 mm and 3 mm apart: the spline's speed |π'| changes inside every
    // segment, so t(s) is not linear there (the case the arc-length table must handle).
    let (mut pts, mut nrm) = (Vec::new(), Vec::new());
    let mut x = 0.0;
    for i in 0..60 {
        let (z, n) = surface(x, 0.0);
        pts.push(Point3::new(x, 0.0, z));
        nrm.push(n);
        x += if i % 2 == 0 { 0.002 } else { 0.003 };
    }
    let path = Path::new(&pts, &nrm).unwrap();
    // Every 1 mm piece, measured as a polyline of 4000 chords (chord error ~ δ²κ²/24
    // relative, below 1e-13 here), is 1 mm long: t(p) is the true arc-length parameter, not
    // just close to it (the table's Hermite guess alone is off by 5e-8 m, 2e-10 m even with
    // 32 entries per segment; the Newton step brings it below 1e-13 m).
    let piece = 1e-3;
    let n = 4000;
    for k in 0..60 {
        let p0 = (path.length() - piece) * k as f64 / 59.0;
        let mut poly = 0.0;
        let mut last = path.frame(p0).position;
        for i in 1..=n {
            let next = path.frame(p0 + piece * i as f64 / n as f64).position;
            poly += (next - last).norm();
            last = next;
        }
        assert!(
            (poly - piece).abs() < 1e-12,
            "piece at {p0}: {:e} m off",
            poly - piece
        );
    }
}

#[test]
fn derivatives_match_finite_differences() {
    let path = test_path();
    let h = 2e-5;
    for k in 1..50 {
        let p = path.length() * k as f64 / 50.0;
        let (a, f, b) = (path.frame(p - h), path.frame(p), path.frame(p + h));
        let close = |x: Vector3<f64>, y: Vector3<f64>, tol: f64| {
            assert!((x - y).norm() < tol, "{x} vs {y}")
        };
        close((b.position - a.position) / (2.0 * h), f.d_position, 1e-6);
        close(
            (b.d_position - a.d_position) / (2.0 * h),
            f.dd_position,
            1e-5 * f.dd_position.norm().max(1.0),
        );
        close(
            (b.dd_position - a.dd_position) / (2.0 * h),
            f.ddd_position,
            1e-3 * f.ddd_position.norm().max(1.0),
        );
        let dr = (b.rotation - a.rotation) / (2.0 * h);
        assert!((dr - f.d_rotation).amax() < 1e-5);
        let ddr = (b.d_rotation - a.d_rotation) / (2.0 * h);
        assert!((ddr - f.dd_rotation).amax() < 1e-3 * f.dd_rotation.amax().max(1.0));
        close(
            (b.omega - a.omega) / (2.0 * h),
            f.d_omega,
            1e-3 * f.d_omega.norm().max(1.0),
        );
        assert!((f.omega.cross_matrix() * f.rotation - f.d_rotation).amax() < 1e-10);
    }
}

#[test]
fn third_derivative_is_continuous_across_knots() {
    let path = test_path();
    let knots = path.knot_lengths();
    for &s in &knots[2..knots.len() - 2] {
        let (a, b) = (path.frame(s - 1e-9), path.frame(s + 1e-9));
        assert!(
            (a.ddd_position - b.ddd_position).norm() < 1e-4 * a.ddd_position.norm().max(1.0),
            "jump at {s}"
        );
    }
}

#[test]
fn bad_paths_are_errors() {
    let p = [Point3::origin(); 3];
    assert!(Path::new(&p, &[Vector3::z(); 3]).is_err());
    let pts: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
    assert!(Path::new(&pts, &[Vector3::z(); 4]).is_err());
    let mut dup = pts.clone();
    dup[2] = dup[1];
    assert!(Path::new(&dup, &[Vector3::z(); 5]).is_err());
    assert!(Path::new(&pts, &[Vector3::zeros(); 5]).is_err());
}

#[test]
fn path_on_a_surface_follows_the_course() {
    // A sphere of radius 0.2: the course from the top along +x is a great circle.
    let project = |p: &Point3<f64>| {
        Some((
            Point3::from(p.coords.normalize() * 0.2),
            p.coords.normalize(),
        ))
    };
    let path = Path::on_surface(
        &Point3::new(0.0, 0.0, 0.25),
        &Vector3::x(),
        0.18,
        0.002,
        project,
    )
    .unwrap();
    assert!(path.length() >= 0.18);
    for k in 0..=90 {
        let f = path.frame(0.18 * k as f64 / 90.0);
        assert!((f.position.norm() - 0.2).abs() < 1e-8);
        assert!(f.position.y.abs() < 1e-12);
        assert!((f.rotation.column(2) - f.position.normalize()).norm() < 1e-7);
        // The curvature of a great circle: |π''| = 1/r.
        assert!(
            (f.dd_position.norm() - 5.0).abs() < 1e-4,
            "{}",
            f.dd_position.norm()
        );
    }
    // Arc length: the great-circle angle from the start is p / r, at any p (not only knots).
    let start = path.frame(0.0).position;
    for k in 0..=997 {
        let p = 0.18 * k as f64 / 997.0;
        let angle = start.angle(&path.frame(p).position);
        assert!((angle * 0.2 - p).abs() < 1e-7, "p {p}: arc {}", angle * 0.2);
    }
}

#[test]
fn trajectory_rests_then_moves_at_v_d_then_rests() {
    let path = test_path();
    let params = TrajectoryParams {
        length: 0.18,
        ..Default::default()
    };
    let mut tr = Trajectory::new(params, &path).unwrap();
    let total = params.t_end() + 2.0;
    let steps = (total / params.dt) as usize;
    let mut max_speed: f64 = 0.0;
    let mut first = None;
    for _ in 0..steps {
        tr.step();
        let d = tr.desired(&path);
        max_speed = max_speed.max(linear_speed(&d.twist));
        if tr.time() < params.t_init {
            assert_eq!(d.p, 0.0);
        }
        if first.is_none() && d.p > 0.0 {
            first = Some(tr.time());
        }
    }
    let d = tr.desired(&path);
    assert!((max_speed - 0.007).abs() < 1e-6, "{max_speed}");
    assert!(
        (d.p - 0.18).abs() < 1e-6 && d.p_dot.abs() < 1e-6,
        "{} {}",
        d.p,
        d.p_dot
    );
    assert!(linear_speed(&d.twist) < 1e-6);
    assert!((params.t_end() - (1.0 + 0.18 / 0.007)).abs() < 1e-12);
    assert!(first.unwrap() > params.t_init - 1e-9);
    assert!(
        Trajectory::new(
            TrajectoryParams {
                length: 1.0,
                ..Default::default()
            },
            &path
        )
        .is_err()
    );
}

#[test]
fn a_stop_rests_the_parameter_for_its_seconds() {
    let path = test_path();
    let params = TrajectoryParams {
        t_init: 1.0,
        speed: 0.01,
        length: 0.1,
        ..Default::default()
    };
    let stops = [
        Stop {
            at: 0.03,
            seconds: 2.0,
        },
        Stop {
            at: 0.05,
            seconds: 0.5,
        },
    ];
    let tr = Trajectory::with_stops(params, &path, &stops).unwrap();
    // 3 s to the first stop, 2 s there, 2 s to the second, 0.5 s there, 5 s to the end.
    for (t, p) in [
        (1.0, 0.0),
        (2.5, 0.015),
        (4.0, 0.03),
        (5.5, 0.03),
        (6.0, 0.03),
        (7.0, 0.04),
        (8.0, 0.05),
        (8.5, 0.05),
        (9.5, 0.06),
        (13.5, 0.1),
        (20.0, 0.1),
    ] {
        assert!(
            (tr.raw_parameter(t) - p).abs() < 1e-12,
            "p({t}) = {}",
            tr.raw_parameter(t)
        );
    }
    assert!((tr.t_end() - 13.5).abs() < 1e-12);
    let back = [stops[1], stops[0]];
    assert!(Trajectory::with_stops(params, &path, &back).is_err());
    let beyond = [Stop {
        at: 0.2,
        seconds: 1.0,
    }];
    assert!(Trajectory::with_stops(params, &path, &beyond).is_err());
}

/// A halt holds the unfiltered parameter where it was: the filtered one comes to rest at
/// that arc length (the filter's gain is 1), its rate falling monotonically from the path
/// speed and never below zero, within 1.5 s; a second halt keeps the first.
#[test]
fn a_halt_brings_the_motion_to_rest_where_it_was() {
    let path = test_path();
    let params = TrajectoryParams {
        t_init: 0.5,
        speed: 0.02,
        length: 0.18,
        ..Default::default()
    };
    let mut tr = Trajectory::new(params, &path).unwrap();
    let halt_at = 4.0;
    while tr.time() < halt_at {
        tr.step();
    }
    let held = tr.raw_parameter(tr.time());
    assert!((held - 0.02 * (tr.time() - 0.5)).abs() < 1e-9, "{held}");
    tr.halt();
    let since = tr.halted_at().unwrap();
    let mut last_rate = tr.parameter()[1];
    assert!((last_rate - 0.02).abs() < 1e-6, "{last_rate}");
    while tr.time() < since + 3.0 {
        tr.step();
        if tr.time() > since + 0.5 {
            tr.halt();
        }
        let [p, rate, _] = tr.parameter();
        assert!(
            rate <= last_rate + 1e-12 && rate >= -1e-15,
            "rate {rate} after {last_rate}"
        );
        assert!(p <= held + 1e-12, "{p} beyond {held}");
        last_rate = rate;
        if tr.time() > since + 1.5 {
            assert!(rate < 1e-5 && (held - p) < 1e-5, "not at rest: {p} {rate}");
        }
    }
    assert_eq!(tr.halted_at(), Some(since));
    assert_eq!(tr.raw_parameter(since + 100.0), held);
}

#[test]
fn a_fixed_heading_holds_x_in_the_tangent_plane_with_consistent_derivatives() {
    let heading = Vector3::new(1.0, 0.3, 0.0);
    let path = test_path().with_heading(Heading::Fixed(heading)).unwrap();
    let h = 2e-5;
    for k in 1..50 {
        let p = path.length() * k as f64 / 50.0;
        let (a, f, b) = (path.frame(p - h), path.frame(p), path.frame(p + h));
        let (x, z) = (f.rotation.column(0), f.rotation.column(2));
        // x is the heading with its normal part removed.
        let along = heading - z * z.dot(&heading);
        assert!((x - along.normalize()).norm() < 1e-12);
        assert!(
            (f.rotation.transpose() * f.rotation - nalgebra::Matrix3::identity()).amax() < 1e-12
        );
        let dr = (b.rotation - a.rotation) / (2.0 * h);
        assert!((dr - f.d_rotation).amax() < 1e-5);
        assert!((f.omega.cross_matrix() * f.rotation - f.d_rotation).amax() < 1e-10);
        let domega = (b.omega - a.omega) / (2.0 * h);
        assert!((domega - f.d_omega).norm() < 1e-3 * f.d_omega.norm().max(1.0));
    }
    let along_normal = test_path().with_heading(Heading::Fixed(Vector3::z()));
    assert!(along_normal.is_err());
}

#[test]
fn not_a_knot_ends_reproduce_a_quintic() {
    let f = |t: f64| {
        Vector3::new(
            t,
            0.3 * t * t - 0.1 * t.powi(3),
            0.02 * t.powi(5) - 0.1 * t.powi(4),
        )
    };
    let pts: Vec<Point3<f64>> = (0..9).map(|k| Point3::from(f(k as f64 * 0.25))).collect();
    let nrm = vec![Vector3::z(); pts.len()];
    let through = Path::through(&pts, &nrm).unwrap();
    let natural = Path::new(&pts, &nrm).unwrap();
    // The quintic's points between the samples, near the ends above all: exact with
    // not-a-knot ends, not with natural ones.
    let mut worst_natural: f64 = 0.0;
    for (k, s) in through.knot_lengths().windows(2).enumerate() {
        let mid = through.frame(0.5 * (s[0] + s[1])).position;
        // The distance from `mid` to the quintic: Newton on f'(t) · (f(t) - mid) = 0.
        let df = |t: f64| (f(t + 1e-6) - f(t - 1e-6)) / 2e-6;
        let mut t = k as f64 * 0.25 + 0.125;
        for _ in 0..30 {
            let g = df(t).dot(&(f(t) - mid));
            let dg = (df(t + 1e-6).dot(&(f(t + 1e-6) - mid))
                - df(t - 1e-6).dot(&(f(t - 1e-6) - mid)))
                / 2e-6;
            t -= g / dg;
        }
        let nearest = (f(t) - mid).norm();
        assert!(nearest < 1e-9, "segment {k}: {nearest}");
        let mid_natural = natural.frame(0.5 * (s[0] + s[1])).position;
        worst_natural = worst_natural.max((mid_natural - mid).norm());
    }
    assert!(worst_natural > 1e-5, "{worst_natural}");
    assert!(Path::through(&pts[..5], &nrm[..5]).is_err());
}
