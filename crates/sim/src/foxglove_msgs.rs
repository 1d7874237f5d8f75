//! The Foxglove messages a run's geometry makes: poses, stamps, the scene entities (meshes,
//! lines, the workpiece's box), the estimate's 3σ ellipsoid, log lines, and the two schemas of
//! ours (`/metrics`, `/icp`). [`FoxgloveRecorder`](crate::FoxgloveRecorder) sends them.

use foxglove::bytes::Bytes;
use foxglove::messages::{
    Color, Duration, FrameTransform, LinePrimitive, Log, ModelPrimitive, Point3 as FgPoint3, Pose,
    Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3 as FgVector3,
    line_primitive::Type as LineType, log::Level,
};
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SymmetricEigen, UnitQuaternion, Vector3};

use crate::faults::{Event, EventKind};

/// The messages of ours (schemas from `foxglove::Encode`, in a module of their own: the
/// derive's code names `Result` unqualified).
mod schemas {
    use foxglove::messages::Timestamp;

    /// The numbers of a recorded instant (`/metrics`).
    #[derive(foxglove::Encode, Default)]
    pub(crate) struct Metrics {
        pub(crate) timestamp: Timestamp,
        pub(crate) time_s: f64,
        pub(crate) model_error_mm: f64,
        pub(crate) model_error_deg: f64,
        pub(crate) pose_estimation_error_mm: f64,
        pub(crate) pose_estimation_error_deg: f64,
        pub(crate) control_error_mm: f64,
        pub(crate) control_error_deg: f64,
        pub(crate) total_error_mm: f64,
        pub(crate) total_error_deg: f64,
        pub(crate) path_speed_mm_s: f64,
        pub(crate) desired_speed_mm_s: f64,
        /// 1σ of the estimated contact point along its worst direction (NaN: no covariance).
        pub(crate) estimate_sigma_mm: f64,
        /// 1σ of the estimated orientation about its worst axis (NaN: no covariance).
        pub(crate) estimate_sigma_deg: f64,
        pub(crate) torques_nm: Vec<f64>,
        pub(crate) q: Vec<f64>,
    }

    /// One registration (`/icp`), the fields of [`IcpRecord`].
    #[derive(foxglove::Encode)]
    pub(crate) struct IcpRun {
        pub(crate) timestamp: Timestamp,
        pub(crate) points: u64,
        pub(crate) iterations: u64,
        pub(crate) rms_m: f64,
        pub(crate) status: &'static str,
        pub(crate) latency_us: f64,
        pub(crate) accepted: bool,
        /// What the estimator made of it (empty: nothing changed).
        pub(crate) event: &'static str,
    }
}

pub(crate) use schemas::{IcpRun, Metrics};

/// Simulated time `t` (s) as nanoseconds (negative times clamp to 0).
pub(crate) fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

pub(crate) fn stamp(t: f64) -> Timestamp {
    let ns = nanos(t);
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

pub(crate) fn vector(v: &Vector3<f64>) -> FgVector3 {
    FgVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub(crate) fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

pub(crate) fn pose(iso: &Isometry3<f64>) -> Pose {
    Pose {
        position: Some(vector(&iso.translation.vector)),
        orientation: Some(quaternion(&iso.rotation)),
    }
}

pub(crate) fn point(p: &Point3<f64>) -> FgPoint3 {
    FgPoint3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

pub(crate) const fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

pub(crate) fn frame_transform(parent: &str, child: &str) -> FrameTransform {
    FrameTransform {
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        ..Default::default()
    }
}

/// An entity of a scene update in `frame`, with nothing drawn yet.
pub(crate) fn entity(t: f64, frame: &str, id: &str, frame_locked: bool) -> SceneEntity {
    SceneEntity {
        timestamp: Some(stamp(t)),
        frame_id: frame.into(),
        id: id.into(),
        lifetime: Some(Duration::new(0, 0)),
        frame_locked,
        ..Default::default()
    }
}

/// A scene update that adds `entities` (and deletes nothing).
pub(crate) fn scene_update(entities: Vec<SceneEntity>) -> SceneUpdate {
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

/// The workpiece mesh (binary STL) fixed in `frame`.
pub(crate) fn mesh_update(frame: &str, id: &str, stl: Bytes, rgba: Color) -> SceneUpdate {
    let mut e = entity(0.0, frame, id, true);
    e.models.push(ModelPrimitive {
        pose: Some(pose(&Isometry3::identity())),
        scale: Some(FgVector3 {
            x: 1.0,
            y: 1.0,
            z: 1.0,
        }),
        color: Some(rgba),
        override_color: true,
        url: String::new(),
        media_type: "model/stl".into(),
        data: stl,
    });
    scene_update(vec![e])
}

/// Lines through `points` in their entity's frame, `width` = (thickness, in pixels rather
/// than metres).
pub(crate) fn line(
    kind: LineType,
    points: Vec<FgPoint3>,
    width: (f64, bool),
    rgba: Color,
) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose(&Isometry3::identity())),
        thickness: width.0,
        scale_invariant: width.1,
        points,
        color: Some(rgba),
        ..Default::default()
    }
}

/// The edges of the box `(lo, hi)` fixed in `frame` (the estimated workpiece: its mesh's
/// bounding box, drawn where the estimate puts it; a second copy of the mesh would cost
/// more to record than the whole run's samples).
pub(crate) fn outline_update(frame: &str, (lo, hi): &(Point3<f64>, Point3<f64>)) -> SceneUpdate {
    let corner = |k: usize| {
        let pick = |bit: usize, a: f64, b: f64| if k & bit == 0 { a } else { b };
        point(&Point3::new(
            pick(1, lo.x, hi.x),
            pick(2, lo.y, hi.y),
            pick(4, lo.z, hi.z),
        ))
    };
    // The 12 edges: corner pairs that differ in one coordinate.
    let points = (0..8)
        .flat_map(|a| [1, 2, 4].map(|bit| (a, a | bit)))
        .filter(|(a, b)| a != b)
        .flat_map(|(a, b)| [corner(a), corner(b)])
        .collect();
    let mut e = entity(0.0, frame, "workpiece_estimated", true);
    let blue = color(0.2, 0.5, 1.0, 1.0);
    e.lines
        .push(line(LineType::LineList, points, (2.0, true), blue));
    scene_update(vec![e])
}

/// The whole course on the real workpiece (`/path`): a line strip through points every
/// `spacing` m of it, fixed in `frame`.
pub(crate) fn course_update(
    frame: &str,
    course: &crate::scene::Course,
    spacing: f64,
) -> SceneUpdate {
    let samples = ((course.length / spacing).ceil() as usize).max(1);
    let points = (0..=samples)
        .map(|i| {
            let p = course.length * i as f64 / samples as f64;
            point(&Point3::from(course.path.frame(p).position))
        })
        .collect();
    let mut e = entity(0.0, frame, "course", true);
    let orange = color(1.0, 0.55, 0.1, 1.0);
    e.lines
        .push(line(LineType::LineStrip, points, (2.0, true), orange));
    scene_update(vec![e])
}

/// The covariance of the contact point K (in O) from the pose covariance Σ (translation,
/// rotation, in O): K moves by δt − \[k\]× δθ under a small pose change.
pub fn contact_covariance(covariance: &Matrix6<f64>, k: &Vector3<f64>) -> Matrix3<f64> {
    let mut jac = nalgebra::Matrix3x6::zeros();
    jac.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    jac.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-k.cross_matrix()));
    jac * covariance * jac.transpose()
}

