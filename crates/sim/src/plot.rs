//! `errors.svg`: pose-estimation, control and total error over time, translation and
//! rotation, like the thesis's Fig. 5.4 / 5.5. Plain SVG, no dependency.

use std::fmt::Write;

use crate::sim::Recording;

/// One panel: a title, a unit, and the series (time, value) with their colours and names.
struct Panel<'a> {
    title: &'a str,
    unit: &'a str,
    series: Vec<(&'a str, &'a str, &'a [f64])>,
}

fn nice_max(v: f64) -> f64 {
    if !(v > 0.0) {
        return 1.0;
    }
    let e = 10f64.powf(v.log10().floor());
    for m in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if v <= m * e {
            return m * e;
        }
    }
    10.0 * e
}

/// The SVG document of a recording.
pub fn errors_svg(rec: &Recording, title: &str) -> String {
    let panels = [
        Panel { title: "translation error", unit: "mm", series: vec![
            ("pose estimation (K~ vs K^)", "#1f77b4", &rec.pose_estimation_error_mm[..]),
            ("control (K^ vs T)", "#2ca02c", &rec.control_error_mm[..]),
            ("total (K~ vs T)", "#d62728", &rec.total_error_mm[..]),
        ] },
        Panel { title: "rotation error", unit: "deg", series: vec![
            ("pose estimation", "#1f77b4", &rec.pose_estimation_error_deg[..]),
            ("control", "#2ca02c", &rec.control_error_deg[..]),
            ("total", "#d62728", &rec.total_error_deg[..]),
        ] },
    ];
    let (w, ph, left, top) = (960.0, 300.0, 70.0, 40.0);
    let height = top + panels.len() as f64 * (ph + 60.0) + 20.0;
    let t_end = rec.time_s.last().copied().unwrap_or(1.0).max(1e-9);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{height}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/><text x="{left}" y="22" font-size="15">{title}</text>"#);
    for (k, panel) in panels.iter().enumerate() {
        let y0 = top + k as f64 * (ph + 60.0) + 20.0;
        let pw = w - left - 30.0;
        // The scale ignores the first second (the pull from the nominal start).
        let skip = rec.time_s.iter().position(|t| *t >= 1.0).unwrap_or(0);
        let vmax = nice_max(panel.series.iter().flat_map(|(_, _, v)| v[skip.min(v.len())..].iter()).filter(|v| v.is_finite()).fold(0.0, |a: f64, b| a.max(*b)));
        let _ = writeln!(s, r##"<rect x="{left}" y="{y0}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
        let _ = writeln!(s, r#"<text x="{left}" y="{}">{} ({})</text>"#, y0 - 6.0, panel.title, panel.unit);
        for i in 0..=5 {
            let v = vmax * i as f64 / 5.0;
            let y = y0 + ph - ph * i as f64 / 5.0;
            let _ = writeln!(s, r##"<line x1="{left}" x2="{}" y1="{y}" y2="{y}" stroke="#ddd"/><text x="{}" y="{}" text-anchor="end">{v:.3}</text>"##, left + pw, left - 6.0, y + 4.0);
        }
        let ticks = (t_end / 5.0).ceil() as usize;
        for i in 0..=ticks {
            let t = i as f64 * 5.0;
            if t > t_end {
                break;
            }
            let x = left + pw * t / t_end;
            let _ = writeln!(s, r#"<text x="{x}" y="{}" text-anchor="middle">{t:.0} s</text>"#, y0 + ph + 16.0);
        }
        for (n, (name, colour, values)) in panel.series.iter().enumerate() {
            let mut d = String::new();
            for (t, v) in rec.time_s.iter().zip(values.iter()) {
                if !v.is_finite() {
                    continue;
                }
                let x = left + pw * t / t_end;
                let y = y0 + ph - ph * (v / vmax).min(1.05);
                let _ = write!(d, "{}{x:.1},{y:.1}", if d.is_empty() { "M" } else { " L" });
            }
            if !d.is_empty() {
                let _ = writeln!(s, r#"<path d="{d}" fill="none" stroke="{colour}" stroke-width="1.2"/>"#);
            }
            let lx = left + 10.0 + n as f64 * 230.0;
            let _ = writeln!(s, r#"<rect x="{lx}" y="{}" width="14" height="3" fill="{colour}"/><text x="{}" y="{}">{name}</text>"#, y0 + ph + 30.0, lx + 18.0, y0 + ph + 35.0);
        }
    }
    s.push_str("</svg>\n");
    s
}
