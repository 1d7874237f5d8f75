//! What a run records: [`Recorder`] is told about the scene once, every registration and
//! every `loop.record_every`-th period; [`Recording`] keeps the series in memory (what
//! `recording.json`, the plot and Python get), [`FoxgloveRecorder`](crate::FoxgloveRecorder) writes them to MCAP and to a live view.

use nalgebra::{Isometry3, Matrix6};
use scanservo_scanner::Profile;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::faults::Event;
use crate::metrics::{Errors, Frames};
use crate::scene::Scene;
use scanservo_estimation::IcpRecord;

/// One recorded instant.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// Simulated time (s).
    pub time: f64,
    /// Whether the run estimates the pose (else `errors.estimation` means nothing).
    pub estimating: bool,
    /// The errors of §5.1.3.
    pub errors: Errors,
    /// Speed of the real contact point since the last sample (mm/s).
    pub path_speed_mm_s: f64,
    /// The trajectory's path speed ṗ (mm/s).
    pub desired_speed_mm_s: f64,
    /// Joint torques (N·m) applied.
    pub tau: &'a [f64],
    /// Joint positions (rad).
    pub q: &'a [f64],
    /// Pose of the real flange E in the base B.
    pub iso_b_e_real: Isometry3<f64>,
    /// Pose of the real object in E (the holder's, moved by any slip).
    pub iso_e_o_real: Isometry3<f64>,
    /// Pose of the nominal object O in W.
    pub iso_w_o_nominal: Isometry3<f64>,
    /// The estimate H̄_icp.
    pub correction: Isometry3<f64>,
    /// Its covariance (translation m², rotation rad², in O), where the estimator has one.
    pub covariance: Option<Matrix6<f64>>,
    /// The desired contact frame K in O.
    pub iso_o_k: Isometry3<f64>,
    /// The real bodies' poses in B.
    pub bodies_b: &'a [Isometry3<f64>],
    /// The frames the errors compare (K, K̃, K̂ and T in W).
    pub frames: Frames,
}

/// The joints' readings of one controller period (what a cell's `/joint_states` carries).
#[derive(Debug, Clone, Copy)]
pub struct JointReading<'a> {
    /// Simulated time (s).
    pub time: f64,
    /// Joint positions as read (rad).
    pub q: &'a [f64],
    /// Joint velocities as read (rad/s).
    pub v: &'a [f64],
    /// Joint torque readings (N·m): the torque sensors' on an elastic arm, else the
    /// torques commanded over the last period.
    pub effort: &'a [f64],
}

/// Something that records a run.
pub trait Recorder {
    /// Before the first period.
    fn begin(&mut self, scene: &Scene) -> Result<()>;
    /// A profile (in S) and its registration.
    fn profile(&mut self, profile: &Profile, record: &IcpRecord) -> Result<()>;
    /// Every `loop.record_every`-th period.
    fn sample(&mut self, sample: &Sample<'_>) -> Result<()>;
    /// After the last period, also when the run failed.
    fn finish(&mut self) -> Result<()>;
    /// Something happened: a fault, or a change of the estimator's state.
    fn event(&mut self, _event: &Event) -> Result<()> {
        Ok(())
    }
    /// Every controller period: the joints' readings.
    fn joints(&mut self, _reading: &JointReading<'_>) -> Result<()> {
        Ok(())
    }
    /// A profile (in S) captured at `time` that the registrar did not take (still busy with
    /// an earlier one, `[loop] icp_one_at_a_time`): what the scanner delivered all the same.
    fn unregistered(&mut self, _profile: &Profile, _time: f64) -> Result<()> {
        Ok(())
    }
}

/// Several recorders as one, each told everything in turn.
pub struct Recorders<'a>(pub Vec<&'a mut dyn Recorder>);

