//! `errors.png` / `errors.svg`: pose-estimation, control and total error over time,
//! translation and rotation, one panel each, like the thesis's Fig. 5.4 / 5.5 (plotters);
//! a sweep's `distribution.png`: the distribution of its runs' errors.
//! The PNG's text uses an ASCII subset of DejaVu Sans embedded in the binary (license in
//! `assets/DejaVuSans-LICENSE`), so no system font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Result, SimError};
use crate::recorder::Recording;
use crate::scene::Course;
use scanservo_scanner::Mesh;

const FONT: &str = "scanservo-sans";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");
static REGISTER: Once = Once::new();

/// Picture size in pixels (SVG user units).
pub const PLOT_SIZE: (u32, u32) = (1200, 900);

/// A y range from 0 to a round number above the largest finite value after `skip`.
fn nice_max(values: &[f64], skip: usize) -> f64 {
    let v = values
        .iter()
        .skip(skip)
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, b| a.max(*b));
    if v <= 0.0 {
        return 1.0;
    }
    let e = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * e)
        .find(|m| v <= *m)
        .unwrap_or(10.0 * e)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    rec: &Recording,
    title: &str,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(title, (FONT, 22))?;
    let rows: [(&str, &[f64], &[f64], RGBColor); 3] = [
        (
            "pose estimation error (K~ vs K^)",
            &rec.pose_estimation_error_mm,
            &rec.pose_estimation_error_deg,
            RGBColor(31, 119, 180),
        ),
        (
            "control error (K^ vs T)",
            &rec.control_error_mm,
            &rec.control_error_deg,
            RGBColor(44, 160, 44),
        ),
        (
            "total error (K~ vs T)",
            &rec.total_error_mm,
            &rec.total_error_deg,
            RGBColor(214, 39, 40),
        ),
    ];
    let t_end = rec.time_s.last().copied().unwrap_or(1.0).max(1e-9);
    // The scale ignores the first second (the pull from the nominal start onto the path).
    let skip = rec.time_s.iter().position(|t| *t >= 1.0).unwrap_or(0);
    let areas = root.split_evenly((3, 2));
    for (k, area) in areas.iter().enumerate() {
        let (name, mm, deg, colour) = rows[k / 2];
        let (values, unit) = if k % 2 == 0 { (mm, "mm") } else { (deg, "deg") };
        let y_max = nice_max(values, skip);
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{name}, {unit}"), (FONT, 15))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, 0.0..y_max)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        let points = rec
            .time_s
            .iter()
            .zip(values.iter())
            .filter(|(_, v)| v.is_finite())
            .map(|(t, v)| (*t, v.min(y_max * 1.05)));
        chart.draw_series(LineSeries::new(points, colour.stroke_width(1)))?;
    }
    root.present()
}

/// A tick label with three significant digits, without a float's trailing noise.
fn round_label(x: f64) -> String {
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{x:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The series' labels in the lower right corner of `chart`.
fn draw_legend<'a, DB: DrawingBackend + 'a, X: Ranged, Y: Ranged>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, 12))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

/// Something drawn on any plotters backend.
trait Figure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// Writes `figure` to `path`: PNG or SVG by the extension.
fn write_figure(figure: &impl Figure, path: &Path) -> Result<()> {
    REGISTER.call_once(|| {
        // The embedded font parses (tests/plot.rs draws with it); were it ever rejected,
        // drawing the first text would return FontUnavailable, reported as an error below.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
    let err = |e: &dyn std::fmt::Display| SimError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    match path.extension().and_then(|e| e.to_str()) {
        Some("png") => figure
            .draw(BitMapBackend::new(path, PLOT_SIZE).into_drawing_area())
            .map_err(|e| err(&e)),
        Some("svg") => figure
            .draw(SVGBackend::new(path, PLOT_SIZE).into_drawing_area())
            .map_err(|e| err(&e)),
        _ => Err(err(&"the plot's file name must end in .png or .svg")),
    }
}

struct ErrorsOverTime<'a>(&'a Recording, &'a str);

impl Figure for ErrorsOverTime<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self.0, self.1)
    }
}

/// Writes the error plot of `rec` to `path`: PNG or SVG by the extension.
pub fn write_errors_plot(rec: &Recording, title: &str, path: &Path) -> Result<()> {
    write_figure(&ErrorsOverTime(rec, title), path)
}

/// `course.png`: the course on the part from above (x, y in O), every recorded sample
/// from `t_init` on coloured by its total error.
struct CourseOnPart<'a> {
    course: &'a Course,
    mesh: &'a Mesh,
    rec: &'a Recording,
    t_init: f64,
    title: &'a str,
}

impl CourseOnPart<'_> {
    /// Green at 0 to red at `top`.
    fn colour(value: f64, top: f64) -> RGBColor {
        let f = (value / top).clamp(0.0, 1.0);
        RGBColor((40.0 + 200.0 * f) as u8, (170.0 - 130.0 * f) as u8, 60)
    }
}

