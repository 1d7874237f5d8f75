//! Correspondences: for each current point its pair on the model, by the variant's search
//! (closest point, nearest centroid, or along its beam), chunk by chunk.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::params::{IcpParams, Variant};
use crate::target::Target;

/// One point's correspondence.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Pair {
    /// Point on the model.
    pub(crate) q: Vector3<f64>,
    /// Plane normal at `q`.
    pub(crate) n: Vector3<f64>,
    /// Triangle of `q` (the walk's start in the next iteration).
    pub(crate) tri: u32,
    /// Robust weight; 0 for a dropped pair.
    pub(crate) w: f64,
    /// Point-to-plane residual at the last search (m); NaN for a dropped pair.
    pub(crate) r: f64,
    /// Distance from the point to `q` at the last search (squared centroid distance for
    /// ApPzE).
    pub(crate) d: f64,
    /// ApPzE: lower bound of the squared distance to the other centroids of the 1-ring at the
    /// last search.
    pub(crate) margin: f64,
    /// How far the point moved since the last search (m).
    pub(crate) moved: f64,
    /// Its beam was cast at the whole mesh at the last search (not found by a walk).
    pub(crate) cast: bool,
}

/// The farthest a beam's hit found by a walk from its last triangle may lie from the
/// measured point along the beam (m): about five times a line scanner's noise (σ = 65 µm,
/// Table 2.2). Farther, the beam is cast at the whole mesh: an outlier, or an occluding
/// surface the walk cannot see.
const BEAM_REACH: f64 = 3e-4;

/// The most steps of a beam's walk from its last triangle: a beam moves micrometres between
/// profiles, and a profile's points a few beams along when one drops out.
const BEAM_WALK_STEPS: usize = 8;

/// Points are searched in fixed chunks: in the first iteration each chunk starts with a
/// kd-tree query and walks on from the previous point of the scan line. Serial and rayon
/// paths use the same chunks, so results do not depend on the thread count.
const CHUNK: usize = 32;
/// Consecutive points farther apart than this do not share a walk (m).
const WALK_REACH: f64 = 0.005;
/// Beyond this move since its last search (m), a point's walk may start from the preceding
/// scan point's new triangle instead of its own old one.
const START_SWITCH: f64 = 0.0005;

/// Fills `pairs` for `points`, chunk by chunk (in parallel above the threshold; each chunk
/// writes only its own slots).
pub(crate) fn fill_pairs(
    target: &Target,
    params: &IcpParams,
    first: bool,
    origin: Option<&Vector3<f64>>,
    points: &[Vector3<f64>],
    pairs: &mut [Pair],
) {
    let chunk = |points: &[Vector3<f64>], pairs: &mut [Pair]| {
        for i in 0..points.len() {
            let p = &points[i];
            // The preceding scan point and its pair of this iteration (already updated).
            let (before, rest) = pairs.split_at_mut(i);
            let previous = before.last().map(|prev| (&points[i - 1], prev));
            let pair = &mut rest[0];
            match (params.variant, origin) {
                (Variant::ProjectivePointToPlane, Some(o)) => along_beam(target, o, p, pair),
                _ => search(target, params, p, first, previous, pair),
            }
            if pair.d.is_infinite() {
                // The beam misses the model at this estimate.
                (pair.w, pair.r) = (0.0, f64::NAN);
                continue;
            }
            let r = pair.n.dot(&(pair.q - p));
            let dist = if params.variant == Variant::ApproxPointToPlane {
                r.abs()
            } else {
                (pair.q - p).norm()
            };
            (pair.w, pair.r) = if dist > params.max_correspondence_distance {
                (0.0, f64::NAN)
            } else {
                (params.robust.weight(r), r)
            };
        }
    };
    if points.len() >= params.parallel_min_points {
        points
            .par_chunks(CHUNK)
            .zip(pairs.par_chunks_mut(CHUNK))
            .for_each(|(p, q)| chunk(p, q));
    } else {
        points
            .chunks(CHUNK)
            .zip(pairs.chunks_mut(CHUNK))
            .for_each(|(p, q)| chunk(p, q));
    }
}

