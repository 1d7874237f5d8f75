//! The course on the workpiece's surface (§5.1.1 and docs/scenario.md, "Courses"): a line
//! marched over the surface from `[path] start`, a polyline or a raster drawn in space and
//! projected onto it, or a spline through waypoints on it; sampled every `spacing`, with the
//! normals interpolated from the vertices, its sections named and its stops placed.

use nalgebra::{Point3, Vector3};
use scanservo_control::{Heading, Path, Stop};
use scanservo_scanner::Mesh;

use super::drawing::Drawing;
use super::surface::Surface;
use crate::error::{Result, SimError};
use crate::scenario::{CourseKind, HeadingRule, PathConfig, Scenario};

/// Samples of margin before the start and past the end of a drawn course, on the drawing
/// continued: they keep the spline's end effects (and a surface's noise amplified there)
/// off the course.
const MARGIN: usize = 3;

/// A named part of the course: a pass, a turn, the segment between two waypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// `line`, `segment 3`, `pass 7`, `turn 7`.
    pub name: String,
    /// Arc length where it starts (m).
    pub from: f64,
    /// Arc length where it ends (m).
    pub to: f64,
}

/// The course a run follows: its path, the length followed, its sections and stops.
#[derive(Debug, Clone)]
pub struct Course {
    /// The arc-length parametrised path with its contact frames.
    pub path: Path,
    /// The length followed (m): `trajectory.length` for a line, the drawing's for the rest.
    pub length: f64,
    /// Its sections in order, covering [0, length].
    pub sections: Vec<Section>,
    /// Where the trajectory rests (`[path] dwell`).
    pub stops: Vec<Stop>,
}

impl Course {
    /// The course `scenario` describes on the workpiece `mesh` (in O): what
    /// [`crate::Scene::new`] builds, to look at before a run. Its length is the whole
    /// drawing's for a drawn course, `trajectory.length` for a line.
    pub fn new(scenario: &Scenario, mesh: &Mesh) -> Result<Self> {
        scenario.path.validate()?;
        course(scenario, mesh)
    }

    /// The section holding arc length `p` (the last one past the end).
    pub fn section_at(&self, p: f64) -> &Section {
        let k = self.sections.partition_point(|s| s.to <= p);
        &self.sections[k.min(self.sections.len() - 1)]
    }
}

/// The course of `scenario` on `mesh`.
pub(super) fn course(scenario: &Scenario, mesh: &Mesh) -> Result<Course> {
    let pc = &scenario.path;
    let surface = Surface::new(mesh);
    let course = match pc.kind {
        CourseKind::Line => line(scenario, &surface)?,
        CourseKind::Polyline => {
            let waypoints = on_surface(&waypoints(pc)?, pc, &surface)?;
            let names = (0..waypoints.len() - 1)
                .map(|k| format!("segment {k}"))
                .collect();
            let drawing = Drawing::polyline(&waypoints, pc.corner_radius, names, |k| k, |_| true)?;
            let along = projection(pc, &surface, &waypoints[0])?;
            lay(&drawing, pc, |p| surface.along(p, &along))?
        }
        CourseKind::Raster => {
            let (waypoints, along, radius) = raster(pc, &surface)?;
            let names = (0..pc.passes)
                .flat_map(|k| [format!("pass {k}"), format!("turn {k}")])
                .take(2 * pc.passes - 1)
                .collect();
            // Rest where a pass ends (its odd corners).
            let drawing = Drawing::polyline(&waypoints, radius, names, |k| k, |w| w % 2 == 1)?;
            lay(&drawing, pc, |p| surface.along(p, &along))?
        }
        CourseKind::Spline => {
            let waypoints = on_surface(&waypoints(pc)?, pc, &surface)?;
            spline(&waypoints, pc, &surface)?
        }
    };
    let heading = match pc.heading.unwrap_or(if pc.kind == CourseKind::Raster {
        HeadingRule::Fixed
    } else {
        HeadingRule::Tangent
    }) {
        HeadingRule::Tangent => Heading::Tangent,
        HeadingRule::Fixed => {
            Heading::Fixed(Vector3::from(pc.heading_direction.unwrap_or(pc.direction)))
        }
    };
    let course = Course {
        path: course
            .path
            .with_heading(heading)
            .map_err(SimError::part("the course"))?,
        ..course
    };
    check_turns(&course, pc.min_turn_radius)?;
    Ok(course)
}

