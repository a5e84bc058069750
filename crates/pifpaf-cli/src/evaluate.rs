//! `pifpaf eval`: a checkpoint over a dataset's validation images and the dataset's metric, as
//! `python -m openpifpaf.eval` (its image selection, eval preprocessing, 20 poses per image,
//! its placeholder pose for images without any, `OUT.stats.json` and `--write-predictions`);
//! PoseTrack's sequences in [`crate::evaluate_posetrack`].

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::dataset::coco::CocoKeypoints;
use pifpaf::decoder::CifCafConfig;
use pifpaf::eval::crowdpose::CrowdPoseEvaluator;
use pifpaf::eval::{CocoKeypointResult, KeypointEvalParams, KeypointEvaluator};
use pifpaf::metadata::Dataset;
use pifpaf::preprocess::Preprocess;
use pifpaf_nn::{Network, Predictor};

use crate::decoder_args::DecoderArgs;
use crate::network::NetworkArgs;

/// Poses scored per image (openpifpaf's `max_per_image`).
const MAX_PER_IMAGE: usize = 20;

/// Evaluate a checkpoint on a dataset's validation images.
///
/// Prints the metric table and the time per image, and writes `OUT.stats.json` (openpifpaf's
/// keys: `stats`, `text_labels`, `dataset`, `checkpoint`, `n_images`, `decoder_time`,
/// `nn_time`, `total_time`, `version`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset: `cocokp`, `crowdpose` (CrowdPose's own metric), `apollo-24`, `apollo-66`,
    /// `animal`, or `posetrack2018` (a tracking network over each sequence, poseval's AP and
    /// MOTA).
    #[arg(long, default_value = "cocokp")]
    dataset: Dataset,
    #[command(flatten)]
    network: NetworkArgs,
    /// The annotations (default: openpifpaf's path for the dataset).
    #[arg(long, visible_aliases = ["cocokp-val-annotations", "crowdpose-val-annotations", "apollo-val-annotations", "animal-val-annotations"])]
    val_annotations: Option<PathBuf>,
    /// The image directory (default: openpifpaf's path for the dataset).
    #[arg(long, visible_aliases = ["cocokp-val-image-dir", "crowdpose-image-dir", "apollo-val-image-dir", "animal-val-image-dir"])]
    val_image_dir: Option<PathBuf>,
    /// Rescale the long edge to this many pixels; 0 keeps the images as they are (default:
    /// openpifpaf's for the dataset, 641 for people, 801 for PoseTrack and 0 for cars and
    /// animals).
    #[arg(long, visible_aliases = ["coco-eval-long-edge", "crowdpose-eval-long-edge", "apollo-eval-long-edge", "animal-eval-long-edge", "posetrack-eval-long-edge"])]
    eval_long_edge: Option<u32>,
    /// PoseTrack 2018 sequence files: a folder, a file or `DIR/*.json` (posetrack2018).
    #[arg(long, default_value = crate::evaluate_posetrack::DEFAULT_ANNOTATIONS)]
    posetrack2018_eval_annotations: PathBuf,
    /// The folder the sequence files' images are relative to (posetrack2018).
    #[arg(long, default_value = crate::evaluate_posetrack::DEFAULT_DATA_ROOT)]
    posetrack2018_data_root: PathBuf,
    #[command(flatten)]
    tracker: crate::video::TrackerArgs,
    /// Images per network batch (above 1 pads to a square of the long edge).
    #[arg(long, default_value_t = 1)]
    batch_size: usize,
    /// Only the first N images.
    #[arg(long)]
    eval_n_images: Option<usize>,
    /// An image needs this many annotated people to be evaluated.
    #[arg(long, default_value_t = 1)]
    min_kp_anns: usize,
    /// Output prefix (default: `<checkpoint>.eval-<dataset>`).
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Also write the predictions as `OUT.pred.json` (COCO results).
    #[arg(long)]
    write_predictions: bool,
    /// Evaluate even when `OUT.stats.json` exists (openpifpaf skips it).
    #[arg(long)]
    eval_no_skip_existing: bool,
    /// Print one JSON object {"stats", "text_labels"} last.
    #[arg(long)]
    json: bool,
    /// Also read the dense-connection CAF head `caf25`.
    #[arg(long)]
    dense_connections: bool,
    #[command(flatten)]
    decoder: DecoderArgs,
}