/// The correspondence of one point. `previous` is the preceding point on the scan line
/// and its pair of this iteration; `pair` holds this point's pair from the last iteration.
#[inline]
fn search(
    target: &Target,
    params: &IcpParams,
    p: &Vector3<f64>,
    first: bool,
    previous: Option<(&Vector3<f64>, &Pair)>,
    pair: &mut Pair,
) {
    // In the first iteration the preceding point's answer is a start when that point is near.
    let neighbour = || {
        previous
            .filter(|(q, _)| (*q - p).norm() < WALK_REACH)
            .map(|(_, prev)| prev)
    };
    // A start triangle near p: the last answer or, when the points moved far since (the
    // first steps of a cold start), the preceding scan point's fresh one if its centroid is
    // nearer; in the first iteration the neighbour's, or the kd-tree's.
    let start = |pair: &Pair| match (first, previous) {
        (false, Some((_, prev))) if pair.moved > START_SWITCH => {
            let (own, theirs) = (pair.tri as usize, prev.tri as usize);
            if (target.centroid(theirs) - p).norm_squared()
                < (target.centroid(own) - p).norm_squared()
            {
                theirs
            } else {
                own
            }
        }
        (false, _) => pair.tri as usize,
        (true, _) => {
            neighbour().map_or_else(|| target.nearest_centroid(p).0, |prev| prev.tri as usize)
        }
    };
    let (q, tri) = match params.variant {
        Variant::ExactPointToPoint | Variant::ExactPointToPlane => {
            // The walk's answer is a point on the surface, so its distance bounds the true
            // one: the BVH then only visits the nodes that close, and the answer is the
            // global closest point whatever the walk found.
            let (q_walk, _) = target.walk_closest_point(p, start(pair));
            let bound = (q_walk - p).norm();
            let (q, t) = target.closest_point_exact_within(p, bound * (1.0 + 1e-9) + 1e-12);
            pair.d = (q - p).norm();
            (q, t)
        }
        Variant::ApproxPointToPlane => {
            // Skip the search when the point cannot have come nearer to a 1-ring centroid
            // than to its own: 2 · moved < √margin - √d (triangle inequality).
            // `d`, `margin` and `moved` stay those of the last real search.
            if !first && 2.0 * pair.moved < pair.margin.sqrt() - pair.d.sqrt() {
                return;
            } else {
                let (t, d, margin) = target.walk_nearest_centroid(p, start(pair));
                pair.d = d;
                pair.margin = margin;
                (target.centroid(t), t)
            }
        }
        // The projective variant searches along the beam (`along_beam`); it comes here only
        // for a source without sensor origin, which `register_points` refuses.
        Variant::RefinedPointToPlane | Variant::ProjectivePointToPlane => {
            let (q, t) = target.walk_closest_point(p, start(pair));
            pair.d = (q - p).norm();
            (q, t)
        }
    };
    pair.moved = 0.0;
    pair.q = q;
    pair.n = target.normals()[tri];
    pair.tri = tri as u32;
}

/// The projective correspondence of point `p` (ProjectivePointToPlane): where its beam from
/// the sensor origin `o` first meets the model, and that face's plane; `d` infinite when
/// the beam misses it.
fn along_beam(target: &Target, o: &Vector3<f64>, p: &Vector3<f64>, pair: &mut Pair) {
    let beam = p - o;
    let length = beam.norm();
    if length <= 0.0 {
        pair.d = f64::INFINITY;
        return;
    }
    let dir = beam / length;
    pair.moved = 0.0;
    // Where the beam met the mesh at the last search (this registration's last iteration,
    // or the last registration's, a profile before, micrometres away): a hit on the surface
    // around it within BEAM_REACH of the measured point is the first along the beam, which
    // lies on the surface the point was measured on.
    let local = (pair.tri as usize) < target.num_triangles();
    if let Some((t, tri)) = local
        .then(|| target.walk_ray(o, &dir, pair.tri as usize, BEAM_WALK_STEPS))
        .flatten()
        .filter(|(t, _)| (t - length).abs() <= BEAM_REACH)
    {
        pair.q = o + dir * t;
        pair.n = target.normals()[tri];
        pair.tri = tri as u32;
        pair.d = (t - length).abs();
        pair.cast = false;
        return;
    }
    pair.cast = true;
    match target
        .mesh()
        .cast_ray(&Point3::from(*o), &dir, f64::INFINITY)
    {
        Some((t, tri)) => {
            pair.q = o + dir * t;
            pair.n = target.normals()[tri];
            pair.tri = tri as u32;
            pair.d = (t - length).abs();
        }
        None => pair.d = f64::INFINITY,
    }
}