impl Figure for CourseOnPart<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let root = root.titled(self.title, (FONT, 22))?;
        // A square area, for equal scales on both axes.
        let (w, h) = root.dim_in_pixel();
        let side = (w.min(h) + 60).min(w);
        let root = root.margin(0, 0, (w - side) / 2, (w - side) / 2);
        let (lo, hi) = self.mesh.bounding_box();
        let (cx, cy) = ((lo.x + hi.x) * 500.0, (lo.y + hi.y) * 500.0);
        // A square around the part.
        let half = (hi.x - lo.x).max(hi.y - lo.y) * 500.0 * 1.05;
        let recorded: Vec<(f64, [f64; 3])> = (self.rec.time_s.iter())
            .zip(&self.rec.contact_o_mm)
            .zip(&self.rec.total_error_mm)
            .filter(|((t, _), e)| **t >= self.t_init && e.is_finite())
            .map(|((_, c), e)| (*e, *c))
            .collect();
        let top = nice_max(&recorded.iter().map(|r| r.0).collect::<Vec<_>>(), 0);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("the course from above, coloured by the total error (0 - {top} mm)"),
                (FONT, 15),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)?;
        chart
            .configure_mesh()
            .x_desc("x in O (mm)")
            .y_desc("y in O (mm)")
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 12))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()?;
        let part = self.mesh.vertices().iter().step_by(7);
        let grey = RGBColor(215, 215, 220).filled();
        chart.draw_series(part.map(|v| Circle::new((v.x * 1e3, v.y * 1e3), 1, grey)))?;
        let samples = ((self.course.length / 5e-4).ceil() as usize).max(1);
        let line = (0..=samples).map(|i| {
            let p = self.course.length * i as f64 / samples as f64;
            let at = self.course.path.frame(p).position * 1e3;
            (at.x, at.y)
        });
        chart.draw_series(LineSeries::new(line, RGBColor(90, 90, 90).stroke_width(1)))?;
        chart.draw_series(
            recorded
                .iter()
                .map(|(e, c)| Circle::new((c[0], c[1]), 2, Self::colour(*e, top).filled())),
        )?;
        root.present()
    }
}

/// Writes the course plot (`course.png`) of a run of `course` on `mesh` to `path`: PNG or
/// SVG by the extension.
pub fn write_course_plot(
    course: &Course,
    mesh: &Mesh,
    rec: &Recording,
    t_init: f64,
    title: &str,
    path: &Path,
) -> Result<()> {
    let figure = CourseOnPart {
        course,
        mesh,
        rec,
        t_init,
        title,
    };
    write_figure(&figure, path)
}

/// One panel of [`write_distribution_plot`]: a quantity and, per group, its values.
pub struct DistributionPanel<'a> {
    /// The quantity and its unit, e.g. `max total error (mm)`.
    pub name: &'a str,
    /// Per group (a label, e.g. the grid cell): the values.
    pub groups: Vec<(String, Vec<f64>)>,
}

struct Distributions<'a>(&'a [DistributionPanel<'a>], &'a str);

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

impl Figure for Distributions<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let root = root.titled(self.1, (FONT, 22))?;
        let areas = root.split_evenly((self.0.len().max(1), 1));
        for (panel, area) in self.0.iter().zip(&areas) {
            let all = panel.groups.iter().flat_map(|(_, v)| v.iter());
            let positive: Vec<f64> = all.copied().filter(|v| v.is_finite() && *v > 0.0).collect();
            let lo = positive.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = positive.iter().copied().fold(0.0, f64::max);
            let (lo, hi) = if lo.is_finite() && hi > lo {
                (lo / 1.2, hi * 1.2)
            } else {
                (1e-3, 1.0)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("share of runs at or below: {}", panel.name),
                    (FONT, 15),
                )
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.0)?;
            chart
                .configure_mesh()
                .x_desc(panel.name)
                .x_label_formatter(&|x| round_label(*x))
                .label_style((FONT, 12))
                .axis_desc_style((FONT, 12))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()?;
            for (k, (label, values)) in panel.groups.iter().enumerate() {
                let mut v: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
                v.sort_by(f64::total_cmp);
                let n = v.len().max(1) as f64;
                let colour = PALETTE[k % PALETTE.len()];
                // The empirical distribution function as steps.
                let steps = v.iter().enumerate().flat_map(|(i, x)| {
                    let x = x.max(lo);
                    [(x, i as f64 / n), (x, (i + 1) as f64 / n)]
                });
                chart
                    .draw_series(LineSeries::new(steps, colour.stroke_width(2)))?
                    .label(format!("{label} ({} runs)", v.len()))
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
            }
            draw_legend(&mut chart)?;
        }
        root.present()
    }
}

