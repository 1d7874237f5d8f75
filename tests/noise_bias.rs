//! Whether a converged registration of one noisy profile is biased by the scanner's noise.
//! The line of the generated workpiece seen from the §3.4 study's first sensor pose, cut to
//! its first third of beams (as the tool cuts it in `realistic`), many noisy scans each
//! registered by one step from the truth (the tracking's step, `precision`): with
//! closest-point correspondences (RePzE) the mean rotation is off by a bias of order σ²
//! (the noise moves the closest point along the curved surface, and with it the normal and
//! the lever arm); with the correspondences along the beams (PrPzE) the step is linear in
//! the noise and its mean is the truth within its scatter (scripts/registration_bias.py
//! measures every pose and cut, converged).

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use scanservo::icp::{IcpParams, Target, Variant, Workspace, register_from};
use scanservo::mesh::{Mesh, Tessellation, WorkpieceParams};
use scanservo::scanner::{LineScanner, ScannerParams};
use scanservo::sim::sensor_poses;

type Rng = rand::rngs::Xoshiro256PlusPlus;

/// Mean and standard error of each component.
fn mean_and_error(v: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<Vector3<f64>>() / n;
    let var = v
        .iter()
        .map(|x| (x - mean).component_mul(&(x - mean)))
        .sum::<Vector3<f64>>()
        / (n - 1.0);
    (mean, var.map(|s| (s / n).sqrt()))
}

#[test]
fn along_the_beams_a_short_line_on_a_curved_surface_is_registered_without_bias() {
    let mesh = Mesh::workpiece_with(&WorkpieceParams {
        triangles: 60_000,
        tessellation: Tessellation::CubeSphere,
        ..Default::default()
    })
    .unwrap();
    let target = Target::new(mesh.clone()).unwrap();
    // Twice the thesis's noise (2.43), so the σ² bias stands out of fewer draws.
    let scanner = LineScanner::new(ScannerParams {
        noise_sigma: 92e-6,
        ..Default::default()
    })
    .unwrap();
    let kept = scanner.params().beams / 3;
    let iso_s_o = sensor_poses(10)[0];
    let iso_o_s = iso_s_o.inverse();
    let origin = Point3::from(iso_o_s.translation.vector);
    let mut rng = Rng::seed_from_u64(3);
    let mut ws = Workspace::new();
    let draws = 600;
    let mut rotations = [Vec::new(), Vec::new()];
    let variants = [
        Variant::RefinedPointToPlane,
        Variant::ProjectivePointToPlane,
    ];
    for _ in 0..draws {
        let profile = scanner.scan(&mesh, &iso_s_o, Some(&mut rng)).unwrap();
        let source: Vec<Point3<f64>> = profile
            .valid_beams()
            .filter(|&i| i < kept)
            .map(|i| iso_o_s * profile.points[i].unwrap())
            .collect();
        assert!(source.len() > 100, "{} points", source.len());
        for (variant, out) in variants.iter().zip(rotations.iter_mut()) {
            let params = IcpParams {
                max_iterations: 1,
                prior: 0.0,
                // The turn about a short line is weak: no gate on where the noise takes it.
                max_translation: 0.05,
                max_rotation: 0.5,
                ..IcpParams::with_variant(*variant)
            };
            let r = register_from(
                &target,
                &source,
                &origin,
                &Isometry3::identity(),
                &params,
                &mut ws,
            )
            .unwrap();
            assert!(r.status.has_estimate(), "{variant:?}: {:?}", r.status);
            out.push(r.transform.rotation.scaled_axis());
        }
    }
    let z = |(m, se): (Vector3<f64>, Vector3<f64>)| {
        println!(
            "mean {:?} deg ± {:?}",
            m.map(f64::to_degrees),
            se.map(f64::to_degrees)
        );
        m.component_div(&se).amax()
    };
    let closest = z(mean_and_error(&rotations[0]));
    let along = z(mean_and_error(&rotations[1]));
    assert!(closest > 5.0, "the closest points' bias: z = {closest}");
    assert!(along < 3.5, "no bias along the beams: z = {along}");
}
