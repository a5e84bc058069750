//! openpifpaf's evaluation loop (`python -m openpifpaf.eval`) on a COCO-format dataset: the
//! images its `annotation_filter` keeps, its eval preprocessing, at most 20 poses per image, a
//! placeholder pose for an image without any (so that pycocotools scores it), and the dataset's
//! metric — COCO's keypoint AP (hotcoco, pycocotools' numbers) with the dataset's sigmas, or
//! CrowdPose's own. PoseTrack's sequences: [`PoseTrackEvaluator`].
//!
//! ```no_run
//! use pifpaf::metadata::{Dataset, KeypointMetric};
//! use pifpaf_nn::{Evaluator, EvaluatorConfig, LoadOptions, Network};
//!
//! let device = pifpaf_nn::DeviceName::Cpu.device()?;
//! let network = Network::from_checkpoint("model.pkl".as_ref(), &device, LoadOptions::default())?;
//! let evaluator = Evaluator::new(network, &EvaluatorConfig::new(Dataset::COCOKP)?)?;
//! let evaluated = evaluator.evaluate(&mut |_done, _total| {})?;
//! println!("{}", evaluated.table);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::PathBuf;
use std::time::{Duration, Instant};

use pifpaf::annotation::CocoKeypointResult;
use pifpaf::dataset::coco::CocoKeypoints;
use pifpaf::decoder::CifCafConfig;
use pifpaf::eval::{KeypointEvalParams, MetricEvaluator, MetricStats};
use pifpaf::metadata::{Dataset, KeypointMetric};
use pifpaf::preprocess::Preprocess;

use crate::{Error, Network, Predictor, Result};

mod posetrack;

pub use posetrack::{PoseTrackConfig, PoseTrackEvaluated, PoseTrackEvaluator};

/// Poses scored per image (openpifpaf's `max_per_image`).
pub const MAX_PER_IMAGE: usize = 20;

/// What [`Evaluator::new`] evaluates a network on, and how (openpifpaf's eval arguments).
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluatorConfig {
    /// The dataset, whose keypoints, sigmas and metric count.
    pub dataset: Dataset,
    /// Its annotations, a COCO keypoint file.
    pub annotations: PathBuf,
    /// The folder of its images.
    pub image_dir: PathBuf,
    /// Rescale the long edge to this many pixels (`None`: the images as they are).
    pub long_edge: Option<u32>,
    /// Images per network batch; above 1 needs `long_edge` (images are padded to a square).
    pub batch_size: usize,
    /// Only the first N images the filter keeps.
    pub n_images: Option<usize>,
    /// An image needs this many annotated people (openpifpaf's `--min-kp-anns`).
    pub min_kp_anns: usize,
    /// The decoder's settings.
    pub decoder: CifCafConfig,
    /// Also read the dense-connection CAF head `caf25`.
    pub dense_connections: bool,
}

impl EvaluatorConfig {
    /// openpifpaf's defaults for `dataset`: its data module's annotation file, image folder
    /// and eval long edge (relative to the working directory, as openpifpaf's), batch size 1,
    /// every image with a person, the default decoder. PoseTrack is evaluated on sequences
    /// instead ([`PoseTrackEvaluator`]), and is an error here.
    pub fn new(dataset: Dataset) -> Result<Self> {
        let Some(defaults) = dataset.evaluation() else {
            return Err(Error::Input {
                what: format!("dataset {dataset}"),
                reason: match dataset.frame_pairs() {
                    true => "a tracking dataset, evaluated on sequences".into(),
                    false => "its spec has no [evaluation]".into(),
                },
            });
        };
        let (annotations, image_dir, long_edge) = (defaults.annotations, defaults.image_dir, defaults.long_edge);
        Ok(Self {
            dataset,
            annotations: annotations.into(),
            image_dir: image_dir.into(),
            long_edge,
            batch_size: 1,
            n_images: None,
            min_kp_anns: 1,
            decoder: CifCafConfig::default(),
            dense_connections: false,
        })
    }
}

/// A network ready to be evaluated on a dataset's images: the predictor, the images and the
/// metric with its ground truth.
pub struct Evaluator {
    predictor: Predictor,
    metric: MetricEvaluator,
    /// The images evaluated: their ids and files.
    image_ids: Vec<u64>,
    paths: Vec<PathBuf>,
    /// Keypoints per pose, for the placeholder.
    keypoints: usize,
}