/// Today's line (§5.1.1): marched from the start along the direction in the plane of the
/// direction and the surface normal, `trajectory.length` long.
fn line(scenario: &Scenario, surface: &Surface<'_>) -> Result<Course> {
    let pc = &scenario.path;
    let length = scenario.trajectory.length;
    let path = Path::on_surface(
        &Point3::from(Vector3::from(pc.start)),
        &Vector3::from(pc.direction),
        length,
        pc.spacing,
        |p| Some(surface.closest(p)),
    )
    .map_err(SimError::part("the course"))?;
    Ok(Course {
        path,
        length,
        sections: vec![Section {
            name: "line".into(),
            from: 0.0,
            to: length,
        }],
        stops: Vec::new(),
    })
}

/// The waypoints of the TOML or of the CSV file, checked.
fn waypoints(pc: &PathConfig) -> Result<Vec<Vector3<f64>>> {
    let bad = |why: String| Err(SimError::Config(format!("`path.waypoints`: {why}")));
    let points: Vec<Vector3<f64>> = match (pc.waypoints.is_empty(), pc.file.is_empty()) {
        (false, true) => pc.waypoints.iter().map(|w| Vector3::from(*w)).collect(),
        (true, false) => read_csv(&pc.file)?,
        (false, false) => return bad("give the waypoints or `path.file`, not both".into()),
        (true, true) => return bad("a polyline or spline needs waypoints (or `path.file`)".into()),
    };
    if points.len() < 2 {
        return bad(format!("need at least 2, got {}", points.len()));
    }
    if let Some(k) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return bad(format!(
            "waypoint {k} is not finite: {:?}",
            points[k].as_slice()
        ));
    }
    if let Some(k) = points.windows(2).position(|w| (w[1] - w[0]).norm() < 1e-6) {
        return bad(format!("waypoints {k} and {} coincide", k + 1));
    }
    Ok(points)
}

/// Waypoints from a CSV file: `x,y,z` per row (m); a first row that is not numbers is a
/// header; empty rows and `#` comments are skipped.
fn read_csv(file: &str) -> Result<Vec<Vector3<f64>>> {
    let text = std::fs::read_to_string(file).map_err(|e| SimError::Io {
        path: file.to_string(),
        message: e.to_string(),
    })?;
    let (mut points, mut header) = (Vec::new(), false);
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let values: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: Option<Vec<f64>> = values.iter().map(|v| v.parse().ok()).collect();
        match parsed {
            Some(v) if v.len() == 3 => points.push(Vector3::new(v[0], v[1], v[2])),
            None if points.is_empty() && !header => header = true,
            _ => {
                return Err(SimError::Config(format!(
                    "`path.file`: {file} line {}: expected `x,y,z` in metres, got `{line}`",
                    i + 1
                )));
            }
        }
    }
    Ok(points)
}

/// The waypoints moved onto the surface (closest points); one farther than
/// `max_offset` off it is refused.
fn on_surface(
    points: &[Vector3<f64>],
    pc: &PathConfig,
    surface: &Surface<'_>,
) -> Result<Vec<Vector3<f64>>> {
    points
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let (q, _) = surface.closest(&Point3::from(*p));
            let off = (q.coords - p).norm();
            if off > pc.max_offset {
                return Err(SimError::Config(format!(
                    "`path.waypoints`: waypoint {k} {:?} is {:.1} mm off the part (at most \
                     `path.max_offset` = {} mm)",
                    p.as_slice(),
                    off * 1e3,
                    pc.max_offset * 1e3
                )));
            }
            Ok(q.coords)
        })
        .collect()
}

