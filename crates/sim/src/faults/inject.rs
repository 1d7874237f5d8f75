//! [`Faults`]: what `[faults]` says, made to happen in the loop on its own random stream.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use scanservo_scanner::{BeamStatus, Mesh, Profile, ScannerParams};

use super::config::{FaultsConfig, OutlierConfig, isometry};
use super::event::{Event, EventKind};
use crate::error::{Result, SimError};

/// The faults a run is given, drawn once from the scenario's seed (its own random stream).
pub struct Faults {
    config: FaultsConfig,
    rng: rand::rngs::Xoshiro256PlusPlus,
    /// The dropouts, sorted and merged: no profile in `[from, to)`.
    dropouts: Vec<(f64, f64)>,
    /// The first dropout not yet over, the dropout in progress (its start), and the next
    /// slip to happen.
    next_dropout: usize,
    dropped_since: Option<f64>,
    next_slip: usize,
    slip: Isometry3<f64>,
    /// The sensor's true pose error (in S), the occluder in W.
    mounting: Isometry3<f64>,
    occluder: Option<Mesh>,
    /// The occluder's start and unit axis in W, for the mask.
    occluder_axis: Option<(Point3<f64>, Vector3<f64>)>,
    jitter: Option<Normal<f64>>,
}

impl Faults {
    /// The faults of `config` over a run of `duration` s, drawn from `seed`.
    pub fn new(config: &FaultsConfig, seed: u64, duration: f64) -> Result<Self> {
        config.validate()?;
        // A stream of its own: the scanner's noise is the same with faults or without.
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6661_756c_7473);
        let d = &config.dropouts;
        let mut windows: Vec<(f64, f64)> = d.windows.iter().map(|[a, b]| (*a, *b)).collect();
        if d.rate > 0.0 {
            let mut t = 0.0;
            loop {
                t += -(1.0 - rng.random_range(0.0..1.0f64)).ln() / d.rate;
                if t >= duration {
                    break;
                }
                let length = rng.random_range(d.min_duration..=d.max_duration);
                windows.push((t, t + length));
                t += length;
            }
        }
        windows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut dropouts: Vec<(f64, f64)> = Vec::with_capacity(windows.len());
        for (a, b) in windows {
            match dropouts.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => dropouts.push((a, b)),
            }
        }
        let mut slips = config.slips.clone();
        slips.sort_by(|a, b| a.at.total_cmp(&b.at));
        let j = config.timing.jitter;
        let jitter = if j > 0.0 {
            let normal = Normal::new(0.0, j)
                .map_err(|e| SimError::Config(format!("`faults.timing.jitter`: {j} s: {e}")))?;
            Some(normal)
        } else {
            None
        };
        Ok(Self {
            config: FaultsConfig {
                slips,
                ..config.clone()
            },
            rng,
            dropouts,
            next_dropout: 0,
            dropped_since: None,
            next_slip: 0,
            slip: Isometry3::identity(),
            mounting: config.mounting.isometry(),
            occluder: None,
            occluder_axis: None,
            jitter,
        })
    }

    /// The occluding tool, a cylinder along the axis `axis` (unit, in W) from `contact`
    /// (the tool point, in W) away from the workpiece, if `[faults.occlusion] tool`.
    pub fn place_occluder(&mut self, contact: &Point3<f64>, axis: &Vector3<f64>) -> Result<()> {
        let c = self.config.occlusion;
        if !c.tool {
            return Ok(());
        }
        let cylinder = cylinder(c.radius, c.length, 24)?;
        // The cylinder's z from the contact along `axis`, starting `clearance` behind it.
        let rotation = UnitQuaternion::rotation_between(&Vector3::z(), axis).unwrap_or_else(|| {
            UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI)
        });
        let start = contact + axis * c.clearance;
        let iso_w_c = Isometry3::from_parts(Translation3::from(start.coords), rotation);
        self.occluder = Some(cylinder.transformed(&iso_w_c));
        self.occluder_axis = Some((start, *axis));
        Ok(())
    }

    /// Drops the points of `profile` within 1 mm of the occluder, located with the
    /// configured sensor pose `iso_w_s` (`[faults.occlusion] mask`); returns how many.
    pub fn mask(&self, iso_w_s: &Isometry3<f64>, profile: &mut Profile) -> usize {
        let c = self.config.occlusion;
        let Some((start, axis)) = self.occluder_axis.filter(|_| c.mask) else {
            return 0;
        };
        const MARGIN: f64 = 1e-3;
        let mut masked = 0;
        for i in 0..profile.points.len() {
            let Some(p) = profile.points[i] else {
                continue;
            };
            let d = iso_w_s * p - start;
            let along = d.dot(&axis);
            let across = (d - axis * along).norm();
            if (-MARGIN..=c.length + MARGIN).contains(&along) && across <= c.radius + MARGIN {
                profile.status[i] = BeamStatus::NoHit;
                profile.points[i] = None;
                profile.distance[i] = f64::NAN;
                masked += 1;
            }
        }
        masked
    }

    /// The sensor's true pose in its configured one.
    pub fn mounting(&self) -> &Isometry3<f64> {
        &self.mounting
    }

    /// The occluder in W, if there is one.
    pub fn occluder(&self) -> Option<&Mesh> {
        self.occluder.as_ref()
    }

    /// The holder's slip at `time` (the real object frame is E · slip; None before the
    /// first), and the event of a slip that happens now (one per period: slips scheduled
    /// at the same time follow each other a controller period apart).
    pub fn slip(&mut self, time: f64) -> (Option<Isometry3<f64>>, Option<Event>) {
        let mut event = None;
        if let Some(s) = self
            .config
            .slips
            .get(self.next_slip)
            .filter(|s| s.at <= time)
        {
            let step = isometry(s.translation, s.rotation_deg);
            self.slip *= step;
            self.next_slip += 1;
            event = Some(Event {
                time_s: time,
                kind: EventKind::Slipped {
                    translation_mm: step.translation.vector.norm() * 1e3,
                    rotation_deg: step.rotation.angle().to_degrees(),
                },
            });
        }
        ((self.next_slip > 0).then_some(self.slip), event)
    }

    /// Whether the profile due at `time` never arrives, and the event of a dropout that
    /// begins or ends now (times in increasing order).
    pub fn dropped(&mut self, time: f64) -> (bool, Option<Event>) {
        while self
            .dropouts
            .get(self.next_dropout)
            .is_some_and(|(_, to)| *to <= time)
        {
            self.next_dropout += 1;
        }
        let inside = self
            .dropouts
            .get(self.next_dropout)
            .is_some_and(|(from, to)| (*from..*to).contains(&time));
        let event = match (inside, self.dropped_since) {
            (true, None) => {
                self.dropped_since = Some(time);
                Some(Event {
                    time_s: time,
                    kind: EventKind::DropoutBegan,
                })
            }
            (false, Some(since)) => {
                self.dropped_since = None;
                Some(Event {
                    time_s: time,
                    kind: EventKind::DropoutEnded {
                        duration_s: time - since,
                    },
                })
            }
            _ => None,
        };
        (inside, event)
    }

    /// The capture-time offset of the next profile (s).
    pub fn jitter(&mut self) -> f64 {
        match &self.jitter {
            Some(normal) => {
                let s = self.config.timing.jitter;
                normal.sample(&mut self.rng).clamp(-3.0 * s, 3.0 * s)
            }
            None => 0.0,
        }
    }

    /// The profile taken at `time` as a real scanner would deliver it: a stretch without
    /// returns, spurious points, a burst at an edge. Returns what was done.
    pub fn corrupt(
        &mut self,
        time: f64,
        scanner: &ScannerParams,
        profile: &mut Profile,
    ) -> Corrupted {
        let mut done = Corrupted::default();
        let n = profile.status.len();
        if n == 0 {
            return done;
        }
        let d = &self.config.dropouts;
        if d.partial_probability > 0.0 && self.rng.random_bool(d.partial_probability) {
            let len = self.rng.random_range(1..=d.partial_max_beams.min(n));
            let start = self.rng.random_range(0..=n - len);
            for i in start..start + len {
                if profile.status[i] == BeamStatus::Valid {
                    done.missing_beams += 1;
                }
                profile.status[i] = BeamStatus::NoHit;
                profile.points[i] = None;
                profile.distance[i] = f64::NAN;
            }
            done.partial = true;
        }
        let o = self.config.outliers;
        if !(o.from..o.until).contains(&time) {
            return done;
        }
        if o.fraction > 0.0 {
            for i in 0..n {
                if profile.status[i] == BeamStatus::Valid && self.rng.random_bool(o.fraction) {
                    self.move_off(scanner, profile, i, &o);
                    done.spurious_points += 1;
                }
            }
        }
        if o.burst_probability > 0.0 && self.rng.random_bool(o.burst_probability) {
            let edges = (0..n).filter(|&i| is_edge(profile, i)).count();
            if edges > 0 {
                let k = self.rng.random_range(0..edges);
                let edge = (0..n).filter(|&i| is_edge(profile, i)).nth(k).unwrap_or(0);
                // Inward from the edge: toward the valid side.
                let inward: isize = if edge + 1 < n && profile.status[edge + 1] == BeamStatus::Valid
                {
                    1
                } else {
                    -1
                };
                let mut i = edge as isize;
                for _ in 0..o.burst_beams {
                    if i < 0 || i >= n as isize || profile.status[i as usize] != BeamStatus::Valid {
                        break;
                    }
                    self.move_off(scanner, profile, i as usize, &o);
                    done.spurious_points += 1;
                    i += inward;
                }
                done.burst = true;
            }
        }
        done
    }

    /// Moves the point of beam `i` along its beam by a random distance, within the range.
    fn move_off(
        &mut self,
        scanner: &ScannerParams,
        profile: &mut Profile,
        i: usize,
        o: &OutlierConfig,
    ) {
        let Some(p) = profile.points[i] else {
            return;
        };
        let distance = p.coords.norm();
        let direction = p.coords / distance;
        // The measuring range along this beam.
        let far = scanner.beam_end(i).norm();
        let near = far * scanner.t_g();
        let off = self.rng.random_range(o.min_distance..=o.max_distance);
        let ahead = self.rng.random_bool(0.5);
        let mut moved = if ahead {
            distance - off
        } else {
            distance + off
        };
        if !(near..=far).contains(&moved) {
            moved = if ahead {
                distance + off
            } else {
                distance - off
            };
        }
        let moved = moved.clamp(near, far);
        profile.points[i] = Some(Point3::from(direction * moved));
        profile.distance[i] = moved;
    }
}

