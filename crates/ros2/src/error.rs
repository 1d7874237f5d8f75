//! What can go wrong writing or reading a bag.

use std::path::PathBuf;

/// A bag error, naming the file, topic or message at fault.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: MCAP: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{path} exists already: a bag is a new folder (nothing is overwritten)")]
    Exists { path: PathBuf },
    #[error("topic `{topic}`: {what}")]
    Topic { topic: String, what: String },
    #[error("CDR of {type_name}: {what}")]
    Cdr { type_name: String, what: String },
}

/// A result of this crate.
pub type Result<T> = std::result::Result<T, Ros2Error>;
