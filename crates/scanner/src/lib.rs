//! Triangle meshes and the 2D laser line scanner of scanservo.
//!
//! - [`Mesh`]: validated triangles with normals, centroids, areas and mass properties;
//!   loaders for STL, OBJ and PLY ([`Mesh::load`]), a binary STL writer
//!   ([`Mesh::save_stl`]) and the generated default workpiece ([`Mesh::workpiece`]).
//! - [`LineScanner`]: the scanCONTROL 2600-100 model of thesis §2.3 with Table 2.2's
//!   defaults ([`ScannerParams`]); [`LineScanner::scan`] gives a [`Profile`] of a
//!   [`ScanTarget`] at a pose, [`LineScanner::scan_into`] of a whole scene.
//!
//! ```
//! use scanservo_scanner::{LineScanner, Mesh, ScanTarget, ScannerParams, WorkpieceParams};
//! use nalgebra::{Isometry3, Vector3};
//! let params = WorkpieceParams { triangles: 5_000, ..Default::default() };
//! let mesh = Mesh::workpiece_with(&params).unwrap();
//! let target = ScanTarget::new(mesh).unwrap();
//! let scanner = LineScanner::new(ScannerParams::default()).unwrap();
//! // Sensor 240 mm above the top, looking down: S's y axis is -z of O (Rx(-90 deg)).
//! let iso_o_s = Isometry3::new(
//!     Vector3::new(0.0, 0.0, 0.112 + 0.24),
//!     Vector3::x() * -std::f64::consts::FRAC_PI_2,
//! );
//! let profile = scanner.scan_exact(&target, &iso_o_s.inverse()).unwrap();
//! assert!(profile.num_valid() > 500);
//! ```
#![warn(missing_docs)]

mod error;
mod io;
mod mesh;
mod scan;
mod workpiece;

pub use error::{Result, ScannerError};
pub use io::MeshFormat;
pub use mesh::{MassProperties, Mesh, MeshReport};
pub use scan::{BeamStatus, LineScanner, Profile, ScanTarget, ScannerParams};
pub use workpiece::{Tessellation, WorkpieceParams};
