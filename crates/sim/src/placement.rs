//! The sensor-placement study of the thesis's outlook (§6; `scanservo placement-study`,
//! docs/sweeps.md): scanner poses drawn in a feasible region around the tool, each rated by
//! its worst observability along the course (the smallest relative eigenvalue of the
//! point-to-plane normal matrix of a noise-free profile, §5.5.1); the closed loop of the
//! best of them and of Appendix A.1's pose then runs as a sweep, one case per pose.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use scanservo_icp::{IcpParams, Workspace, register};
use scanservo_scanner::{LineScanner, Mesh, Profile};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::scenario::PoseConfig;
use crate::{Scenario, Scene};

/// The region searched and how (`scanservo placement-study`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlacementConfig {
    /// The preset whose scene is scanned and whose closed loop rates the best poses.
    /// Default `precision`.
    pub preset: String,
    /// Poses drawn. Default 600.
    pub candidates: usize,
    /// Seed of the draws. Default 1.
    pub seed: u64,
    /// Profiles along the course per pose. Default 25.
    pub course_samples: usize,
    /// Distance of the sensor from the aimed-at surface point along its central beam (m):
    /// inside the measuring range l_min..l_max (Table 2.2). Default [0.19, 0.29].
    pub distance: [f64; 2],
    /// Largest tilt of the central beam from the surface normal at the contact (deg).
    /// Default 60.
    pub max_tilt_deg: f64,
    /// How far the aimed-at point may lie from the contact along and across the course
    /// (m). Default 0.04.
    pub max_aim_offset: f64,
    /// Radius of a sphere around the sensor's origin that its housing fills (m): it must
    /// not meet the tool nor the workpiece anywhere on the course. Default 0.04.
    pub housing_radius: f64,
    /// The tool: a cylinder along its axis from the contact (radius, length in m), in the
    /// scanned scene and kept clear of the housing. Default 0.025, 0.08.
    pub tool: [f64; 2],
    /// Poses, besides Appendix A.1's, whose closed loop runs: the best by worst
    /// observability. Default 5.
    pub closed_loop: usize,
}

impl Default for PlacementConfig {
    fn default() -> Self {
        Self {
            preset: "precision".into(),
            candidates: 600,
            seed: 1,
            course_samples: 25,
            distance: [0.19, 0.29],
            max_tilt_deg: 60.0,
            max_aim_offset: 0.04,
            housing_radius: 0.04,
            tool: [0.025, 0.08],
            closed_loop: 5,
        }
    }
}

impl PlacementConfig {
    /// Checks the settings; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(SimError::Config(format!("placement `{key}`: {why}")));
        let [near, far] = self.distance;
        if !(near > 0.0 && near <= far && far.is_finite()) {
            return bad("distance", "needs 0 < near <= far");
        }
        if !(0.0..=89.0).contains(&self.max_tilt_deg) {
            return bad("max_tilt_deg", "must lie in 0..=89");
        }
        if !(self.max_aim_offset >= 0.0 && self.max_aim_offset.is_finite()) {
            return bad("max_aim_offset", "must be a non-negative distance");
        }
        if !(self.housing_radius >= 0.0 && self.housing_radius.is_finite()) {
            return bad("housing_radius", "must be a non-negative distance");
        }
        if !self.tool.iter().all(|v| *v > 0.0 && v.is_finite()) {
            return bad("tool", "radius and length must be positive");
        }
        if self.candidates == 0 {
            return bad("candidates", "must be at least 1");
        }
        Ok(())
    }
}

/// One scanner pose and how well it observes the workpiece along the course.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Name: `A.1` or `pose N`.
    pub name: String,
    /// The pose of S in W, as `[poses] sensor` takes it.
    pub pose: PoseConfig,
    /// The central beam's measured distance at the middle of the course (m; NaN if it
    /// misses the workpiece there).
    pub distance_m: f64,
    /// Tilt of the central beam from the contact's normal (deg).
    pub tilt_deg: f64,
    /// Why the pose is infeasible (it collides), or None.
    pub infeasible: Option<String>,
    /// Per course sample: the smallest relative eigenvalue of the normal matrix (0 with
    /// fewer than six points).
    pub observability: Vec<f64>,
    /// Per course sample: valid points of the profile.
    pub points: Vec<usize>,
    /// The smallest of `observability`: the figure of merit.
    pub worst_observability: f64,
}