/// openpifpaf's defaults per dataset: annotations, image directory, eval long edge.
pub fn defaults(dataset: Dataset) -> Result<(&'static str, &'static str, u32)> {
    Ok(match dataset {
        Dataset::CocoKp => {
            ("data-mscoco/annotations/person_keypoints_val2017.json", "data-mscoco/images/val2017/", 641)
        }
        Dataset::CrowdPose => ("data-crowdpose/json/crowdpose_val.json", "data-crowdpose/images/", 641),
        Dataset::ApolloCar24 => {
            ("data-apollocar3d/annotations/apollo_keypoints_24_val.json", "data-apollocar3d/images/val/", 0)
        }
        Dataset::ApolloCar66 => {
            ("data-apollocar3d/annotations/apollo_keypoints_66_val.json", "data-apollocar3d/images/val/", 0)
        }
        Dataset::AnimalPose => {
            ("data-animalpose/annotations/animal_keypoints_20_val.json", "data-animalpose/images/val/", 0)
        }
        Dataset::PoseTrack => {
            bail!("PoseTrack is a tracking dataset, evaluated on sequences (`pifpaf eval --dataset posetrack2018`)")
        }
    })
}

/// The metric of a dataset.
enum Metric {
    Coco(KeypointEvaluator),
    CrowdPose(CrowdPoseEvaluator),
}

impl Metric {
    /// The stats, their names and the printed table.
    fn evaluate(&self, results: &[CocoKeypointResult]) -> Result<(Vec<f64>, Vec<&'static str>, String)> {
        Ok(match self {
            Self::Coco(metric) => {
                let stats = metric.evaluate(results)?;
                (stats.stats.to_vec(), pifpaf::eval::KeypointStats::NAMES.to_vec(), stats.to_string())
            }
            Self::CrowdPose(metric) => {
                let stats = metric.evaluate(results)?;
                let names = pifpaf::eval::crowdpose::CrowdPoseStats::NAMES.to_vec();
                (stats.stats.to_vec(), names, stats.to_string())
            }
        })
    }
}

/// What to evaluate a network on: a dataset's images and how to read them.
pub struct Evaluation<'a> {
    /// The dataset, whose sigmas and metric count.
    pub dataset: Dataset,
    /// Its annotations.
    pub annotations: &'a Path,
    /// Its images.
    pub image_dir: &'a Path,
    /// The eval long edge, `None` to keep the images' size.
    pub long_edge: Option<u32>,
    /// Images per network batch.
    pub batch_size: usize,
    /// Only the first N images.
    pub n_images: Option<usize>,
    /// An image needs this many annotated people.
    pub min_kp_anns: usize,
    /// The decoder.
    pub decoder: CifCafConfig,
    /// Read the dense head too.
    pub dense: bool,
}

/// A network's evaluation.
pub struct Evaluated {
    /// The metric's numbers, their names and its table.
    pub stats: Vec<f64>,
    pub names: Vec<&'static str>,
    pub table: String,
    /// The predictions, COCO results.
    pub results: Vec<CocoKeypointResult>,
    /// Images, time in the network, in the decoder, in all.
    pub n_images: usize,
    pub nn_time: Duration,
    pub decoder_time: Duration,
    pub total_time: Duration,
}

