//! The Foxglove view of a run, through Foxglove's own SDK (the `foxglove` crate): an MCAP
//! file, a live WebSocket view, or both at once, with the official schemas (protobuf).
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | W, B, the links, E, O_real, O, O_est, K, T, S |
//! | `/scan` | `foxglove.PointCloud` | the profiles' valid points in S, at most one per sample |
//! | `/workpiece` | `foxglove.SceneUpdate` | the mesh, once, fixed in O_real |
//! | `/estimate` | `foxglove.SceneUpdate` | the workpiece's box in O_est (once), the 3σ ellipsoid of K̂ |
//! | `/robot` | `foxglove.SceneUpdate` | the link frames joined by a line; the URDF's visuals (once) |
//! | `/metrics` | `metrics.Metrics` | the errors of §5.1.3, speeds, σ of the estimate, τ, q |
//! | `/icp` | `icprun.IcpRun` | every registration |
//! | `/events` | `foxglove.Log` | faults and the estimator's lock-on, losses, slips |
//!
//! A live client that subscribes after the start gets the once-only messages (the meshes,
//! the box, the skeleton) when it subscribes. The MCAP file is written under a temporary
//! name and renamed when finished; a failed run still finishes it, so it stays readable.

use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use foxglove::bytes::Bytes;
use foxglove::messages::{
    FrameTransforms, KeyValuePair, Log, PackedElementField, Point3 as FgPoint3, PointCloud,
    SceneUpdate, SpherePrimitive, TextPrimitive, line_primitive::Type as LineType, log::Level,
    packed_element_field::NumericType,
};
use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle};
use foxglove::{WebSocketServer, WebSocketServerHandle};
use nalgebra::{Isometry3, Matrix3, Point3};
use scanservo_kinematics::JointType;
use scanservo_scanner::Profile;

use crate::error::{Result, SimError};
use crate::faults::{Event, EventKind};
use crate::foxglove_msgs::{
    IcpRun, Metrics, color, contact_covariance, course_update, ellipsoid, entity, frame_transform,
    line, log, log_entry, mesh_update, nanos, outline_update, point, pose, quaternion,
    scene_update, stamp, vector, worst_sigma,
};
use crate::recorder::{Recorder, Sample};
use crate::scene::Scene;
use crate::visuals::{Visuals, robot_visuals, ros_package_path};
use scanservo_estimation::IcpRecord;

/// How much larger than life `/estimate` draws the 3σ ellipsoid of the contact point
/// (micrometres would not show next to the workpiece).
pub const ELLIPSOID_MAGNIFICATION: f64 = 100.0;

/// How long the live view goes on serving after the run, so that its last messages reach
/// the clients.
const LIVE_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Where and how fast the live view runs.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Address to listen on (the default `127.0.0.1` admits this machine only).
    pub host: String,
    /// Port (0: any free one, see [`FoxgloveRecorder::live_port`]).
    pub port: u16,
    /// Simulated seconds per wall-clock second (1: real time; 0.001 to 1000); the run
    /// goes no faster.
    pub speed: f64,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: 8765,
            speed: 1.0,
        }
    }
}

/// The channels of a run, on a context of their own (runs in parallel do not mix).
struct Channels {
    tf: Channel<FrameTransforms>,
    scan: Channel<PointCloud>,
    workpiece: Arc<Channel<SceneUpdate>>,
    path: Arc<Channel<SceneUpdate>>,
    estimate: Arc<Channel<SceneUpdate>>,
    robot: Arc<Channel<SceneUpdate>>,
    metrics: Channel<Metrics>,
    icp: Channel<IcpRun>,
    events: Channel<Log>,
}

impl Channels {
    fn new(context: &Arc<Context>) -> Self {
        Self {
            tf: context.channel_builder("/tf").build(),
            scan: context.channel_builder("/scan").build(),
            workpiece: Arc::new(context.channel_builder("/workpiece").build()),
            path: Arc::new(context.channel_builder("/path").build()),
            estimate: Arc::new(context.channel_builder("/estimate").build()),
            robot: Arc::new(context.channel_builder("/robot").build()),
            metrics: context.channel_builder("/metrics").build(),
            icp: context.channel_builder("/icp").build(),
            events: context.channel_builder("/events").build(),
        }
    }
}