/// The feasible-region search: A.1's pose and every candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementSearch {
    /// The settings.
    pub config: PlacementConfig,
    /// Course positions of the samples (m from the start).
    pub course_m: Vec<f64>,
    /// Appendix A.1's pose.
    pub appendix: Candidate,
    /// The drawn poses, best worst observability first; infeasible ones last.
    pub candidates: Vec<Candidate>,
}

/// The scene's geometry the search needs: the workpiece pose along the course and the tool.
struct Course<'s> {
    scene: &'s Scene,
    scanner: LineScanner,
    /// W from O at each sample: the course point at the tool (K = T).
    iso_w_o: Vec<Isometry3<f64>>,
    tool: Mesh,
    /// The tool's axis from the contact, away from the workpiece (W).
    tool_axis: Vector3<f64>,
}

impl<'s> Course<'s> {
    fn new(scene: &'s Scene, config: &PlacementConfig) -> Result<(Self, Vec<f64>)> {
        let s = &scene.scenario();
        let n = config.course_samples.max(2);
        let length = s.trajectory.length.min(scene.path().length());
        let course: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
        let iso_w_t = scene.setup().iso_w_t;
        let iso_w_o = course
            .iter()
            .map(|&p| {
                let f = scene.path().frame(p);
                let iso_o_k = Isometry3::from_parts(
                    Translation3::from(f.position),
                    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                        f.rotation,
                    )),
                );
                iso_w_t * iso_o_k.inverse()
            })
            .collect();
        // K's z is the workpiece's outward normal: the tool stands along it.
        let tool_axis = iso_w_t.rotation * Vector3::z();
        let [radius, tool_length] = config.tool;
        let tool = crate::faults::cylinder(radius, tool_length, 24)?.transformed(&iso_w_t);
        let scanner =
            LineScanner::new(s.scanner).map_err(|e| SimError::Config(format!("`scanner`: {e}")))?;
        Ok((
            Self {
                scene,
                scanner,
                iso_w_o,
                tool,
                tool_axis,
            },
            course,
        ))
    }

    /// Why `iso_w_s` collides with the tool or the workpiece, if it does.
    fn collision(&self, iso_w_s: &Isometry3<f64>, config: &PlacementConfig) -> Option<String> {
        let origin = Point3::from(iso_w_s.translation.vector);
        let contact = Point3::from(self.scene.setup().iso_w_t.translation.vector);
        let d = origin - contact;
        let along = d.dot(&self.tool_axis);
        let across = (d - self.tool_axis * along).norm();
        let [radius, length] = config.tool;
        if along > -config.housing_radius
            && along < length + config.housing_radius
            && across < radius + config.housing_radius
        {
            return Some("the housing meets the tool".into());
        }
        self.iso_w_o.iter().enumerate().find_map(|(i, iso_w_o)| {
            let p = iso_w_o.inverse() * origin;
            let (q, _) = self.scene.mesh().closest_point(&p);
            ((q - p).norm() < config.housing_radius)
                .then(|| format!("the housing meets the workpiece at course sample {i}"))
        })
    }

    /// Observability and valid points per course sample.
    fn rate(&self, iso_w_s: &Isometry3<f64>) -> (Vec<f64>, Vec<usize>) {
        // The profiles are registered without their sensor origin.
        let params = IcpParams {
            max_iterations: 1,
            variant: self.scene.scenario().icp.variant.with_closest_points(),
            ..self.scene.scenario().icp
        };
        let mut ws = Workspace::with_capacity(self.scanner.params().beams);
        let iso_s_w = iso_w_s.inverse();
        // The tool stands still: its profile is the same at every sample.
        let tool = self.scan(&self.tool, &iso_s_w);
        self.iso_w_o
            .iter()
            .map(|iso_w_o| {
                let Some(workpiece) = self.scan(self.scene.mesh(), &(iso_s_w * iso_w_o)) else {
                    return (0.0, 0);
                };
                // The workpiece's points in O, but where the tool is nearer along the beam.
                let iso_o_s = iso_w_o.inverse() * iso_w_s;
                let points: Vec<Point3<f64>> = (0..workpiece.points.len())
                    .filter_map(|i| {
                        let p = workpiece.points[i]?;
                        let hidden = tool
                            .as_ref()
                            .is_some_and(|t| t.distance[i] < workpiece.distance[i]);
                        (!hidden).then(|| iso_o_s * p)
                    })
                    .collect();
                let ratio = match register(
                    self.scene.target(),
                    &points,
                    &Isometry3::identity(),
                    &params,
                    &mut ws,
                ) {
                    Ok(r) if points.len() >= 6 && r.eigenvalues[5] > 0.0 => {
                        (r.eigenvalues[0] / r.eigenvalues[5]).max(0.0)
                    }
                    _ => 0.0,
                };
                (ratio, points.len())
            })
            .unzip()
    }

    /// The noise-free profile of `mesh` at `iso_s_m` (None if the pose is not finite).
    fn scan(&self, mesh: &Mesh, iso_s_m: &Isometry3<f64>) -> Option<Profile> {
        self.scanner.scan_exact(mesh, iso_s_m).ok()
    }

    fn candidate(
        &self,
        name: String,
        iso_w_s: &Isometry3<f64>,
        config: &PlacementConfig,
    ) -> Candidate {
        let infeasible = self.collision(iso_w_s, config);
        let (observability, points) = if infeasible.is_none() {
            self.rate(iso_w_s)
        } else {
            (Vec::new(), Vec::new())
        };
        let worst = observability.iter().copied().fold(f64::INFINITY, f64::min);
        let middle = self.iso_w_o[self.iso_w_o.len() / 2];
        let distance_m = self
            .scan(self.scene.mesh(), &(iso_w_s.inverse() * middle))
            .map_or(f64::NAN, |p| p.distance[p.distance.len() / 2]);
        let beam = iso_w_s.rotation * Vector3::y();
        let normal = self.tool_axis;
        Candidate {
            name,
            pose: pose_config(iso_w_s),
            distance_m,
            tilt_deg: (-beam.dot(&normal)).clamp(-1.0, 1.0).acos().to_degrees(),
            infeasible,
            observability,
            points,
            worst_observability: if worst.is_finite() { worst } else { 0.0 },
        }
    }
}

