//! [`Target`]: the model surface the scans are registered to, with every acceleration
//! structure built once.

use std::sync::Arc;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Point3, Vector3};
use parry3d_f64::partitioning::TraversalAction;
use scanservo_mesh::{Mesh, NO_NEIGHBOUR, Topology};

use crate::closest::{Feature, closest_point_on_triangle};
use crate::error::{IcpError, Result};

/// A triangle mesh prepared for registration: a kd-tree over the face centroids (§3.2.3)
/// and the bounds that let a walk across the mesh stop early, on top of the [`Mesh`]'s own
/// normals, centroids and [`Topology`]. Immutable; share it between threads.
///
/// The mesh is shared, not copied: a scanner scanning the same `Arc<Mesh>` uses the same
/// BVH, which the exact variants (`ExPzP`, `ExPzE`) need too. It is built on its first use
/// (about as long as everything else together for 1e5 triangles); call
/// [`Target::prepare_exact`] (or [`Mesh::prepare`]) to build it up front.
pub struct Target {
    mesh: Arc<Mesh>,
    topology: Arc<Topology>,
    kdtree: ImmutableKdTree<f64, 3>,
    /// Half the smallest distance from each triangle's centroid to the centroid of a 1-ring
    /// triangle that is not an edge neighbour (infinite if there is none): a point nearer
    /// than that to the centroid is nearer to it than to all of those (triangle inequality).
    clearance: Vec<f64>,
    /// Per triangle, the largest |sin| of the angle between its plane and the direction to
    /// a non-edge 1-ring centroid: how much a point's height above the plane can bring it
    /// nearer to one of those (0 on a flat patch).
    tilt: Vec<f64>,
    /// Per triangle and edge: the side of the triangle's plane on which the neighbour across
    /// that edge bends, the sign of `n · (v - a)` for its far vertex v (-1 convex, +1
    /// concave, 0 flat or no neighbour).
    bend: Vec<[i8; 3]>,
}

impl std::fmt::Debug for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Target")
            .field("vertices", &self.mesh.vertices().len())
            .field("triangles", &self.mesh.triangles().len())
            .finish()
    }
}

impl Target {
    /// Prepares `mesh` (model frame, m; any validated [`Mesh`], e.g. from
    /// [`Mesh::new`] or [`Mesh::load`]) for registration. Builds the mesh's topology if
    /// nothing has yet.
    pub fn new(mesh: impl Into<Arc<Mesh>>) -> Result<Self> {
        let mesh: Arc<Mesh> = mesh.into();
        let topology = mesh.topology().clone();
        let centroids: Vec<[f64; 3]> = mesh.centroids().iter().map(|c| [c.x, c.y, c.z]).collect();
        let kdtree = ImmutableKdTree::new_from_slice(&centroids)
            .map_err(|e| IcpError::Build(format!("{e:?}")))?;
        let (vertices, triangles, normals) = (mesh.vertices(), mesh.triangles(), mesh.normals());
        let bend = (0..triangles.len())
            .map(|t| {
                let tri = triangles[t];
                let (n, a) = (normals[t], vertices[tri[0] as usize]);
                topology.edge_neighbours(t).map(|o| {
                    if o == NO_NEIGHBOUR {
                        return 0;
                    }
                    let far = triangles[o as usize]
                        .iter()
                        .copied()
                        .find(|v| !tri.contains(v));
                    far.map_or(0, |v| n.dot(&(vertices[v as usize] - a)).signum() as i8)
                })
            })
            .collect();
        let (clearance, tilt) = (0..triangles.len())
            .map(|t| {
                let (c, n) = (mesh.centroids()[t], normals[t]);
                let edge = topology.edge_neighbours(t);
                let (mut nearest, mut tilt) = (f64::INFINITY, 0.0f64);
                for &o in topology.ring(t).iter().filter(|o| !edge.contains(o)) {
                    let e = mesh.centroids()[o as usize] - c;
                    let len = e.norm();
                    nearest = nearest.min(len);
                    tilt = tilt.max(e.dot(&n).abs() / len);
                }
                (0.5 * nearest, tilt)
            })
            .unzip();
        Ok(Self {
            mesh,
            topology,
            kdtree,
            clearance,
            tilt,
            bend,
        })
    }

