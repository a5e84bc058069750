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
    /// A training run's settings do not fit its data, its network or the run it resumes.
    #[error("{setting}: {reason}")]
    Run {
        /// The setting at fault.
        setting: RunSetting,
        /// What is wrong.
        reason: String,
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

impl Error {
    /// An [`Error::Run`].
    pub(crate) fn unfit(setting: RunSetting, reason: impl Into<String>) -> Self {
        Self::Run { setting, reason: reason.into() }
    }
}

/// The setting of a [`TrainingRunConfig`](crate::train::TrainingRunConfig) that an
/// [`Error::Run`] is about (the CLI names its flag).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunSetting {
    /// The datasets (`sets`) and the network's heads for them.
    Dataset,
    /// A dataset's dense head (`DataSettings::dense`).
    Dense,
    /// A dataset's augmentation (`DataSettings::augment`).
    Augmentation,
    /// The counts that must be at least 1: batch size, epochs, validation interval, stride.
    Counts,
    /// The batch size for the data.
    BatchSize,
    /// The cap on the training batches of an epoch.
    TrainBatches,
    /// The run to resume (`resume`, its state file).
    Resume,
    /// The COCO AP validation (`val_coco_ap`).
    ValCocoAp,
}

impl std::fmt::Display for RunSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Dataset => "dataset",
            Self::Dense => "dense head",
            Self::Augmentation => "augmentation",
            Self::Counts => "batch size, epochs, validation interval and stride",
            Self::BatchSize => "batch size",
            Self::TrainBatches => "training batches",
            Self::Resume => "resume",
            Self::ValCocoAp => "COCO AP validation",
        })
    }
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
