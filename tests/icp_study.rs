//! Thesis §3.4 (Tables 3.4 and 3.5) on the generated workpiece: ten sensor poses,
//! noise-free profiles from the scanner, without and with the offset Tz(-5 mm) Ry(2 deg).
//! The exact variants are exact without offset and reach nanometres with it; the refined
//! variant matches ExPzE; ApPzE keeps its systematic error of micrometres, which depends on
//! the mesh's triangle shapes.

use scanservo::scanner::{Tessellation, WorkpieceParams};
use scanservo::sim::{IcpStudyConfig, IcpStudyRow, icp_study};

fn row<'a>(rows: &'a [IcpStudyRow], name: &str, offset: bool) -> &'a IcpStudyRow {
    rows.iter()
        .find(|r| r.variant == name && r.offset == offset)
        .unwrap()
}

#[test]
fn thesis_section_3_4_study() {
    let study = icp_study(&IcpStudyConfig {
        timing_repeats: 1,
        ..Default::default()
    })
    .unwrap();
    println!("{}", study.table());
    let rows = &study.rows;
    for name in ["ExPzE", "RePzE", "ExPzP"] {
        let r = row(rows, name, false);
        assert!(
            r.mean_r_t_m < 1e-12 && r.mean_r_r_deg < 1e-8,
            "{name} without offset: {r:?}"
        );
        assert_eq!(r.rejected, 0);
    }
    for name in ["ExPzE", "RePzE"] {
        let r = row(rows, name, true);
        assert_eq!(r.rejected, 0, "{name}");
        assert!(
            r.mean_r_t_m <= 0.1e-6 && r.mean_r_r_deg <= 1e-3,
            "{name} with offset: {r:?}"
        );
    }
    // Ours 1.4 um / 0.011 deg with the offset (docs/icp.md, the README); the thesis's 4.9
    // um / 0.027 deg without, 4.5 um / 0.026 deg with it.
    for offset in [false, true] {
        let ap = row(rows, "ApPzE", offset);
        assert_eq!(ap.rejected, 0);
        assert!(
            ap.mean_r_t_m <= 2.1e-6,
            "ApPzE r_T {} (offset {offset})",
            ap.mean_r_t_m
        );
        assert!(
            ap.mean_r_r_deg <= 0.0165,
            "ApPzE r_R {} (offset {offset})",
            ap.mean_r_r_deg
        );
    }
    // Point-to-point slides along the surface: far worse, as in the thesis (4 mm / 4.4 deg).
    let pp = row(rows, "ExPzP", true);
    assert!(pp.rejected > 0 || pp.mean_r_t_m > 1e-3, "{pp:?}");
    assert!(study.triangles > 95_000);
}

/// ApPzE takes the plane of the nearest centroid. On the geodesic mesh's near-equilateral
/// triangles the region nearest to a centroid is (nearly) its own triangle; on the cube
/// sphere's right triangles many points on the mesh get a neighbour's plane, and the single
/// profiles' weakly constrained rotation about the scan line amplifies that bias.
#[test]
fn approx_point_to_plane_error_depends_on_the_triangle_shapes() {
    let run = |tessellation| {
        let config = IcpStudyConfig {
            timing_repeats: 1,
            workpiece: WorkpieceParams {
                tessellation,
                ..Default::default()
            },
            variants: vec![scanservo::icp::Variant::ApproxPointToPlane],
            ..Default::default()
        };
        let study = icp_study(&config).unwrap();
        row(&study.rows, "ApPzE", false).clone()
    };
    let (geo, cube) = (run(Tessellation::Geodesic), run(Tessellation::CubeSphere));
    assert!(
        cube.mean_r_r_deg > 3.0 * geo.mean_r_r_deg,
        "cube sphere {cube:?} vs geodesic {geo:?}"
    );
    assert!(
        cube.mean_r_t_m > 2.0 * geo.mean_r_t_m,
        "cube sphere {cube:?} vs geodesic {geo:?}"
    );
}
