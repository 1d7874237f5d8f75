//! Meshes: validation and repairs, mass properties of analytic solids, the loaders (round
//! trip, malformed input, arbitrary bytes never panic) and the default workpiece's size.

use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use scanservo_mesh::*;

#[test]
fn default_workpiece_is_closed_outward_and_thesis_sized() {
    let m = Mesh::workpiece();
    let n = m.triangles().len();
    assert!((95_000..=105_000).contains(&n), "{n} triangles");
    assert!(m.is_closed());
    assert!(!m.report().flipped && m.report().dropped_degenerate == 0);
    assert!(m.volume() > 0.0);
    let (lo, hi) = m.bounding_box();
    let size = hi - lo;
    for (got, want) in size.iter().zip([0.252, 0.230, 0.112]) {
        assert!((got - want).abs() < 1e-12, "size {size}");
    }
    assert!(lo.z.abs() < 1e-15 && (lo.x + hi.x).abs() < 1e-12 && (lo.y + hi.y).abs() < 1e-12);
    let area = m.surface_area();
    assert!(
        (0.09..0.13).contains(&area),
        "surface {area} m² (thesis 0.107)"
    );
    // Normals point outward: away from the interior centroid on average, everywhere on the top.
    let com = m.mass_properties(1.0).unwrap().com;
    let outward = m
        .normals()
        .iter()
        .zip(m.centroids())
        .filter(|(n, c)| n.dot(&(*c - com)) > 0.0)
        .count();
    assert_eq!(outward, n);
}

#[test]
fn workpiece_has_no_mirror_symmetry_about_its_principal_planes() {
    let m = Mesh::workpiece_with(&WorkpieceParams {
        triangles: 20_000,
        ..Default::default()
    })
    .unwrap();
    let props = m.mass_properties(1.0).unwrap();
    let eig = props.inertia_com.symmetric_eigen();
    // Distinct principal moments: no axis of rotational symmetry.
    let mut ev: Vec<f64> = eig.eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    assert!(
        ev[1] - ev[0] > 0.02 * ev[2] && ev[2] - ev[1] > 0.02 * ev[2],
        "{ev:?}"
    );
    // Mirroring the vertices about each principal plane through the centroid moves them off
    // the surface by millimetres on average.
    for k in 0..3 {
        let axis = eig.eigenvectors.column(k).into_owned();
        let mut mean = 0.0;
        let verts = m.vertices();
        for v in verts.iter().step_by(10) {
            let d = (v - props.com).dot(&axis);
            let mirrored = v - axis * (2.0 * d);
            let nearest = verts
                .iter()
                .map(|w| (w - mirrored).norm())
                .fold(f64::INFINITY, f64::min);
            mean += nearest;
        }
        mean /= (verts.len() / 10) as f64;
        assert!(
            mean > 1e-3,
            "mirror about principal plane {k}: mean distance {mean}"
        );
    }
}

#[test]
fn mass_properties_of_a_box_and_a_sphere_are_analytic() {
    let b = Mesh::cuboid([0.3, 0.2, 0.1]).unwrap();
    assert!(b.is_closed());
    let p = b.mass_properties(6.0).unwrap();
    assert!((p.volume - 0.006).abs() < 1e-15);
    assert!(p.com.coords.norm() < 1e-15);
    let expected = [0.2f64 * 0.2 + 0.01, 0.09 + 0.01, 0.09 + 0.04].map(|s| 6.0 / 12.0 * s);
    for (i, want) in expected.iter().enumerate() {
        assert!(
            (p.inertia_com[(i, i)] - want).abs() < 1e-14,
            "{}",
            p.inertia_com
        );
    }
    assert!((b.surface_area() - 2.0 * (0.06 + 0.03 + 0.02)).abs() < 1e-15);
    let s = Mesh::sphere(0.1, 40).unwrap();
    let p = s.mass_properties(1.0).unwrap();
    let v = 4.0 / 3.0 * std::f64::consts::PI * 1e-3;
    assert!((p.volume / v - 1.0).abs() < 2e-3);
    assert!((p.inertia_com[(0, 0)] / (0.4 * 0.01) - 1.0).abs() < 4e-3);
}