/// The unit direction a drawing is projected along: `project_along`, or against the
/// surface normal at `first`.
fn projection(
    pc: &PathConfig,
    surface: &Surface<'_>,
    first: &Vector3<f64>,
) -> Result<Vector3<f64>> {
    match pc.project_along {
        Some(d) => Vector3::from(d)
            .try_normalize(1e-12)
            .filter(|d| d.iter().all(|c| c.is_finite()))
            .ok_or_else(|| SimError::Config("`path.project_along`: zero or not finite".into())),
        None => Ok(-surface.closest(&Point3::from(*first)).1),
    }
}

/// The raster's corner points (the passes' ends, back and forth) in the plane of its passes
/// and steps through the start (projected onto the surface), the direction they are
/// projected along and
/// the turns' radius (half the step across the passes).
fn raster(
    pc: &PathConfig,
    surface: &Surface<'_>,
) -> Result<(Vec<Vector3<f64>>, Vector3<f64>, f64)> {
    let bad = |key: &str, why: &str| Err(SimError::Config(format!("`path.{key}`: {why}")));
    let Some(dir) = Vector3::from(pc.direction).try_normalize(1e-9) else {
        return bad("direction", "must not be zero");
    };
    let step = Vector3::from(pc.pass_step);
    let step = step - dir * dir.dot(&step);
    if step.norm() < 1e-4 {
        return bad("pass_step", "must reach at least 0.1 mm across `direction`");
    }
    if pc.pass_length < step.norm() {
        return bad(
            "pass_length",
            "must be at least the pass step (the turns' diameter)",
        );
    }
    // The drawing lies in the plane of the passes and the steps through the start, which
    // may lie above the surface; it is projected across that plane toward the surface
    // (unless `project_along` says otherwise), the start first.
    let given = Point3::from(Vector3::from(pc.start));
    let outward = surface.closest(&given).1;
    let along = match pc.project_along {
        Some(_) => projection(pc, surface, &given.coords)?,
        None => {
            let normal = dir.cross(&step).normalize();
            if normal.dot(&outward) > 0.0 {
                -normal
            } else {
                normal
            }
        }
    };
    let Some((start, _)) = surface.along(&given, &along) else {
        return bad(
            "start",
            "projected along the drawing's normal it misses the part",
        );
    };
    let start = start.coords;
    let mut corners = Vec::with_capacity(2 * pc.passes);
    for k in 0..pc.passes {
        let a = start + step * k as f64;
        let b = a + dir * pc.pass_length;
        if k % 2 == 0 {
            corners.extend([a, b]);
        } else {
            corners.extend([b, a]);
        }
    }
    Ok((corners, along, step.norm() / 2.0))
}

/// A spline through the waypoints, each of its samples moved to the closest point of the
/// surface. The spline is uniform in the waypoint index: waypoints about evenly spaced
/// give the smoothest course.
fn spline(waypoints: &[Vector3<f64>], pc: &PathConfig, surface: &Surface<'_>) -> Result<Course> {
    // The spline needs six points: fewer waypoints get points halfway between.
    let mut points = waypoints.to_vec();
    let mut index: Vec<f64> = (0..points.len()).map(|k| k as f64).collect();
    while points.len() < 6 {
        let (mut p, mut i) = (vec![points[0]], vec![index[0]]);
        for k in 1..points.len() {
            p.extend([(points[k - 1] + points[k]) / 2.0, points[k]]);
            i.extend([(index[k - 1] + index[k]) / 2.0, index[k]]);
        }
        (points, index) = (p, i);
    }
    let normals: Vec<Vector3<f64>> = points
        .iter()
        .map(|p| surface.closest(&Point3::from(*p)).1)
        .collect();
    let points: Vec<Point3<f64>> = points.into_iter().map(Point3::from).collect();
    let guide = Path::through(&points, &normals).map_err(SimError::part("the course's spline"))?;
    // The waypoints' arc lengths along the guide.
    let knots = guide.knot_lengths();
    let at_waypoint: Vec<f64> = (0..waypoints.len())
        .map(|w| knots[index.iter().position(|&i| i == w as f64).unwrap_or(0)])
        .collect();
    let names = (0..waypoints.len() - 1)
        .map(|k| format!("segment {k}"))
        .collect();
    let drawing = Drawing::guide(guide, &at_waypoint, names);
    lay(&drawing, pc, |p| Some(surface.closest(p)))
}

