//! Thesis §3.4 (Tables 3.4 and 3.5) on the generated workpiece: ten sensor poses,
//! noise-free profiles from the scanner, without and with the offset Tz(-5 mm) Ry(2 deg).
//! The exact variants are exact without offset and reach nanometres with it; the refined
//! variant matches ExPzE; ApPzE keeps its systematic error of micrometres.

use scanservo::sim::{icp_study, IcpStudyConfig, IcpStudyRow};

fn row<'a>(rows: &'a [IcpStudyRow], name: &str, offset: bool) -> &'a IcpStudyRow {
    rows.iter().find(|r| r.variant == name && r.offset == offset).unwrap()
}

#[test]
fn thesis_section_3_4_study() {
    let study = icp_study(&IcpStudyConfig { timing_repeats: 1, ..Default::default() }).unwrap();
    println!("{}", study.table());
    let rows = &study.rows;
    for name in ["ExPzE", "RePzE", "ExPzP"] {
        let r = row(rows, name, false);
        assert!(r.mean_r_t_m < 1e-12 && r.mean_r_r_deg < 1e-8, "{name} without offset: {r:?}");
        assert_eq!(r.rejected, 0);
    }
    for name in ["ExPzE", "RePzE"] {
        let r = row(rows, name, true);
        assert_eq!(r.rejected, 0, "{name}");
        assert!(r.mean_r_t_m <= 0.1e-6 && r.mean_r_r_deg <= 1e-3, "{name} with offset: {r:?}");
    }
    let ap = row(rows, "ApPzE", true);
    assert_eq!(ap.rejected, 0);
    assert!(ap.mean_r_t_m <= 10e-6, "ApPzE r_T {}", ap.mean_r_t_m);
    // Thesis: 0.026 deg. This workpiece's single profiles leave the rotation about the
    // scan line weakly constrained, which amplifies ApPzE's centroid-plane error.
    assert!(ap.mean_r_r_deg <= 0.1, "ApPzE r_R {}", ap.mean_r_r_deg);
    // Point-to-point slides along the surface: far worse, as in the thesis (4 mm / 4.4 deg).
    let pp = row(rows, "ExPzP", true);
    assert!(pp.rejected > 0 || pp.mean_r_t_m > 1e-3, "{pp:?}");
    assert!(study.triangles > 95_000);
}
