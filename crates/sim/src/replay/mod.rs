//! An estimator on recorded data ([`replay`]): a ROS 2 bag's profiles and joint states,
//! the cell's geometry from a scenario ([`CellModel`]), nothing simulated. Each profile is
//! paired with the joint readings interpolated to its stamp and registered on the
//! scenario's `[loop]` schedule (its result in effect after the latency, a busy
//! registrar's profiles skipped), and the estimate taken at the next joint reading; where
//! the bag carries the ground truth (a simulated run's `/sim/ground_truth/workpiece`), the
//! estimate's error at each of its stamps. The profiles are read one at a time.

use std::path::Path;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use scanservo_estimation::{
    CalibratingEstimator, Calibration, CellFeed, FilteringEstimator, JointReadings, Split,
};
use scanservo_ros2::msg::{JointState, PointCloud2, PoseStamped, TFMessage};
use scanservo_ros2::{BagReader, cloud_points};
use serde::Serialize;

use crate::error::{Result, SimError};
use crate::scenario::EstimatorKind;
use crate::scene::CellModel;
use crate::scheduler::Scheduled;

mod frames;

pub use frames::FrameCheck;
use frames::StaticFrames;

/// The topic of the static transforms (rosbag2 records tf2's under this name).
const TF_STATIC: &str = "/tf_static";

/// The topics a replay reads (the drivers' defaults, docs/ros2.md).
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayTopics {
    /// The profiles (`sensor_msgs/msg/PointCloud2`, points in the sensor frame).
    pub profiles: String,
    /// The joint readings (`sensor_msgs/msg/JointState`, by the URDF's joint names).
    pub joints: String,
    /// The ground truth of a simulated run (`geometry_msgs/msg/PoseStamped`), if present.
    pub truth: String,
    /// The frame the profiles must be in (their `header.frame_id`), the sensor frame S of
    /// the cell's `poses.sensor`; empty: any.
    pub sensor_frame: String,
    /// Compare with the ground truth from this time on (s; None: from the scenario's
    /// `trajectory.t_init`, as summary.json does).
    pub compare_from: Option<f64>,
}

impl Default for ReplayTopics {
    fn default() -> Self {
        Self {
            profiles: "/scancontrol_pointcloud".into(),
            joints: "/joint_states".into(),
            truth: "/sim/ground_truth/workpiece".into(),
            sensor_frame: "scancontrol".into(),
            compare_from: None,
        }
    }
}

/// What a replay did (`replay.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct ReplaySummary {
    /// Profiles in the bag.
    pub profiles_read: usize,
    /// Registered and used by the estimator.
    pub registered: usize,
    /// Registered but not used (gates, acquisition attempts that did not lock).
    pub rejected: usize,
    /// Not registered: outside the joint states' time span.
    pub outside_joint_states: usize,
    /// Not registered: no valid point.
    pub empty: usize,
    /// Not registered: stamped no later than the profile before.
    pub out_of_order: usize,
    /// Not registered: the registrar was still busy with an earlier profile (`[loop]
    /// icp_one_at_a_time`, its compute time modelled or measured).
    pub busy: usize,
    /// Points dropped for a coordinate that is not finite.
    pub points_dropped: usize,
    /// Gaps between consecutive profiles longer than 1.5 median periods.
    pub dropouts: usize,
    /// First lock-on (s), where the estimator locks.
    pub locked_at_s: Option<f64>,
    /// The estimator's events, with their times (s).
    pub events: Vec<(f64, String)>,
    /// Against the bag's ground truth from `compare_from` (or `trajectory.t_init`) on, where
    /// it has one: the largest error of the estimated workpiece pose (mm, deg).
    pub max_error_mm: Option<f64>,
    /// As `max_error_mm` (deg).
    pub max_error_deg: Option<f64>,
    /// Ground-truth stamps compared.
    pub truth_compared: usize,
    /// The config's fixed frames (base, sensor, workpiece mounting) found in the bag's
    /// `/tf_static`, each with its offset from the config's pose.
    pub frames: Vec<FrameCheck>,
}