/// The once-only messages, sent again to each live client that subscribes to them.
#[derive(Default)]
struct Latched(Mutex<Vec<(Arc<Channel<SceneUpdate>>, SceneUpdate)>>);

impl ServerListener for Latched {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let Ok(latched) = self.0.lock() else { return };
        for (ch, message) in latched.iter().filter(|(ch, _)| ch.id() == channel.id()) {
            ch.log_to_sink(message, client.sink_id());
        }
    }
}

/// The MCAP file, remembering its first write error: the SDK logs a failed write and goes
/// on, [`FoxgloveRecorder::finish`] reports it.
struct Checked {
    inner: BufWriter<File>,
    failed: Option<std::io::Error>,
}

impl Checked {
    fn new(file: File) -> Self {
        Self {
            inner: BufWriter::new(file),
            failed: None,
        }
    }

    fn check<T>(&mut self, result: std::io::Result<T>) -> std::io::Result<T> {
        if let Err(e) = &result {
            self.failed
                .get_or_insert_with(|| std::io::Error::new(e.kind(), e.to_string()));
        }
        result
    }
}

impl std::io::Write for Checked {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let result = self.inner.write(buf);
        self.check(result)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let result = self.inner.flush();
        self.check(result)
    }
}

impl std::io::Seek for Checked {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        let result = self.inner.seek(pos);
        self.check(result)
    }
}

/// The WebSocket server of the live view and its pace.
struct Live {
    server: WebSocketServerHandle,
    speed: f64,
    /// Wall-clock start and simulated time of the first sample.
    started: Option<(Instant, f64)>,
}

/// The messages rewritten every sample, kept so that their strings and lists are reused.
#[derive(Default)]
struct Scratch {
    tf: FrameTransforms,
    robot: SceneUpdate,
    ellipsoid: SceneUpdate,
    metrics: Metrics,
    scan: PointCloud,
}

/// Records a run for Foxglove: to an MCAP file ([`FoxgloveRecorder::mcap`]), to a live
/// view ([`FoxgloveRecorder::with_live`]), or both.
pub struct FoxgloveRecorder {
    context: Arc<Context>,
    channels: Channels,
    latched: Arc<Latched>,
    mcap: Option<(McapWriterHandle<Checked>, PathBuf, PathBuf)>,
    live: Option<Live>,
    /// The fixed frames of the scene (W→B, W→T, W→S), from `begin`.
    fixed: Option<[Isometry3<f64>; 3]>,
    /// `/scan` keeps at most one profile per sample period (s), and when it kept the last.
    scan_period: f64,
    last_scan: f64,
    scratch: Scratch,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

impl FoxgloveRecorder {
    /// A recorder with no sink yet: add an MCAP file, a live view or both.
    pub fn new() -> Self {
        let context = Context::new();
        Self {
            channels: Channels::new(&context),
            context,
            latched: Arc::default(),
            mcap: None,
            live: None,
            fixed: None,
            scan_period: 0.0,
            last_scan: f64::NEG_INFINITY,
            scratch: Scratch::default(),
        }
    }

    /// A recorder writing `path` (as `path.tmp` until [`FoxgloveRecorder::finish`]).
    pub fn mcap(path: &Path) -> Result<Self> {
        Self::new().with_mcap(path)
    }

    /// Also writes the MCAP file `path`.
    pub fn with_mcap(mut self, path: &Path) -> Result<Self> {
        let tmp = path.with_extension("mcap.tmp");
        let file = File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
        // LZ4 (at its default level): zstd's smaller files cost the loop twice as much time.
        let options = McapWriteOptions::new().compression(Some(McapCompression::Lz4));
        let writer = self
            .context
            .mcap_writer_with_options(options)
            .create(Checked::new(file))
            .map_err(|e| io_err(&tmp, e))?;
        self.mcap = Some((writer, tmp, path.to_path_buf()));
        Ok(self)
    }