/// A network's evaluation.
#[derive(Debug, Clone)]
pub struct Evaluated {
    /// The metric's numbers (openpifpaf's `stats`).
    pub stats: Vec<f64>,
    /// Their names (openpifpaf's `text_labels`).
    pub names: Vec<&'static str>,
    /// The metric's table, as pycocotools prints it.
    pub table: String,
    /// The poses scored, in the COCO results format, placeholders included.
    pub results: Vec<CocoKeypointResult>,
    /// The images evaluated.
    pub n_images: usize,
    /// Time in the network, in the decoder, and in all (openpifpaf's `nn_time`,
    /// `decoder_time`, `total_time`).
    pub nn_time: Duration,
    /// See `nn_time`.
    pub decoder_time: Duration,
    /// See `nn_time`.
    pub total_time: Duration,
}

impl Evaluator {
    /// Reads the ground truth, selects the images (people not in crowds, `min_kp_anns` of them
    /// with a labelled keypoint, as openpifpaf's `CocoDataset` with `annotation_filter`), and
    /// binds the decoder to the network's heads.
    pub fn new(network: Network, config: &EvaluatorConfig) -> Result<Self> {
        let pose = config.dataset.pose();
        let annotations = &config.annotations;
        let coco = CocoKeypoints::open(annotations, 1, pose.keypoints.len())?;
        let mut images = coco.images_with_people(config.min_kp_anns);
        if let Some(n) = config.n_images {
            images.truncate(n);
        }
        if images.is_empty() {
            return Err(Error::Input {
                what: annotations.display().to_string(),
                reason: format!("no image has {} annotated people", config.min_kp_anns.max(1)),
            });
        }
        let image_ids: Vec<u64> = images.iter().map(|image| image.id).collect();
        let paths = images.iter().map(|image| config.image_dir.join(&image.file_name)).collect();
        let params = KeypointEvalParams { image_ids: Some(image_ids.clone()), ..KeypointEvalParams::default() }
            .with_f32_sigmas(pose.sigmas);
        let metric = MetricEvaluator::new(
            config.dataset.evaluation().map_or(KeypointMetric::Coco, |e| e.metric),
            annotations,
            &params,
        )?;
        let decoder = network.decoder(config.decoder.clone(), config.dense_connections)?;
        let padding = Preprocess::padding(config.long_edge, config.batch_size)?;
        let preprocess = Preprocess::eval(config.long_edge, padding)?;
        let predictor = Predictor::from_parts(network, preprocess, decoder, config.batch_size)?;
        Ok(Self { predictor, metric, image_ids, paths, keypoints: pose.keypoints.len() })
    }

    /// The number of images [`evaluate`](Self::evaluate) runs on.
    pub fn n_images(&self) -> usize {
        self.paths.len()
    }

    /// Predicts every image (the pipeline of [`Predictor::predict_paths`]), calling
    /// `progress(images done, images in all)` after each, and scores the poses.
    pub fn evaluate(&self, progress: &mut dyn FnMut(usize, usize)) -> Result<Evaluated> {
        let mut results: Vec<CocoKeypointResult> = Vec::new();
        let (mut nn_time, mut decoder_time) = (Duration::ZERO, Duration::ZERO);
        let started = Instant::now();
        for (done, (index, prediction)) in self.predictor.predict_paths(self.paths.clone(), false).enumerate() {
            let prediction = prediction?;
            nn_time += prediction.timing.network;
            decoder_time += prediction.timing.decoder;
            let image_id = self.image_ids[index];
            let before = results.len();
            results.extend(prediction.poses.iter().take(MAX_PER_IMAGE).map(|p| p.to_coco_result(image_id)));
            if results.len() == before {
                // openpifpaf's placeholder, so that pycocotools scores the image
                results.push(CocoKeypointResult {
                    image_id,
                    category_id: 1,
                    keypoints: vec![0.0; 3 * self.keypoints],
                    score: 0.001,
                    bbox: Some([0.0, 0.0, 1.0, 1.0]),
                });
            }
            progress(done + 1, self.paths.len());
        }
        let total_time = started.elapsed();
        let MetricStats { stats, names, table } = self.metric.evaluate(&results)?;
        let names = names.to_vec();
        let n_images = self.paths.len();
        Ok(Evaluated { stats, names, table, results, n_images, nn_time, decoder_time, total_time })
    }
}
