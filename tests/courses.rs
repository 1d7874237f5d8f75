//! Courses of any shape (docs/scenario.md, "Courses"): analytic cases on a flat part, the
//! bundled seam and raster with the calibrating estimator, random seams, and bad courses
//! refused with errors that name the culprit.

use nalgebra::{Point3, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use scanservo::mesh::Mesh;
use scanservo::sim::{Course, CourseKind, Scenario, Scene, simulate};

/// A flat square plate at z = 0 in O, 0.4 m wide, of 2 x 20 x 20 triangles.
fn plate() -> Mesh {
    let n = 20;
    let at = |i: usize| -0.2 + 0.4 * i as f64 / n as f64;
    let mut vertices = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            vertices.push(Point3::new(at(i), at(j), 0.0));
        }
    }
    let v = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..n {
        for i in 0..n {
            triangles.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
            triangles.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
        }
    }
    Mesh::new(vertices, triangles).unwrap()
}

fn scenario(toml: &str) -> Scenario {
    Scenario::from_toml(toml, "precision").unwrap()
}

#[test]
fn a_polyline_through_points_of_the_line_reproduces_it() {
    let mesh = plate();
    let line = Course::new(
        &scenario("[path]\nstart = [-0.1, 0.02, 0.01]\n[trajectory]\nlength = 0.18"),
        &mesh,
    )
    .unwrap();
    let polyline = Course::new(
        &scenario(
            "[path]\nkind = \"polyline\"\n\
             waypoints = [[-0.1, 0.02, 0.0], [-0.03, 0.02, 0.0], [0.01, 0.02, 0.0], [0.08, 0.02, 0.0]]",
        ),
        &mesh,
    )
    .unwrap();
    assert!((polyline.length - 0.18).abs() < 1e-9, "{}", polyline.length);
    assert_eq!(polyline.sections.len(), 3);
    for k in 0..=180 {
        let p = k as f64 * 1e-3;
        let (a, b) = (line.path.frame(p), polyline.path.frame(p));
        assert!(
            (a.position - b.position).norm() < 1e-6,
            "at {p} m: {} µm apart",
            (a.position - b.position).norm() * 1e6
        );
        assert!((a.rotation - b.rotation).norm() < 1e-6, "at {p} m");
    }
}

#[test]
fn a_circle_of_waypoints_has_the_circles_curvature() {
    let radius = 0.05;
    let waypoints: Vec<String> = (0..=60)
        .map(|k| {
            let phi = k as f64 * 5f64.to_radians();
            format!("[{}, {}, 0.0]", radius * phi.cos(), radius * phi.sin())
        })
        .collect();
    let course = Course::new(
        &scenario(&format!(
            "[path]\nkind = \"spline\"\nwaypoints = [{}]",
            waypoints.join(", ")
        )),
        &plate(),
    )
    .unwrap();
    let arc = radius * 300f64.to_radians();
    assert!(
        (course.length - arc).abs() < 1e-6 * arc,
        "{}",
        course.length
    );
    // Past two waypoint spacings at each end, where the spline's (not-a-knot) ends
    // are good to 3e-5.
    let margin = radius * 10f64.to_radians();
    let mut p = margin;
    while p <= course.length - margin {
        let f = course.path.frame(p);
        let curvature = f.dd_position.norm();
        assert!(
            (curvature * radius - 1.0).abs() < 1e-6,
            "at {p} m: curvature {curvature}, relative error {}",
            curvature * radius - 1.0
        );
        assert!((f.position.norm() - radius).abs() < 1e-9);
        p += 1e-3;
    }
}

