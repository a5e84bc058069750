//! `--dataset-spec FILE`: a dataset of one's own keypoints ([`pifpaf::metadata::custom`]) for
//! `train` and `eval`, named on `--dataset` by the spec's `name` (`custom` unless it says
//! otherwise). Networks trained on it carry its pose in their heads, so `predict` and `video`
//! need no spec.

use std::path::PathBuf;

use anyhow::{Context, Result};
use pifpaf::metadata::Dataset;

/// The dataset spec flag.
#[derive(Debug, Clone, clap::Args)]
pub struct DatasetSpecArgs {
    /// A dataset of your own keypoints: a TOML file with its keypoints, skeleton, sigmas, flip
    /// pairs and COCO-format annotation files; `--dataset` names it by the file's `name`
    /// (`custom` by default).
    #[arg(long, value_name = "FILE")]
    dataset_spec: Option<PathBuf>,
}

impl DatasetSpecArgs {
    /// The dataset of `--dataset-spec`, if given.
    pub fn read(&self) -> Result<Option<Dataset>> {
        self.dataset_spec.as_deref().map(|path| Dataset::from_spec_file(path).context("--dataset-spec")).transpose()
    }

    /// The dataset `name`: the spec's, where it has that name, else a built-in one.
    pub fn dataset(&self, name: &str) -> Result<Dataset> {
        match self.read()? {
            Some(custom) if custom.name() == name => Ok(custom),
            _ => name.parse().context("--dataset"),
        }
    }
}