/// openpifpaf's evaluation of `network` on `evaluation`'s images (see the module docs).
pub fn evaluate(network: Network, evaluation: &Evaluation<'_>, progress: &ProgressBar) -> Result<Evaluated> {
    let (annotations, dataset) = (evaluation.annotations, evaluation.dataset);
    // openpifpaf's `CocoDataset` with `annotation_filter`: images with at least `min_kp_anns`
    // people (not crowds) with a labelled keypoint
    let pose = dataset.pose();
    let coco = CocoKeypoints::open(annotations, 1, pose.keypoints.len())?;
    let mut images = coco.images_with_people(evaluation.min_kp_anns);
    if let Some(n) = evaluation.n_images {
        images.truncate(n);
    }
    if images.is_empty() {
        bail!("{}: no image has {} annotated people", annotations.display(), evaluation.min_kp_anns.max(1));
    }
    let image_ids: Vec<u64> = images.iter().map(|image| image.id).collect();
    let paths: Vec<PathBuf> = images.iter().map(|image| evaluation.image_dir.join(&image.file_name)).collect();
    let params = KeypointEvalParams { image_ids: Some(image_ids.clone()), ..KeypointEvalParams::default() }
        .with_f32_sigmas(pose.sigmas);
    let metric = match dataset {
        Dataset::CrowdPose => Metric::CrowdPose(CrowdPoseEvaluator::new(annotations, &params)?),
        _ => Metric::Coco(KeypointEvaluator::new(annotations, &params)?),
    };

    let decoder = network.decoder(evaluation.decoder.clone(), evaluation.dense)?;
    let long_edge = evaluation.long_edge;
    let preprocess = Preprocess::eval(long_edge, Preprocess::padding(long_edge, evaluation.batch_size)?)?;
    let predictor = Predictor::from_parts(network, preprocess, decoder, evaluation.batch_size)?;
    progress.set_length(paths.len() as u64);
    let mut results: Vec<CocoKeypointResult> = Vec::new();
    let (mut nn_time, mut decoder_time) = (Duration::ZERO, Duration::ZERO);
    let started = Instant::now();
    for (index, prediction) in predictor.predict_paths(paths.clone(), false) {
        let prediction = prediction?;
        nn_time += prediction.timing.network;
        decoder_time += prediction.timing.decoder;
        let image_id = image_ids[index];
        let before = results.len();
        results.extend(prediction.poses.iter().take(MAX_PER_IMAGE).map(|p| p.to_coco_result(image_id)));
        if results.len() == before {
            // openpifpaf's placeholder, so that pycocotools scores the image
            results.push(CocoKeypointResult {
                image_id,
                category_id: 1,
                keypoints: vec![0.0; 3 * pose.keypoints.len()],
                score: 0.001,
                bbox: Some([0.0, 0.0, 1.0, 1.0]),
            });
        }
        progress.inc(1);
    }
    let total_time = started.elapsed();
    let (stats, names, table) = metric.evaluate(&results)?;
    Ok(Evaluated { stats, names, table, results, n_images: paths.len(), nn_time, decoder_time, total_time })
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    if args.dataset == Dataset::PoseTrack {
        return run_posetrack(args, quiet);
    }
    let (annotations, image_dir, long_edge) = defaults(args.dataset)?;
    let annotations = args.val_annotations.clone().unwrap_or_else(|| annotations.into());
    let image_dir = args.val_image_dir.clone().unwrap_or_else(|| image_dir.into());
    let long_edge = args.eval_long_edge.unwrap_or(long_edge);
    let (output, stats_path) = outputs(args);
    if stats_path.exists() && !args.eval_no_skip_existing {
        println!("Output file {} exists already. Exiting.", stats_path.display());
        return Ok(());
    }
    let network = args.network.load(quiet)?;
    let progress = progress_bar(quiet)?;
    let evaluation = Evaluation {
        dataset: args.dataset,
        annotations: &annotations,
        image_dir: &image_dir,
        long_edge: (long_edge > 0).then_some(long_edge),
        batch_size: args.batch_size,
        n_images: args.eval_n_images,
        min_kp_anns: args.min_kp_anns,
        decoder: args.decoder.config(),
        dense: args.dense_connections,
    };
    let evaluated = evaluate(network, &evaluation, &progress)?;
    progress.finish_and_clear();
    let Evaluated { stats, names, table, results, n_images, nn_time, decoder_time, total_time } = evaluated;
    println!("{table}");
    let n = n_images as f64;
    println!(
        "time per image: decoder = {:.0}ms, nn = {:.0}ms, total = {:.0}ms",
        1000.0 * decoder_time.as_secs_f64() / n,
        1000.0 * nn_time.as_secs_f64() / n,
        1000.0 * total_time.as_secs_f64() / n,
    );
    if args.write_predictions {
        let path = PathBuf::from(format!("{}.pred.json", output.display()));
        let predictions: Vec<_> = results
            .iter()
            .map(|r| serde_json::json!({"image_id": r.image_id, "category_id": r.category_id, "keypoints": r.keypoints, "score": r.score}))
            .collect();
        pifpaf::atomic::write(&path, serde_json::to_string(&predictions)?.as_bytes())?;
    }
    let times = [decoder_time, nn_time, total_time];
    write_stats(args, &stats_path, &stats, &names, n_images, times)
}

