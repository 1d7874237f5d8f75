//! `errors.png` / `errors.svg`: pose-estimation, control and total error over time,
//! translation and rotation, one panel each, like the thesis's Fig. 5.4 / 5.5 (plotters).
//! The PNG's text uses an ASCII subset of DejaVu Sans embedded in the binary (license in
//! `assets/DejaVuSans-LICENSE`), so no system font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Result, SimError};
use crate::recorder::Recording;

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

/// Writes the error plot of `rec` to `path`: PNG or SVG by the extension.
pub fn write_errors_plot(rec: &Recording, title: &str, path: &Path) -> Result<()> {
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
        Some("png") => draw(
            BitMapBackend::new(path, PLOT_SIZE).into_drawing_area(),
            rec,
            title,
        )
        .map_err(|e| err(&e)),
        Some("svg") => draw(
            SVGBackend::new(path, PLOT_SIZE).into_drawing_area(),
            rec,
            title,
        )
        .map_err(|e| err(&e)),
        _ => Err(err(&"the plot's file name must end in .png or .svg")),
    }
}