/// The 3σ ellipsoid of a covariance: its axes (full lengths) and orientation.
pub fn ellipsoid(covariance: &Matrix3<f64>) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let eig = SymmetricEigen::new(covariance.symmetric_part());
    let mut axes = eig.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-axes.column(2)));
    }
    let lengths = eig.eigenvalues.map(|l| 6.0 * l.max(0.0).sqrt());
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(axes);
    (lengths, UnitQuaternion::from_rotation_matrix(&rotation))
}

/// The largest eigenvalue's square root of a symmetric 3×3 block (1σ along the worst axis).
pub(crate) fn worst_sigma(block: &Matrix3<f64>) -> f64 {
    SymmetricEigen::new(block.symmetric_part())
        .eigenvalues
        .max()
        .max(0.0)
        .sqrt()
}

/// A line of Foxglove's log panel.
pub(crate) fn log(t: f64, level: Level, message: String) -> Log {
    Log {
        timestamp: Some(stamp(t)),
        level: level as i32,
        message,
        name: "scanservo".into(),
        file: String::new(),
        line: 0,
    }
}

/// How an event reads in Foxglove's log panel.
pub(crate) fn log_entry(event: &Event) -> Log {
    let level = match event.kind {
        EventKind::LockedOn | EventKind::DropoutEnded { .. } => Level::Info,
        _ => Level::Warning,
    };
    log(event.time_s, level, event.kind.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_3_sigma_ellipsoid_has_the_covariance_axes() {
        // Σ = R diag(σ²) Rᵀ with σ = 1, 2, 3 mm about a rotated frame.
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let s = Matrix3::from_diagonal(&Vector3::new(1e-6, 4e-6, 9e-6));
        let cov = r.to_rotation_matrix().matrix() * s * r.to_rotation_matrix().matrix().transpose();
        let (lengths, q) = ellipsoid(&cov);
        let back = q.to_rotation_matrix().matrix()
            * Matrix3::from_diagonal(&lengths.map(|l| (l / 6.0).powi(2)))
            * q.to_rotation_matrix().matrix().transpose();
        assert!((back - cov).norm() < 1e-18, "{back} vs {cov}");
        let mut sorted: Vec<f64> = lengths.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        for (l, sigma) in sorted.iter().zip([1e-3, 2e-3, 3e-3]) {
            assert!((l - 6.0 * sigma).abs() < 1e-15, "{l}");
        }
    }

    #[test]
    fn the_contact_covariance_adds_the_lever_arm_of_the_rotation() {
        // A rotation variance about z alone moves a point at x = 0.1 m along y only.
        let mut cov = Matrix6::zeros();
        cov[(5, 5)] = 1e-4;
        let k = Vector3::new(0.1, 0.0, 0.0);
        let cov_k = contact_covariance(&cov, &k);
        let mut expected = Matrix3::zeros();
        expected[(1, 1)] = 1e-4 * 0.01;
        assert!((cov_k - expected).norm() < 1e-20, "{cov_k}");
        // A rank-one Σ = δ δᵀ moves K by J δ: against the finite motion R(δθ) k + δt − k.
        let delta = nalgebra::Vector6::new(1e-5, -2e-5, 3e-5, 2e-4, -1e-4, 3e-4);
        let iso = Isometry3::new(
            delta.fixed_rows::<3>(0).into(),
            delta.fixed_rows::<3>(3).into(),
        );
        let moved = iso * Point3::from(k) - Point3::from(k);
        let cov_k = contact_covariance(&(delta * delta.transpose()), &k);
        let expected = moved * moved.transpose();
        assert!(
            (cov_k - expected).norm() < 1e-3 * expected.norm(),
            "{cov_k} vs {expected}"
        );
    }
}
