//! From a cell's raw readings to an estimator ([`CellFeed`]): a profile as points in the
//! sensor frame with the joint readings of its capture, a controller period as the joint
//! readings then. What `scanservo replay` and the Python estimators drive an estimator
//! with; the simulated loop builds its measurements itself (it knows more: the sensor's
//! beams, the torques the controller expects).

use nalgebra::{Isometry3, Point3};
use scanservo_kinematics::{Data, Kinematics, forward_kinematics};
use scanservo_scanner::{BeamStatus, Profile};

use crate::cell::Cell;
use crate::error::{EstimationError, Result};
use crate::estimator::Estimator;
use crate::measurement::{Estimate, IcpRecord, JointTorques, ProfileMeasurement};

/// The joint readings of one instant: positions (rad, m) and torques (N m, N), in the
/// nominal model's joint order.
#[derive(Debug, Clone, Copy)]
pub struct JointReadings<'a> {
    /// Time of the readings (s).
    pub time: f64,
    /// Joint positions, one per joint of the model.
    pub q: &'a [f64],
    /// Joint torques, one per joint of the model (zeros where the cell has none).
    pub torques: &'a [f64],
}

/// What a period's tick gave: the estimate and the estimated workpiece pose.
#[derive(Debug, Clone, Copy)]
pub struct FedEstimate {
    /// The estimator's output (the correction `H̄_icp` of the nominal object pose).
    pub estimate: Estimate,
    /// Pose of the nominal object frame O in W, from the nominal kinematics of the
    /// readings.
    pub iso_w_o_nominal: Isometry3<f64>,
    /// Pose of the estimated (real) object frame in W: the nominal one with the correction
    /// undone, `iso_w_o_nominal · H̄_icp⁻¹` (3.6).
    pub iso_w_o: Isometry3<f64>,
}

/// Turns a cell's readings into an estimator's measurements and ticks: the nominal
/// kinematics of each reading, the pose of S in the nominal O, the profile's buffer. Sized
/// once; no allocation per profile once the buffer has the profile's size.
pub struct CellFeed {
    cell: Cell,
    iso_w_b: Isometry3<f64>,
    iso_w_s: Isometry3<f64>,
    data: Data,
    profile: Profile,
}

impl CellFeed {
    /// The feed of `cell` with the robot base at `iso_w_b` and the sensor at `iso_w_s` (both
    /// in the world frame W).
    pub fn new(cell: Cell, iso_w_b: Isometry3<f64>, iso_w_s: Isometry3<f64>) -> Self {
        let n = cell.profile_points;
        Self {
            data: Data::new(&cell.nominal),
            cell,
            iso_w_b,
            iso_w_s,
            profile: Profile {
                status: Vec::with_capacity(n),
                t: Vec::with_capacity(n),
                distance: Vec::with_capacity(n),
                points: Vec::with_capacity(n),
            },
        }
    }

    /// The cell this feed serves.
    pub fn cell(&self) -> &Cell {
        &self.cell
    }

    /// Gives `estimator` the profile `points` (in S; a point with a coordinate that is not
    /// finite is a beam without a point) captured at `joints.time` with the joint readings
    /// `joints`; `frame` is the scanner's frame counter (a gap in it is a dropout).
    pub fn measure<E: Estimator + ?Sized>(
        &mut self,
        estimator: &mut E,
        frame: u64,
        joints: JointReadings<'_>,
        points: impl IntoIterator<Item = [f64; 3]>,
    ) -> Result<IcpRecord> {
        self.measurement(frame, 0, joints, points, |m| estimator.measure(m))?
    }