/// A replay's result: its summary, the estimated workpiece pose in W after each profile,
/// and what a calibrating estimator learnt.
#[derive(Debug, Clone)]
pub struct ReplayResult {
    /// What the replay did.
    pub summary: ReplaySummary,
    /// (stamp s, estimated pose of the workpiece in W).
    pub estimates: Vec<(f64, Isometry3<f64>)>,
    /// A calibrating estimator's calibration (`calibration.json`).
    pub calibration: Option<Calibration>,
}

/// Runs the estimator of `cell.scenario` (`[estimator] kind`) on the bag at `bag`.
/// `progress` is told the fraction done now and then (about every percent of the joint
/// states); when it returns false the replay stops ([`SimError::Interrupted`]).
pub fn replay(
    cell: &CellModel,
    bag: &Path,
    topics: &ReplayTopics,
    progress: &mut dyn FnMut(f64) -> bool,
) -> Result<ReplayResult> {
    let reader = BagReader::open(bag)?;
    let recorded = Recorded::read(&reader, topics, cell)?;
    let Recorded {
        joints,
        truth,
        frames,
    } = &recorded;
    let profiles = Profiles {
        reader: &reader,
        topics,
    };
    let s = &cell.scenario;
    let mut result = match s.estimator.kind {
        EstimatorKind::Thesis => {
            let mut e =
                FilteringEstimator::new(cell.target.clone(), s.icp, s.filter, s.scanner.beams);
            e.set_cost_model(s.estimator.cost);
            run(cell, &mut e, &profiles, joints, progress)?
        }
        EstimatorKind::Calibrating => {
            let mut e = CalibratingEstimator::new(
                &cell.cell(),
                s.icp,
                s.estimator.calibration,
                cell.calibration.as_ref(),
            )?;
            e.set_budget(s.estimator.budget(&s.run))?;
            let mut r = run(cell, &mut e, &profiles, joints, progress)?;
            r.summary.locked_at_s = e.locked_at();
            r.calibration = Some(e.calibration());
            r
        }
    };
    let from = topics.compare_from.unwrap_or(s.trajectory.t_init);
    compare_truth(&mut result, truth, from);
    result.summary.frames = frames.check(cell, &topics.sensor_frame);
    Ok(result)
}

/// What a replay keeps of a bag besides its profiles, read in a first pass: the joint
/// states, the ground truth and the static frames (a few hundred bytes a message; the
/// profiles, kilobytes each, are read one at a time in the second).
struct Recorded {
    joints: JointTrack,
    truth: Vec<(u64, PoseStamped)>,
    frames: StaticFrames,
}

impl Recorded {
    fn read(reader: &BagReader, topics: &ReplayTopics, cell: &CellModel) -> Result<Self> {
        let mut joints = JointTrack::new(cell);
        let mut truth = Vec::new();
        let (mut frames, mut tf) = (StaticFrames::default(), 0);
        let mut profiles = 0;
        reader.for_each(|m| {
            if m.topic == topics.joints {
                let k = joints.times.len();
                let state = m.decode::<JointState>(k)?;
                joints
                    .push(k, &state)
                    .map_err(|what| scanservo_ros2::Ros2Error::Topic {
                        topic: topics.joints.clone(),
                        what,
                    })
            } else if m.topic == topics.truth {
                truth.push((m.log_time, m.decode::<PoseStamped>(truth.len())?));
                Ok(())
            } else if m.topic == TF_STATIC {
                frames.add(&m.decode::<TFMessage>(tf)?);
                tf += 1;
                Ok(())
            } else {
                profiles += usize::from(m.topic == topics.profiles);
                Ok(())
            }
        })?;
        for (topic, count) in [
            (&topics.profiles, profiles),
            (&topics.joints, joints.times.len()),
        ] {
            if count == 0 {
                return Err(SimError::Bag(format!("topic `{topic}`: not in the bag")));
            }
        }
        Ok(Self {
            joints,
            truth,
            frames,
        })
    }
}