#[test]
fn validation_repairs_and_errors() {
    let v = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
    ];
    let m = Mesh::new(v.clone(), vec![[0, 1, 2], [0, 0, 1], [0, 1, 1]]).unwrap();
    assert_eq!(m.report().dropped_degenerate, 2);
    assert_eq!(m.triangles().len(), 1);
    assert!((m.normals()[0] - Vector3::z()).norm() < 1e-15);
    assert!((m.centroids()[0] - Point3::new(1.0 / 3.0, 1.0 / 3.0, 0.0)).norm() < 1e-15);
    assert!(matches!(
        Mesh::new(v.clone(), vec![[0, 1, 3]]),
        Err(MeshError::IndexOutOfRange {
            triangle: 0,
            vertex: 3,
            count: 3
        })
    ));
    assert!(matches!(
        Mesh::new(v.clone(), vec![]),
        Err(MeshError::EmptyMesh { .. })
    ));
    assert!(matches!(
        Mesh::new(v.clone(), vec![[0, 0, 0]]),
        Err(MeshError::EmptyMesh { .. })
    ));
    let mut bad = v.clone();
    bad[1].y = f64::NAN;
    assert!(matches!(
        Mesh::new(bad, vec![[0, 1, 2]]),
        Err(MeshError::NonFiniteVertex { index: 1, .. })
    ));
    // An inward box is flipped and reported.
    let b = Mesh::cuboid([1.0, 1.0, 1.0]).unwrap();
    let inward: Vec<[u32; 3]> = b.triangles().iter().map(|t| [t[0], t[2], t[1]]).collect();
    let f = Mesh::new(b.vertices().to_vec(), inward).unwrap();
    assert!(f.report().flipped);
    assert!((f.volume() - 1.0).abs() < 1e-12);
}

#[test]
fn topology_of_closed_meshes_is_symmetric_and_matches_brute_force() {
    for mesh in [
        Mesh::cuboid([0.3, 0.2, 0.1]).unwrap(),
        Mesh::sphere(0.1, 12).unwrap(),
        Mesh::workpiece_with(&WorkpieceParams {
            triangles: 2_000,
            ..Default::default()
        })
        .unwrap(),
    ] {
        let (tris, topo) = (mesh.triangles(), mesh.topology());
        for (t, tri) in tris.iter().enumerate() {
            // Brute force: the triangles sharing a vertex, and the one sharing each edge.
            let ring: Vec<u32> = (0..tris.len() as u32)
                .filter(|&o| o as usize != t && tris[o as usize].iter().any(|v| tri.contains(v)))
                .collect();
            assert_eq!(topo.ring(t), &ring[..], "1-ring of {t}");
            for (k, &o) in topo.edge_neighbours(t).iter().enumerate() {
                // Closed: every edge has a neighbour, which has this triangle across it.
                assert_ne!(o, NO_NEIGHBOUR, "triangle {t} edge {k}");
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let other = tris[o as usize];
                assert!(other.contains(&a) && other.contains(&b));
                assert!(topo.edge_neighbours(o as usize).contains(&(t as u32)));
            }
            for &v in tri {
                assert!(topo.faces_at(v).contains(&(t as u32)));
            }
        }
        let faces: usize = (0..mesh.vertices().len() as u32)
            .map(|v| topo.faces_at(v).len())
            .sum();
        assert_eq!(faces, 3 * tris.len());
    }
    // An open patch: the border edges have no neighbour.
    let v = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(1.0, 1.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
    ];
    let square = Mesh::new(v, vec![[0, 1, 2], [0, 2, 3]]).unwrap();
    assert_eq!(
        square.topology().edge_neighbours(0),
        [NO_NEIGHBOUR, NO_NEIGHBOUR, 1]
    );
    assert_eq!(
        square.topology().edge_neighbours(1),
        [0, NO_NEIGHBOUR, NO_NEIGHBOUR]
    );
}

