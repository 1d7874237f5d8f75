//! Errors of the simulation crate.

use thiserror::Error;

/// What can stop a run.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    /// The scenario is invalid; the message names the key.
    #[error("config: {0}")]
    Config(String),
    /// Building the scene failed (mesh, URDF, path, IK).
    #[error("setup: {0}")]
    Setup(String),
    /// The run failed at a time; the records up to then are kept.
    #[error("run failed at t = {time:.4} s: {reason}")]
    Failed {
        /// Simulated time (s).
        time: f64,
        /// What happened.
        reason: String,
    },
    /// Interrupted by the caller.
    #[error("interrupted at t = {0:.3} s")]
    Interrupted(f64),
    /// Writing output failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, SimError>;