#[test]
fn a_fixed_heading_keeps_the_tool_still_through_a_rasters_turns() {
    let course = Course::new(
        &scenario(
            "[path]\nkind = \"raster\"\nstart = [-0.05, -0.02, 0.01]\npass_length = 0.1\n\
             pass_step = [0.0, 0.01, 0.0]\npasses = 4\ndwell = 0.5",
        ),
        &plate(),
    )
    .unwrap();
    let names: Vec<&str> = course.sections.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "pass 0", "turn 0", "pass 1", "turn 1", "pass 2", "turn 2", "pass 3"
        ]
    );
    // The turns' quarter circles cut 5 mm off the passes' inner ends.
    // The spline through the samples rounds the curvature's steps where a turn meets a
    // pass: its length is the drawing's to some micrometres.
    let expected = 4.0 * 0.1 - 6.0 * 0.005 + 3.0 * std::f64::consts::PI * 0.005;
    assert!((course.length - expected).abs() < 2e-5, "{}", course.length);
    for k in 0..=100 {
        let f = course.path.frame(course.length * k as f64 / 100.0);
        assert!((f.rotation - nalgebra::Matrix3::identity()).norm() < 1e-9);
        assert!(f.omega.norm() < 1e-9);
    }
    // A stop at the end of every pass but the last.
    assert_eq!(course.stops.len(), 3);
    // ... in the middle of the quarter circle that ends the pass.
    assert!(
        (course.stops[0].at - 0.099).abs() < 1e-3,
        "{:?}",
        course.stops
    );
}

/// A bad course and the words its error must contain.
fn refused(toml: &str, words: &[&str]) {
    let e = match Scenario::from_toml(toml, "precision").and_then(|s| Scene::new(&s)) {
        Ok(_) => panic!("accepted: {toml}"),
        Err(e) => format!("{e:#}"),
    };
    for w in words {
        assert!(e.contains(w), "`{w}` not in: {e}");
    }
}

