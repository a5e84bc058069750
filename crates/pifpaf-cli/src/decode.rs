//! `pifpaf decode`: fields files to poses.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::annotation::{Annotation, CocoKeypointResult};
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::headmeta::{PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use pifpaf::preprocess::InverseTransform;
use rayon::prelude::*;
use serde::Serialize;

use crate::decoder_args::DecoderArgs;

/// Decode composite fields into poses.
///
/// Each FIELDS.npz holds `cif` (n_keypoints, 5, H, W) and `caf` (n_connections, 8, H, W) in
/// openpifpaf's eval layout, positions and scales in field cells (and `caf25` for
/// --dense-connections). Poses are written in the fields' input pixels (cells x stride): for one
/// input a JSON array of {"keypoints": [x, y, c, ...], "joint_scales": [...], "score": s}; for
/// several, an array of {"fields": PATH, "annotations": [...]}.
///
/// With --coco-results, the poses are also written in the COCO results format, in original image
/// pixels: each `[NAME.]fields.npz` then needs a `[NAME.]meta.json` beside it with the image's
/// `image_id` and the preprocessing's `offset` and `scale` (as openpifpaf's meta and the
/// reference fixtures have).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Fields files (.npz).
    #[arg(required = true)]
    fields: Vec<PathBuf>,
    /// Output JSON file (standard output if absent).
    #[arg(long)]
    json_output: Option<PathBuf>,
    /// Also write all poses as COCO results (original image pixels) to this file.
    #[arg(long)]
    coco_results: Option<PathBuf>,
    /// The head's output stride in input pixels.
    #[arg(long, default_value_t = 8)]
    stride: usize,
    /// Dataset of the pose.
    #[arg(long, default_value = "cocokp")]
    dataset: Dataset,
    /// Also read the dense-connection CAF head `caf25`.
    #[arg(long)]
    dense_connections: bool,
    /// Decode this many files in parallel.
    #[arg(long, default_value_t = 1)]
    decoder_workers: usize,
    #[command(flatten)]
    decoder: DecoderArgs,
}

/// One pose as `pifpaf decode` writes it (the reference fixtures' `decoded.json`).
#[derive(Serialize)]
struct DecodedPose {
    keypoints: Vec<f32>,
    joint_scales: Vec<f32>,
    score: f32,
}

impl From<&Annotation> for DecodedPose {
    fn from(a: &Annotation) -> Self {
        Self {
            keypoints: a.keypoints.iter().flat_map(|k| [k.x, k.y, k.confidence]).collect(),
            joint_scales: a.keypoints.iter().map(|k| k.scale).collect(),
            score: a.score,
        }
    }
}

/// What `--coco-results` needs of an image's `meta.json`.
#[derive(serde::Deserialize)]
struct FieldsMeta {
    image_id: u64,
    #[serde(flatten)]
    inverse: InverseTransform,
}

/// The COCO results of `poses` decoded from `fields`, with the `meta.json` beside it.
fn coco_results(fields: &Path, poses: &[Annotation]) -> Result<Vec<CocoKeypointResult>> {
    let name = fields.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let Some(prefix) = name.strip_suffix("fields.npz") else {
        anyhow::bail!("{}: --coco-results needs files named [NAME.]fields.npz", fields.display());
    };
    let path = fields.with_file_name(format!("{prefix}meta.json"));
    let text = pifpaf::limits::read_to_string(&path, pifpaf::limits::MAX_SMALL_JSON_BYTES)?;
    let meta: FieldsMeta =
        serde_json::from_str(&text).with_context(|| format!("{}: malformed meta", path.display()))?;
    Ok(poses.iter().map(|a| meta.inverse.apply(a).to_coco_result(meta.image_id)).collect())
}

#[derive(Serialize)]
struct FileResult<'a> {
    fields: &'a Path,
    annotations: Vec<DecodedPose>,
}

/// A decoder for the heads of `dataset` at `stride`.
pub fn decoder(dataset: Dataset, stride: usize, dense: bool, config: CifCafConfig) -> Result<CifCaf> {
    let heads = PoseHeads::new(dataset, Strides::new(stride, 1)?, dense)?;
    let cafs: Vec<_> = std::iter::once(&heads.caf).chain(heads.dense.as_ref()).collect();
    Ok(CifCaf::new(&heads.cif, &cafs, config)?)
}

/// Reads and decodes one fields file.
pub fn decode_file(decoder: &CifCaf, path: &Path, dense: bool) -> Result<Vec<Annotation>> {
    let names: &[&str] = if dense { &["cif", "caf", "caf25"] } else { &["cif", "caf"] };
    let arrays = pifpaf::fields::read_npz(path, names)?;
    let cafs: Vec<_> = arrays[1..].iter().map(|a| a.view()).collect();
    let poses = decoder.decode(arrays[0].view(), &cafs).with_context(|| format!("{}", path.display()))?;
    tracing::debug!("{}: {} poses", path.display(), poses.len());
    Ok(poses)
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let config = args.decoder.config();
    let decoder = decoder(args.dataset, args.stride, args.dense_connections, config)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(args.decoder_workers.max(1)).build()?;
    let progress = if quiet || args.fields.len() < 2 {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.fields.len() as u64)
            .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} fields files, {eta} left")?)
    };
    let decoded: Vec<Vec<Annotation>> = pool.install(|| {
        args.fields
            .par_iter()
            .map(|path| {
                let poses = decode_file(&decoder, path, args.dense_connections);
                progress.inc(1);
                poses
            })
            .collect::<Result<_>>()
    })?;
    progress.finish_and_clear();
    let json = if let [poses] = decoded.as_slice() {
        serde_json::to_string(&poses.iter().map(DecodedPose::from).collect::<Vec<_>>())?
    } else {
        let files: Vec<_> = args
            .fields
            .iter()
            .zip(&decoded)
            .map(|(fields, poses)| FileResult { fields, annotations: poses.iter().map(DecodedPose::from).collect() })
            .collect();
        serde_json::to_string(&files)?
    };
    if let Some(path) = &args.coco_results {
        let mut results = Vec::new();
        for (fields, poses) in args.fields.iter().zip(&decoded) {
            results.extend(coco_results(fields, poses)?);
        }
        let text = serde_json::to_string(&results)?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    crate::write_output(args.json_output.as_deref(), &json)
}
