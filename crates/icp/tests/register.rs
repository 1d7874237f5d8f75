//! Registration on the generated workpiece: known transforms recovered by the exact and
//! refined variants, each termination condition on a case built for it, warm start,
//! degeneracy of planes, spheres and lines, bad input, and serial = parallel bit for bit.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use scanservo_icp::*;
use scanservo_mesh::WorkpieceParams;

type Rng = rand::rngs::Xoshiro256PlusPlus;

fn target_of(mesh: &Mesh) -> Target {
    Target::new(mesh.clone()).unwrap()
}

fn mesh_of(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> std::result::Result<Mesh, MeshError> {
    Mesh::new(
        vertices.iter().map(|v| Point3::from(*v)).collect(),
        triangles.to_vec(),
    )
}

fn workpiece() -> (Mesh, Target) {
    let mesh = Mesh::workpiece();
    let t = target_of(&mesh);
    (mesh, t)
}

/// Points sampled on the top of the mesh inside a 90 x 40 mm patch (like a few scan lines).
fn sample_top(mesh: &Mesh, n: usize, seed: u64) -> Vec<Point3<f64>> {
    let mut r = Rng::seed_from_u64(seed);
    let candidates: Vec<usize> = (0..mesh.triangles().len())
        .filter(|&t| {
            mesh.normals()[t].z > 0.3
                && mesh.centroids()[t].x.abs() < 0.045
                && mesh.centroids()[t].y.abs() < 0.04
        })
        .collect();
    (0..n)
        .map(|_| {
            let t = candidates[r.random_range(0..candidates.len())];
            let [a, b, c] = mesh.triangle(t);
            let (mut u, mut v) = (r.random_range(0.0..1.0), r.random_range(0.0..1.0));
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            a + (b - a) * u + (c - a) * v
        })
        .collect()
}

fn tight(variant: Variant) -> IcpParams {
    IcpParams {
        max_iterations: 30,
        min_step_translation: 1e-13,
        min_step_rotation: 1e-13,
        ..IcpParams::with_variant(variant)
    }
}

fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

#[test]
fn exact_and_refined_recover_a_known_transform_to_1e_9() {
    let (mesh, target) = workpiece();
    let on_model = sample_top(&mesh, 600, 1);
    let truth = Isometry3::new(
        Vector3::new(0.003, -0.002, 0.0015),
        Vector3::new(0.01, -0.015, 0.02),
    );
    let source: Vec<Point3<f64>> = on_model.iter().map(|p| truth.inverse() * p).collect();
    for variant in [
        Variant::ExactPointToPlane,
        Variant::RefinedPointToPlane,
        Variant::ExactPointToPoint,
    ] {
        let r = register(
            &target,
            &source,
            &Isometry3::identity(),
            &tight(variant),
            &mut Workspace::new(),
        )
        .unwrap();
        let (dt, dr) = pose_error(&r.transform, &truth);
        if variant == Variant::ExactPointToPoint {
            // Point-to-point slides slowly along a smooth surface (the thesis's finding): it
            // only has to get closer than the start.
            let (t0, r0) = pose_error(&Isometry3::identity(), &truth);
            assert!(dt < t0 && dr < r0, "ExPzP {dt:e} {dr:e}");
        } else {
            assert!(
                dt < 1e-9 && dr < 1e-7,
                "{variant:?}: {dt:e} m {dr:e} rad after {} it ({:?})",
                r.iterations,
                r.status
            );
            assert_eq!(r.status, Status::Converged);
            assert!(r.rms < 1e-9);
        }
    }
    // ApPzE: close but with its systematic error of a few µm.
    let r = register(
        &target,
        &source,
        &Isometry3::identity(),
        &tight(Variant::ApproxPointToPlane),
        &mut Workspace::new(),
    )
    .unwrap();
    let (dt, dr) = pose_error(&r.transform, &truth);
    assert!(dt < 50e-6 && dr < 1e-3, "ApPzE {dt:e} {dr:e}");
}

/// The projective variant (PrPzE) pairs each point with where its beam from the sensor
/// meets the model: noise-free profiles, first hits of beams from a sensor above the patch,
/// are registered exactly from a start millimetres off; a beam that misses the model is
/// left out; without the sensor origin the variant refuses.
#[test]
fn projective_correspondences_recover_a_known_transform_along_the_beams() {
    let (mesh, target) = workpiece();
    let sensor = Point3::new(0.01, -0.02, 0.35);
    let on_model: Vec<Point3<f64>> = sample_top(&mesh, 600, 5)
        .iter()
        .filter_map(|p| {
            let dir = (p - sensor).normalize();
            mesh.cast_ray(&sensor, &dir, 1.0)
                .map(|(t, _)| sensor + dir * t)
        })
        .collect();
    assert!(on_model.len() > 550, "{} hits", on_model.len());
    let truth = Isometry3::new(
        Vector3::new(0.002, -0.001, 0.0015),
        Vector3::new(0.01, -0.008, 0.015),
    );
    let mut source: Vec<Point3<f64>> = on_model.iter().map(|p| truth.inverse() * p).collect();
    // A beam past the workpiece's side, which no estimate near the truth makes hit it.
    let origin = truth.inverse() * sensor;
    source.push(origin + (truth.inverse() * Point3::new(0.5, 0.0, 0.0) - origin) * 0.7);
    let params = tight(Variant::ProjectivePointToPlane);
    let ws = &mut Workspace::new();
    let r = register_from(
        &target,
        &source,
        &origin,
        &Isometry3::identity(),
        &params,
        ws,
    )
    .unwrap();
    let (dt, dr) = pose_error(&r.transform, &truth);
    assert!(
        dt < 1e-9 && dr < 1e-7,
        "PrPzE: {dt:e} m {dr:e} rad after {} it ({:?})",
        r.iterations,
        r.status
    );
    assert_eq!(r.status, Status::Converged);
    assert_eq!(r.num_correspondences, source.len() - 1);
    assert_eq!(
        register(&target, &source, &Isometry3::identity(), &params, ws).unwrap_err(),
        IcpError::NeedsSensorOrigin("projective_point_to_plane")
    );
}

/// A beam walked across the mesh from a triangle two edges from where it meets the mesh
/// finds the hit the BVH's ray cast finds (the same triangle and length); a registration
/// along the beams that walks from the last one's triangles gives the transform of one
/// that casts every beam, and casts none of them.
#[test]
fn a_walked_beam_meets_the_mesh_where_the_cast_one_does() {
    let (mesh, target) = workpiece();
    let sensor = Point3::new(0.01, -0.02, 0.35);
    let mut walked = 0;
    for p in sample_top(&mesh, 300, 11) {
        let dir = (p - sensor).normalize();
        let Some((t, tri)) = mesh.cast_ray(&sensor, &dir, 1.0) else {
            continue;
        };
        let topology = mesh.topology();
        let first = topology.edge_neighbours(tri)[0];
        let Some(second) = (first != scanservo_mesh::NO_NEIGHBOUR)
            .then(|| topology.edge_neighbours(first as usize))
            .and_then(|n| {
                n.into_iter()
                    .find(|&o| o as usize != tri && o != scanservo_mesh::NO_NEIGHBOUR)
            })
        else {
            continue;
        };
        let (t_walk, tri_walk) = target
            .walk_ray(&sensor.coords, &dir, second as usize, 8)
            .expect("a walk two edges from the hit");
        assert_eq!(tri_walk, tri, "{p}");
        assert!((t_walk - t).abs() < 1e-12, "{t_walk} vs {t}");
        walked += 1;
    }
    assert!(walked > 250, "{walked} beams walked");
    // Registered twice from a start micrometres off (a tracked profile's): first with
    // every beam cast (a fresh workspace), then walking from the first registration's hits.
    let truth = Isometry3::new(
        Vector3::new(2e-5, -1e-5, 1e-5),
        Vector3::new(2e-5, -1e-5, 3e-5),
    );
    let source: Vec<Point3<f64>> = sample_top(&mesh, 400, 12)
        .iter()
        .filter_map(|p| {
            let dir = (p - sensor).normalize();
            mesh.cast_ray(&sensor, &dir, 1.0)
                .map(|(t, _)| truth.inverse() * (sensor + dir * t))
        })
        .collect();
    let origin = truth.inverse() * sensor;
    let params = tight(Variant::ProjectivePointToPlane);
    let register = |ws: &mut Workspace| {
        register_from(
            &target,
            &source,
            &origin,
            &Isometry3::identity(),
            &params,
            ws,
        )
        .unwrap()
    };
    let ws = &mut Workspace::new();
    let cast = register(ws);
    let walk = register(ws);
    assert!(cast.cast_beams >= source.len(), "{} cast", cast.cast_beams);
    assert_eq!(walk.cast_beams, 0);
    let (dt, dr) = pose_error(&walk.transform, &cast.transform);
    assert!(dt < 1e-12 && dr < 1e-12, "{dt:e} m {dr:e} rad");
    let (dt, dr) = pose_error(&walk.transform, &truth);
    assert!(dt < 1e-9 && dr < 1e-7, "{dt:e} m {dr:e} rad");
}

#[test]
fn walks_agree_with_kd_tree_and_bvh() {
    let (mesh, target) = workpiece();
    let mut r = Rng::seed_from_u64(2);
    let pts = sample_top(&mesh, 2000, 3);
    let mut centroid_mismatch = 0;
    for p in &pts {
        // Within ±0.3 mm of the surface (noise, converged ICP) or up to 1 mm outside it.
        // Farther out (the first iterations from a large offset) a walk may stop in a local
        // minimum next to the true closest point; later iterations, closer in, correct it.
        let n = target.normals()[target.closest_point_exact(&p.coords).1];
        let off = if r.random_range(0.0..1.0) < 0.5 {
            r.random_range(-3e-4..3e-4)
        } else {
            r.random_range(0.0..1e-3)
        };
        let p = p.coords
            + n * off
            + Vector3::new(
                r.random_range(-1e-3..1e-3),
                r.random_range(-1e-3..1e-3),
                0.0,
            );
        let (exact_q, _) = target.closest_point_exact(&p);
        let (t0, _) = target.nearest_centroid(&p);
        let (walk_q, _) = target.walk_closest_point(&p, t0);
        assert!(
            (walk_q - exact_q).norm() < 1e-12,
            "walk {walk_q} vs BVH {exact_q}: dist walk {:e} exact {:e} brute {:e}",
            (walk_q - p).norm(),
            (exact_q - p).norm(),
            (0..target.num_triangles())
                .map(|t| (target.closest_on(&p, t).0 - p).norm())
                .fold(f64::INFINITY, f64::min)
        );
        // From a start a few triangles away, as in later iterations.
        let far_start = target
            .nearest_centroid(&(p + Vector3::new(0.002, -0.001, 0.0)))
            .0;
        let (walk_q, wt) = target.walk_closest_point(&p, far_start);
        assert!(
            (walk_q - exact_q).norm() < 1e-12,
            "far walk: dist walk {:e} exact {:e}, tri {wt} feature {:?}, start {far_start}",
            (walk_q - p).norm(),
            (exact_q - p).norm(),
            target.closest_on(&p, wt).1
        );
        let (tw, dw, margin) = target.walk_nearest_centroid(&p, far_start);
        let (_, dk) = target.nearest_centroid(&p);
        if tw != t0 && (dw - dk).abs() > 1e-18 {
            centroid_mismatch += 1;
        }
        // The margin bounds the distance to every other centroid of the 1-ring from below
        // (the skip test of later iterations relies on it) and is not below the own one.
        let ring_min = target
            .mesh()
            .topology()
            .ring(tw)
            .iter()
            .map(|&o| (target.centroid(o as usize) - p).norm_squared())
            .fold(f64::INFINITY, f64::min);
        assert!(
            margin <= ring_min * (1.0 + 1e-12) && margin >= dw * (1.0 - 1e-12),
            "margin {margin:e}, ring {ring_min:e}, own {dw:e}"
        );
    }
    assert_eq!(
        centroid_mismatch, 0,
        "centroid walk missed the kd-tree answer"
    );
    // Far off the surface (a cold start's first iterations: up to 5 mm above or below it,
    // anywhere along it) the walk may stop next to the kd-tree's answer, but its margin must
    // still bound every other 1-ring centroid's distance from below.
    for p in pts.iter().take(500) {
        let n = target.normals()[target.closest_point_exact(&p.coords).1];
        let p = p.coords
            + n * r.random_range(-5e-3..5e-3)
            + Vector3::new(
                r.random_range(-2e-3..2e-3),
                r.random_range(-2e-3..2e-3),
                0.0,
            );
        let start = target
            .nearest_centroid(&(p + Vector3::new(0.003, 0.002, 0.0)))
            .0;
        let (tw, dw, margin) = target.walk_nearest_centroid(&p, start);
        assert!((dw - (target.centroid(tw) - p).norm_squared()).abs() <= 1e-15);
        let ring_min = target
            .mesh()
            .topology()
            .ring(tw)
            .iter()
            .map(|&o| (target.centroid(o as usize) - p).norm_squared())
            .fold(f64::INFINITY, f64::min);
        assert!(
            margin <= ring_min * (1.0 + 1e-12) && margin >= dw * (1.0 - 1e-12),
            "far: margin {margin:e}, ring {ring_min:e}, own {dw:e}"
        );
    }
}

#[test]
fn bounded_exact_query_is_the_global_closest_point() {
    // Points on, near and up to 10 mm off the surface, with bounds from tight (the distance
    // to some surface point) to loose; the answer must be the brute-force minimum over all
    // triangles and parry's own projection, whatever the bound, as long as it bounds.
    let (mesh, target) = workpiece();
    let mut r = Rng::seed_from_u64(21);
    for p in sample_top(&mesh, 300, 22) {
        let n = target.normals()[target.closest_point_exact(&p.coords).1];
        let p = p.coords
            + n * r.random_range(-1e-2..1e-2)
            + Vector3::new(
                r.random_range(-3e-3..3e-3),
                r.random_range(-3e-3..3e-3),
                0.0,
            );
        let brute = (0..target.num_triangles())
            .map(|t| (target.closest_on(&p, t).0 - p).norm())
            .fold(f64::INFINITY, f64::min);
        let (parry_q, _) = target.closest_point_exact(&p);
        // A surface point's distance (a random triangle near p) bounds the true distance.
        let some_tri = target
            .nearest_centroid(&(p + Vector3::new(r.random_range(-5e-3..5e-3), 0.004, 0.0)))
            .0;
        let loose = (target.closest_on(&p, some_tri).0 - p).norm();
        for bound in [brute * (1.0 + 1e-9) + 1e-12, loose, 1.0] {
            let (q, t) = target.closest_point_exact_within(&p, bound);
            assert!(
                ((q - p).norm() - brute).abs() < 1e-15,
                "bound {bound:e}: {:e} vs brute {brute:e}",
                (q - p).norm()
            );
            assert!(
                (q - parry_q).norm() < 1e-12 && (target.closest_on(&p, t).0 - q).norm() < 1e-15,
                "bound {bound:e}: point or triangle differ"
            );
        }
        // A bound below the true distance finds nothing within it and falls back.
        let (q, _) = target.closest_point_exact_within(&p, brute * 0.5);
        assert!(((q - p).norm() - brute).abs() < 1e-15);
    }
}

#[test]
fn closest_point_on_triangle_matches_brute_force() {
    let mut r = Rng::seed_from_u64(4);
    for _ in 0..2000 {
        let mut v = || {
            Vector3::new(
                r.random_range(-1.0..1.0),
                r.random_range(-1.0..1.0),
                r.random_range(-1.0..1.0),
            )
        };
        let (a, b, c, p) = (v(), v(), v(), v() * 2.0);
        let (q, _) = closest_point_on_triangle(&p, &a, &b, &c);
        let mut best = f64::INFINITY;
        let n = 300;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, w) = (i as f64 / n as f64, j as f64 / n as f64);
                best = best.min((a + (b - a) * u + (c - a) * w - p).norm());
            }
        }
        let d = (q - p).norm();
        assert!(d <= best + 1e-12 && d > best - 0.01, "{d} vs grid {best}");
    }
}