fn progress_bar(quiet: bool) -> Result<ProgressBar> {
    Ok(match quiet {
        true => ProgressBar::hidden(),
        false => ProgressBar::new(0)
            .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} images, {per_sec}, {eta} left")?),
    })
}

/// The output prefix `OUT` and `OUT.stats.json`.
fn outputs(args: &Args) -> (PathBuf, PathBuf) {
    let output = args
        .output
        .clone()
        .unwrap_or_else(|| format!("{}.eval-{}", args.network.checkpoint, args.dataset.name()).into());
    let stats_path = PathBuf::from(format!("{}.stats.json", output.display()));
    (output, stats_path)
}

/// `OUT.stats.json` with openpifpaf's keys (times: decoder, network, total), and with
/// `--json` the stats on standard output.
fn write_stats(
    args: &Args,
    stats_path: &Path,
    stats: &[f64],
    names: &[&str],
    n_images: usize,
    [decoder_time, nn_time, total_time]: [Duration; 3],
) -> Result<()> {
    let summary = serde_json::json!({
        "stats": stats,
        "text_labels": names,
        "args": std::env::args().collect::<Vec<_>>(),
        "version": env!("CARGO_PKG_VERSION"),
        "dataset": args.dataset.name(),
        "checkpoint": args.network.checkpoint,
        "n_images": n_images,
        "decoder_time": decoder_time.as_secs_f64(),
        "nn_time": nn_time.as_secs_f64(),
        "total_time": total_time.as_secs_f64(),
    });
    pifpaf::atomic::write(stats_path, summary.to_string().as_bytes())
        .with_context(|| format!("cannot write {}", stats_path.display()))?;
    if args.json {
        println!("{}", serde_json::json!({"stats": summary["stats"], "text_labels": summary["text_labels"]}));
    }
    Ok(())
}

/// `--dataset posetrack2018` ([`crate::evaluate_posetrack`]); `--write-predictions` writes
/// each sequence's PoseTrack 2018 predictions into the folder `OUT.posetrack/`.
fn run_posetrack(args: &Args, quiet: bool) -> Result<()> {
    let (output, stats_path) = outputs(args);
    if stats_path.exists() && !args.eval_no_skip_existing {
        println!("Output file {} exists already. Exiting.", stats_path.display());
        return Ok(());
    }
    let long_edge = args.eval_long_edge.unwrap_or(crate::evaluate_posetrack::DEFAULT_LONG_EDGE);
    let network = args.network.load(quiet)?;
    let progress = progress_bar(quiet)?;
    let evaluation = crate::evaluate_posetrack::PoseTrackEvaluation {
        files: pifpaf::dataset::posetrack::sequence_files(&args.posetrack2018_eval_annotations)?,
        data_root: &args.posetrack2018_data_root,
        long_edge: (long_edge > 0).then_some(long_edge),
        decoder: args.decoder.config(),
        tracker: &args.tracker,
    };
    let evaluated = crate::evaluate_posetrack::evaluate(network, &evaluation, &progress)?;
    progress.finish_and_clear();
    println!("{}", evaluated.table());
    let n = evaluated.n_images.max(1) as f64;
    println!(
        "time per image: decoder = {:.0}ms, nn = {:.0}ms, total = {:.0}ms",
        1000.0 * evaluated.decoder_time.as_secs_f64() / n,
        1000.0 * evaluated.nn_time.as_secs_f64() / n,
        1000.0 * evaluated.total_time.as_secs_f64() / n,
    );
    if args.write_predictions {
        let dir = PathBuf::from(format!("{}.posetrack", output.display()));
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (file, writer) in &evaluated.predictions {
            let name = file.file_name().context("a sequence file without name")?;
            writer.write(&dir.join(name))?;
        }
    }
    let times = [evaluated.decoder_time, evaluated.nn_time, evaluated.total_time];
    let names = crate::evaluate_posetrack::PoseTrackEvaluated::NAMES;
    write_stats(args, &stats_path, &evaluated.stats(), &names, evaluated.n_images, times)
}