/// The drawing sampled every about `spacing` m (and samples of margin past both ends),
/// each sample laid onto the surface by `project`; sections and stops placed at the
/// samples' arc lengths along the path.
fn lay(
    drawing: &Drawing,
    pc: &PathConfig,
    project: impl Fn(&Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)>,
) -> Result<Course> {
    let n = ((drawing.length() / pc.spacing).ceil() as usize).max(1);
    let h = drawing.length() / n as f64;
    let count = n + 1 + 2 * MARGIN;
    let (mut points, mut normals, mut section) = (
        Vec::with_capacity(count),
        Vec::with_capacity(count),
        Vec::with_capacity(count),
    );
    for j in 0..count {
        let s = (j as f64 - MARGIN as f64) * h;
        let (p, _, sec) = drawing.at(s);
        let Some((q, normal)) = project(&Point3::from(p)) else {
            let name = &drawing.sections[sec];
            let margin = if j < MARGIN || j > n + MARGIN {
                ", in the samples of margin past its ends"
            } else {
                ""
            };
            return Err(SimError::Config(format!(
                "`path`: the course leaves the part at {s:.3} m ({name}{margin})"
            )));
        };
        points.push(q);
        normals.push(normal);
        section.push(sec);
    }
    let path = Path::through_with_margin(&points, &normals, MARGIN)
        .map_err(SimError::part("the course"))?;
    let lengths = path.knot_lengths();
    let length = lengths[n + MARGIN];
    let mut sections: Vec<Section> = Vec::new();
    for j in MARGIN..=n + MARGIN {
        let name = &drawing.sections[section[j]];
        match sections.last_mut() {
            Some(last) if &last.name == name => last.to = lengths[j],
            _ => {
                if let Some(last) = sections.last_mut() {
                    last.to = lengths[j];
                }
                sections.push(Section {
                    name: name.clone(),
                    from: lengths[j],
                    to: lengths[j],
                });
            }
        }
    }
    let stops = if pc.dwell > 0.0 {
        drawing
            .marks
            .iter()
            .map(|m| Stop {
                at: lengths[((m / h).round() as usize).min(n) + MARGIN],
                seconds: pc.dwell,
            })
            .filter(|s| s.at > 0.0 && s.at < length)
            .collect()
    } else {
        Vec::new()
    };
    Ok(Course {
        path,
        length,
        sections,
        stops,
    })
}

/// Refuses a course that turns tighter than `min_radius` anywhere along it.
fn check_turns(course: &Course, min_radius: f64) -> Result<()> {
    let step = 2.5e-4;
    let samples = (course.length / step).ceil() as usize;
    for i in 0..=samples {
        let p = (i as f64 * step).min(course.length);
        let curvature = course.path.frame(p).dd_position.norm();
        if curvature * min_radius > 1.0 {
            return Err(SimError::Config(format!(
                "`path`: the course turns with a radius of {:.2} mm at {p:.4} m ({}), \
                 tighter than `path.min_turn_radius` = {} mm",
                1e3 / curvature,
                course.section_at(p).name,
                min_radius * 1e3
            )));
        }
    }
    Ok(())
}
