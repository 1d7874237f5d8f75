//! The triangle mesh that scanner and ICP of scanservo share.
//!
//! - [`Mesh`]: validated triangles (one policy: non-finite vertices and bad indices are
//!   errors, zero-area triangles are dropped, an inward closed surface is flipped, all
//!   recorded in [`MeshReport`]) with normals (2.13), centroids (2.14), areas and mass
//!   properties; its [`Topology`] and parry BVH are built once, on first use.
//! - Loaders for STL, OBJ and PLY ([`Mesh::load`]), a binary STL writer ([`Mesh::save_stl`])
//!   and the generated default workpiece ([`Mesh::workpiece`]).
//!
//! ```
//! use nalgebra::Point3;
//! use scanservo_mesh::Mesh;
//! let v = vec![
//!     Point3::new(0.0, 0.0, 0.0),
//!     Point3::new(1.0, 0.0, 0.0),
//!     Point3::new(0.0, 1.0, 0.0),
//!     Point3::new(0.0, 0.0, 1.0),
//! ];
//! // A closed surface given inward is flipped as a whole.
//! let mesh = Mesh::new(v, vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]).unwrap();
//! assert!(mesh.report().flipped);
//! assert!((mesh.volume() - 1.0 / 6.0).abs() < 1e-15);
//! let (q, _) = mesh.closest_point(&Point3::new(0.2, 0.2, -1.0));
//! assert!((q - Point3::new(0.2, 0.2, 0.0)).norm() < 1e-12);
//! assert_eq!(mesh.topology().ring(0).len(), 3);
//! ```
#![warn(missing_docs)]

mod error;
mod io;
mod mesh;
mod topology;
mod workpiece;

pub use error::{MeshError, Result};
pub use io::MeshFormat;
pub use mesh::{MassProperties, Mesh, MeshReport};
pub use topology::{NO_NEIGHBOUR, Topology};
pub use workpiece::{Tessellation, WorkpieceParams};
