//! Forward kinematics, frame Jacobians and the bias acceleration `J̇ q̇`.

use nalgebra::{Isometry3, IsometryMatrix3, UnitQuaternion, Vector3, Vector6};

use crate::data::Data;
use crate::error::{KinematicsError, Result};
use crate::model::{FrameId, JointType, Model};

/// In which axes (and about which point) a Jacobian or acceleration is expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Reference {
    /// About the point, in the base frame's axes (Pinocchio's `LOCAL_WORLD_ALIGNED`): the
    /// classical geometric Jacobian, `[ṗ; ω] = J q̇` in base coordinates.
    #[default]
    BaseAligned,
    /// About the point, in the frame's own axes (Pinocchio's `LOCAL`).
    Local,
}

/// Checks the sizes of `data` and of a joint vector.
pub(crate) fn check(model: &Model, data: &Data, what: &str, x: &[f64]) -> Result<()> {
    check_data(model, data)?;
    model.check_vector(what, x)
}

/// Checks that `data` was made for `model` (every buffer of a [`Data`] is sized by
/// [`Data::new`] from the joint count, so one length tells).
pub(crate) fn check_data(model: &Model, data: &Data) -> Result<()> {
    if data.tau.len() != model.nq() {
        return Err(KinematicsError::SizeMismatch {
            what: "data (made for another model)".into(),
            got: data.tau.len(),
            expected: model.nq(),
        });
    }
    Ok(())
}

/// Fills `data.iso_parent_body` for configuration `q` (no checks; callers check).
#[inline(always)]
pub(crate) fn joint_transforms(model: &Model, data: &mut Data, q: &[f64]) {
    for ((iso, j), q) in data.iso_parent_body.iter_mut().zip(&model.joints).zip(q) {
        *iso = j.transform(*q);
    }
}

/// `data.iso_base_body` of bodies `0..n` from `data.iso_parent_body`.
#[inline(always)]
pub(crate) fn compose_base_poses(data: &mut Data, n: usize) {
    let (parent, base) = (&data.iso_parent_body[..n], &mut data.iso_base_body[..n]);
    for i in 0..n {
        base[i] = if i == 0 {
            parent[0]
        } else {
            base[i - 1] * parent[i]
        };
    }
}

/// The forward kinematics of one configuration, held in a [`Data`]: what the Jacobian, the
/// bias acceleration J̇ q̇, the mass matrix, the bias forces and the plant's first RK4 stage
/// of that configuration are computed through, so that one FK serves them all. It borrows
/// the `Data` mutably, so nothing can change the poses while it lives.
pub struct Kinematics<'a> {
    model: &'a Model,
    data: &'a mut Data,
}

/// Forward kinematics: fills `data.iso_base_body` (every body) and `data.iso_base_frame`
/// (every frame, the flange among them) for joint positions `q` (length nq, rad or m), and
/// returns the [`Kinematics`] of `q` for the quantities that reuse them. Allocates nothing.
pub fn forward_kinematics<'a>(
    model: &'a Model,
    data: &'a mut Data,
    q: &[f64],
) -> Result<Kinematics<'a>> {
    check(model, data, "q", q)?;
    data.q_fk.copy_from_slice(q);
    data.fit_frames(model);
    joint_transforms(model, data, q);
    compose_base_poses(data, model.nq());
    let identity = IsometryMatrix3::identity();
    for (k, f) in model.frames.iter().enumerate() {
        data.iso_base_frame[k] = match f.body {
            // The link frames sit at their body's origin: a copy, not a product.
            Some(b) if f.placement == identity => data.iso_base_body[b],
            Some(b) => data.iso_base_body[b] * f.placement,
            None => f.placement,
        };
    }
    Ok(Kinematics { model, data })
}

impl<'a> Kinematics<'a> {
    /// The model.
    pub fn model(&self) -> &'a Model {
        self.model
    }

    /// The data: the poses of this configuration and what the methods computed last.
    pub fn data(&self) -> &Data {
        self.data
    }

    /// The configuration.
    pub fn q(&self) -> &[f64] {
        &self.data.q_fk
    }

    /// Pose of `frame` in the base.
    pub fn frame_pose(&self, frame: FrameId) -> Result<Isometry3<f64>> {
        frame_pose(self.model, self.data, frame)
    }

    /// [`point_jacobian`] of this configuration, into `data().jacobian`.
    pub fn point_jacobian(
        &mut self,
        frame: FrameId,
        offset: &Vector3<f64>,
        reference: Reference,
    ) -> Result<()> {
        point_jacobian_at_fk(self.model, self.data, frame, offset, reference)
    }

    /// [`point_bias_acceleration`] of this configuration at joint velocities `v`.
    pub fn point_bias_acceleration(
        &mut self,
        v: &[f64],
        frame: FrameId,
        offset: &Vector3<f64>,
    ) -> Result<Vector6<f64>> {
        point_bias_acceleration_at_fk(self.model, self.data, v, frame, offset)
    }

    pub(crate) fn parts(&mut self) -> (&'a Model, &mut Data) {
        (self.model, self.data)
    }

    pub(crate) fn into_parts(self) -> (&'a Model, &'a mut Data) {
        (self.model, self.data)
    }
}

/// Converts an internal rotation-matrix pose to the quaternion pose used at interfaces.
pub fn to_isometry(iso: &IsometryMatrix3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        iso.translation,
        UnitQuaternion::from_rotation_matrix(&iso.rotation),
    )
}

