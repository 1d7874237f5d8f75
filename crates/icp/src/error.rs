//! Errors of the ICP crate.

use thiserror::Error;

/// Invalid input to [`crate::register`], or a [`crate::Target`] that could not be built
/// (the mesh itself is validated by [`crate::Mesh::new`]).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum IcpError {
    /// A source point is NaN or infinite.
    #[error("source point {0} is not finite")]
    NonFinitePoint(usize),
    /// The initial guess is not a finite rigid transform.
    #[error("the initial guess is not finite")]
    NonFiniteGuess,
    /// The sensor origin of [`crate::register_from`] is NaN or infinite.
    #[error("the sensor origin is not finite")]
    NonFiniteSensorOrigin,
    /// The variant needs the points' sensor origin: [`crate::register_from`].
    #[error("the ICP variant `{0}` needs the sensor origin of the points (register_from)")]
    NeedsSensorOrigin(&'static str),
    /// A parameter outside its range.
    #[error("invalid ICP parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Name.
        name: &'static str,
        /// Value.
        value: f64,
        /// Valid range.
        reason: &'static str,
    },
    /// The kd-tree or BVH could not be built.
    #[error("acceleration structure could not be built: {0}")]
    Build(String),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, IcpError>;