/// Writes the distributions of `panels` (one above the other, each group's empirical
/// distribution function on a log scale) to `path`: PNG or SVG by the extension.
pub fn write_distribution_plot(
    panels: &[DistributionPanel<'_>],
    title: &str,
    path: &Path,
) -> Result<()> {
    write_figure(&Distributions(panels, title), path)
}

/// A pose of the placement study in the plot: its name, observability along the course and,
/// once its closed loop ran, the worst max total error over its runs.
pub struct PlacedPose<'a> {
    /// `A.1` or `pose N`.
    pub name: &'a str,
    /// Per course sample, the smallest relative eigenvalue.
    pub observability: &'a [f64],
    /// The worst max total error of its closed-loop runs (mm).
    pub max_total_error_mm: f64,
    /// The same in rotation (deg).
    pub max_total_error_deg: f64,
}

/// A.1's pose in black, the others from the palette.
fn pose_colour(k: usize) -> RGBColor {
    match k {
        0 => BLACK,
        k => PALETTE[(k - 1) % PALETTE.len()],
    }
}

struct Placement<'a>(&'a [f64], &'a [PlacedPose<'a>]);

/// One of a placed pose's errors.
type PoseError = fn(&PlacedPose) -> f64;

impl Figure for Placement<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (course, poses) = (self.0, self.1);
        root.fill(&WHITE)?;
        let root = root.titled(
            "sensor placement: observability and closed-loop error",
            (FONT, 22),
        )?;
        let (top, bottom) = root.split_vertically(PLOT_SIZE.1 / 2);
        let positive = |v: &f64| v.is_finite() && *v > 0.0;
        let values = poses.iter().flat_map(|p| p.observability.iter()).copied();
        let lo = values
            .clone()
            .filter(positive)
            .fold(f64::INFINITY, f64::min);
        let hi = values.filter(positive).fold(0.0, f64::max);
        let (lo, hi) = if lo < hi {
            (lo / 1.5, hi * 1.5)
        } else {
            (1e-6, 1.0)
        };
        observability_panel(&top, course, poses, (lo, hi))?;
        error_panels(&bottom, poses, (lo, hi))?;
        root.present()
    }
}

/// The placement plot's top panel: each pose's observability along the `course` (m), on
/// the log scale `lo..hi`.
fn observability_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    course: &[f64],
    poses: &[PlacedPose<'_>],
    (lo, hi): (f64, f64),
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let end = course.last().copied().unwrap_or(1.0) * 1e3;
    let mut chart = ChartBuilder::on(area)
        .caption(
            "smallest relative eigenvalue of each profile along the course",
            (FONT, 15),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..end.max(1e-9), (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("course (mm)")
        .y_label_formatter(&|y| format!("{y:.0e}"))
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 12))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (k, pose) in poses.iter().enumerate() {
        let colour = pose_colour(k);
        let points = course
            .iter()
            .zip(pose.observability)
            .map(|(c, v)| (c * 1e3, v.max(lo)));
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
            .label(pose.name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
    }
    draw_legend(&mut chart)
}

/// The placement plot's bottom panels: each pose's worst closed-loop error (mm, deg) over
/// its worst observability (log scale `lo..hi`).
fn error_panels<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    poses: &[PlacedPose<'_>],
    (lo, hi): (f64, f64),
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let worst = |p: &PlacedPose| {
        p.observability
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
    };
    let panels = area.split_evenly((1, 2));
    let units: [(&str, PoseError); 2] = [
        ("mm", |p| p.max_total_error_mm),
        ("deg", |p| p.max_total_error_deg),
    ];
    for (area, (unit, error)) in panels.iter().zip(units) {
        let e_hi = poses
            .iter()
            .map(error)
            .filter(|e| e.is_finite())
            .fold(0.0, f64::max)
            .max(1e-6)
            * 1.2;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("closed loop: worst max total error ({unit})"),
                (FONT, 15),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((lo..hi).log_scale(), 0.0..e_hi)?;
        chart
            .configure_mesh()
            .x_desc("worst observability along the course")
            .y_desc(unit)
            .x_label_formatter(&|x| format!("{x:.0e}"))
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (k, pose) in poses.iter().enumerate() {
            let at = (worst(pose).max(lo), error(pose));
            if at.1.is_finite() {
                chart.draw_series([EmptyElement::at(at)
                    + Circle::new((0, 0), 5, pose_colour(k).filled())
                    + Text::new(pose.name.to_string(), (8, -16), (FONT, 12))])?;
            }
        }
    }
    Ok(())
}

/// Writes the placement study's plot: the observability along the `course` (m) of each of
/// `poses` (A.1's first) and, below, each one's closed-loop errors against its worst
/// observability.
pub fn write_placement_plot(course: &[f64], poses: &[PlacedPose<'_>], path: &Path) -> Result<()> {
    write_figure(&Placement(course, poses), path)
}
