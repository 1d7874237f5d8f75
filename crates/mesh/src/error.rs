//! Errors of the mesh crate.

use thiserror::Error;

/// Everything that can go wrong loading, generating or validating a mesh.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum MeshError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A mesh file could not be parsed.
    #[error("{path}: not a valid {format} file: {message}")]
    Parse {
        /// The file (or `<bytes>`).
        path: String,
        /// STL, OBJ or PLY.
        format: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A file extension the loaders do not know.
    #[error("{path}: unknown mesh format (expected .stl, .obj or .ply)")]
    UnknownFormat {
        /// The file.
        path: String,
    },
    /// The mesh has no triangle left.
    #[error("the mesh is empty ({reason})")]
    EmptyMesh {
        /// Why.
        reason: String,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {index} has a non-finite coordinate {value:?}")]
    NonFiniteVertex {
        /// Vertex index.
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {vertex}, but the mesh has {count} vertices")]
    IndexOutOfRange {
        /// Triangle index.
        triangle: usize,
        /// The bad vertex index.
        vertex: usize,
        /// Number of vertices.
        count: usize,
    },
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
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, MeshError>;
