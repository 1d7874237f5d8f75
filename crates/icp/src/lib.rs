//! Model-based ICP for registering 2D line-scanner profiles (or any point set) to a
//! triangle mesh, after thesis chapter 3. Needs only the mesh crate (re-exported: [`Mesh`]):
//! give it vertices, triangles and points.
//!
//! - [`Target::new`]: a kd-tree (kiddo) over the centroids and walking bounds on top of a
//!   shared [`Mesh`] (normals, centroids, adjacency, and the BVH of the exact variants on
//!   their first use or by [`Target::prepare_exact`]).
//! - [`register`]: the iteration of §3.2.5 with the variants of §3.4 ([`Variant`]) and ours,
//!   termination (3.19)-(3.21), warm start (3.27)-(3.28), optional outlier handling, and a
//!   [`Registration`] with status, residual and the conditioning of the problem.
//!
//! ```
//! use nalgebra::{Isometry3, Point3, Vector3};
//! use scanservo_icp::{register, IcpParams, Target, Variant, Workspace};
//! // A unit tetrahedron-like target: the four faces of a simplex.
//! use scanservo_icp::Mesh;
//! let v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
//! let t = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
//! let mesh = Mesh::new(v.map(Point3::from).to_vec(), t).unwrap();
//! let target = Target::new(mesh).unwrap();
//! let truth = Isometry3::new(Vector3::new(0.002, -0.001, 0.001), Vector3::new(0.01, 0.0, -0.01));
//! let pts: Vec<Point3<f64>> = (0..200).map(|i| {
//!     let (a, b) = ((i % 14) as f64 / 15.0, (i / 14) as f64 / 15.0);
//!     let on = match i % 3 {
//!         0 => Point3::new(a * (1.0 - b), b, 0.0),
//!         1 => Point3::new(0.0, a * (1.0 - b), b),
//!         _ => Point3::new(b, 0.0, a * (1.0 - b)),
//!     };
//!     truth.inverse() * on
//! }).collect();
//! let params = IcpParams {
//!     max_iterations: 20,
//!     min_step_translation: 1e-12,
//!     min_step_rotation: 1e-12,
//!     ..IcpParams::with_variant(Variant::ExactPointToPlane)
//! };
//! let mut ws = Workspace::new();
//! let r = register(&target, &pts, &Isometry3::identity(), &params, &mut ws).unwrap();
//! assert!((r.transform.translation.vector - truth.translation.vector).norm() < 1e-9);
//! ```
#![warn(missing_docs)]

mod closest;
mod error;
mod pairs;
mod params;
mod register;
mod target;

pub use closest::{Feature, closest_point_on_triangle};
pub use error::{IcpError, Result};
pub use params::{IcpParams, RobustKernel, Variant};
pub use register::{
    Direction, Registration, RejectReason, Status, Workspace, register, register_from,
    register_resumed, rotation_metric, translation_metric,
};
pub use scanservo_mesh::{Mesh, MeshError};
pub use target::Target;