/// The profiles of a bag, read one at a time.
struct Profiles<'r> {
    reader: &'r BagReader,
    topics: &'r ReplayTopics,
}

impl Profiles<'_> {
    /// Calls `f` with each profile (its index on the topic) in the bag's order; a profile
    /// in another frame than `topics.sensor_frame` (where it names one) is an error: it
    /// would be registered as if it were in S.
    fn each(&self, mut f: impl FnMut(usize, &PointCloud2) -> Result<()>) -> Result<()> {
        let topics = self.topics;
        let mut k = 0;
        self.reader.for_each(|m| {
            if m.topic != topics.profiles {
                return Ok(());
            }
            let cloud = m.decode::<PointCloud2>(k)?;
            let frame = &cloud.header.frame_id;
            if !topics.sensor_frame.is_empty() && *frame != topics.sensor_frame {
                return Err(SimError::Bag(format!(
                    "profile {k} on `{}` is in frame `{frame}`, not the cell's sensor frame \
                     `{}` (the sensor frame to expect is configurable; empty accepts any)",
                    topics.profiles, topics.sensor_frame
                )));
            }
            f(k, &cloud)?;
            k += 1;
            Ok(())
        })
    }
}

/// The joint readings by time, in the model's joint order.
struct JointTrack {
    names: Vec<String>,
    times: Vec<f64>,
    q: Vec<Vec<f64>>,
    /// The velocities, where a message has one finite per joint.
    velocity: Vec<Option<Vec<f64>>>,
    effort: Vec<Vec<f64>>,
}

impl JointTrack {
    /// No readings yet, for the joints of `cell`'s model.
    fn new(cell: &CellModel) -> Self {
        Self {
            names: cell
                .nominal
                .joints()
                .iter()
                .map(|j| j.name.clone())
                .collect(),
            times: Vec::new(),
            q: Vec::new(),
            velocity: Vec::new(),
            effort: Vec::new(),
        }
    }

    /// Adds the joint state `m`, the `k`-th: the model's joints by name; an error names
    /// what does not fit (a joint missing, too few positions, a stamp not after the last).
    fn push(&mut self, k: usize, m: &JointState) -> std::result::Result<(), String> {
        let fail = |what: String| format!("joint state {k}: {what}");
        let order: Option<Vec<usize>> = self
            .names
            .iter()
            .map(|n| m.name.iter().position(|x| x == n))
            .collect();
        let order = order.ok_or_else(|| {
            fail(format!(
                "the URDF's joints {:?} are not all among {:?}",
                self.names, m.name
            ))
        })?;
        if order.iter().any(|&i| i >= m.position.len()) {
            return Err(fail(format!(
                "{} positions for {} names",
                m.position.len(),
                m.name.len()
            )));
        }
        let t = m.header.stamp.seconds();
        if self.times.last().is_some_and(|&last| t <= last) {
            return Err(fail(format!("stamp {t} s is not after the one before")));
        }
        self.times.push(t);
        self.q.push(order.iter().map(|&i| m.position[i]).collect());
        let velocity: Option<Vec<f64>> =
            order.iter().map(|&i| m.velocity.get(i).copied()).collect();
        self.velocity
            .push(velocity.filter(|v| v.iter().all(|x| x.is_finite())));
        self.effort.push(
            order
                .iter()
                .map(|&i| m.effort.get(i).copied().unwrap_or(0.0))
                .collect(),
        );
        Ok(())
    }