/// Pose of `frame` in the base after [`forward_kinematics`].
pub fn frame_pose(model: &Model, data: &Data, frame: FrameId) -> Result<Isometry3<f64>> {
    if frame >= model.frames.len() || frame >= data.iso_base_frame.len() {
        return Err(KinematicsError::UnknownFrame(format!("#{frame}")));
    }
    Ok(to_isometry(&data.iso_base_frame[frame]))
}

/// Runs [`forward_kinematics`] and returns the tip (flange) pose in the base.
pub fn tip_pose(model: &Model, data: &mut Data, q: &[f64]) -> Result<Isometry3<f64>> {
    forward_kinematics(model, data, q)?;
    frame_pose(model, data, model.tip)
}

fn frame_check(model: &Model, frame: FrameId) -> Result<()> {
    if frame >= model.frames.len() {
        return Err(KinematicsError::UnknownFrame(format!("#{frame}")));
    }
    Ok(())
}

/// Geometric Jacobian of a point fixed to `frame` (at `offset`, in the frame's coordinates,
/// m) for configuration `q`, into `data.jacobian` (6 x nq, rows `[linear; angular]`).
/// Runs [`forward_kinematics`] first, so the poses in `data` are current afterwards.
/// Joints that do not move the frame have zero columns. Allocates nothing.
pub fn point_jacobian(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    frame: FrameId,
    offset: &Vector3<f64>,
    reference: Reference,
) -> Result<()> {
    frame_check(model, frame)?;
    forward_kinematics(model, data, q)?;
    point_jacobian_at_fk(model, data, frame, offset, reference)
}

/// [`point_jacobian`] from the poses in `data` (only through [`Kinematics`]).
fn point_jacobian_at_fk(
    model: &Model,
    data: &mut Data,
    frame: FrameId,
    offset: &Vector3<f64>,
    reference: Reference,
) -> Result<()> {
    frame_check(model, frame)?;
    let iso_b_f = data.iso_base_frame[frame];
    let point = iso_b_f * nalgebra::Point3::from(*offset);
    let last = model.frames[frame].body;
    data.jacobian.fill(0.0);
    if let Some(last) = last {
        for i in 0..=last {
            let iso = &data.iso_base_body[i];
            let axis = iso.rotation * model.joints[i].axis;
            let (lin, ang) = match model.joints[i].kind {
                JointType::Revolute => (axis.cross(&(point.coords - iso.translation.vector)), axis),
                JointType::Prismatic => (axis, Vector3::zeros()),
            };
            let (lin, ang) = match reference {
                Reference::BaseAligned => (lin, ang),
                Reference::Local => (
                    iso_b_f.rotation.inverse_transform_vector(&lin),
                    iso_b_f.rotation.inverse_transform_vector(&ang),
                ),
            };
            data.jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            data.jacobian.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
    }
    Ok(())
}

/// Geometric Jacobian of `frame`'s origin; see [`point_jacobian`].
pub fn frame_jacobian(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    frame: FrameId,
    reference: Reference,
) -> Result<()> {
    point_jacobian(model, data, q, frame, &Vector3::zeros(), reference)
}

/// Bias acceleration `J̇ q̇` of a point fixed to `frame` (at `offset` in frame coordinates):
/// the classical linear and the angular acceleration `[p̈; ω̇]` at `q̈ = 0`, in base axes
/// (m/s², rad/s²). Allocates nothing; overwrites the recursion scratch in `data`.
pub fn point_bias_acceleration(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
    frame: FrameId,
    offset: &Vector3<f64>,
) -> Result<Vector6<f64>> {
    forward_kinematics(model, data, q)?;
    point_bias_acceleration_at_fk(model, data, v, frame, offset)
}

/// [`point_bias_acceleration`] from the poses in `data` (only through [`Kinematics`]).
fn point_bias_acceleration_at_fk(
    model: &Model,
    data: &mut Data,
    v: &[f64],
    frame: FrameId,
    offset: &Vector3<f64>,
) -> Result<Vector6<f64>> {
    frame_check(model, frame)?;
    check(model, data, "v", v)?;
    let Some(last) = model.frames[frame].body else {
        return Ok(Vector6::zeros());
    };
    crate::forward_pass::forward_pass(model, data, Some(v), None, false, last + 1);
    // Point in body coordinates, then a = a_o + ω̇ × r + ω × (ω × r).
    let f = &model.frames[frame];
    let r = f.placement * nalgebra::Point3::from(*offset);
    let (w, wd, a) = (data.omega[last], data.omega_dot[last], data.acc[last]);
    let lin = a + wd.cross(&r.coords) + w.cross(&w.cross(&r.coords));
    let rot = &data.iso_base_body[last].rotation;
    let mut out = Vector6::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&(rot * lin));
    out.fixed_rows_mut::<3>(3).copy_from(&(rot * wd));
    Ok(out)
}

/// Spatial velocity `[ṗ; ω]` of a point fixed to `frame`, in base axes: `J q̇`.
pub fn point_velocity(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
    frame: FrameId,
    offset: &Vector3<f64>,
) -> Result<Vector6<f64>> {
    check(model, data, "v", v)?;
    point_jacobian(model, data, q, frame, offset, Reference::BaseAligned)?;
    let mut out = Vector6::zeros();
    for (i, vi) in v.iter().enumerate() {
        out += data.jacobian.column(i) * *vi;
    }
    Ok(out)
}
