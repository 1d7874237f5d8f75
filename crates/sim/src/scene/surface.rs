//! The workpiece's surface as a course sees it: points projected onto it (to the closest
//! point, or along a direction as a drawing is), with the smooth normal there.

use nalgebra::{Point3, Vector3};
use scanservo_scanner::Mesh;

/// The mesh with its vertex normals.
pub(super) struct Surface<'a> {
    mesh: &'a Mesh,
    /// Smooth normals at the vertices (area-weighted face normals).
    vertex_normals: Vec<Vector3<f64>>,
    /// The diagonal of the mesh's bounding box (m): a ray that starts this far before a
    /// point near the part sees all of it.
    reach: f64,
}

impl<'a> Surface<'a> {
    pub(super) fn new(mesh: &'a Mesh) -> Self {
        let mut n = vec![Vector3::zeros(); mesh.vertices().len()];
        for (t, tri) in mesh.triangles().iter().enumerate() {
            for &v in tri {
                n[v as usize] += mesh.normals()[t] * mesh.areas()[t];
            }
        }
        let (lo, hi) = mesh.bounding_box();
        Self {
            mesh,
            vertex_normals: n.into_iter().map(|v| v.normalize()).collect(),
            reach: (hi - lo).norm(),
        }
    }

    /// The closest point of the surface to `p` and the outward normal there, interpolated
    /// from the vertices.
    pub(super) fn closest(&self, p: &Point3<f64>) -> (Point3<f64>, Vector3<f64>) {
        let (q, t) = self.mesh.closest_point(p);
        (q, self.normal_at(&q, t))
    }

    /// Where the line through `p` (near the part) along the unit vector `along` meets the
    /// surface first, coming from beyond the part (as a view along `along` sees it); None
    /// if it misses.
    pub(super) fn along(
        &self,
        p: &Point3<f64>,
        along: &Vector3<f64>,
    ) -> Option<(Point3<f64>, Vector3<f64>)> {
        let origin = p - along * self.reach;
        let (t, tri) = self.mesh.cast_ray(&origin, along, 2.0 * self.reach)?;
        let q = origin + along * t;
        Some((q, self.normal_at(&q, tri)))
    }

    /// The vertex normals of triangle `t` interpolated at its point `q` (barycentric).
    fn normal_at(&self, q: &Point3<f64>, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.mesh.triangle(t);
        let tri = self.mesh.triangles()[t];
        let (v0, v1, v2) = (b - a, c - a, q.coords - a.coords);
        let (d00, d01, d11, d20, d21) = (
            v0.dot(&v0),
            v0.dot(&v1),
            v1.dot(&v1),
            v2.dot(&v0),
            v2.dot(&v1),
        );
        let den = d00 * d11 - d01 * d01;
        let (wb, wc) = ((d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den);
        let vn = &self.vertex_normals;
        let n = vn[tri[0] as usize] * (1.0 - wb - wc)
            + vn[tri[1] as usize] * wb
            + vn[tri[2] as usize] * wc;
        n.normalize()
    }
}