    /// The readings at `t` between the two around it (None outside their span): the
    /// positions by cubic Hermite interpolation where both have velocities (an arm's
    /// vibration between readings a few milliseconds apart is no straight line), linearly
    /// otherwise; the torques linearly. At a reading's own stamp, that reading exactly.
    fn at(&self, t: f64, q: &mut [f64], effort: &mut [f64]) -> Option<()> {
        let i = self.times.partition_point(|&s| s <= t);
        if i == 0 || (i == self.times.len() && self.times.last() != Some(&t)) {
            return None;
        }
        let (a, b) = if i == self.times.len() {
            (i - 1, i - 1)
        } else {
            (i - 1, i)
        };
        let w = if a == b {
            0.0
        } else {
            (t - self.times[a]) / (self.times[b] - self.times[a])
        };
        match (&self.velocity[a], &self.velocity[b]) {
            (Some(va), Some(vb)) if a != b => {
                let h = self.times[b] - self.times[a];
                let (w2, w3) = (w * w, w * w * w);
                let h00 = 2.0 * w3 - 3.0 * w2 + 1.0;
                let h10 = (w3 - 2.0 * w2 + w) * h;
                let h01 = -2.0 * w3 + 3.0 * w2;
                let h11 = (w3 - w2) * h;
                for (j, out) in q.iter_mut().enumerate() {
                    *out = h00 * self.q[a][j] + h10 * va[j] + h01 * self.q[b][j] + h11 * vb[j];
                }
            }
            _ => {
                for (out, (x, y)) in q.iter_mut().zip(self.q[a].iter().zip(&self.q[b])) {
                    *out = x + w * (y - x);
                }
            }
        }
        for (out, (x, y)) in effort
            .iter_mut()
            .zip(self.effort[a].iter().zip(&self.effort[b]))
        {
            *out = x + w * (y - x);
        }
        Some(())
    }
}

/// The profiles and the joint readings in time order through `estimator`, as the loop
/// has it: each profile registered at its stamp (its joint readings interpolated there) on
/// the `[loop]` schedule, the estimate ticked at every joint reading's stamp with the
/// readings then, so that its output sees the arm's rate; the estimate after each profile
/// is the next tick's.
fn run<E: Split>(
    cell: &CellModel,
    estimator: &mut E,
    profiles: &Profiles<'_>,
    joints: &JointTrack,
    progress: &mut dyn FnMut(f64) -> bool,
) -> Result<ReplayResult> {
    let mut r = Replayer {
        feed: CellFeed::new(cell.cell(), cell.setup.iso_w_b, cell.iso_w_s),
        q: vec![0.0; cell.nominal.nq()],
        effort: vec![0.0; cell.nominal.nq()],
        summary: ReplaySummary::default(),
        estimates: Vec::new(),
        pending: false,
        next_tick: 0,
    };
    let (registrar, output) = estimator.halves();
    let estimator = &mut Scheduled::new(registrar, output, &cell.scenario.run);
    let mut stamps = Vec::new();
    let mut last = f64::NEG_INFINITY;
    let n = joints.times.len();
    let every = (n / 100).max(1);
    profiles.each(|k, cloud| {
        let stamp = cloud.header.stamp.seconds();
        stamps.push(stamp);
        r.summary.profiles_read += 1;
        // Every joint reading before the profile ticks first: at a reading's stamp, the
        // profiles up to it are in.
        while r.next_tick < n && joints.times[r.next_tick] < stamp {
            if r.next_tick.is_multiple_of(every) && !progress(r.next_tick as f64 / n as f64) {
                return Err(SimError::Interrupted(joints.times[r.next_tick]));
            }
            r.tick(estimator, joints)?;
        }
        if stamp <= last {
            r.summary.out_of_order += 1;
        } else {
            r.pending |= r.measure(estimator, k, cloud, joints)?;
            last = stamp;
        }
        Ok(())
    })?;
    while r.next_tick < n {
        r.tick(estimator, joints)?;
    }
    r.summary.dropouts = dropouts(&stamps);
    Ok(ReplayResult {
        summary: r.summary,
        estimates: r.estimates,
        calibration: None,
    })
}

/// A replay's state between profiles and ticks: buffers sized once.
struct Replayer {
    feed: CellFeed,
    q: Vec<f64>,
    effort: Vec<f64>,
    summary: ReplaySummary,
    estimates: Vec<(f64, Isometry3<f64>)>,
    /// A profile was registered since the last tick: the next tick's estimate is its.
    pending: bool,
    /// The joint reading to tick at next.
    next_tick: usize,
}

