//! `pifpaf eval`: a checkpoint over a dataset's validation images and the dataset's metric, as
//! `python -m openpifpaf.eval` (the loop is [`pifpaf_nn::Evaluator`]; here its flags,
//! `OUT.stats.json` and `--write-predictions`); PoseTrack's sequences through
//! [`pifpaf_nn::PoseTrackEvaluator`].

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::metadata::Dataset;
use pifpaf_nn::{Evaluated, Evaluator, EvaluatorConfig, PoseTrackConfig, PoseTrackEvaluated, PoseTrackEvaluator};

use crate::dataset_spec::DatasetSpecArgs;
use crate::decoder_args::DecoderArgs;
use crate::network::{self, NetworkArgs};
use crate::train_data;

/// Evaluate a checkpoint on a dataset's validation images.
///
/// Prints the metric table and the time per image, and writes `OUT.stats.json` (openpifpaf's
/// keys: `stats`, `text_labels`, `dataset`, `checkpoint`, `n_images`, `decoder_time`,
/// `nn_time`, `total_time`, `version`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset: `cocokp`, `crowdpose` (CrowdPose's own metric), `apollo-24`, `apollo-66`,
    /// `animal`, `wholebody` (COCO-WholeBody's AP over 133 keypoints), `posetrack2018` (a
    /// tracking network over each sequence, poseval's AP and MOTA), or a --dataset-spec's name.
    #[arg(long, default_value = "cocokp")]
    dataset: String,
    #[command(flatten)]
    dataset_spec: DatasetSpecArgs,
    #[command(flatten)]
    network: NetworkArgs,
    #[command(flatten)]
    data: EvalDataArgs,
    /// PoseTrack 2018 sequence files: a folder, a file or `DIR/*.json` (posetrack2018).
    #[arg(long, default_value = PoseTrackConfig::DEFAULT_ANNOTATIONS)]
    posetrack2018_eval_annotations: PathBuf,
    /// The folder the sequence files' images are relative to (posetrack2018).
    #[arg(long, default_value = PoseTrackConfig::DEFAULT_DATA_ROOT)]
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

/// The evaluation data flags, with openpifpaf's data modules' spellings as aliases, generated
/// from the datasets' specs (`--cocokp-val-annotations`, `--crowdpose-image-dir`,
/// `--coco-eval-long-edge`, ...).
#[derive(Debug, Clone, Default)]
struct EvalDataArgs {
    val_annotations: Option<PathBuf>,
    val_image_dir: Option<PathBuf>,
    eval_long_edge: Option<u32>,
}

const VAL_ANNOTATIONS: &str = "val-annotations";
const VAL_IMAGE_DIR: &str = "val-image-dir";
const EVAL_LONG_EDGE: &str = "eval-long-edge";

impl clap::Args for EvalDataArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        use clap::{Arg, value_parser};
        let mut prefixes: Vec<&str> = Dataset::ALL.iter().map(|d| d.spec().eval_flag_prefix).collect();
        prefixes.dedup();
        let long_edges: Vec<&'static str> =
            prefixes.iter().map(|p| &*Box::leak(format!("{p}-{EVAL_LONG_EDGE}").into_boxed_str())).collect();
        cmd.arg(
            Arg::new(VAL_ANNOTATIONS)
                .long(VAL_ANNOTATIONS)
                .value_name("PATH")
                .value_parser(value_parser!(PathBuf))
                .visible_aliases(train_data::val_annotation_spellings())
                .help("The annotations (default: openpifpaf's path for the dataset)"),
        )
        .arg(
            Arg::new(VAL_IMAGE_DIR)
                .long(VAL_IMAGE_DIR)
                .value_name("PATH")
                .value_parser(value_parser!(PathBuf))
                .visible_aliases(train_data::val_image_dir_spellings())
                .help("The image directory (default: openpifpaf's path for the dataset)"),
        )
        .arg(
            Arg::new(EVAL_LONG_EDGE)
                .long(EVAL_LONG_EDGE)
                .value_name("PIXELS")
                .value_parser(value_parser!(u32))
                .visible_aliases(long_edges)
                .help(
                    "Rescale the long edge to this many pixels; 0 keeps the images as they are (default: \
                     openpifpaf's for the dataset, 641 for people, 801 for PoseTrack and 0 for cars and animals)",
                ),
        )
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