impl Recorder for Recorders<'_> {
    fn begin(&mut self, scene: &Scene) -> Result<()> {
        self.0.iter_mut().try_for_each(|r| r.begin(scene))
    }
    fn profile(&mut self, profile: &Profile, record: &IcpRecord) -> Result<()> {
        self.0
            .iter_mut()
            .try_for_each(|r| r.profile(profile, record))
    }
    fn sample(&mut self, sample: &Sample<'_>) -> Result<()> {
        self.0.iter_mut().try_for_each(|r| r.sample(sample))
    }
    /// Every recorder finishes, also after one failed (the first error is returned).
    fn finish(&mut self) -> Result<()> {
        let mut first = Ok(());
        for r in &mut self.0 {
            let done = r.finish();
            if first.is_ok() {
                first = done;
            }
        }
        first
    }
    fn event(&mut self, event: &Event) -> Result<()> {
        self.0.iter_mut().try_for_each(|r| r.event(event))
    }
    fn unregistered(&mut self, profile: &Profile, time: f64) -> Result<()> {
        self.0
            .iter_mut()
            .try_for_each(|r| r.unregistered(profile, time))
    }
    fn joints(&mut self, reading: &JointReading<'_>) -> Result<()> {
        self.0.iter_mut().try_for_each(|r| r.joints(reading))
    }
}

/// The series recorded every `record_every` steps (the in-memory recorder).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Recording {
    /// Time (s).
    pub time_s: Vec<f64>,
    /// Model error K̃ vs K (mm).
    pub model_error_mm: Vec<f64>,
    /// Model error (deg).
    pub model_error_deg: Vec<f64>,
    /// Pose-estimation error K̃ vs K̂ (mm; NaN without estimation).
    pub pose_estimation_error_mm: Vec<f64>,
    /// Pose-estimation error (deg).
    pub pose_estimation_error_deg: Vec<f64>,
    /// Control error K̂ vs T (mm).
    pub control_error_mm: Vec<f64>,
    /// Control error (deg).
    pub control_error_deg: Vec<f64>,
    /// Total error K̃ vs T (mm).
    pub total_error_mm: Vec<f64>,
    /// Total error (deg).
    pub total_error_deg: Vec<f64>,
    /// Speed of the real contact point along the workpiece (mm/s).
    pub path_speed_mm_s: Vec<f64>,
    /// Desired path speed (mm/s).
    pub desired_speed_mm_s: Vec<f64>,
    /// The desired contact point K on the workpiece, in O (mm).
    #[serde(default)]
    pub contact_o_mm: Vec<[f64; 3]>,
    /// The real contact frame K̃ in W: x, y, z (m), qx, qy, qz, qw.
    #[serde(default)]
    pub contact_real_w: Vec<[f64; 7]>,
    /// The estimated contact frame K̂ in W (K without estimation), as `contact_real_w`.
    #[serde(default)]
    pub contact_estimated_w: Vec<[f64; 7]>,
    /// The desired contact frame K on the nominal object in W, as `contact_real_w`.
    #[serde(default)]
    pub contact_nominal_w: Vec<[f64; 7]>,
    /// The total error as a 6-vector: K̃ in the tool frame T, its translation (mm) and
    /// rotation vector (deg), both in T's axes; their norms are `total_error_mm` and
    /// `total_error_deg`.
    #[serde(default)]
    pub total_error_6d: Vec<[f64; 6]>,
    /// The pose-estimation error as a 6-vector: K̃ in K̂, as `total_error_6d` (NaN
    /// without estimation).
    #[serde(default)]
    pub pose_estimation_error_6d: Vec<[f64; 6]>,
    /// Joints of the arm: the row length of `torques` and `q`.
    pub joints: usize,
    /// Joint torques (N·m), `joints` per sample, sample after sample.
    pub torques: Vec<f64>,
    /// Joint positions (rad, or m for prismatic joints), `joints` per sample.
    pub q: Vec<f64>,
    /// Per ICP run.
    pub icp: Vec<IcpRecord>,
}

