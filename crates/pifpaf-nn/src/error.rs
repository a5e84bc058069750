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
        /// The checkpoint as given: a path, a URL or a published name.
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
    /// The network lacks a head that a decoder needs.
    #[error("checkpoint heads: no {kind}")]
    MissingHead {
        /// The head that is missing.
        kind: HeadKind,
    },
    /// Tracking a sequence's frames failed.
    #[error("{}: {error}", path.display())]
    InSequence {
        /// The sequence file.
        path: PathBuf,
        /// What failed.
        error: Box<Error>,
    },
    /// An input tensor does not fit the network.
    #[error("{what}: {reason}")]
    Input {
        /// The input, e.g. `input.npy`.
        what: String,
        /// What is wrong.
        reason: String,
    },
}

/// A head a decoder looks for, as [`Error::MissingHead`] names it: openpifpaf's decoders take
/// the first CIF head and the heads that follow it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadKind {
    /// A CIF head.
    Cif,
    /// A CAF head right after the CIF head.
    Caf,
    /// The dense-connection CAF head `caf25` (openpifpaf's `--dense-connections`).
    DenseCaf,
    /// A TCAF head right after the CAF head: only tracking networks have one.
    Tcaf,
}

impl std::fmt::Display for HeadKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Cif => "CIF head",
            Self::Caf => "CAF head after the CIF head",
            Self::DenseCaf => "dense-connection CAF head caf25",
            Self::Tcaf => "TCAF head after the CAF head: this is not a tracking network",
        })
    }
}

/// The network crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