impl clap::FromArgMatches for EvalDataArgs {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        let mut args = Self::default();
        args.update_from_arg_matches(matches)?;
        Ok(args)
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        self.val_annotations = matches.get_one(VAL_ANNOTATIONS).cloned();
        self.val_image_dir = matches.get_one(VAL_IMAGE_DIR).cloned();
        self.eval_long_edge = matches.get_one(EVAL_LONG_EDGE).copied();
        Ok(())
    }
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let dataset = args.dataset_spec.dataset(&args.dataset)?;
    if dataset == Dataset::POSETRACK {
        return run_posetrack(args, quiet);
    }
    let defaults = EvaluatorConfig::new(dataset)?;
    let config = EvaluatorConfig {
        dataset,
        annotations: args.data.val_annotations.clone().unwrap_or(defaults.annotations),
        image_dir: args.data.val_image_dir.clone().unwrap_or(defaults.image_dir),
        long_edge: args.data.eval_long_edge.map_or(defaults.long_edge, |edge| (edge > 0).then_some(edge)),
        batch_size: args.batch_size,
        n_images: args.eval_n_images,
        min_kp_anns: args.min_kp_anns,
        decoder: args.decoder.config(),
        dense_connections: args.dense_connections,
    };
    let (output, stats_path) = outputs(args);
    if stats_path.exists() && !args.eval_no_skip_existing {
        println!("Output file {} exists already. Exiting.", stats_path.display());
        return Ok(());
    }
    let network = args.network.load(quiet)?;
    let evaluator = Evaluator::new(network, &config).map_err(network::flagged)?;
    let progress = progress_bar(quiet)?;
    progress.set_length(evaluator.n_images() as u64);
    let evaluated = evaluator.evaluate(&mut |done, _| progress.set_position(done as u64))?;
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
    let output =
        args.output.clone().unwrap_or_else(|| format!("{}.eval-{}", args.network.checkpoint, args.dataset).into());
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
        "dataset": args.dataset,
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

/// `--dataset posetrack2018` ([`pifpaf_nn::PoseTrackEvaluator`]); `--write-predictions` writes
/// each sequence's PoseTrack 2018 predictions into the folder `OUT.posetrack/`.
fn run_posetrack(args: &Args, quiet: bool) -> Result<()> {
    let (output, stats_path) = outputs(args);
    if stats_path.exists() && !args.eval_no_skip_existing {
        println!("Output file {} exists already. Exiting.", stats_path.display());
        return Ok(());
    }
    let long_edge = args.data.eval_long_edge.unwrap_or(PoseTrackConfig::DEFAULT_LONG_EDGE);
    let network = args.network.load(quiet)?;
    let config = PoseTrackConfig {
        files: pifpaf::posetrack::sequence_files(&args.posetrack2018_eval_annotations)?,
        data_root: args.posetrack2018_data_root.clone(),
        long_edge: (long_edge > 0).then_some(long_edge),
        tracker: args.tracker.config(args.decoder.config()),
    };
    let mut evaluator = PoseTrackEvaluator::new(network, &config).map_err(|err| args.tracker.flagged(err))?;
    let progress = progress_bar(quiet)?;
    progress.set_length(evaluator.n_images() as u64);
    let evaluated = evaluator.evaluate(&mut |done, _| progress.set_position(done as u64))?;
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
    let names = PoseTrackEvaluated::NAMES;
    write_stats(args, &stats_path, &evaluated.stats(), &names, evaluated.n_images, times)
}