#[test]
fn closest_point_agrees_with_brute_force_and_moves_with_the_mesh() {
    let mesh = Mesh::sphere(0.1, 16).unwrap();
    let topology = mesh.topology().clone();
    let brute = |mesh: &Mesh, p: &Point3<f64>| {
        (0..mesh.triangles().len())
            .map(|t| {
                // Dense barycentric sampling is not exact; project onto the plane and clamp
                // through the three edges instead: the minimum over vertices, edges and
                // interior projections.
                let [a, b, c] = mesh.triangle(t);
                let mut best = f64::INFINITY;
                let n = mesh.normals()[t];
                let q = p - n * n.dot(&(p - a));
                let inside = [(a, b), (b, c), (c, a)]
                    .iter()
                    .all(|(u, w)| (w - u).cross(&(q - u)).dot(&n) >= 0.0);
                if inside {
                    best = (q - p).norm();
                }
                for (u, w) in [(a, b), (b, c), (c, a)] {
                    let e = w - u;
                    let s = ((p - u).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
                    best = best.min((u + e * s - p).norm());
                }
                best
            })
            .fold(f64::INFINITY, f64::min)
    };
    let moved = mesh.transformed(&nalgebra::Isometry3::new(
        Vector3::new(0.3, -0.2, 0.1),
        Vector3::new(0.4, -0.7, 1.1),
    ));
    for (i, m) in [&mesh, &moved].into_iter().enumerate() {
        for k in 0..40 {
            let f = k as f64;
            let p = Point3::new((1.3 * f).sin(), (0.7 * f).cos(), (2.1 * f).sin()) * 0.2
                + if i == 1 {
                    Vector3::new(0.3, -0.2, 0.1)
                } else {
                    Vector3::zeros()
                };
            let (q, t) = m.closest_point(&p);
            assert!(((q - p).norm() - brute(m, &p)).abs() < 1e-12, "point {k}");
            // The point lies in its triangle's plane.
            assert!(m.normals()[t].dot(&(q - m.triangle(t)[0])).abs() < 1e-12);
        }
    }
    // Moved meshes keep the invariants of a new one exactly, and their topology.
    let again = Mesh::new(moved.vertices().to_vec(), moved.triangles().to_vec()).unwrap();
    assert_eq!(moved.normals(), again.normals());
    assert_eq!(moved.centroids(), again.centroids());
    assert_eq!(moved.areas(), again.areas());
    assert!(std::sync::Arc::ptr_eq(moved.topology(), &topology));
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("scanservo-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn stl_written_loads_back_identical() {
    let m = Mesh::workpiece_with(&WorkpieceParams {
        triangles: 3_000,
        ..Default::default()
    })
    .unwrap();
    let path = tmp("round.stl");
    m.save_stl(&path, 1000.0).unwrap();
    let back = Mesh::load(&path, 1.0).unwrap();
    assert_eq!(back.triangles().len(), m.triangles().len());
    assert_eq!(back.vertices().len(), m.vertices().len());
    for i in 0..m.triangles().len() {
        let want = m.triangle(i).map(|p| p.map(|c| (c * 1000.0) as f32 as f64));
        assert_eq!(back.triangle(i), want);
    }
    assert!(back.is_closed());
    // Writing the loaded mesh again and loading it gives the same triangles: the round trip
    // is a fixed point once coordinates are f32.
    let again = tmp("again.stl");
    back.save_stl(&again, 1.0).unwrap();
    let twice = Mesh::load(&again, 1.0).unwrap();
    assert_eq!(twice.vertices(), back.vertices());
    assert_eq!(twice.triangles(), back.triangles());
}

#[test]
fn ascii_stl_obj_and_ply_load_with_scale() {
    let stl = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1000 0 0\nvertex 0 1000 0\nendloop\nendfacet\nendsolid t\n";
    let m = Mesh::from_bytes(stl.as_bytes(), MeshFormat::Stl, 1e-3).unwrap();
    assert_eq!(m.vertices()[1], Point3::new(1.0, 0.0, 0.0));
    let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
    let m = Mesh::from_bytes(obj.as_bytes(), MeshFormat::Obj, 2.0).unwrap();
    assert_eq!(m.triangles().len(), 2);
    assert!((m.surface_area() - 4.0).abs() < 1e-12);
    let ply = "ply\nformat ascii 1.0\ncomment test\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n4 0 1 2 3\n";
    let m = Mesh::from_bytes(ply.as_bytes(), MeshFormat::Ply, 1.0).unwrap();
    assert_eq!(m.triangles(), &[[0, 1, 2], [0, 2, 3]]);
    // Binary little-endian PLY with doubles.
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
    for p in [[0.0f64, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.25, 0.0]] {
        for c in p {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    bin.push(3);
    for i in [0u32, 1, 2] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let m = Mesh::from_bytes(&bin, MeshFormat::Ply, 1.0).unwrap();
    assert_eq!(m.vertices()[2], Point3::new(0.0, 0.25, 0.0));
}

#[test]
fn malformed_files_give_errors_naming_the_problem() {
    assert!(matches!(
        Mesh::load("/nonexistent.stl", 1.0),
        Err(MeshError::Io { .. })
    ));
    assert!(matches!(
        Mesh::load("model.step", 1.0),
        Err(MeshError::UnknownFormat { .. })
    ));
    let truncated = [0u8; 90];
    let mut t = truncated.to_vec();
    t[80] = 200; // announces 200 triangles
    assert!(matches!(
        Mesh::from_bytes(&t, MeshFormat::Stl, 1.0),
        Err(MeshError::Parse { .. })
    ));
    let bad_index = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
    assert!(matches!(
        Mesh::from_bytes(bad_index.as_bytes(), MeshFormat::Ply, 1.0),
        Err(MeshError::IndexOutOfRange { vertex: 7, .. })
    ));
    let nan = "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n";
    assert!(Mesh::from_bytes(nan.as_bytes(), MeshFormat::Obj, 1.0).is_err());
    assert!(matches!(
        Mesh::from_bytes(b"", MeshFormat::Obj, 1.0),
        Err(MeshError::EmptyMesh { .. })
    ));
    assert!(matches!(
        Mesh::from_bytes(b"ply\nformat ascii 1.0\n", MeshFormat::Ply, 1.0),
        Err(MeshError::Parse { .. })
    ));
    assert!(Mesh::from_bytes(b"x", MeshFormat::Stl, 0.0).is_err());
    // Saving never leaves a half-written file behind when the directory is missing.
    assert!(
        Mesh::cuboid([1.0; 3])
            .unwrap()
            .save_stl("/nonexistent-dir/x.stl", 1.0)
            .is_err()
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    #[test]
    fn arbitrary_bytes_never_panic_a_loader(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        for f in [MeshFormat::Stl, MeshFormat::Obj, MeshFormat::Ply] {
            let _ = Mesh::from_bytes(&bytes, f, 1.0);
        }
    }

    #[test]
    fn mangled_headers_never_panic_a_loader(cut in 0usize..200, flip in 0usize..200, byte in any::<u8>()) {
        let ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\x00\x00\x00\x00".to_vec();
        let mut b = ply[..cut.min(ply.len())].to_vec();
        if flip < b.len() { b[flip] = byte; }
        let _ = Mesh::from_bytes(&b, MeshFormat::Ply, 1.0);
        let mut stl = b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid x\n".to_vec();
        stl.truncate(cut.min(stl.len()));
        if flip < stl.len() { stl[flip] = byte; }
        let _ = Mesh::from_bytes(&stl, MeshFormat::Stl, 1.0);
    }
}

/// Longest over shortest edge of every triangle, sorted.
fn edge_ratios(m: &Mesh) -> Vec<f64> {
    let mut r: Vec<f64> = (0..m.triangles().len())
        .map(|i| {
            let [a, b, c] = m.triangle(i);
            let e = [(b - a).norm(), (c - b).norm(), (a - c).norm()];
            e.iter().cloned().fold(0.0, f64::max) / e.iter().cloned().fold(f64::INFINITY, f64::min)
        })
        .collect();
    r.sort_by(f64::total_cmp);
    r
}

#[test]
fn both_tessellations_are_closed_outward_with_the_expected_counts() {
    for (tessellation, expected) in [
        (Tessellation::Geodesic, 20 * 22 * 22),
        (Tessellation::CubeSphere, 12 * 29 * 29),
    ] {
        let m = Mesh::workpiece_with(&WorkpieceParams {
            triangles: 10_000,
            tessellation,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(m.triangles().len(), expected, "{tessellation:?}");
        assert!(m.is_closed(), "{tessellation:?}");
        // Generated outward: nothing needed flipping, nothing was degenerate.
        assert_eq!(m.report(), MeshReport::default(), "{tessellation:?}");
        // Euler characteristic of a sphere: V - E + F = 2 with E = 3F/2.
        let (v, f) = (m.vertices().len() as i64, m.triangles().len() as i64);
        assert_eq!(v - 3 * f / 2 + f, 2, "{tessellation:?}");
    }
}

#[test]
fn geodesic_triangles_are_near_equilateral_where_the_cube_sphere_has_right_triangles() {
    let geo = edge_ratios(
        &Mesh::workpiece_with(&WorkpieceParams {
            triangles: 20_000,
            size: [0.2, 0.2, 0.2],
            ..Default::default()
        })
        .unwrap(),
    );
    let cube = edge_ratios(
        &Mesh::workpiece_with(&WorkpieceParams {
            triangles: 20_000,
            size: [0.2, 0.2, 0.2],
            tessellation: Tessellation::CubeSphere,
        })
        .unwrap(),
    );
    let median = |r: &[f64]| r[r.len() / 2];
    // A right isosceles triangle has sqrt(2) = 1.41; an equilateral one 1.
    assert!(
        median(&geo) < 1.25,
        "geodesic median edge ratio {}",
        median(&geo)
    );
    assert!(
        median(&cube) > 1.35,
        "cube-sphere median edge ratio {}",
        median(&cube)
    );
}
