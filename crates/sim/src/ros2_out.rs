//! A run as a ROS 2 bag ([`Ros2BagRecorder`]): what a real cell's drivers publish, so that
//! a simulated run and a recorded one go through the same tools (`ros2 bag`, Foxglove,
//! `scanservo replay`).
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/scancontrol_pointcloud` | `sensor_msgs/msg/PointCloud2` | every profile's valid points (x, y, z float32) in `scancontrol`, stamped with its capture time |
//! | `/joint_states` | `sensor_msgs/msg/JointState` | the joints' readings every `joint_states_every` controller periods: position, velocity, effort = the torque readings |
//! | `/tf_static` | `tf2_msgs/msg/TFMessage` | `world` → `base_link`, `scancontrol`, `tool`; the flange → `workpiece` (the nominal mounting) |
//! | `/scanservo/course` | `nav_msgs/msg/Path` | the course on the workpiece, every millimetre, in `workpiece` |
//! | `/scanservo/estimate` | `geometry_msgs/msg/PoseWithCovarianceStamped` | the estimated workpiece in `world` (its covariance turned to `world`'s axes), with each sample |
//! | `/sim/ground_truth/workpiece` | `geometry_msgs/msg/PoseStamped` | simulation only: the real workpiece in `world` |
//!
//! Stamps are simulated time from 0 (1970-01-01 in `ros2 bag info`).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix6};
use scanservo_estimation::IcpRecord;
use scanservo_ros2::msg::{
    Covariance, Header, JointState, Path as PathMsg, Point, PointCloud2, Pose, PoseStamped,
    PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, TFMessage, Time, Transform,
    TransformStamped, Vector3, nanos_of,
};
use scanservo_ros2::{BagWriter, Ros2Error, TopicId};
use scanservo_scanner::Profile;

use crate::error::{Result, SimError};
use crate::recorder::{JointReading, Recorder, Sample};
use crate::scene::Scene;

/// The frame ids of the bag.
pub const WORLD: &str = "world";
/// The robot's base B.
pub const BASE: &str = "base_link";
/// The scanner S (the scanCONTROL driver's frame id).
pub const SENSOR: &str = "scancontrol";
/// The stationary tool T.
pub const TOOL: &str = "tool";
/// The workpiece O (nominal, on the flange).
pub const WORKPIECE: &str = "workpiece";

/// The bag's topics.
struct Topics {
    cloud: TopicId,
    joints: TopicId,
    estimate: TopicId,
    truth: TopicId,
}

/// Writes a run as a rosbag2 folder (MCAP; [`scanservo_ros2::bag`]).
pub struct Ros2BagRecorder {
    bag: Option<BagWriter>,
    dir: PathBuf,
    topics: Option<Topics>,
    joint_states_every: usize,
    periods: usize,
    joint_state: JointState,
    iso_w_b: Isometry3<f64>,
    float64_points: bool,
}

fn bag_err(e: Ros2Error) -> SimError {
    SimError::Io {
        path: "ROS 2 bag".into(),
        message: e.to_string(),
    }
}

impl Ros2BagRecorder {
    /// A bag in the new folder `dir`, with `joint_state_rate` joint states per second (at
    /// most the controller's, whose period is `controller_dt`; rounded to a whole number
    /// of periods).
    pub fn create(dir: &Path, joint_state_rate: f64, controller_dt: f64) -> Result<Self> {
        let rate = joint_state_rate;
        if !(rate.is_finite() && rate > 0.0 && rate * controller_dt <= 1.0 + 1e-9) {
            return Err(SimError::Config(format!(
                "joint_state_rate {rate}: must be above 0 and at most the controller's {} Hz",
                1.0 / controller_dt
            )));
        }
        let joint_states_every = ((1.0 / (rate * controller_dt)).round() as usize).max(1);
        Ok(Self {
            bag: Some(BagWriter::create(dir).map_err(bag_err)?),
            dir: dir.into(),
            topics: None,
            joint_states_every,
            periods: 0,
            joint_state: JointState::default(),
            iso_w_b: Isometry3::identity(),
            float64_points: false,
        })
    }

    /// The profiles' points as float64 (24 bytes a point, the simulated points to the bit)
    /// instead of a scanner driver's float32.
    pub fn with_float64_points(mut self) -> Self {
        self.float64_points = true;
        self
    }

    /// Finishes the bag (also done on drop, into `NAME.partial`); its folder.
    pub fn finish_bag(&mut self) -> Result<PathBuf> {
        match self.bag.take() {
            Some(bag) => bag.finish().map_err(bag_err),
            None => Ok(self.dir.clone()),
        }
    }

    fn bag(&mut self) -> Result<&mut BagWriter> {
        self.bag
            .as_mut()
            .ok_or_else(|| SimError::Setup("the ROS 2 bag is finished".into()))
    }

    /// The profile's valid points captured at `t`, as a cloud on its topic.
    fn cloud(&mut self, profile: &Profile, t: f64) -> Result<()> {
        let points = profile.valid_points();
        let cloud = if self.float64_points {
            PointCloud2::xyz64(header(t, SENSOR), points.map(|p| [p.x, p.y, p.z]))
        } else {
            PointCloud2::xyz(
                header(t, SENSOR),
                points.map(|p| [p.x as f32, p.y as f32, p.z as f32]),
            )
        };
        let topic = self.topics()?.cloud;
        self.bag()?
            .write(topic, nanos_of(t), &cloud)
            .map_err(bag_err)
    }

    fn topics(&self) -> Result<&Topics> {
        self.topics
            .as_ref()
            .ok_or_else(|| SimError::Setup("the ROS 2 bag recorder got data before `begin`".into()))
    }
}

impl Recorder for Ros2BagRecorder {
    fn begin(&mut self, scene: &Scene) -> Result<()> {
        let setup = *scene.setup();
        self.iso_w_b = setup.iso_w_b;
        let model = scene.nominal();
        let flange = model.frames()[setup.flange].name.clone();
        self.joint_state.name = model.joints().iter().map(|j| j.name.clone()).collect();
        self.joint_state.header.frame_id = BASE.into();
        let bag = self.bag()?;
        let tf = bag.topic::<TFMessage>("/tf_static").map_err(bag_err)?;
        let course = bag.topic::<PathMsg>("/scanservo/course").map_err(bag_err)?;
        let topics = Topics {
            cloud: bag
                .topic::<PointCloud2>("/scancontrol_pointcloud")
                .map_err(bag_err)?,
            joints: bag.topic::<JointState>("/joint_states").map_err(bag_err)?,
            estimate: bag
                .topic::<PoseWithCovarianceStamped>("/scanservo/estimate")
                .map_err(bag_err)?,
            truth: bag
                .topic::<PoseStamped>("/sim/ground_truth/workpiece")
                .map_err(bag_err)?,
        };
        let fixed = [
            (WORLD, BASE, setup.iso_w_b),
            (WORLD, SENSOR, scene.iso_w_s()),
            (WORLD, TOOL, setup.iso_w_t),
            (flange.as_str(), WORKPIECE, setup.iso_e_o),
        ];
        let transforms = fixed
            .iter()
            .map(|(parent, child, iso)| TransformStamped {
                header: header(0.0, parent),
                child_frame_id: (*child).into(),
                transform: transform(iso),
            })
            .collect();
        bag.write(tf, 0, &TFMessage { transforms })
            .map_err(bag_err)?;
        bag.write(course, 0, &course_path(scene)).map_err(bag_err)?;
        self.topics = Some(topics);
        Ok(())
    }

    fn profile(&mut self, profile: &Profile, record: &IcpRecord) -> Result<()> {
        self.cloud(profile, record.time_s)
    }

    /// The scanner delivered it whether or not the registrar took it: a cell's bag has it.
    fn unregistered(&mut self, profile: &Profile, time: f64) -> Result<()> {
        self.cloud(profile, time)
    }

    fn joints(&mut self, reading: &JointReading<'_>) -> Result<()> {
        let due = self.periods.is_multiple_of(self.joint_states_every);
        self.periods += 1;
        if !due {
            return Ok(());
        }
        let m = &mut self.joint_state;
        m.header.stamp = Time::from_seconds(reading.time);
        for (to, from) in [
            (&mut m.position, reading.q),
            (&mut m.velocity, reading.v),
            (&mut m.effort, reading.effort),
        ] {
            to.clear();
            to.extend_from_slice(from);
        }
        let topic = self.topics()?.joints;
        let message = std::mem::take(&mut self.joint_state);
        let written = self
            .bag()?
            .write(topic, nanos_of(reading.time), &message)
            .map_err(bag_err);
        self.joint_state = message;
        written
    }

    fn sample(&mut self, s: &Sample<'_>) -> Result<()> {
        let topics = self.topics()?;
        let (estimate, truth) = (topics.estimate, topics.truth);
        let iso_w_o_est = s.iso_w_o_nominal * s.correction.inverse();
        let iso_w_o_real = self.iso_w_b * s.iso_b_e_real * s.iso_e_o_real;
        let covariance = s.covariance.map_or(Covariance::default(), |c| {
            world_covariance(&c, &iso_w_o_est)
        });
        let est = PoseWithCovarianceStamped {
            header: header(s.time, WORLD),
            pose: PoseWithCovariance {
                pose: pose(&iso_w_o_est),
                covariance,
            },
        };
        let real = PoseStamped {
            header: header(s.time, WORLD),
            pose: pose(&iso_w_o_real),
        };
        let ns = nanos_of(s.time);
        let bag = self.bag()?;
        bag.write(estimate, ns, &est).map_err(bag_err)?;
        bag.write(truth, ns, &real).map_err(bag_err)
    }

    fn finish(&mut self) -> Result<()> {
        self.finish_bag().map(|_| ())
    }
}

/// The course on the workpiece, a pose every millimetre (its frame: x along the course, z
/// the surface's normal).
fn course_path(scene: &Scene) -> PathMsg {
    let course = scene.course();
    let samples = ((course.length / 1e-3).ceil() as usize).max(1);
    let poses = (0..=samples)
        .map(|i| {
            let frame = course.path.frame(course.length * i as f64 / samples as f64);
            let rotation = nalgebra::UnitQuaternion::from_matrix(&frame.rotation);
            let iso = Isometry3::from_parts(frame.position.into(), rotation);
            PoseStamped {
                header: header(0.0, WORKPIECE),
                pose: pose(&iso),
            }
        })
        .collect();
    PathMsg {
        header: header(0.0, WORKPIECE),
        poses,
    }
}

/// The estimator's covariance (translation, rotation, about the workpiece's own axes) in
/// `world`'s axes, the order ROS uses (x, y, z, then the rotations about x, y, z).
fn world_covariance(c: &Matrix6<f64>, iso_w_o: &Isometry3<f64>) -> Covariance {
    let r = iso_w_o.rotation.to_rotation_matrix().into_inner();
    let mut turn = Matrix6::zeros();
    turn.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    turn.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    let w = turn * c * turn.transpose();
    let mut out = [0.0; 36];
    for (i, v) in out.iter_mut().enumerate() {
        *v = w[(i / 6, i % 6)];
    }
    Covariance(out)
}

fn header(time: f64, frame: &str) -> Header {
    Header {
        stamp: Time::from_seconds(time),
        frame_id: frame.into(),
    }
}

fn pose(iso: &Isometry3<f64>) -> Pose {
    let (t, q) = (iso.translation.vector, iso.rotation);
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

fn transform(iso: &Isometry3<f64>) -> Transform {
    let p = pose(iso);
    Transform {
        translation: Vector3 {
            x: p.position.x,
            y: p.position.y,
            z: p.position.z,
        },
        rotation: p.orientation,
    }
}

/// Estimates `(stamp s, pose of the workpiece in W)` as a new bag in `dir`:
/// `/scanservo/estimate`, `geometry_msgs/msg/PoseStamped` in `world` (`scanservo replay`'s).
pub fn write_estimates(dir: &Path, estimates: &[(f64, Isometry3<f64>)]) -> Result<PathBuf> {
    let mut bag = BagWriter::create(dir).map_err(bag_err)?;
    let topic = bag
        .topic::<PoseStamped>("/scanservo/estimate")
        .map_err(bag_err)?;
    for (t, iso) in estimates {
        let m = PoseStamped {
            header: header(*t, WORLD),
            pose: pose(iso),
        };
        bag.write(topic, nanos_of(*t), &m).map_err(bag_err)?;
    }
    bag.finish().map_err(bag_err)
}
