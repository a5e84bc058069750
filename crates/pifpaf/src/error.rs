//! The one error type of the core crate.

use std::path::PathBuf;

/// Everything that can go wrong in the core crate, with the file, array or value it concerns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said (shown in the message, so not a `source`).
        error: std::io::Error,
    },
    /// A JSON document did not parse or did not have the expected structure.
    #[error("{path}: malformed JSON: {error}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What serde_json said, with line and column (shown in the message).
        error: serde_json::Error,
    },
    /// An `.npz` archive or one of its `.npy` arrays could not be read.
    #[error("{path}: {reason}")]
    Npz {
        /// The archive.
        path: PathBuf,
        /// What went wrong, naming the array where it concerns one.
        reason: String,
    },
    /// A field array has the wrong shape for the head it is bound to.
    #[error("{what}: expected shape {expected}, got {got:?}")]
    Shape {
        /// The head or array.
        what: String,
        /// The expected shape, in words (e.g. `(17, 5, H, W)`).
        expected: String,
        /// The shape found.
        got: Vec<usize>,
    },
    /// A field holds a value that is not finite where the decoder reads it.
    #[error("{what}: non-finite value {value} at {index:?}")]
    NonFinite {
        /// The head or array.
        what: String,
        /// The offending value.
        value: f32,
        /// Its index.
        index: Vec<usize>,
    },
    /// A configuration or input value is outside its valid range.
    #[error("invalid {what}: {reason}")]
    Invalid {
        /// The value's name.
        what: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A checkpoint could not be read.
    #[error("{path}: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An image could not be decoded.
    #[error("{path}: cannot decode the image: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What the decoder said.
        reason: String,
    },
    /// A video could not be read or written: the `ffmpeg` program is missing or failed on it,
    /// or its stream ended inside a frame.
    #[error("{path}: {reason}")]
    Video {
        /// The video file or image directory (`<stdin>` for standard input).
        path: PathBuf,
        /// What went wrong, with ffmpeg's own message where it gave one.
        reason: String,
    },
    /// A raw dataset file (an XML or keypoint text annotation, a split list) is missing a part or
    /// has a value that a dataset conversion cannot use.
    #[error("{path}: {reason}")]
    Dataset {
        /// The file or directory.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A dataset spec file ([`crate::metadata::custom`]) is malformed or describes an
    /// inconsistent pose.
    #[error("{path}: dataset spec: {reason}")]
    Spec {
        /// The spec file.
        path: PathBuf,
        /// What is wrong with it, naming the key.
        reason: String,
    },
    /// The COCO evaluation could not run.
    #[error("COCO evaluation: {0}")]
    Eval(String),
}

/// The core crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Self::Io { path: path.into(), error }
    }

    /// A JSON error on `path`.
    pub fn json(path: impl Into<PathBuf>, error: serde_json::Error) -> Self {
        Self::Json { path: path.into(), error }
    }

    /// A raw dataset error on `path`.
    pub fn dataset(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Dataset { path: path.into(), reason: reason.into() }
    }

    /// A video error on `path`.
    pub fn video(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Video { path: path.into(), reason: reason.into() }
    }

    /// An invalid value.
    pub fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Invalid { what: what.into(), reason: reason.into() }
    }
}