#[test]
fn termination_conditions_trigger_on_their_cases() {
    let (mesh, target) = workpiece();
    let on_model = sample_top(&mesh, 500, 5);
    let ws = &mut Workspace::new();
    // (3.21) translation: a 60 mm offset is beyond tau_T,max = 50 mm.
    let shift = Isometry3::translation(0.0, 0.0, 0.06);
    let far: Vec<Point3<f64>> = on_model.iter().map(|p| shift * p).collect();
    // Plain Gauss-Newton (the thesis's step) jumps straight to the shift.
    let plain = IcpParams {
        damping: 0.0,
        ..IcpParams::with_variant(Variant::ExactPointToPlane)
    };
    let r = register(&target, &far, &Isometry3::identity(), &plain, ws).unwrap();
    assert_eq!(r.status, Status::Rejected(RejectReason::Translation));
    assert_eq!(r.transform, Isometry3::identity());
    // (3.21) rotation: a tiny rotation limit rejects a 2 deg correction.
    let turn = Isometry3::rotation(Vector3::new(0.0, 2f64.to_radians(), 0.0));
    let turned: Vec<Point3<f64>> = on_model.iter().map(|p| turn * p).collect();
    let p = IcpParams {
        max_rotation: 0.5f64.to_radians(),
        ..IcpParams::with_variant(Variant::ExactPointToPlane)
    };
    let r = register(&target, &turned, &Isometry3::identity(), &p, ws).unwrap();
    assert_eq!(r.status, Status::Rejected(RejectReason::Rotation));
    // (3.20) k_max: one iteration from 2 deg off cannot meet 0.1 deg / 100 µm steps.
    let p = IcpParams {
        max_iterations: 1,
        ..IcpParams::with_variant(Variant::ExactPointToPlane)
    };
    let r = register(&target, &turned, &Isometry3::identity(), &p, ws).unwrap();
    assert_eq!((r.status, r.iterations), (Status::MaxIterations, 1));
    // (3.19) converged, and a warm start from the exact answer converges in one iteration.
    let r = register(
        &target,
        &turned,
        &Isometry3::identity(),
        &IcpParams::with_variant(Variant::RefinedPointToPlane),
        ws,
    )
    .unwrap();
    assert_eq!(r.status, Status::Converged);
    let again = register(
        &target,
        &turned,
        &r.transform,
        &IcpParams::with_variant(Variant::RefinedPointToPlane),
        ws,
    )
    .unwrap();
    assert_eq!((again.status, again.iterations), (Status::Converged, 1));
    let exact = register(
        &target,
        &turned,
        &turn.inverse(),
        &IcpParams::with_variant(Variant::RefinedPointToPlane),
        ws,
    )
    .unwrap();
    assert_eq!((exact.status, exact.iterations), (Status::Converged, 1));
    assert!(pose_error(&exact.transform, &turn.inverse()).0 < 1e-12);
}

