//! pifpaf-nn: OpenPifPaf's networks in burn — the base networks (ShuffleNetV2K, ResNet), the
//! composite-field heads, and the import of openpifpaf's published checkpoints without
//! executing pickle code.
//!
//! The modules mirror the PyTorch module tree and are built from the checkpoint's own module
//! graph: every hyper-parameter (strides, paddings, groups, epsilons) is read as saved.
//!
//! Data flows one way: a checkpoint ([`zoo`], [`Network`]) on a [`Device`] ([`DeviceName`]);
//! images through the preprocessing, the network ([`Shell`]: base network and heads) and the
//! decoder bound to its heads ([`PoseDecoder`]) — all three together a [`Predictor`], for
//! single images or streams; video frames through a [`Tracker`]; a dataset's images through
//! an [`Evaluator`] and the dataset's metric; and for training a [`TrainingRun`] (epochs,
//! log, checkpoints, validation, resume) over the composite [`loss`] and the step
//! [`train::Trainer`].
//!
//! Poses on an image with the detector fixture (a ShuffleNetV2K16 whose heads were fitted to six
//! coco-mini images), as `pifpaf predict` gives them:
//!
//! ```
//! use pifpaf_nn::{DeviceName, Predictor, PredictorConfig};
//!
//! let checkpoint = "../../../shared/reference/fixtures/detector/shufflenetv2k16-detector.pkl";
//! let config = PredictorConfig {
//!     checkpoint: checkpoint.into(),
//!     device: DeviceName::Cpu,
//!     long_edge: Some(321),
//!     ..PredictorConfig::default()
//! };
//! let predictor = Predictor::new(&config)?;
//! let image = "../../../shared/data/coco-mini/train2017/000000000790.jpg";
//! let prediction = predictor.predict(&pifpaf::preprocess::read_image(image.as_ref())?)?;
//! assert!(!prediction.poses.is_empty());
//! for pose in &prediction.poses {
//!     println!("{:.3}: {:?}", pose.score, pose.bbox());
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod device;
mod error;
pub mod evaluator;
pub mod factory;
pub mod head;
mod inference;
pub mod layers;
mod loader;
pub mod loss;
pub mod model;
mod pipeline;
pub mod predictor;
pub mod profile;
pub mod resnet;
pub mod shufflenetv2k;
pub mod tracker;
pub mod tracking;
pub mod train;
pub mod zoo;

pub use burn::tensor::{Device, Tensor, TensorData};
pub use device::DeviceName;
pub use error::{Error, HeadKind, Result, RunSetting};
pub use evaluator::{Evaluated, Evaluator, EvaluatorConfig, PoseTrackConfig, PoseTrackEvaluated, PoseTrackEvaluator};
pub use inference::DeviceFields;
pub use model::{Head, LoadOptions, Network, Shell};
pub use predictor::{PoseDecoder, Prediction, Predictions, Predictor, PredictorConfig, Timing};
pub use tracker::{TrackedFrame, Tracker, TrackerConfig};
pub use train::{NetworkSource, TrainingProgress, TrainingRun, TrainingRunConfig, TrainingSummary};
