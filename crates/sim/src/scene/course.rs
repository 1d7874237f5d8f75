//! The course on the workpiece's surface: points marched along `[path] direction` from its
//! start, projected onto the mesh, with normals interpolated from the vertices (§5.1.1).

use nalgebra::{Point3, Vector3};
use scanservo_control::Path;
use scanservo_scanner::Mesh;

use crate::error::{Result, SimError};
use crate::scenario::Scenario;

/// The course of `scenario` on `mesh`: closest points on the mesh, normals interpolated
/// from the vertices.
pub(super) fn course(scenario: &Scenario, mesh: &Mesh) -> Result<Path> {
    let vn = vertex_normals(mesh);
    let project = |p: &Point3<f64>| {
        let (q, t) = mesh.closest_point(p);
        let q = q.coords;
        let [a, b, c] = mesh.triangle(t);
        let tri = mesh.triangles()[t];
        // Barycentric weights of q in its triangle.
        let (v0, v1, v2) = (b - a, c - a, q - a.coords);
        let (d00, d01, d11, d20, d21) = (
            v0.dot(&v0),
            v0.dot(&v1),
            v1.dot(&v1),
            v2.dot(&v0),
            v2.dot(&v1),
        );
        let den = d00 * d11 - d01 * d01;
        let (wb, wc) = ((d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den);
        let n = vn[tri[0] as usize] * (1.0 - wb - wc)
            + vn[tri[1] as usize] * wb
            + vn[tri[2] as usize] * wc;
        Some((Point3::from(q), n.normalize()))
    };
    let pc = &scenario.path;
    Path::on_surface(
        &Point3::from(Vector3::from(pc.start)),
        &Vector3::from(pc.direction),
        scenario.trajectory.length,
        pc.spacing,
        project,
    )
    .map_err(SimError::part("the course"))
}

/// Smooth normals at mesh vertices (area-weighted face normals), for the path's frames.
fn vertex_normals(mesh: &Mesh) -> Vec<Vector3<f64>> {
    let mut n = vec![Vector3::zeros(); mesh.vertices().len()];
    for (t, tri) in mesh.triangles().iter().enumerate() {
        for &v in tri {
            n[v as usize] += mesh.normals()[t] * mesh.areas()[t];
        }
    }
    n.into_iter().map(|v| v.normalize()).collect()
}