fn flat_grid(n: usize) -> (Target, Vec<Point3<f64>>) {
    let v = [
        [-1.0, -1.0, 0.0],
        [1.0, -1.0, 0.0],
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
    ];
    let t = Target::new(mesh_of(&v, &[[0, 1, 2], [0, 2, 3]]).unwrap()).unwrap();
    let pts = (0..n * n)
        .map(|i| Point3::new((i % n) as f64 * 0.01, (i / n) as f64 * 0.01, 0.001))
        .collect();
    (t, pts)
}

#[test]
fn planes_spheres_and_lines_are_degenerate_and_name_their_free_directions() {
    let ws = &mut Workspace::new();
    // A plane: translation in x and y and rotation about z are free.
    let (plane, pts) = flat_grid(10);
    for variant in Variant::ALL {
        let r = register(
            &plane,
            &pts,
            &Isometry3::identity(),
            &IcpParams::with_variant(variant),
            ws,
        )
        .unwrap();
        assert_eq!(r.status, Status::Degenerate, "{variant:?}");
        assert_eq!(r.transform, Isometry3::identity());
        let free: Vec<Direction> = r.weak_directions().collect();
        assert_eq!(free.len(), 3, "{free:?}");
        assert!(free.iter().all(|d| d.relative_eigenvalue.is_finite()));
        // The free space is spanned by t_x, t_y and r_z.
        for d in &free {
            assert!(
                d.translation.z.abs() < 1e-9
                    && d.rotation.x.abs() < 1e-9
                    && d.rotation.y.abs() < 1e-9,
                "{d:?}"
            );
        }
        let names: Vec<String> = free.iter().map(|d| d.to_string()).collect();
        assert!(
            names.iter().any(|n| n.starts_with("rotation about z")),
            "{names:?}"
        );
    }
    // A sphere: all three rotations are free.
    let sphere = Mesh::sphere(0.1, 100).unwrap();
    let st = target_of(&sphere);
    let spts: Vec<Point3<f64>> = sphere
        .centroids()
        .iter()
        .step_by(7)
        .map(|c| Point3::from(c.coords * 1.0001))
        .collect();
    let r = register(
        &st,
        &spts,
        &Isometry3::identity(),
        &IcpParams::with_variant(Variant::RefinedPointToPlane),
        ws,
    )
    .unwrap();
    // The facets pin the rotations only through their tiny tilts: flagged, not singular.
    assert!(r.is_poorly_constrained());
    let free: Vec<Direction> = r.weak_directions().collect();
    assert_eq!(free.len(), 3);
    assert!(
        free.iter()
            .all(|d| d.translation.norm() < 1e-2 && d.to_string().starts_with("rotation")),
        "{free:?}"
    );
    // A straight line of points on a plane.
    let line: Vec<Point3<f64>> = (0..50)
        .map(|i| Point3::new(i as f64 * 0.002, 0.0, 0.0005))
        .collect();
    let r = register(
        &plane,
        &line,
        &Isometry3::identity(),
        &IcpParams::default(),
        ws,
    )
    .unwrap();
    assert_eq!(r.status, Status::Degenerate);
    assert!(r.weak_directions().count() >= 3);
    assert!(!r.transform.translation.vector.iter().any(|v| v.is_nan()));
}