    /// The mesh.
    pub fn mesh(&self) -> &Arc<Mesh> {
        &self.mesh
    }
    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.mesh.triangles().len()
    }
    /// Unit face normals (2.13).
    pub fn normals(&self) -> &[Vector3<f64>] {
        self.mesh.normals()
    }
    /// Face centroid of triangle `t` (2.14).
    pub fn centroid(&self, t: usize) -> Vector3<f64> {
        self.mesh.centroids()[t].coords
    }

    /// The triangle whose centroid is nearest to `p` (kd-tree query), and the squared
    /// distance to that centroid.
    #[inline]
    pub fn nearest_centroid(&self, p: &Vector3<f64>) -> (usize, f64) {
        let r = self
            .kdtree
            .query(&[p.x, p.y, p.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        (r.item as usize, r.distance)
    }

    #[inline]
    fn centroid_d2(&self, t: usize, p: &Vector3<f64>) -> f64 {
        let c = &self.mesh.centroids()[t];
        let (dx, dy, dz) = (c.x - p.x, c.y - p.y, c.z - p.z);
        dx * dx + dy * dy + dz * dz
    }

    /// Moves `best` (triangle, squared distance) to triangle `o` if its centroid is nearer to
    /// `p`; `second` keeps the smallest squared distance of the others seen.
    #[inline]
    fn try_centroid(&self, p: &Vector3<f64>, o: u32, best: &mut (usize, f64), second: &mut f64) {
        let d = self.centroid_d2(o as usize, p);
        if d < best.1 {
            *second = second.min(best.1);
            *best = (o as usize, d);
        } else {
            *second = second.min(d);
        }
    }

    /// Descends from triangle `start` (across edges, then over 1-rings) to a triangle whose
    /// centroid is nearer to `p` than every centroid of its 1-ring. Cheaper than a kd-tree
    /// query when `start` is close (the previous iteration's or the previous scan point's
    /// answer). On a fine, smooth mesh this local minimum is the global one for points near
    /// the surface; the tests compare it with the kd-tree. Returns the triangle, its squared
    /// distance and a lower bound of the squared distance to every other centroid of its
    /// 1-ring (the margin [`register`] uses to skip searches for points that barely moved).
    ///
    /// [`register`]: crate::register
    #[inline]
    pub fn walk_nearest_centroid(&self, p: &Vector3<f64>, start: usize) -> (usize, f64, f64) {
        let mut best = (start, self.centroid_d2(start, p));
        for _ in 0..256 {
            // Most of the way goes across edges, three centroids a step.
            let mut edge_min = f64::INFINITY;
            for _ in 0..256 {
                let current = best.0;
                edge_min = f64::INFINITY;
                for o in self.topology.edge_neighbours(current) {
                    if o != NO_NEIGHBOUR {
                        self.try_centroid(p, o, &mut best, &mut edge_min);
                    }
                }
                if best.0 == current {
                    break;
                }
            }
            // Nearer than every edge neighbour; the rest of the 1-ring (about nine) is only
            // looked at when the point may be nearer to one of them. Near the surface (a
            // converged or warm-started scan) the triangle inequality decides, cheaply:
            // |p - c_j| >= |e| - |p - c| >= 2a - |p - c| for e = c_j - c, a the clearance.
            let current = best.0;
            let (d, clearance) = (best.1.sqrt(), self.clearance[current]);
            if d < clearance {
                return (current, best.1, edge_min.min((2.0 * clearance - d).powi(2)));
            }
            // Above the surface (a cold start's first iterations), with p - c = δ n + t (height
            // δ above the plane, t in it) and |e · n| <= b |e| (b the tilt):
            // |p - c_j|² = |p - c|² + |e|² - 2 e · (p - c) >= |p - c|² + |e| (|e| - 2 |t| - 2 |δ| b),
            // which exceeds |p - c|² by at least 4 a s when s = a - |t| - |δ| b > 0: the height
            // barely counts (b is small on a fine mesh). On the surface (δ = 0) the two tests
            // agree.
            let rel = p - self.centroid(current);
            let height = rel.dot(&self.mesh.normals()[current]);
            let slack = clearance
                - (best.1 - height * height).max(0.0).sqrt()
                - height.abs() * self.tilt[current];
            if slack > 0.0 {
                return (
                    current,
                    best.1,
                    edge_min.min(best.1 + 4.0 * clearance * slack),
                );
            }
            let mut second = f64::INFINITY;
            for &o in self.topology.ring(current) {
                self.try_centroid(p, o, &mut best, &mut second);
            }
            if best.0 == current {
                return (best.0, best.1, second);
            }
        }
        let (t, d) = self.nearest_centroid(p);
        (t, d, d)
    }

    /// Builds the BVH of the exact closest-point queries and of PrPzE's ray casts now rather
    /// than on their first use (for timing the queries alone, or to keep the cost out of a
    /// real-time loop).
    pub fn prepare_exact(&self) {
        self.mesh.bvh();
    }

    /// The exact closest point to `p` on the whole surface through the BVH, and its triangle.
    #[inline]
    pub fn closest_point_exact(&self, p: &Vector3<f64>) -> (Vector3<f64>, usize) {
        let (q, t) = self.mesh.closest_point(&Point3::from(*p));
        (q.coords, t)
    }

    /// As [`Target::closest_point_exact`], but the BVH search only visits nodes within
    /// `bound` of `p` (a known upper bound of the distance, e.g. the distance to any point
    /// on the surface); falls back to the full search if nothing lies within it.
    ///
    /// A depth-first walk of parry's BVH that prunes every node whose box lies farther than
    /// the best distance so far, on squared distances (parry's own projection takes a square
    /// root per box and runs its robust triangle test with feature bookkeeping), testing the
    /// triangles with [`closest_point_on_triangle`]. In the ICP, with the walk's distance as
    /// the bound, it takes about 2,800 instructions a query against parry's 3,300, and 30 %
    /// less time. Every triangle within the bound is either tested or in a pruned box, so
    /// the answer is the global closest point.
    #[inline]
    pub fn closest_point_exact_within(
        &self,
        p: &Vector3<f64>,
        bound: f64,
    ) -> (Vector3<f64>, usize) {
        let mut best = (bound * bound, None);
        self.mesh.bvh().bvh().traverse(|node| {
            let (lo, hi) = (node.mins(), node.maxs());
            let gap = |x: f64, lo: f64, hi: f64| (lo - x).max(x - hi).max(0.0);
            let (gx, gy, gz) = (
                gap(p.x, lo.x, hi.x),
                gap(p.y, lo.y, hi.y),
                gap(p.z, lo.z, hi.z),
            );
            if gx * gx + gy * gy + gz * gz > best.0 {
                return TraversalAction::Prune;
            }
            if let Some(t) = node.leaf_data() {
                let (q, _) = self.closest_on(p, t as usize);
                let d2 = (q - p).norm_squared();
                if d2 <= best.0 {
                    best = (d2, Some((q, t as usize)));
                }
            }
            TraversalAction::Continue
        });
        best.1.unwrap_or_else(|| self.closest_point_exact(p))
    }

    /// Closest point to `p` on triangle `t` and its feature.
    #[inline]
    pub fn closest_on(&self, p: &Vector3<f64>, t: usize) -> (Vector3<f64>, Feature) {
        let vertices = self.mesh.vertices();
        let [a, b, c] = self.mesh.triangles()[t].map(|i| &vertices[i as usize].coords);
        closest_point_on_triangle(p, a, b, c)
    }

    /// Where the ray from `o` along the unit `dir` meets triangle `start`, or a triangle a
    /// walk across the surface reaches from it in at most `steps` steps (each across the
    /// edge beyond which the ray meets the current triangle's plane farthest): the ray's
    /// length to the hit and the triangle. None where the walk leaves the mesh, meets a
    /// plane the ray parallels or lies behind, or runs out of steps. The hit is on the
    /// surface around `start`, not necessarily the first along the ray: the caller judges
    /// whether it is (a beam that moved micrometres since it met `start`).
    pub fn walk_ray(
        &self,
        o: &Vector3<f64>,
        dir: &Vector3<f64>,
        start: usize,
        steps: usize,
    ) -> Option<(f64, usize)> {
        let (vertices, triangles) = (self.mesh.vertices(), self.mesh.triangles());
        let mut t = start;
        for _ in 0..=steps {
            let [a, b, c] = triangles[t].map(|i| vertices[i as usize].coords);
            let n = (b - a).cross(&(c - a));
            let along = n.dot(dir);
            if along.abs() <= 1e-12 * n.norm() {
                return None;
            }
            let length = n.dot(&(a - o)) / along;
            if length <= 0.0 {
                return None;
            }
            let hit = o + dir * length;
            // Barycentric coordinates times |n|²; the edge opposite each corner: b-c (1),
            // c-a (2), a-b (0) in the topology's order.
            let weights = [
                (c - b).cross(&(hit - b)).dot(&n),
                (a - c).cross(&(hit - c)).dot(&n),
                (b - a).cross(&(hit - a)).dot(&n),
            ];
            let (corner, least) =
                weights
                    .iter()
                    .copied()
                    .enumerate()
                    .fold(
                        (0, f64::INFINITY),
                        |m, (k, w)| if w < m.1 { (k, w) } else { m },
                    );
            if least >= 0.0 {
                return Some((length, t));
            }
            let across = self.topology.edge_neighbours(t)[(corner + 1) % 3];
            if across == NO_NEIGHBOUR {
                return None;
            }
            t = across as usize;
        }
        None
    }

    /// Walks from triangle `start` across the surface to the triangle that holds the closest
    /// point to `p`: while the closest point on the current triangle lies on an edge, step to
    /// the neighbour across it; on a vertex, try every triangle around it; inside the face,
    /// try the three edge neighbours. Stops when no candidate is strictly closer, a local
    /// minimum of the distance, which is the global one for points near a smooth surface.
    /// Returns the closest point and its triangle; falls back to the BVH after 256 steps
    /// (never seen on smooth meshes).
    #[inline]
    pub fn walk_closest_point(&self, p: &Vector3<f64>, start: usize) -> (Vector3<f64>, usize) {
        let (mut q, mut feature) = self.closest_on(p, start);
        let mut t = start;
        let mut d2 = (q - p).norm_squared();
        for _ in 0..256 {
            let mut improved = false;
            let try_face = |o: u32,
                            q: &mut Vector3<f64>,
                            feature: &mut Feature,
                            t: &mut usize,
                            d2: &mut f64| {
                if o == NO_NEIGHBOUR || o as usize == *t {
                    return false;
                }
                let (qo, fo) = self.closest_on(p, o as usize);
                let d = (qo - p).norm_squared();
                if d < *d2 {
                    (*q, *feature, *t, *d2) = (qo, fo, o as usize, d);
                    return true;
                }
                false
            };
            match feature {
                // On the concave side of a faceted surface a neighbour's interior can hold a
                // closer projection too: look across the edges before stopping. A neighbour
                // that bends away to the far side of this face's plane from p cannot hold a
                // closer point (all of it is at least the plane distance away): skipped.
                Feature::Face => {
                    let (mut bq, mut bf, mut bt, mut bd) = (q, feature, t, d2);
                    let side = self.mesh.normals()[t].dot(&(p - q));
                    let across = self.topology.edge_neighbours(t);
                    for (o, bend) in across.into_iter().zip(self.bend[t]) {
                        let beyond = if side >= 0.0 { bend <= 0 } else { bend >= 0 };
                        if !beyond {
                            improved |= try_face(o, &mut bq, &mut bf, &mut bt, &mut bd);
                        }
                    }
                    (q, feature, t, d2) = (bq, bf, bt, bd);
                }
                Feature::Edge(k) => {
                    let o = self.topology.edge_neighbours(t)[k as usize];
                    improved |= try_face(o, &mut q, &mut feature, &mut t, &mut d2);
                }
                Feature::Vertex(k) => {
                    let v = self.mesh.triangles()[t][k as usize];
                    let (mut bq, mut bf, mut bt, mut bd) = (q, feature, t, d2);
                    for &o in self.topology.faces_at(v) {
                        improved |= try_face(o, &mut bq, &mut bf, &mut bt, &mut bd);
                    }
                    (q, feature, t, d2) = (bq, bf, bt, bd);
                }
            }
            if !improved {
                return (q, t);
            }
        }
        self.closest_point_exact(p)
    }
}