    /// Also serves the run live (Foxglove's WebSocket protocol) and paces it to
    /// `options.speed` times real time.
    pub fn with_live(mut self, options: &LiveOptions) -> Result<Self> {
        if !(1e-3..=1e3).contains(&options.speed) {
            return Err(SimError::Config(format!(
                "live speed: {} simulated seconds per second is not in [0.001, 1000]",
                options.speed
            )));
        }
        let listener: Arc<dyn ServerListener> = self.latched.clone();
        let server = WebSocketServer::new()
            .context(&self.context)
            .name("scanservo")
            .bind(options.host.clone(), options.port)
            .capabilities([Capability::Time])
            .listener(listener)
            .start_blocking()
            .map_err(|e| {
                SimError::Setup(format!(
                    "live view: cannot serve on {}:{}: {e}",
                    options.host, options.port
                ))
            })?;
        self.live = Some(Live {
            server,
            speed: options.speed,
            started: None,
        });
        Ok(self)
    }

    /// Whether anything receives the recording (an MCAP file, a live view).
    pub fn has_sinks(&self) -> bool {
        self.mcap.is_some() || self.live.is_some()
    }

    /// The port the live view listens on (None without one).
    pub fn live_port(&self) -> Option<u16> {
        self.live.as_ref().map(|l| l.server.port())
    }

    /// Finishes the MCAP file (renamed to its final name, returned) and stops the live view.
    /// Later calls do nothing. A write that failed during the run (the SDK's sinks do not
    /// report them to the caller) fails here, naming the file; the file keeps its temporary
    /// name.
    pub fn finish(&mut self) -> Result<Option<PathBuf>> {
        if let Some(live) = self.live.take() {
            // The server has no flush: the last messages get a moment to leave its queues.
            std::thread::sleep(LIVE_GRACE);
            live.server.stop().wait_blocking();
        }
        let Some((writer, tmp, path)) = self.mcap.take() else {
            return Ok(None);
        };
        let file = writer.close().map_err(|e| io_err(&tmp, e))?;
        if let Some(e) = file.failed {
            return Err(io_err(&tmp, e));
        }
        // Flushed, not synced (like the run's other files): a recording is cheap to redo.
        file.inner
            .into_inner()
            .map_err(|e| io_err(&tmp, e.error()))?;
        std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))?;
        Ok(Some(path))
    }

    /// Sends a once-only message now and to each live client that subscribes later.
    fn latch(&self, channel: &Arc<Channel<SceneUpdate>>, message: SceneUpdate, t: f64) {
        channel.log_with_time(&message, nanos(t));
        if self.live.is_none() {
            return; // no one can subscribe later
        }
        if let Ok(mut latched) = self.latched.0.lock() {
            latched.push((channel.clone(), message));
        }
    }

    /// Waits until the wall clock has caught up with simulated time `t` (live view only).
    fn pace(&mut self, t: f64) {
        let Some(live) = self.live.as_mut() else {
            return;
        };
        let (start, t0) = *live.started.get_or_insert((Instant::now(), t));
        let due = std::time::Duration::from_secs_f64(((t - t0) / live.speed).max(0.0));
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        live.server.broadcast_time(nanos(t));
    }
}