/// A pose as `[poses]` takes it.
fn pose_config(iso: &Isometry3<f64>) -> PoseConfig {
    let m = iso.rotation.to_rotation_matrix();
    PoseConfig {
        translation: iso.translation.vector.into(),
        rotation: [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)])),
    }
}

/// A pose drawn in the region: the central beam (S's y axis, Table 2.2) aimed at a point
/// near the contact from `distance`, tilted from the normal and turned about the beam.
fn draw(
    rng: &mut Xoshiro256PlusPlus,
    iso_w_t: &Isometry3<f64>,
    c: &PlacementConfig,
) -> (Isometry3<f64>, f64) {
    let r = iso_w_t.rotation;
    let (x, y, n) = (r * Vector3::x(), r * Vector3::y(), r * Vector3::z());
    let aim = iso_w_t.translation.vector
        + x * rng.random_range(-c.max_aim_offset..=c.max_aim_offset)
        + y * rng.random_range(-c.max_aim_offset..=c.max_aim_offset);
    // Directions uniform on the cap of the sphere within the tilt.
    let cos_max = c.max_tilt_deg.to_radians().cos();
    let cos_tilt = rng.random_range(cos_max..=1.0);
    let sin_tilt = (1.0 - cos_tilt * cos_tilt).sqrt();
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let towards_sensor = n * cos_tilt + (x * azimuth.cos() + y * azimuth.sin()) * sin_tilt;
    let distance = rng.random_range(c.distance[0]..=c.distance[1]);
    let origin = aim + towards_sensor * distance;
    let beam = -towards_sensor;
    // The fan's direction (S's x axis) turned about the beam from the course's direction.
    let reference = (x - beam * x.dot(&beam)).normalize();
    let roll = rng.random_range(0.0..std::f64::consts::PI);
    let fan =
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(beam), roll) * reference;
    let z = fan.cross(&beam);
    let rotation = Rotation3::from_basis_unchecked(&[fan, beam, z]);
    (
        Isometry3::from_parts(
            Translation3::from(origin),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ),
        distance,
    )
}

