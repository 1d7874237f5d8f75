//! [`Mesh`]: a validated triangle mesh with normals (2.13), centroids (2.14), areas, the
//! mass properties of the solid it bounds, and its adjacency and BVH built once on demand.

use std::sync::{Arc, OnceLock};

use nalgebra::{Matrix3, Point3, Vector3};
use parry3d_f64::math::Vector as PVector;
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::TriMesh;

use crate::error::{MeshError, Result};
use crate::topology::Topology;

/// What [`Mesh::new`] repaired while validating.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MeshReport {
    /// Zero-area triangles that were dropped.
    pub dropped_degenerate: usize,
    /// True when the triangles were inward-facing (negative signed volume) and were flipped.
    pub flipped: bool,
}

/// A triangle mesh. Units are whatever the vertices are in (m inside scanservo).
///
/// Normals are outward unit face normals `(d2 - d1) × (d3 - d1)`, normalised (2.13);
/// centroids are the vertex means (2.14). Built only through [`Mesh::new`], so every mesh
/// is valid: finite vertices, indices in range, no zero-area triangle, non-empty.
///
/// The scanner and the ICP share one mesh (wrap it in an [`Arc`]): what both need is
/// computed once, the [`Topology`] and the parry BVH on their first use (each about as long
/// as validation for 1e5 triangles), so a mesh that is only loaded and saved never pays
/// for them. Call [`Mesh::prepare`] to build both up front, outside a timed loop.
#[derive(Debug, Clone)]
pub struct Mesh {
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    normals: Vec<Vector3<f64>>,
    centroids: Vec<Point3<f64>>,
    areas: Vec<f64>,
    report: MeshReport,
    topology: OnceLock<Arc<Topology>>,
    bvh: OnceLock<TriMesh>,
}

/// Equal geometry (the derived tables follow from it).
impl PartialEq for Mesh {
    fn eq(&self, other: &Self) -> bool {
        self.vertices == other.vertices && self.triangles == other.triangles
    }
}

/// Mass properties of the solid a closed mesh bounds, for a uniform density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Volume (unit³).
    pub volume: f64,
    /// Mass given by the caller.
    pub mass: f64,
    /// Centre of mass.
    pub com: Point3<f64>,
    /// Inertia tensor about the centre of mass, mesh axes.
    pub inertia_com: Matrix3<f64>,
}

impl Mesh {
    /// Validates and builds a mesh. Non-finite vertices, out-of-range indices and an empty
    /// result are errors; zero-area triangles are dropped and an inward orientation (negative
    /// signed volume) is flipped, both recorded in [`Mesh::report`].
    pub fn new(vertices: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Result<Self> {
        if let Some((index, v)) = vertices
            .iter()
            .enumerate()
            .find(|(_, v)| !v.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex {
                index,
                value: [v.x, v.y, v.z],
            });
        }
        let count = vertices.len();
        for (t, tri) in triangles.iter().enumerate() {
            if let Some(&bad) = tri.iter().find(|&&i| i as usize >= count) {
                return Err(MeshError::IndexOutOfRange {
                    triangle: t,
                    vertex: bad as usize,
                    count,
                });
            }
        }
        if triangles.is_empty() {
            return Err(MeshError::EmptyMesh {
                reason: "no triangles".into(),
            });
        }
        let mut report = MeshReport::default();
        let before = triangles.len();
        let mut triangles: Vec<[u32; 3]> = triangles
            .into_iter()
            .filter(|t| {
                let [a, b, c] = t.map(|i| vertices[i as usize]);
                let cross = (b - a).cross(&(c - a));
                let n = cross.norm();
                // Zero area, or a sliver whose normal is pure rounding noise.
                n > 0.0 && n.is_finite() && n > 1e-14 * (b - a).norm() * (c - a).norm()
            })
            .collect();
        report.dropped_degenerate = before - triangles.len();
        if triangles.is_empty() {
            return Err(MeshError::EmptyMesh {
                reason: format!("all {before} triangles have zero area"),
            });
        }
        // Orientation is only defined for a closed surface; an open patch is kept as given.
        if closed(&triangles) && signed_volume(&vertices, &triangles) < 0.0 {
            for t in &mut triangles {
                t.swap(1, 2);
            }
            report.flipped = true;
        }
        let mut mesh = Self {
            vertices,
            triangles,
            normals: Vec::new(),
            centroids: Vec::new(),
            areas: Vec::new(),
            report,
            topology: OnceLock::new(),
            bvh: OnceLock::new(),
        };
        mesh.derive();
        Ok(mesh)
    }

