//! The one error type of the network crate.

use std::path::PathBuf;

/// Everything that can go wrong building or running a network, with the file and module it
/// concerns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading the checkpoint or an input failed in the core crate.
    #[error(transparent)]
    Core(#[from] pifpaf::Error),
    /// The checkpoint's modules do not form a network this crate builds.
    #[error("{path}: {module}: {reason}")]
    Architecture {
        /// The checkpoint file.
        path: PathBuf,
        /// The module path, e.g. `base_net.stage2.0.branch2`.
        module: String,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint name could not be resolved to a file.
    #[error("checkpoint {checkpoint}: {reason}")]
    Checkpoint {
        /// What `--checkpoint` said.
        checkpoint: String,
        /// What is wrong, and how to pass a local file.
        reason: String,
    },
    /// Training cannot go on: targets that do not fit the heads, a loss that is not finite.
    #[error("training: {0}")]
    Training(String),
    /// A device name this build has no device for, or devices that cannot train together.
    #[error("{0}")]
    Device(String),
    /// An input tensor does not fit the network.
    #[error("{what}: {reason}")]
    Input {
        /// The input, e.g. `input.npy`.
        what: String,
        /// What is wrong.
        reason: String,
    },
}

/// The network crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
