//! Errors of the ICP crate.

use thiserror::Error;

/// Invalid input to [`crate::Target::new`] or [`crate::register`].
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum IcpError {
    /// The target has no triangle.
    #[error("the target mesh is empty")]
    EmptyTarget,
    /// A vertex coordinate is NaN or infinite.
    #[error("target vertex {0} is not finite")]
    NonFiniteVertex(usize),
    /// A triangle refers to a missing vertex.
    #[error("target triangle {triangle} refers to vertex {vertex}, but there are {count} vertices")]
    IndexOutOfRange {
        /// Triangle index.
        triangle: usize,
        /// Bad vertex index.
        vertex: usize,
        /// Number of vertices.
        count: usize,
    },
    /// A triangle with zero area (its normal is undefined).
    #[error("target triangle {0} has zero area")]
    DegenerateTriangle(usize),
    /// A source point is NaN or infinite.
    #[error("source point {0} is not finite")]
    NonFinitePoint(usize),
    /// The initial guess is not a finite rigid transform.
    #[error("the initial guess is not finite")]
    NonFiniteGuess,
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