impl Default for FoxgloveRecorder {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for FoxgloveRecorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

impl Recorder for FoxgloveRecorder {
    fn begin(&mut self, scene: &Scene) -> Result<()> {
        let setup = &scene.setup();
        self.fixed = Some([setup.iso_w_b, setup.iso_w_t, scene.iso_w_s()]);
        let run = &scene.scenario().run;
        self.scan_period = run.controller_dt * run.record_every as f64;
        self.last_scan = f64::NEG_INFINITY;
        // The bodies by the names of their URDF links.
        let frames = scene.nominal().frames();
        let links: Vec<String> = (0..scene.nominal().nq())
            .map(|b| {
                frames
                    .iter()
                    .find(|f| f.body == Some(b))
                    .map_or_else(|| format!("body{}", b + 1), |f| f.name.clone())
            })
            .collect();
        let tf = &mut self.scratch.tf.transforms;
        tf.clear();
        for (parent, child) in FIXED_FRAMES {
            tf.push(frame_transform(parent, child));
        }
        tf.extend(links.iter().map(|name| frame_transform("B", name)));
        self.skeleton(scene, &links);
        let field = |name: &str, offset: u32| PackedElementField {
            name: name.into(),
            offset,
            r#type: NumericType::Float32 as i32,
        };
        self.scratch.scan = PointCloud {
            frame_id: "S".into(),
            pose: Some(pose(&Isometry3::identity())),
            point_stride: 12,
            fields: vec![field("x", 0), field("y", 4), field("z", 8)],
            ..Default::default()
        };
        let mut stl = Vec::new();
        scene
            .mesh()
            .write_stl(&mut stl, 1.0)
            .map_err(|e| io_err(Path::new("workpiece"), e))?;
        let grey = color(0.7, 0.72, 0.78, 1.0);
        let real = mesh_update("O_real", "workpiece", Bytes::from(stl), grey);
        self.latch(&self.channels.workpiece, real, 0.0);
        let course = course_update("O_real", scene.course(), 1e-3);
        self.latch(&self.channels.path, course, 0.0);
        let outline = outline_update("O_est", &scene.mesh().bounding_box());
        self.latch(&self.channels.estimate, outline, 0.0);
        self.visuals(scene, &links);
        Ok(())
    }

