//! The 2D laser line scanner (thesis §2.3, Table 2.2).
//!
//! Beam `i` runs from the sensor origin to `[l_max tan φᵢ, l_max, 0]` in S (2.31), points
//! along it are `t · l₂` with `t ∈ [0, 1]` (2.32). The first surface hit over the whole beam
//! counts; a hit before `t_G = l_min / l_max` shadows the beam (2.34, 2.42), a hit in
//! `[t_G, 1]` is a valid point, and Gaussian noise is added along the beam (2.43).
//!
//! All beams lie in the sensor's x-y plane, so only triangles that cross that plane can be
//! hit (the thesis's §2.3.5 idea). The scan transforms the plane into the object frame,
//! collects the crossing triangles from a BVH built once in O (the mesh is never moved), cuts
//! each into a 2D segment in the fan plane and intersects that segment with just the beams
//! whose angles it spans. The result is the exact beam-triangle intersection of (2.38)-(2.42).

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use parry3d_f64::partitioning::TraversalAction;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::error::{Result, ScannerError};
use scanservo_mesh::Mesh;

/// Scanner parameters; defaults are Table 2.2 (MICRO-EPSILON scanCONTROL 2600-100).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScannerParams {
    /// Opening angle φ_S of the fan (deg). Default 21.4.
    pub opening_angle_deg: f64,
    /// Number of beams N_S. Default 640.
    pub beams: usize,
    /// Start of the measuring range l_min (m). Default 0.190.
    pub l_min: f64,
    /// End of the measuring range l_max (m). Default 0.290.
    pub l_max: f64,
    /// Profile period (s). Default 0.3e-3.
    pub period: f64,
    /// Standard deviation σ_E of the noise along the beam (m). Default 65e-6.
    pub noise_sigma: f64,
    /// Mean μ_E of the noise along the beam (m). Default 0.
    pub noise_mean: f64,
}

impl Default for ScannerParams {
    fn default() -> Self {
        Self {
            opening_angle_deg: 21.4,
            beams: 640,
            l_min: 0.190,
            l_max: 0.290,
            period: 0.3e-3,
            noise_sigma: 65e-6,
            noise_mean: 0.0,
        }
    }
}

impl ScannerParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, reason| {
            Err(ScannerError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.opening_angle_deg > 0.0 && self.opening_angle_deg < 180.0) {
            return bad(
                "opening_angle_deg",
                self.opening_angle_deg,
                "must lie in (0, 180)",
            );
        }
        if self.beams < 2 {
            return bad("beams", self.beams as f64, "at least 2 beams");
        }
        if !(self.l_max.is_finite() && self.l_max > 0.0) {
            return bad("l_max", self.l_max, "must be positive");
        }
        if !(self.l_min >= 0.0 && self.l_min < self.l_max) {
            return bad("l_min", self.l_min, "must lie in [0, l_max)");
        }
        if !(self.period.is_finite() && self.period > 0.0) {
            return bad("period", self.period, "must be positive");
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0) {
            return bad("noise_sigma", self.noise_sigma, "must be non-negative");
        }
        if !self.noise_mean.is_finite() {
            return bad("noise_mean", self.noise_mean, "must be finite");
        }
        Ok(())
    }

    /// Beam angle φᵢ (rad) of beam `i` (0-based) by (2.31b).
    pub fn beam_angle(&self, i: usize) -> f64 {
        let phi = self.opening_angle_deg.to_radians();
        phi / (self.beams - 1) as f64 * i as f64 - phi / 2.0
    }

    /// The far end l₂ of beam `i` in S (2.31d).
    pub fn beam_end(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.l_max * self.beam_angle(i).tan(), self.l_max, 0.0)
    }

    /// t_G = l_min / l_max (2.33b).
    pub fn t_g(&self) -> f64 {
        self.l_min / self.l_max
    }
}

/// What happened to a beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BeamStatus {
    /// Hit in the measuring range `[t_G, 1]`: a valid point.
    Valid,
    /// First hit before `t_G`: something between sensor and measuring range (2.42).
    Shadowed,
    /// Nothing along the beam.
    NoHit,
}

/// One profile: per beam its status, hit parameter and point in S.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Profile {
    /// Status per beam.
    pub status: Vec<BeamStatus>,
    /// Parameter t of the first hit along the beam (noise-free), `f64::INFINITY` if none.
    pub t: Vec<f64>,
    /// Measured distance from the sensor origin along the beam (m), noise included; NaN
    /// for beams without a valid point.
    pub distance: Vec<f64>,
    /// Measured point in S per beam (noise included), `None` unless valid.
    pub points: Vec<Option<Point3<f64>>>,
}