#[test]
fn too_few_points_and_bad_input() {
    let (_, target) = workpiece();
    let ws = &mut Workspace::new();
    let r = register(
        &target,
        &[],
        &Isometry3::identity(),
        &IcpParams::default(),
        ws,
    )
    .unwrap();
    assert_eq!(r.status, Status::TooFewPoints);
    let few = [Point3::new(0.0, 0.0, 0.1); 5];
    assert_eq!(
        register(
            &target,
            &few,
            &Isometry3::identity(),
            &IcpParams::default(),
            ws
        )
        .unwrap()
        .status,
        Status::TooFewPoints
    );
    let mut pts = vec![Point3::new(0.0, 0.0, 0.11); 20];
    pts[7].y = f64::NAN;
    assert_eq!(
        register(
            &target,
            &pts,
            &Isometry3::identity(),
            &IcpParams::default(),
            ws
        )
        .unwrap_err(),
        IcpError::NonFinitePoint(7)
    );
    let bad = IcpParams {
        max_iterations: 0,
        ..IcpParams::default()
    };
    assert!(matches!(
        register(&target, &few, &Isometry3::identity(), &bad, ws),
        Err(IcpError::InvalidParameter {
            name: "max_iterations",
            ..
        })
    ));
    let guess = Isometry3::translation(f64::INFINITY, 0.0, 0.0);
    assert_eq!(
        register(&target, &few, &guess, &IcpParams::default(), ws).unwrap_err(),
        IcpError::NonFiniteGuess
    );
    let nowhere = Point3::new(0.0, f64::NAN, 0.0);
    let identity = Isometry3::identity();
    assert_eq!(
        register_from(
            &target,
            &few,
            &nowhere,
            &identity,
            &IcpParams::default(),
            ws
        )
        .unwrap_err(),
        IcpError::NonFiniteSensorOrigin
    );
    // Far-away points with a correspondence limit: none usable.
    let far = vec![Point3::new(0.0, 0.0, 0.5); 20];
    let p = IcpParams {
        max_correspondence_distance: 0.01,
        ..IcpParams::default()
    };
    assert_eq!(
        register(&target, &far, &Isometry3::identity(), &p, ws)
            .unwrap()
            .status,
        Status::TooFewPoints
    );
    // Bad meshes are refused before a target exists (the mesh crate's one policy), naming
    // the culprit; a zero-area triangle is dropped, and with it the last one here.
    assert!(matches!(
        mesh_of(&[], &[]),
        Err(MeshError::EmptyMesh { .. })
    ));
    assert!(matches!(
        mesh_of(&[[0.0; 3]; 3], &[[0, 1, 5]]),
        Err(MeshError::IndexOutOfRange { vertex: 5, .. })
    ));
    assert!(matches!(
        mesh_of(&[[0.0; 3]; 3], &[[0, 1, 2]]),
        Err(MeshError::EmptyMesh { .. })
    ));
    assert!(matches!(
        mesh_of(
            &[[f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            &[[0, 1, 2]]
        ),
        Err(MeshError::NonFiniteVertex { index: 0, .. })
    ));
}

#[test]
fn outliers_are_down_weighted() {
    let (mesh, target) = workpiece();
    let mut pts: Vec<Point3<f64>> = mesh.centroids().iter().step_by(200).copied().collect();
    let normals: Vec<Vector3<f64>> = mesh.normals().iter().step_by(200).copied().collect();
    for (p, n) in pts.iter_mut().zip(&normals).step_by(10) {
        *p += n * 0.004; // 10 % of the points 4 mm off the surface
    }
    let ws = &mut Workspace::new();
    let plain = register(
        &target,
        &pts,
        &Isometry3::identity(),
        &tight(Variant::RefinedPointToPlane),
        ws,
    )
    .unwrap();
    let robust = IcpParams {
        robust: RobustKernel::Tukey { c: 0.001 },
        ..tight(Variant::RefinedPointToPlane)
    };
    let r = register(&target, &pts, &Isometry3::identity(), &robust, ws).unwrap();
    let (dt_plain, _) = pose_error(&plain.transform, &Isometry3::identity());
    let (dt, _) = pose_error(&r.transform, &Isometry3::identity());
    assert!(
        dt_plain > 1e-4,
        "outliers should bias plain least squares: {dt_plain} {:?}",
        plain.status
    );
    assert!(dt < 1e-9, "Tukey should ignore them: {dt}");
}

#[test]
fn serial_and_parallel_paths_give_identical_transforms() {
    let (mesh, target) = workpiece();
    let on_model = sample_top(&mesh, 3000, 7);
    let truth = Isometry3::new(
        Vector3::new(0.002, 0.001, -0.003),
        Vector3::new(0.02, 0.01, -0.01),
    );
    let source: Vec<Point3<f64>> = on_model.iter().map(|p| truth.inverse() * p).collect();
    for variant in Variant::ALL {
        let serial = IcpParams {
            parallel_min_points: usize::MAX,
            ..IcpParams::with_variant(variant)
        };
        let parallel = IcpParams {
            parallel_min_points: 1,
            ..IcpParams::with_variant(variant)
        };
        let a = register(
            &target,
            &source,
            &Isometry3::identity(),
            &serial,
            &mut Workspace::new(),
        )
        .unwrap();
        let b = register(
            &target,
            &source,
            &Isometry3::identity(),
            &parallel,
            &mut Workspace::new(),
        )
        .unwrap();
        assert_eq!(a.transform, b.transform, "{variant:?}");
        assert_eq!(a.iterations, b.iterations);
        assert_eq!(a.rms.to_bits(), b.rms.to_bits());
    }
}

#[test]
fn smaller_workpieces_work_too() {
    let mesh = Mesh::workpiece_with(&WorkpieceParams {
        triangles: 5_000,
        ..Default::default()
    })
    .unwrap();
    let target = target_of(&mesh);
    let on_model = sample_top(&mesh, 300, 8);
    let truth = Isometry3::new(
        Vector3::new(-0.002, 0.001, 0.001),
        Vector3::new(0.0, 0.01, 0.01),
    );
    let source: Vec<Point3<f64>> = on_model.iter().map(|p| truth.inverse() * p).collect();
    let r = register(
        &target,
        &source,
        &Isometry3::identity(),
        &tight(Variant::RefinedPointToPlane),
        &mut Workspace::new(),
    )
    .unwrap();
    assert!(pose_error(&r.transform, &truth).0 < 1e-9);
}

#[test]
fn prior_holds_weakly_constrained_directions_at_the_warm_start() {
    // On a sphere the rotations are only pinned by the facets; a shifted scan with noise-like
    // wiggles should move the translation but leave the rotation at the guess.
    let sphere = Mesh::sphere(0.1, 60).unwrap();
    let target = target_of(&sphere);
    let shift = Vector3::new(0.001, -0.0005, 0.0008);
    let mut r = Rng::seed_from_u64(12);
    let pts: Vec<Point3<f64>> = sphere
        .centroids()
        .iter()
        .zip(sphere.normals())
        .step_by(5)
        .map(|(c, n)| c + n * r.random_range(-2e-5..2e-5) - shift)
        .collect();
    let with = IcpParams {
        prior: 1e-3,
        max_iterations: 20,
        ..IcpParams::with_variant(Variant::RefinedPointToPlane)
    };
    let reg = register(
        &target,
        &pts,
        &Isometry3::identity(),
        &with,
        &mut Workspace::new(),
    )
    .unwrap();
    assert!(
        (reg.transform.translation.vector - shift).norm() < 2e-5,
        "{}",
        reg.transform.translation.vector
    );
    let without = IcpParams { prior: 0.0, ..with };
    let free = register(
        &target,
        &pts,
        &Isometry3::identity(),
        &without,
        &mut Workspace::new(),
    )
    .unwrap();
    let (held, drifted) = (
        reg.transform.rotation.angle(),
        free.transform.rotation.angle(),
    );
    assert!(
        held < 0.5 * drifted,
        "rotation with prior {held}, without {drifted}"
    );
    let bad = IcpParams {
        prior: -1.0,
        ..IcpParams::default()
    };
    assert!(
        register(
            &target,
            &pts,
            &Isometry3::identity(),
            &bad,
            &mut Workspace::new()
        )
        .is_err()
    );
}

/// A scanner's noise lies along its beams (2.43): at oblique incidence the plain
/// point-to-plane step's lever arms carry the same noise as its residuals, and the mean
/// rotation over many noisy scans is off by a bias of order σ² (errors in variables).
/// `register_from` takes the lever arms where the beams meet the tangent planes: its mean
/// is the truth within the scatter, the plain one's is not. A pyramid seen from above and
/// off its axis, exaggerated noise to make the σ² term stand out.
#[test]
fn lever_arms_on_the_beams_remove_the_noise_bias_of_the_rotation() {
    let (half, height) = (0.2, 0.15);
    let mesh = mesh_of(
        &[
            [-half, -half, 0.0],
            [half, -half, 0.0],
            [half, half, 0.0],
            [-half, half, 0.0],
            [0.0, 0.0, height],
        ],
        &[
            [0, 1, 4],
            [1, 2, 4],
            [2, 3, 4],
            [3, 0, 4],
            [0, 2, 1],
            [0, 3, 2],
        ],
    )
    .unwrap();
    let target = target_of(&mesh);
    let origin = Point3::new(0.12, -0.25, 0.6);
    let (sigma, points, scans) = (3e-3, 1500, 1200);
    let params = tight(Variant::RefinedPointToPlane);
    let mut rng = Rng::seed_from_u64(7);
    let mut ws = Workspace::new();
    let (mut plain, mut along) = (Vec::new(), Vec::new());
    for _ in 0..scans {
        // Points of the faces the sensor sees (convex: each is the first hit of its beam),
        // many σ from the edges, where the closest point would change face.
        let mut source = Vec::with_capacity(points);
        while source.len() < points {
            let t = rng.random_range(0..4);
            let [a, b, c] = mesh.triangle(t);
            let (u, v) = (rng.random_range(0.1..0.8), rng.random_range(0.1..0.8));
            if u + v > 0.9 {
                continue;
            }
            let p = a + (b - a) * u + (c - a) * v;
            if mesh.normals()[t].dot(&(origin - p)) <= 0.0 {
                continue;
            }
            let beam = (p - origin).normalize();
            // Box-Muller.
            let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
            let noise = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            source.push(p + beam * (noise * sigma));
        }
        let guess = Isometry3::identity();
        let a = register(&target, &source, &guess, &params, &mut ws).unwrap();
        let b = register_from(&target, &source, &origin, &guess, &params, &mut ws).unwrap();
        assert!(a.status.has_estimate() && b.status.has_estimate());
        plain.push(a.transform.rotation.scaled_axis());
        along.push(b.transform.rotation.scaled_axis());
    }
    let stats = |v: &[Vector3<f64>]| {
        let n = v.len() as f64;
        let mean = v.iter().sum::<Vector3<f64>>() / n;
        let var = v
            .iter()
            .map(|x| (x - mean).component_mul(&(x - mean)))
            .sum::<Vector3<f64>>()
            / (n - 1.0);
        (mean, var.map(|s| (s / n).sqrt()))
    };
    let (mean_plain, se_plain) = stats(&plain);
    let (mean_along, se_along) = stats(&along);
    let z = |m: &Vector3<f64>, se: &Vector3<f64>| m.component_div(se).amax();
    println!("plain {mean_plain:?} ± {se_plain:?}; along the beams {mean_along:?} ± {se_along:?}");
    assert!(
        z(&mean_plain, &se_plain) > 6.0,
        "the plain step has its bias"
    );
    assert!(z(&mean_along, &se_along) < 3.5, "no bias along the beams");
}

#[test]
fn an_adaptive_kernel_ignores_outliers_from_a_far_start() {
    // 8 % of the points 3-30 mm off the surface along their normals, the rest with 50 µm
    // noise, registered from a start 6 mm and 2 deg away: the adaptive Tukey's threshold
    // follows the residuals down and the result is that of the inliers alone.
    let (mesh, target) = workpiece();
    let on_model = sample_top(&mesh, 2000, 11);
    let truth = Isometry3::new(
        Vector3::new(0.004, -0.003, 0.003),
        Vector3::new(0.02, -0.025, 0.015),
    );
    let mut rng = Rng::seed_from_u64(5);
    let mut inliers = Vec::new();
    let source: Vec<Point3<f64>> = on_model
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (_, t) = mesh.closest_point(p);
            let n = mesh.normals()[t];
            let off = if i % 12 == 0 {
                rng.random_range(0.003..0.03) * if i % 24 == 0 { 1.0 } else { -1.0 }
            } else {
                rng.random_range(-1.0..1.0) * 5e-5 * 3f64.sqrt()
            };
            let moved = truth.inverse() * (p + n * off);
            if i % 12 != 0 {
                inliers.push(moved);
            }
            moved
        })
        .collect();
    let base = IcpParams {
        max_iterations: 60,
        ..tight(Variant::RefinedPointToPlane)
    };
    let solve = |points: &[Point3<f64>], robust| {
        let params = IcpParams { robust, ..base };
        register(
            &target,
            points,
            &Isometry3::identity(),
            &params,
            &mut Workspace::new(),
        )
        .unwrap()
    };
    let plain = solve(&source, RobustKernel::None);
    let clean = solve(&inliers, RobustKernel::None);
    let adaptive = solve(
        &source,
        RobustKernel::AdaptiveTukey {
            factor: 4.685,
            min: 5e-5,
        },
    );
    let (dt_plain, _) = pose_error(&plain.transform, &truth);
    let (dt_clean, dr_clean) = pose_error(&clean.transform, &truth);
    let (dt, dr) = pose_error(&adaptive.transform, &truth);
    assert!(dt_plain > 1e-4, "plain least squares is pulled: {dt_plain}");
    assert_eq!(adaptive.status, Status::Converged);
    assert!(
        dt < 1.5 * dt_clean + 2e-6 && dr < 1.5 * dr_clean + 2e-5,
        "adaptive {dt} m {dr} rad, the inliers alone {dt_clean} m {dr_clean} rad"
    );
    // Its weighted RMS is the inliers' (uniform noise of 50 µm σ), not the outliers'.
    assert!(adaptive.rms < 6e-5, "rms {}", adaptive.rms);
    // Either of its numbers at zero is refused, naming the field.
    for robust in [
        RobustKernel::AdaptiveTukey {
            factor: 0.0,
            min: 5e-5,
        },
        RobustKernel::AdaptiveTukey {
            factor: 4.685,
            min: f64::NAN,
        },
    ] {
        let err = IcpParams { robust, ..base }.validate().unwrap_err();
        assert!(err.to_string().contains("robust"), "{err}");
    }
}