#[test]
fn bad_courses_are_refused_naming_the_culprit() {
    let spline = "[path]\nkind = \"spline\"\n";
    refused(
        &format!("{spline}waypoints = [[0.0, 0.01, 0.0219]]"),
        &["waypoints", "at least 2"],
    );
    refused(
        &format!("{spline}waypoints = [[0.0, 0.01, 0.0219], [0.02, nan, 0.02]]"),
        &["waypoint 1", "not finite"],
    );
    refused(
        &format!("{spline}waypoints = [[0.0, 0.01, 0.0219], [0.02, 0.01, 0.12]]"),
        &["waypoint 1", "off the part"],
    );
    refused(
        "[path]\nkind = \"raster\"\nstart = [-0.06, -0.028, 0.1]\npass_length = 0.14\n\
         pass_step = [0.0, 0.004, 0.0]\npasses = 15\nmin_turn_radius = 0.001",
        &["cannot follow", "by 0.140 m (pass 0)", "joint 7"],
    );
    refused(
        "[path]\nwaypoints = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]",
        &["only a `polyline` or `spline`"],
    );
    let dir = std::env::temp_dir().join(format!("scanservo-courses-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("seam.csv");
    std::fs::write(&csv, "x,y,z\n0.0,0.01,0.0219\n0.02,0.0065,oops\n").unwrap();
    refused(
        &format!("{spline}file = {:?}", csv.display().to_string()),
        &["seam.csv line 3", "x,y,z"],
    );
}

#[test]
fn a_seam_from_a_csv_file_is_the_seam_of_the_toml() {
    let dir = std::env::temp_dir().join(format!("scanservo-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("seam.csv");
    std::fs::write(
        &csv,
        "# a seam\nx,y,z\n-0.06,0.01,0.0131\n-0.04,0.0163,0.0182\n\n-0.02,0.0178,0.0214\n",
    )
    .unwrap();
    let from_file = scenario(&format!(
        "[path]\nkind = \"spline\"\nfile = {:?}",
        csv.display().to_string()
    ));
    let inline = scenario(
        "[path]\nkind = \"spline\"\n\
         waypoints = [[-0.06, 0.01, 0.0131], [-0.04, 0.0163, 0.0182], [-0.02, 0.0178, 0.0214]]",
    );
    let mesh = freeform();
    let (a, b) = (
        Course::new(&from_file, &mesh).unwrap(),
        Course::new(&inline, &mesh).unwrap(),
    );
    assert_eq!(a.length, b.length);
    assert_eq!(a.path.frame(0.03), b.path.frame(0.03));
}

/// Random seams on the freeform part: a start in the region the arm reaches, a heading
/// within ±25 deg of +x, a sideways wave, 6 to 9 waypoints on the surface; random model
/// errors of Table 5.1's magnitude. The calibrating estimator keeps 0.1 mm / 0.1 deg on
/// every seam the arm can follow (one refused before the run, unreachable or over a fold
/// of the part, is drawn again).
#[test]
fn twenty_random_seams_within_a_tenth() {
    let mesh = freeform();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(41);
    let (mut done, mut refused, mut worst) = (0, 0, (0.0f64, 0.0f64));
    while done < 20 {
        let mut s = Scenario::preset("precision").unwrap();
        s.seed = rng.random_range(1..1000);
        s.robot.model_error_d_y = (0..7).map(|_| rng.random_range(-0.002..0.002)).collect();
        s.robot.model_error_q_deg = (0..7).map(|_| rng.random_range(-1.0..1.0)).collect();
        s.path.kind = CourseKind::Spline;
        s.path.waypoints = random_seam(&mut rng, &mesh);
        let scene = match Scene::new(&s) {
            Ok(scene) => scene,
            Err(e) => {
                // Refused before the run: beyond the arm, or over a fold of the part
                // tighter than the tool's turn.
                let e = format!("{e}");
                assert!(
                    e.contains("cannot follow") || e.contains("turns with"),
                    "{e}"
                );
                refused += 1;
                assert!(refused < 40, "most random seams are unreachable");
                continue;
            }
        };
        let r = simulate(&scene, |_| true);
        let m = &r.summary;
        assert!(r.error.is_none(), "seam {done}: {:?}", r.error);
        assert!(
            m.max_total_error_mm <= 0.1 && m.max_total_error_deg <= 0.1,
            "seam {done} {:?}: {} mm / {} deg",
            s.path.waypoints,
            m.max_total_error_mm,
            m.max_total_error_deg
        );
        worst = (
            worst.0.max(m.max_total_error_mm),
            worst.1.max(m.max_total_error_deg),
        );
        done += 1;
    }
    eprintln!(
        "20 seams ({refused} refused before the run): worst {:.4} mm / {:.4} deg",
        worst.0, worst.1
    );
}

/// The presets' workpiece in O.
fn freeform() -> Mesh {
    let scene = Scene::new(&Scenario::preset("precision").unwrap()).unwrap();
    Mesh::clone(scene.mesh())
}

fn random_seam(rng: &mut Xoshiro256PlusPlus, mesh: &Mesh) -> Vec<[f64; 3]> {
    let count = rng.random_range(6..=9);
    let heading = rng.random_range(-25f64..25.0).to_radians();
    let (amplitude, waves) = (rng.random_range(0.0..0.008), rng.random_range(0.3..1.2));
    let start = (rng.random_range(-0.06..-0.04), rng.random_range(0.0..0.02));
    let step = rng.random_range(0.015..0.02);
    (0..count)
        .map(|k| {
            let (along, across) = (k as f64 * step, amplitude * (k as f64 * waves).sin());
            let x = start.0 + along * heading.cos() - across * heading.sin();
            let y = start.1 + along * heading.sin() + across * heading.cos();
            let top = Point3::new(x, y, 0.5);
            let hit = mesh
                .cast_ray(&top, &-Vector3::z(), 1.0)
                .map_or(0.0, |h| 0.5 - h.0);
            [x, y, hit]
        })
        .collect()
}

#[test]
fn the_course_plot_colours_the_samples_by_their_error() {
    let mesh = plate();
    let course = Course::new(&scenario("[path]\nstart = [-0.1, 0.02, 0.01]"), &mesh).unwrap();
    let n = 50;
    let at = |k: usize| {
        course
            .path
            .frame(course.length * k as f64 / n as f64)
            .position
            * 1e3
    };
    let recording = scanservo::sim::Recording {
        time_s: (0..n).map(|k| 1.0 + k as f64).collect(),
        total_error_mm: (0..n).map(|k| if k == 7 { 0.1 } else { 0.0 }).collect(),
        contact_o_mm: (0..n).map(|k| at(k).into()).collect(),
        ..Default::default()
    };
    let dir = std::env::temp_dir().join(format!("scanservo-course-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("course.svg");
    scanservo::sim::write_course_plot(&course, &mesh, &recording, 1.0, "test", &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    // One red sample (the largest error, at the top of the scale), the rest green.
    assert_eq!(text.matches("#F0283C").count(), 1, "{}", &text[..400]);
    assert_eq!(text.matches("#28AA3C").count(), n - 1);
}