impl Recording {
    /// Reserves room for `samples` samples and `scans` ICP records.
    pub fn reserve(&mut self, samples: usize, scans: usize) {
        for v in [
            &mut self.time_s,
            &mut self.model_error_mm,
            &mut self.model_error_deg,
            &mut self.pose_estimation_error_mm,
            &mut self.pose_estimation_error_deg,
            &mut self.control_error_mm,
            &mut self.control_error_deg,
            &mut self.total_error_mm,
            &mut self.total_error_deg,
            &mut self.path_speed_mm_s,
            &mut self.desired_speed_mm_s,
        ] {
            v.reserve(samples);
        }
        self.contact_o_mm.reserve(samples);
        for v in [
            &mut self.contact_real_w,
            &mut self.contact_estimated_w,
            &mut self.contact_nominal_w,
        ] {
            v.reserve(samples);
        }
        self.total_error_6d.reserve(samples);
        self.pose_estimation_error_6d.reserve(samples);
        self.torques.reserve(samples * self.joints);
        self.q.reserve(samples * self.joints);
        self.icp.reserve(scans);
    }
}

/// A pose as x, y, z (m), qx, qy, qz, qw.
fn pose7(iso: &Isometry3<f64>) -> [f64; 7] {
    let (t, q) = (iso.translation.vector, iso.rotation);
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// A relative pose as its translation (mm) and rotation vector (deg).
fn error6(d: &Isometry3<f64>) -> [f64; 6] {
    let (t, r) = (
        d.translation.vector * 1e3,
        d.rotation.scaled_axis().map(f64::to_degrees),
    );
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

impl Recorder for Recording {
    fn begin(&mut self, scene: &Scene) -> Result<()> {
        let s = &scene.scenario();
        self.joints = scene.nominal().nq();
        self.reserve(
            scene.controller_steps() / s.run.record_every + 1,
            scene.scans() + 1,
        );
        Ok(())
    }

    fn profile(&mut self, _profile: &Profile, record: &IcpRecord) -> Result<()> {
        self.icp.push(*record);
        Ok(())
    }

    fn sample(&mut self, s: &Sample<'_>) -> Result<()> {
        let e = &s.errors;
        let estimation = if s.estimating {
            e.estimation
        } else {
            (f64::NAN, f64::NAN)
        };
        self.time_s.push(s.time);
        self.model_error_mm.push(e.model.0);
        self.model_error_deg.push(e.model.1);
        self.pose_estimation_error_mm.push(estimation.0);
        self.pose_estimation_error_deg.push(estimation.1);
        self.control_error_mm.push(e.control.0);
        self.control_error_deg.push(e.control.1);
        self.total_error_mm.push(e.total.0);
        self.total_error_deg.push(e.total.1);
        self.path_speed_mm_s.push(s.path_speed_mm_s);
        self.desired_speed_mm_s.push(s.desired_speed_mm_s);
        self.contact_o_mm
            .push((s.iso_o_k.translation.vector * 1e3).into());
        let f = &s.frames;
        let estimated = if s.estimating {
            f.contact_estimated
        } else {
            f.contact_nominal
        };
        self.contact_real_w.push(pose7(&f.contact_real));
        self.contact_estimated_w.push(pose7(&estimated));
        self.contact_nominal_w.push(pose7(&f.contact_nominal));
        self.total_error_6d
            .push(error6(&(f.tool.inverse() * f.contact_real)));
        self.pose_estimation_error_6d.push(if s.estimating {
            error6(&(f.contact_estimated.inverse() * f.contact_real))
        } else {
            [f64::NAN; 6]
        });
        if s.tau.len() != self.joints || s.q.len() != self.joints {
            return Err(SimError::Setup(format!(
                "the recording holds {} joints, the sample {}",
                self.joints,
                s.q.len()
            )));
        }
        self.torques.extend_from_slice(s.tau);
        self.q.extend_from_slice(s.q);
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}
