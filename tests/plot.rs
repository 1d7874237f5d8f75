//! The error plot: a PNG of the configured size (read back from its header) or an SVG,
//! from any recording, NaN samples (no estimation) included; a wrong extension is an error.

use scanservo::sim::{PLOT_SIZE, Recording, write_errors_plot};

fn recording() -> Recording {
    let n = 500;
    let time_s: Vec<f64> = (0..n).map(|k| k as f64 * 0.01).collect();
    let wave = |s: f64| {
        time_s
            .iter()
            .map(|t| s * (1.0 + (t * 3.0).sin()))
            .collect::<Vec<f64>>()
    };
    Recording {
        pose_estimation_error_mm: vec![f64::NAN; n],
        pose_estimation_error_deg: vec![f64::NAN; n],
        control_error_mm: wave(0.01),
        control_error_deg: wave(0.02),
        total_error_mm: wave(0.5),
        total_error_deg: wave(0.3),
        time_s,
        ..Recording::default()
    }
}

#[test]
fn png_and_svg_are_written() {
    let dir = std::env::temp_dir().join(format!("scanservo-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("errors.png");
    write_errors_plot(&recording(), "test", &png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    assert_eq!((be(16), be(20)), PLOT_SIZE);
    let svg = dir.join("errors.svg");
    write_errors_plot(&recording(), "test", &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("total error"),
        "{}",
        &text[..100.min(text.len())]
    );
    let e = write_errors_plot(&recording(), "test", &dir.join("errors.jpg"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("errors.jpg") && e.contains(".png"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
