//! Errors of the scanner crate.

use thiserror::Error;

/// Invalid scanner parameters or poses (mesh errors are [`scanservo_mesh::MeshError`]).
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ScannerError {
    /// A parameter outside its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The valid range.
        reason: &'static str,
    },
    /// A pose with non-finite entries.
    #[error("the pose `{0}` is not finite")]
    NonFinitePose(&'static str),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, ScannerError>;