    /// Normals (2.13), areas and centroids (2.14) from the vertices, the one place they are
    /// computed.
    fn derive(&mut self) {
        let cross: Vec<Vector3<f64>> = self.triangles.iter().map(|t| self.face_cross(t)).collect();
        self.normals = cross.iter().map(|c| c.normalize()).collect();
        self.areas = cross.iter().map(|c| 0.5 * c.norm()).collect();
        self.centroids = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize].coords);
                Point3::from((a + b + c) / 3.0)
            })
            .collect();
    }

    fn face_cross(&self, t: &[u32; 3]) -> Vector3<f64> {
        let [a, b, c] = t.map(|i| self.vertices[i as usize]);
        (b - a).cross(&(c - a))
    }

    /// Vertices.
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    /// Outward unit face normals (2.13).
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }
    /// Face centroids (2.14).
    pub fn centroids(&self) -> &[Point3<f64>] {
        &self.centroids
    }
    /// Face areas.
    pub fn areas(&self) -> &[f64] {
        &self.areas
    }
    /// What validation repaired.
    pub fn report(&self) -> MeshReport {
        self.report
    }
    /// The three corners of triangle `i`.
    pub fn triangle(&self, i: usize) -> [Point3<f64>; 3] {
        self.triangles[i].map(|k| self.vertices[k as usize])
    }
    /// Total surface area.
    pub fn surface_area(&self) -> f64 {
        self.areas.iter().sum()
    }
    /// Axis-aligned bounding box (min, max).
    pub fn bounding_box(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::from(Vector3::repeat(f64::INFINITY));
        let mut hi = Point3::from(Vector3::repeat(f64::NEG_INFINITY));
        for v in &self.vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        (lo, hi)
    }
    /// Signed volume enclosed (positive for an outward closed mesh).
    pub fn volume(&self) -> f64 {
        signed_volume(&self.vertices, &self.triangles)
    }

    /// True when every edge is shared by exactly two triangles with opposite directions
    /// (a closed, consistently oriented 2-manifold).
    pub fn is_closed(&self) -> bool {
        closed(&self.triangles)
    }

    /// Volume, centre of mass and inertia about the centre of mass of the solid for a
    /// uniform density giving `mass`, from signed tetrahedra to the origin (divergence
    /// theorem). Only meaningful for a closed mesh.
    pub fn mass_properties(&self, mass: f64) -> Result<MassProperties> {
        if !(mass.is_finite() && mass > 0.0) {
            return Err(MeshError::InvalidParameter {
                name: "mass",
                value: mass,
                reason: "must be positive and finite",
            });
        }
        let mut volume = 0.0;
        let mut first = Vector3::zeros();
        let mut second = Matrix3::zeros();
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize].coords);
            let det = a.dot(&b.cross(&c));
            volume += det / 6.0;
            first += (a + b + c) * (det / 24.0);
            let s = a + b + c;
            // ∫ x xᵀ dV over the tetrahedron (0, a, b, c) = det/120 (Σ vᵢ vᵢᵀ + s sᵀ).
            second +=
                (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose())
                    * (det / 120.0);
        }
        if volume <= 0.0 {
            return Err(MeshError::InvalidParameter {
                name: "volume",
                value: volume,
                reason: "the mesh encloses no volume (not closed?)",
            });
        }
        let density = mass / volume;
        let com = first / volume;
        // Second moment about the COM, then I = tr(C) 1 - C.
        let c = (second - com * com.transpose() * volume) * density;
        let inertia_com = Matrix3::identity() * c.trace() - c;
        Ok(MassProperties {
            volume,
            mass,
            com: Point3::from(com),
            inertia_com,
        })
    }

    /// Which triangles meet at each vertex, across each edge and around each triangle;
    /// built on the first call, shared by every clone made after it.
    pub fn topology(&self) -> &Arc<Topology> {
        self.topology
            .get_or_init(|| Arc::new(Topology::new(&self.triangles, self.vertices.len())))
    }

    /// The parry mesh with its bounding-volume hierarchy over the triangles (same indices),
    /// built on the first call.
    pub fn bvh(&self) -> &TriMesh {
        self.bvh.get_or_init(|| {
            let vertices = self
                .vertices
                .iter()
                .map(|p| PVector::new(p.x, p.y, p.z))
                .collect();
            // parry refuses only an empty index list (with the default flags, no topology
            // checks), and `new` refused that already.
            match TriMesh::new(vertices, self.triangles.clone()) {
                Ok(mesh) => mesh,
                Err(e) => unreachable!("parry rejected a non-empty triangle list: {e:?}"),
            }
        })
    }

    /// Builds the topology and the BVH now rather than on their first use.
    pub fn prepare(&self) {
        self.topology();
        self.bvh();
    }

    /// The closest point of the surface to `p` and the triangle holding it (BVH query).
    pub fn closest_point(&self, p: &Point3<f64>) -> (Point3<f64>, usize) {
        let (proj, _) = self
            .bvh()
            .project_local_point_and_get_feature(PVector::new(p.x, p.y, p.z));
        (
            Point3::new(proj.point.x, proj.point.y, proj.point.z),
            proj.subshape as usize,
        )
    }

    /// The first hit of the ray from `origin` along the unit vector `dir` within `max_t`:
    /// its distance along the ray and the triangle hit, from either side (BVH query).
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max_t: f64,
    ) -> Option<(f64, usize)> {
        let ray = Ray::new(
            PVector::new(origin.x, origin.y, origin.z),
            PVector::new(dir.x, dir.y, dir.z),
        );
        self.bvh()
            .cast_local_ray_and_get_normal(&ray, max_t, false)
            .map(|hit| (hit.time_of_impact, hit.subshape as usize))
    }

    /// A copy with every vertex mapped by `iso`; normals, areas and centroids recomputed
    /// from the moved vertices (so they stay exactly what [`Mesh::new`] would give), the
    /// topology kept, the BVH rebuilt on demand.
    pub fn transformed(&self, iso: &nalgebra::Isometry3<f64>) -> Self {
        let mut m = self.clone();
        m.bvh = OnceLock::new();
        for v in &mut m.vertices {
            *v = iso * *v;
        }
        m.derive();
        m
    }
}

fn closed(triangles: &[[u32; 3]]) -> bool {
    // Directed edge a -> b as one integer; its reverse b -> a is the halves swapped.
    let key = |a: u32, b: u32| (a as u64) << 32 | b as u64;
    let mut edges: Vec<u64> = triangles
        .iter()
        .flat_map(|t| [key(t[0], t[1]), key(t[1], t[2]), key(t[2], t[0])])
        .collect();
    edges.sort_unstable();
    if edges.windows(2).any(|w| w[0] == w[1]) {
        return false; // the same directed edge twice: inconsistent or non-manifold
    }
    // Every edge has its reverse iff the (duplicate-free, equally long) sets are equal.
    let mut reversed: Vec<u64> = edges.iter().map(|e| e.rotate_left(32)).collect();
    reversed.sort_unstable();
    edges == reversed
}

fn signed_volume(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}