    /// The measurement of the profile `points` as [`Self::measure`] makes it (`skipped`:
    /// profiles the sensor delivered since the last one that a busy registrar did not
    /// take), handed to `register`: for a caller that schedules the registrations itself
    /// (a [`crate::Split`] estimator's registrar).
    pub fn measurement<R>(
        &mut self,
        frame: u64,
        skipped: u64,
        joints: JointReadings<'_>,
        points: impl IntoIterator<Item = [f64; 3]>,
        register: impl FnOnce(&ProfileMeasurement<'_>) -> R,
    ) -> Result<R> {
        fill_profile(&mut self.profile, points);
        let t = joints.time;
        let fk = kinematics(&self.cell, &mut self.data, joints)?;
        let iso_w_o = nominal_object(&self.cell, self.iso_w_b, &fk, t)?;
        let m = ProfileMeasurement {
            time: t,
            frame,
            skipped,
            profile: &self.profile,
            iso_o_s: iso_w_o.inverse() * self.iso_w_s,
            nominal: &fk,
            joint_torques: joints.torques,
        };
        Ok(register(&m))
    }

    /// One controller period of `estimator` at `joints.time` with the readings `joints`.
    pub fn tick<E: Estimator + ?Sized>(
        &mut self,
        estimator: &mut E,
        joints: JointReadings<'_>,
    ) -> Result<FedEstimate> {
        self.period(joints, |time, fk, torques| {
            estimator.tick(time, fk, torques)
        })
    }

    /// One controller period at `joints.time` as [`Self::tick`] has it, the estimate from
    /// `output` (time, the nominal kinematics of the readings, the torques): for a caller
    /// that applies a split estimator's updates itself.
    pub fn period(
        &mut self,
        joints: JointReadings<'_>,
        output: impl FnOnce(f64, &Kinematics<'_>, JointTorques<'_>) -> Estimate,
    ) -> Result<FedEstimate> {
        let fk = kinematics(&self.cell, &mut self.data, joints)?;
        let iso_w_o_nominal = nominal_object(&self.cell, self.iso_w_b, &fk, joints.time)?;
        let torques = JointTorques {
            measured: joints.torques,
            expected: None,
        };
        let estimate = output(joints.time, &fk, torques);
        Ok(FedEstimate {
            estimate,
            iso_w_o_nominal,
            iso_w_o: iso_w_o_nominal * estimate.correction.pose.inverse(),
        })
    }
}

/// The nominal kinematics of `joints`, their lengths checked against the model.
fn kinematics<'d>(
    cell: &'d Cell,
    data: &'d mut Data,
    joints: JointReadings<'_>,
) -> Result<Kinematics<'d>> {
    let nq = cell.nominal.nq();
    for (name, len) in [
        ("positions", joints.q.len()),
        ("torques", joints.torques.len()),
    ] {
        if len != nq {
            return Err(EstimationError::Config(format!(
                "joint readings at t = {} s: {len} {name} for the {nq} joints of the model",
                joints.time
            )));
        }
    }
    forward_kinematics(&cell.nominal, data, joints.q).map_err(|source| {
        EstimationError::Kinematics {
            time: joints.time,
            source,
        }
    })
}

/// The nominal object frame O in W of the nominal kinematics `fk` (base · flange · O).
fn nominal_object(
    cell: &Cell,
    iso_w_b: Isometry3<f64>,
    fk: &Kinematics<'_>,
    time: f64,
) -> Result<Isometry3<f64>> {
    let iso_b_e = fk
        .frame_pose(cell.flange)
        .map_err(|source| EstimationError::Kinematics { time, source })?;
    Ok(iso_w_b * iso_b_e * cell.iso_e_o)
}

/// `profile` from `points` (in S), one beam each: a finite point is valid, any other a
/// beam without a hit.
fn fill_profile(profile: &mut Profile, points: impl IntoIterator<Item = [f64; 3]>) {
    profile.status.clear();
    profile.t.clear();
    profile.distance.clear();
    profile.points.clear();
    for p in points {
        let p = Point3::from(p);
        if p.iter().all(|c| c.is_finite()) {
            let d = p.coords.norm();
            profile.status.push(BeamStatus::Valid);
            profile.t.push(d);
            profile.distance.push(d);
            profile.points.push(Some(p));
        } else {
            profile.status.push(BeamStatus::NoHit);
            profile.t.push(f64::INFINITY);
            profile.distance.push(f64::NAN);
            profile.points.push(None);
        }
    }
}