/// Draws and rates the poses (in parallel; the result does not depend on the threads).
pub fn placement_search(config: &PlacementConfig) -> Result<PlacementSearch> {
    let c = config;
    c.validate()?;
    let scenario = Scenario::preset(&c.preset)?;
    let scene = Scene::new(&scenario)?;
    let (course, course_m) = Course::new(&scene, c)?;
    // A.1's pose as configured, so that its closed loop is the preset's to the bit.
    let appendix = Candidate {
        pose: scenario.poses.sensor,
        ..course.candidate("A.1".into(), &scene.iso_w_s(), c)
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(c.seed);
    let drawn: Vec<Isometry3<f64>> = (0..c.candidates)
        .map(|_| draw(&mut rng, &scene.setup().iso_w_t, c).0)
        .collect();
    let mut candidates: Vec<Candidate> = drawn
        .par_iter()
        .enumerate()
        .map(|(i, iso_w_s)| course.candidate(format!("pose {i}"), iso_w_s, c))
        .collect();
    candidates.sort_by(|a, b| {
        (a.infeasible.is_some(), -a.worst_observability)
            .partial_cmp(&(b.infeasible.is_some(), -b.worst_observability))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    Ok(PlacementSearch {
        config: c.clone(),
        course_m,
        appendix,
        candidates,
    })
}

impl PlacementSearch {
    /// The sweep spec (TOML) of the closed-loop comparison: one case per pose (A.1's and
    /// the best `closed_loop` feasible ones), `scenarios` random model errors of the
    /// thesis's magnitude each, the same for every case.
    pub fn closed_loop_spec(&self, scenarios: usize, seed: u64) -> String {
        let mut s = format!(
            "# The closed loop of the sensor-placement study (scanservo placement-study).\n\
             samples = {scenarios}\nseed = {seed}\n\n"
        );
        let best = self
            .candidates
            .iter()
            .filter(|c| c.infeasible.is_none())
            .take(self.config.closed_loop);
        for c in std::iter::once(&self.appendix).chain(best) {
            let p = &c.pose;
            s += &format!(
                "[[cases]]\nname = \"{}\"\npreset = \"{}\"\nposes.sensor.translation = {:?}\n\
                 poses.sensor.rotation = {:?}\n\n",
                c.name, self.config.preset, p.translation, p.rotation
            );
        }
        s += "[random]\nrobot.model_error_d_y = { uniform = [-0.002, 0.002] }\n\
              robot.model_error_q_deg = { uniform = [-1.0, 1.0] }\n";
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn course(scene: &Scene) -> Course<'_> {
        let config = PlacementConfig {
            course_samples: 5,
            ..Default::default()
        };
        Course::new(scene, &config).unwrap().0
    }

    fn scene() -> Scene {
        let mut s = Scenario::preset("precision").unwrap();
        s.workpiece.generator.triangles = 20_000;
        s.trajectory.length = 0.04;
        Scene::new(&s).unwrap()
    }

    #[test]
    fn drawn_poses_lie_in_the_region_and_aim_at_the_contact() {
        let scene = scene();
        let c = PlacementConfig::default();
        let iso_w_t = scene.setup().iso_w_t;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        for _ in 0..200 {
            let (iso_w_s, distance) = draw(&mut rng, &iso_w_t, &c);
            assert!((c.distance[0]..=c.distance[1]).contains(&distance));
            let beam = iso_w_s.rotation * Vector3::y();
            let normal = iso_w_t.rotation * Vector3::z();
            assert!((-beam.dot(&normal)).acos().to_degrees() <= c.max_tilt_deg + 1e-9);
            // The central beam passes within the aim offset of the contact, at `distance`.
            let aim = iso_w_s.translation.vector + beam * distance;
            let off = iso_w_t.inverse() * Point3::from(aim);
            assert!(
                off.z.abs() < 1e-12 && off.x.abs().max(off.y.abs()) <= c.max_aim_offset + 1e-12
            );
            // A right-handed rotation, as `[poses] sensor` reads it back.
            let back = pose_config(&iso_w_s).isometry("s").unwrap();
            let e = (back.to_homogeneous() - iso_w_s.to_homogeneous()).amax();
            // (`isometry` re-orthonormalises to 1e-12.)
            assert!(e < 1e-10, "{e:e}");
        }
    }

    #[test]
    fn appendix_a1_sees_the_course_and_a_pose_in_the_tool_collides() {
        let scene = scene();
        let course = course(&scene);
        let c = PlacementConfig::default();
        let a1 = course.candidate("A.1".into(), &scene.iso_w_s(), &c);
        assert!(a1.infeasible.is_none());
        assert_eq!(a1.observability.len(), 5);
        assert!(a1.points.iter().all(|&n| n > 100), "{:?}", a1.points);
        assert!(a1.worst_observability > 0.0 && a1.worst_observability < 1.0);
        // The thesis's line lies in the measuring range, about 24 cm away (Appendix A.1).
        assert!((0.19..=0.29).contains(&a1.distance_m), "{}", a1.distance_m);
        assert!((a1.tilt_deg - 30.0).abs() < 0.1, "{}", a1.tilt_deg);
        // The sensor inside the tool: infeasible, and not rated.
        let inside = Isometry3::from_parts(
            Translation3::from(scene.setup().iso_w_t * Point3::new(0.0, 0.0, 0.04)),
            scene.iso_w_s().rotation,
        );
        let hit = course.candidate("in".into(), &inside, &c);
        assert_eq!(
            hit.infeasible.as_deref(),
            Some("the housing meets the tool")
        );
        assert!(hit.observability.is_empty() && hit.worst_observability == 0.0);
        // Looking away from the workpiece: nothing to register, observability 0.
        let away = Isometry3::from_parts(
            scene.iso_w_s().translation,
            scene.iso_w_s().rotation
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        );
        let blind = course.candidate("away".into(), &away, &c);
        assert!(blind.points.iter().all(|&n| n == 0));
        assert_eq!(blind.worst_observability, 0.0);
    }

    #[test]
    fn the_closed_loop_spec_has_a_case_per_pose_with_its_sensor() {
        let scene = scene();
        let c = PlacementConfig {
            closed_loop: 2,
            ..Default::default()
        };
        let course = course(&scene);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let candidates = (0..3)
            .map(|i| {
                course.candidate(
                    format!("pose {i}"),
                    &draw(&mut rng, &scene.setup().iso_w_t, &c).0,
                    &c,
                )
            })
            .collect();
        let search = PlacementSearch {
            config: c,
            course_m: vec![],
            appendix: Candidate {
                pose: scene.scenario().poses.sensor,
                ..course.candidate("A.1".into(), &scene.iso_w_s(), &PlacementConfig::default())
            },
            candidates,
        };
        let spec = crate::SweepSpec::from_toml(&search.closed_loop_spec(2, 5), None).unwrap();
        assert_eq!((spec.cell_count(), spec.len()), (3, 6));
        let s = spec.scenario(0).unwrap();
        assert_eq!(s.poses.sensor, scene.scenario().poses.sensor);
        let s = spec.scenario(3).unwrap();
        assert_eq!(s.poses.sensor, search.candidates[0].pose);
        assert_eq!(spec.cell_label(3), "pose 0");
    }
}