    fn profile(&mut self, profile: &Profile, record: &IcpRecord) -> Result<()> {
        let t = record.time_s;
        self.icp(record);
        // A viewer needs no more profiles than samples (a profile per ms would be 30 times
        // the rest of the recording); every registration is on `/icp`.
        if t < self.last_scan + self.scan_period * (1.0 - 1e-9) {
            return Ok(());
        }
        self.last_scan = t;
        let cloud = &mut self.scratch.scan;
        // The last profile's buffer, back (no copy: the sinks kept none of it).
        let mut data = std::mem::take(&mut cloud.data)
            .try_into_mut()
            .unwrap_or_default();
        data.clear();
        for p in profile.valid_points() {
            for c in [p.x, p.y, p.z] {
                data.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        cloud.timestamp = Some(stamp(t));
        cloud.data = data.freeze();
        self.channels.scan.log_with_time(cloud, nanos(t));
        Ok(())
    }

    fn sample(&mut self, s: &Sample<'_>) -> Result<()> {
        let Some([iso_w_b, iso_w_t, iso_w_s]) = self.fixed else {
            return Err(SimError::Setup(
                "the Foxglove recorder got a sample before `begin`".into(),
            ));
        };
        self.pace(s.time);
        let (t, ns) = (s.time, nanos(s.time));
        let poses = [
            iso_w_b,
            s.iso_b_e_real,
            s.iso_e_o_real,
            s.iso_w_o_nominal,
            s.correction.inverse(),
            s.iso_o_k,
            iso_w_t,
            iso_w_s,
        ];
        let tf = &mut self.scratch.tf.transforms;
        for (tr, iso) in tf.iter_mut().zip(poses.iter().chain(s.bodies_b)) {
            tr.timestamp = Some(stamp(t));
            tr.translation = Some(vector(&iso.translation.vector));
            tr.rotation = Some(quaternion(&iso.rotation));
        }
        self.channels.tf.log_with_time(&self.scratch.tf, ns);
        self.robot(s, ns);
        let sigma = self.uncertainty(s, ns);
        let m = &mut self.scratch.metrics;
        let e = &s.errors;
        let estimation = if s.estimating {
            e.estimation
        } else {
            (f64::NAN, f64::NAN)
        };
        m.timestamp = stamp(t);
        m.time_s = t;
        (m.model_error_mm, m.model_error_deg) = e.model;
        (m.pose_estimation_error_mm, m.pose_estimation_error_deg) = estimation;
        (m.control_error_mm, m.control_error_deg) = e.control;
        (m.total_error_mm, m.total_error_deg) = e.total;
        m.path_speed_mm_s = s.path_speed_mm_s;
        m.desired_speed_mm_s = s.desired_speed_mm_s;
        (m.estimate_sigma_mm, m.estimate_sigma_deg) = sigma;
        m.torques_nm.clear();
        m.torques_nm.extend_from_slice(s.tau);
        m.q.clear();
        m.q.extend_from_slice(s.q);
        self.channels.metrics.log_with_time(m, ns);
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        FoxgloveRecorder::finish(self).map(|_| ())
    }

    fn event(&mut self, event: &Event) -> Result<()> {
        self.channels
            .events
            .log_with_time(&log_entry(event), nanos(event.time_s));
        Ok(())
    }
}

/// The transforms of `/tf` besides the links, in the order `sample` fills them.
const FIXED_FRAMES: [(&str, &str); 8] = [
    ("W", "B"),
    ("B", "E"),
    ("E", "O_real"),
    ("W", "O"),
    ("O", "O_est"),
    ("O_real", "K"),
    ("W", "T"),
    ("W", "S"),
];

impl FoxgloveRecorder {
    /// `/icp`: one registration.
    fn icp(&self, record: &IcpRecord) {
        self.channels.icp.log_with_time(
            &IcpRun {
                timestamp: stamp(record.time_s),
                points: record.points as u64,
                iterations: record.iterations as u64,
                rms_m: record.rms_m,
                status: record.status.name(),
                latency_us: record.latency_us,
                accepted: record.accepted,
                event: record.event.map_or("", |e| EventKind::from(e).name()),
            },
            nanos(record.time_s),
        );
    }

    /// `/robot`, once: the URDF's visuals fixed in the link frames (if it has any); what
    /// cannot be drawn is a warning on `/events`.
    fn visuals(&mut self, scene: &Scene, links: &[String]) {
        let path = Path::new(&scene.scenario().robot.urdf);
        if path.as_os_str().is_empty() {
            return; // the bundled iiwa has no visuals
        }
        let visuals = match std::fs::read_to_string(path) {
            Ok(text) => robot_visuals(&text, path, scene.nominal(), links, &ros_package_path()),
            Err(e) => Visuals {
                warnings: vec![format!("robot visuals: {}: {e}", path.display())],
                ..Default::default()
            },
        };
        for warning in visuals.report() {
            let entry = log(0.0, Level::Warning, warning);
            self.channels.events.log_with_time(&entry, 0);
        }
        if !visuals.entities.is_empty() {
            let update = scene_update(visuals.entities);
            self.latch(&self.channels.robot, update, 0.0);
        }
    }

    /// `/robot`: the base, the bodies' origins and the flange joined by a line. With
    /// revolute joints only, each segment is fixed in its parent body's frame (a child's
    /// origin does not move there): a line per body, once, that `/tf` moves. Otherwise one
    /// line strip in B, every sample.
    fn skeleton(&mut self, scene: &Scene, links: &[String]) {
        let real = &scene.real();
        let orange = color(1.0, 0.45, 0.1, 1.0);
        let strip = |points| line(LineType::LineStrip, points, (0.06, false), orange);
        let revolute = real.joints().iter().all(|j| j.kind == JointType::Revolute);
        if !revolute {
            let mut e = entity(0.0, "B", "robot", false);
            e.lines
                .push(strip(vec![FgPoint3::default(); real.nq() + 2]));
            self.scratch.robot.entities = vec![e];
            return;
        }
        let flange = &real.frames()[real.tip()];
        let parents = std::iter::once("B").chain(links.iter().map(String::as_str));
        let child_origins = real
            .joints()
            .iter()
            .map(|j| j.placement.translation.vector)
            .chain(std::iter::once(flange.placement.translation.vector));
        let entities = parents
            .zip(child_origins)
            .enumerate()
            .map(|(k, (frame, to))| {
                let mut e = entity(0.0, frame, &format!("robot/{k}"), true);
                e.lines
                    .push(strip(vec![FgPoint3::default(), point(&to.into())]));
                e
            })
            .collect();
        self.latch(&self.channels.robot, scene_update(entities), 0.0);
    }

    /// `/robot` every sample, for a chain with a prismatic joint (see `skeleton`).
    fn robot(&mut self, s: &Sample<'_>, ns: u64) {
        let Some(e) = self.scratch.robot.entities.first_mut() else {
            return;
        };
        e.timestamp = Some(stamp(s.time));
        let origins = std::iter::once(Point3::origin())
            .chain(
                s.bodies_b
                    .iter()
                    .map(|iso| Point3::from(iso.translation.vector)),
            )
            .chain(std::iter::once(Point3::from(
                s.iso_b_e_real.translation.vector,
            )));
        if let Some(line) = e.lines.first_mut() {
            for (p, o) in line.points.iter_mut().zip(origins) {
                *p = point(&o);
            }
        }
        self.channels.robot.log_with_time(&self.scratch.robot, ns);
    }

    /// `/estimate`: the 3σ ellipsoid of the estimated contact point K̂ (in O_est, magnified
    /// [`ELLIPSOID_MAGNIFICATION`] times), where the estimator has a covariance. Returns 1σ
    /// along the worst axis (mm, deg; NaN without a covariance).
    fn uncertainty(&mut self, s: &Sample<'_>, ns: u64) -> (f64, f64) {
        let Some(cov) = s.covariance.filter(|c| c.iter().all(|v| v.is_finite())) else {
            return (f64::NAN, f64::NAN);
        };
        let k = s.iso_o_k.translation.vector;
        let cov_k = contact_covariance(&cov, &k);
        let rotation: Matrix3<f64> = cov.fixed_view::<3, 3>(3, 3).into_owned();
        let sigma = (
            worst_sigma(&cov_k) * 1e3,
            worst_sigma(&rotation).to_degrees(),
        );
        let (lengths, orientation) = ellipsoid(&cov_k);
        let update = &mut self.scratch.ellipsoid;
        if update.entities.is_empty() {
            let mut e = entity(s.time, "O_est", "uncertainty", false);
            e.spheres.push(SpherePrimitive::default());
            e.texts.push(TextPrimitive {
                billboard: true,
                font_size: 12.0,
                scale_invariant: true,
                color: Some(color(0.2, 0.5, 1.0, 1.0)),
                ..Default::default()
            });
            e.metadata.push(KeyValuePair {
                key: "magnification".into(),
                value: format!("{ELLIPSOID_MAGNIFICATION}"),
            });
            update.entities.push(e);
        }
        let e = &mut update.entities[0];
        e.timestamp = Some(stamp(s.time));
        let at = Isometry3::from_parts(k.into(), orientation);
        e.spheres[0] = SpherePrimitive {
            pose: Some(pose(&at)),
            size: Some(vector(&(lengths * ELLIPSOID_MAGNIFICATION))),
            color: Some(color(0.2, 0.5, 1.0, 0.5)),
        };
        let text = &mut e.texts[0];
        text.pose = Some(pose(&Isometry3::translation(k.x, k.y, k.z + 0.01)));
        text.text.clear();
        let _ = write!(
            text.text,
            "K̂ 3σ ×{ELLIPSOID_MAGNIFICATION}: {:.1} µm",
            3e3 * sigma.0
        );
        self.channels.estimate.log_with_time(update, ns);
        sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The SDK logs a failed write and goes on; `Checked` keeps the first failure for
    /// `finish`, also when later writes succeed.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_failed_write_is_remembered() {
        use std::io::Write;
        let full = File::options().write(true).open("/dev/full").unwrap();
        let mut file = Checked::new(full);
        assert!(file.write_all(&[0; 1 << 16]).is_err());
        assert!(file.write_all(&[0; 16]).is_ok()); // into the buffer: no error now
        let kept = file.failed.as_ref().map(std::io::Error::kind);
        assert_eq!(kept, Some(std::io::ErrorKind::StorageFull));
    }
}