impl Profile {
    /// The valid points in S, in beam order.
    pub fn valid_points(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        self.points.iter().flatten().copied()
    }
    /// Indices of the valid beams.
    pub fn valid_beams(&self) -> impl Iterator<Item = usize> + '_ {
        self.status
            .iter()
            .enumerate()
            .filter(|(_, s)| **s == BeamStatus::Valid)
            .map(|(i, _)| i)
    }
    /// Number of valid points.
    pub fn num_valid(&self) -> usize {
        self.status
            .iter()
            .filter(|s| **s == BeamStatus::Valid)
            .count()
    }
}

/// The line scanner: parameters and precomputed beam directions.
#[derive(Debug, Clone)]
pub struct LineScanner {
    params: ScannerParams,
    /// Far ends l₂ of the beams in the fan plane (x, y), and their slopes x / y = tan φᵢ
    /// (increasing with i), to find the beams a segment spans without an arc tangent.
    ends: Vec<Vector2<f64>>,
    slopes: Vec<f64>,
    noise: Option<Normal<f64>>,
}

impl LineScanner {
    /// A scanner with validated parameters.
    pub fn new(params: ScannerParams) -> Result<Self> {
        params.validate()?;
        let ends: Vec<Vector2<f64>> = (0..params.beams).map(|i| params.beam_end(i).xy()).collect();
        let slopes = ends.iter().map(|e| e.x / e.y).collect();
        let noise = (params.noise_sigma > 0.0 || params.noise_mean != 0.0).then(|| {
            Normal::new(params.noise_mean, params.noise_sigma)
                .expect("sigma validated non-negative")
        });
        Ok(Self {
            params,
            ends,
            slopes,
            noise,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ScannerParams {
        &self.params
    }

    /// One profile of a single target at pose `iso_s_o` (object frame O in S); `rng`
    /// `None` gives the noise-free profile. Allocates the returned profile.
    pub fn scan<R: Rng + ?Sized>(
        &self,
        target: &Mesh,
        iso_s_o: &Isometry3<f64>,
        rng: Option<&mut R>,
    ) -> Result<Profile> {
        let mut profile = Profile::default();
        self.scan_into(&[(target, *iso_s_o)], rng, &mut profile)?;
        Ok(profile)
    }

    /// The noise-free profile of a single target (as [`LineScanner::scan`] without an RNG).
    pub fn scan_exact(&self, target: &Mesh, iso_s_o: &Isometry3<f64>) -> Result<Profile> {
        self.scan::<rand::rngs::Xoshiro256PlusPlus>(target, iso_s_o, None)
    }

    /// One profile of a scene of several targets (the workpiece, a tool, any occluder),
    /// each with its pose in S, into `profile` (reused: no allocation once it has the size).
    pub fn scan_into<R: Rng + ?Sized>(
        &self,
        targets: &[(&Mesh, Isometry3<f64>)],
        rng: Option<&mut R>,
        profile: &mut Profile,
    ) -> Result<()> {
        let n = self.params.beams;
        profile.status.resize(n, BeamStatus::NoHit);
        profile.t.resize(n, f64::INFINITY);
        profile.distance.resize(n, f64::NAN);
        profile.points.resize(n, None);
        profile.t.fill(f64::INFINITY);
        for (target, iso_s_o) in targets {
            if !(iso_s_o
                .translation
                .vector
                .iter()
                .chain(iso_s_o.rotation.coords.iter())
                .all(|v| v.is_finite()))
            {
                return Err(ScannerError::NonFinitePose("iso_s_o"));
            }
            self.first_hits(target, iso_s_o, &mut profile.t);
        }
        let t_g = self.params.t_g();
        let mut rng = rng;
        for i in 0..n {
            let t = profile.t[i];
            let (status, point) = if t.is_infinite() {
                (BeamStatus::NoHit, None)
            } else if t < t_g {
                (BeamStatus::Shadowed, None)
            } else {
                let end = self.ends[i];
                let mut p = Vector3::new(end.x * t, end.y * t, 0.0);
                if let (Some(noise), Some(rng)) = (&self.noise, rng.as_deref_mut()) {
                    // (2.43): the error moves the point along its beam.
                    p += p.normalize() * noise.sample(rng);
                }
                (BeamStatus::Valid, Some(Point3::from(p)))
            };
            profile.status[i] = status;
            profile.distance[i] = point.map_or(f64::NAN, |p| p.coords.norm());
            profile.points[i] = point;
        }
        Ok(())
    }

    /// Lowers `t[i]` to the first hit of beam i on `target` (noise-free).
    fn first_hits(&self, mesh: &Mesh, iso_s_o: &Isometry3<f64>, t: &mut [f64]) {
        // The fan plane in O: origin, in-plane axes ex (S's x) and ey (S's y, the beams'
        // forward direction), normal nz.
        let iso_o_s = iso_s_o.inverse();
        let origin = iso_o_s.translation.vector;
        let ex = iso_o_s.rotation * Vector3::x();
        let ey = iso_o_s.rotation * Vector3::y();
        let nz = iso_o_s.rotation * Vector3::z();
        // Bounding box of the fan triangle, to prune BVH nodes far from the beams.
        let (mut flo, mut fhi) = (origin, origin);
        for e in [self.ends[0], self.ends[self.ends.len() - 1]] {
            let p = origin + ex * e.x + ey * e.y;
            flo = flo.inf(&p);
            fhi = fhi.sup(&p);
        }
        let abs_n = nz.abs();
        let last = self.params.beams - 1;
        let vertices = mesh.vertices();
        mesh.bvh().bvh().traverse(|node| {
            let (lo, hi) = (node.mins(), node.maxs());
            let (lo, hi) = (
                Vector3::new(lo.x, lo.y, lo.z),
                Vector3::new(hi.x, hi.y, hi.z),
            );
            // Node misses the fan's box, or lies wholly on one side of the fan plane.
            if (0..3).any(|k| lo[k] > fhi[k] || hi[k] < flo[k]) {
                return TraversalAction::Prune;
            }
            let centre = (lo + hi) * 0.5;
            let half = (hi - lo) * 0.5;
            if nz.dot(&(centre - origin)).abs() > abs_n.dot(&half) {
                return TraversalAction::Prune;
            }
            let Some(tri) = node.leaf_data() else {
                return TraversalAction::Continue;
            };
            let [a, b, c] =
                mesh.triangles()[tri as usize].map(|k| vertices[k as usize].coords - origin);
            let d = [nz.dot(&a), nz.dot(&b), nz.dot(&c)];
            let v = [a, b, c];
            // The two edges whose ends lie on different sides (a vertex on the plane counts as
            // below) give the segment's ends.
            let mut ends = [Vector2::zeros(); 2];
            let mut count = 0;
            for k in 0..3 {
                let (i, j) = (k, (k + 1) % 3);
                if (d[i] > 0.0) != (d[j] > 0.0) {
                    let s = d[i] / (d[i] - d[j]);
                    let p = v[i] + (v[j] - v[i]) * s;
                    ends[count] = Vector2::new(ex.dot(&p), ey.dot(&p));
                    count += 1;
                }
            }
            if count == 2 {
                self.cut_segment(ends[0], ends[1], last, t);
            }
            TraversalAction::Continue
        });
    }

    /// Intersects the segment P-Q in the fan plane with the beams whose angles it spans.
    #[inline]
    fn cut_segment(&self, p: Vector2<f64>, q: Vector2<f64>, last: usize, t: &mut [f64]) {
        if p.y <= 0.0 && q.y <= 0.0 {
            return; // behind the sensor: beams only go forward
        }
        let (lo, hi) = if p.y > 0.0 && q.y > 0.0 {
            // In front of the sensor the slope x / y orders the directions as the angle does:
            // the beams from the last below the segment's to the first above it (one beyond
            // each end, against rounding).
            let (a, b) = (p.x / p.y, q.x / q.y);
            let (a, b) = if a <= b { (a, b) } else { (b, a) };
            let lo = self.slopes.partition_point(|&s| s < a).saturating_sub(1);
            let hi = self.slopes.partition_point(|&s| s <= b);
            (lo.min(last), hi.min(last))
        } else {
            (0, last) // the segment passes beside the sensor: test every beam
        };
        let dseg = q - p;
        for (u, t_i) in self.ends[lo..=hi].iter().zip(&mut t[lo..=hi]) {
            let den = u.perp(&dseg);
            if den == 0.0 {
                continue;
            }
            // t u = p + s (q - p)
            let ti = p.perp(&dseg) / den;
            let si = p.perp(u) / den;
            if (0.0..=1.0).contains(&si) && (0.0..=1.0).contains(&ti) && ti < *t_i {
                *t_i = ti;
            }
        }
    }
}