impl Replayer {
    /// Registers the profile `frame` (`cloud`) with the joint readings at its stamp;
    /// whether it was registered.
    fn measure<U>(
        &mut self,
        estimator: &mut Scheduled<'_, U>,
        frame: usize,
        cloud: &PointCloud2,
        joints: &JointTrack,
    ) -> Result<bool> {
        let t = cloud.header.stamp.seconds();
        let read = cloud_points(cloud)
            .map_err(|what| SimError::Bag(format!("profile {frame} (t = {t} s): {what}")))?;
        self.summary.points_dropped += read.dropped;
        if read.points.is_empty() {
            self.summary.empty += 1;
            return Ok(false);
        }
        if joints.at(t, &mut self.q, &mut self.effort).is_none() {
            self.summary.outside_joint_states += 1;
            return Ok(false);
        }
        // As the loop: a registrar still busy with an earlier profile does not take it.
        if !estimator.schedule.admits(t) {
            self.summary.busy += 1;
            return Ok(false);
        }
        let readings = JointReadings {
            time: t,
            q: &self.q,
            torques: &self.effort,
        };
        let skipped = estimator.schedule.take_skipped();
        let record = self.feed.measurement(
            frame as u64,
            skipped,
            readings,
            read.points.iter().copied(),
            |m| estimator.register(m),
        )??;
        if record.accepted {
            self.summary.registered += 1;
        } else {
            self.summary.rejected += 1;
        }
        if let Some(event) = &record.event {
            self.summary.events.push((t, format!("{event:?}")));
        }
        Ok(true)
    }

    /// One tick at the next joint reading's stamp with its readings; the estimated
    /// workpiece in W kept where a profile was registered since the last.
    fn tick<U>(&mut self, estimator: &mut Scheduled<'_, U>, joints: &JointTrack) -> Result<()> {
        let k = self.next_tick;
        self.q.copy_from_slice(&joints.q[k]);
        self.effort.copy_from_slice(&joints.effort[k]);
        let t = joints.times[k];
        let readings = JointReadings {
            time: t,
            q: &self.q,
            torques: &self.effort,
        };
        let fed = self.feed.period(readings, |time, fk, torques| {
            estimator.tick(time, fk, torques)
        })?;
        if std::mem::take(&mut self.pending) {
            self.estimates.push((t, fed.iso_w_o));
        }
        self.next_tick += 1;
        Ok(())
    }
}

/// Gaps between consecutive profiles' stamps longer than 1.5 times their median.
fn dropouts(stamps: &[f64]) -> usize {
    let mut gaps: Vec<f64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if gaps.is_empty() {
        return 0;
    }
    let mut sorted = gaps.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    gaps.retain(|&g| g > 1.5 * median);
    gaps.len()
}

/// The estimate's largest error against the ground truth from `from` (s) on: at each truth
/// stamp, the last estimate at or before it.
fn compare_truth(result: &mut ReplayResult, truth: &[(u64, PoseStamped)], from: f64) {
    let (mut mm, mut deg, mut n) = (0.0f64, 0.0f64, 0);
    for (_, m) in truth {
        let t = m.header.stamp.seconds();
        if t < from {
            continue;
        }
        let i = result.estimates.partition_point(|(s, _)| *s <= t);
        let Some((_, est)) = i.checked_sub(1).map(|i| result.estimates[i]) else {
            continue;
        };
        let p = &m.pose;
        let real = Isometry3::from_parts(
            Vector3::new(p.position.x, p.position.y, p.position.z).into(),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p.orientation.w,
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
            )),
        );
        let d = real.inverse() * est;
        mm = mm.max(d.translation.vector.norm() * 1e3);
        deg = deg.max(d.rotation.angle().to_degrees());
        n += 1;
    }
    if n > 0 {
        result.summary.max_error_mm = Some(mm);
        result.summary.max_error_deg = Some(deg);
        result.summary.truth_compared = n;
    }
}