/// What [`Faults::corrupt`] did to a profile.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Corrupted {
    /// Points moved off the surface.
    pub spurious_points: usize,
    /// Valid beams blanked by a partial profile.
    pub missing_beams: usize,
    /// The profile had a stretch without returns.
    pub partial: bool,
    /// The profile had a burst at an edge.
    pub burst: bool,
    /// Points dropped as the known tool's.
    pub masked_points: usize,
}

/// A valid beam next to an invalid one or to a jump of the range by more than 1 mm.
fn is_edge(profile: &Profile, i: usize) -> bool {
    if profile.status[i] != BeamStatus::Valid {
        return false;
    }
    let n = profile.status.len();
    [i.checked_sub(1), (i + 1 < n).then_some(i + 1)]
        .into_iter()
        .any(|j| match j {
            None => true,
            Some(j) => {
                profile.status[j] != BeamStatus::Valid
                    || (profile.distance[j] - profile.distance[i]).abs() > 1e-3
            }
        })
}

/// A closed cylinder of `radius` and `length` along +z from the origin, `segments` around.
pub(crate) fn cylinder(radius: f64, length: f64, segments: u32) -> Result<Mesh> {
    let mut vertices = Vec::with_capacity(2 * segments as usize + 2);
    for k in 0..segments {
        let a = std::f64::consts::TAU * k as f64 / segments as f64;
        let (x, y) = (radius * a.cos(), radius * a.sin());
        vertices.push(Point3::new(x, y, 0.0));
        vertices.push(Point3::new(x, y, length));
    }
    let (bottom, top) = (2 * segments, 2 * segments + 1);
    vertices.push(Point3::new(0.0, 0.0, 0.0));
    vertices.push(Point3::new(0.0, 0.0, length));
    let mut triangles = Vec::with_capacity(4 * segments as usize);
    for k in 0..segments {
        let (a0, a1) = (2 * k, 2 * k + 1);
        let (b0, b1) = (2 * ((k + 1) % segments), 2 * ((k + 1) % segments) + 1);
        triangles.push([a0, b0, b1]);
        triangles.push([a0, b1, a1]);
        triangles.push([bottom, b0, a0]);
        triangles.push([top, a1, b1]);
    }
    Mesh::new(vertices, triangles).map_err(|e| SimError::Setup(format!("the occluding tool: {e}")))
}
