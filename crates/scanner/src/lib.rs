//! The 2D laser line scanner of scanservo.
//!
//! - [`LineScanner`]: the scanCONTROL 2600-100 model of thesis §2.3 with Table 2.2's
//!   defaults ([`ScannerParams`]); [`LineScanner::scan`] gives a [`Profile`] of a [`Mesh`]
//!   at a pose (through the mesh's BVH, built on the first scan or by [`Mesh::prepare`]),
//!   [`LineScanner::scan_into`] of a whole scene.
//! - [`Mesh`] and its loaders and generator are `scanservo-mesh`'s, re-exported here.
//!
//! ```
//! use scanservo_scanner::{LineScanner, Mesh, ScannerParams, WorkpieceParams};
//! use nalgebra::{Isometry3, Vector3};
//! let params = WorkpieceParams { triangles: 5_000, ..Default::default() };
//! let mesh = Mesh::workpiece_with(&params).unwrap();
//! let scanner = LineScanner::new(ScannerParams::default()).unwrap();
//! // Sensor 240 mm above the top, looking down: S's y axis is -z of O (Rx(-90 deg)).
//! let iso_o_s = Isometry3::new(
//!     Vector3::new(0.0, 0.0, 0.112 + 0.24),
//!     Vector3::x() * -std::f64::consts::FRAC_PI_2,
//! );
//! let profile = scanner.scan_exact(&mesh, &iso_o_s.inverse()).unwrap();
//! assert!(profile.num_valid() > 500);
//! ```
#![warn(missing_docs)]

mod error;
mod scan;

pub use error::{Result, ScannerError};
pub use scan::{BeamStatus, LineScanner, Profile, ScannerParams};
pub use scanservo_mesh::{
    MassProperties, Mesh, MeshError, MeshFormat, MeshReport, Tessellation, WorkpieceParams,
};
