//! `pifpaf bench`: timings of the pipeline's parts.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use pifpaf::metadata::Dataset;

use pifpaf::decoder::CifCafConfig;

use crate::decode::decoder;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Median decoder time per image over fixture cases (directories of <image>/fields.npz with
    /// meta.json), single-threaded unless --parallel, reading excluded.
    Decoder(DecoderBench),
}

#[derive(Debug, clap::Args)]
pub struct DecoderBench {
    /// Case directories.
    #[arg(required = true)]
    cases: Vec<PathBuf>,
    /// Decodes per image; the fastest counts.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Print one JSON object per case.
    #[arg(long)]
    json: bool,
    /// Split each decode over rayon's threads (RAYON_NUM_THREADS) by keypoint type and
    /// connection.
    #[arg(long)]
    parallel: bool,
}

#[derive(serde::Deserialize)]
struct CaseMeta {
    stride: usize,
    #[serde(default)]
    force_complete_pose: bool,
}

pub fn run(command: &Command) -> Result<()> {
    match command {
        Command::Decoder(bench) => bench.cases.iter().try_for_each(|case| decoder_case(case, bench)),
    }
}

fn decoder_case(case: &Path, bench: &DecoderBench) -> Result<()> {
    let mut images: Vec<PathBuf> = std::fs::read_dir(case)
        .with_context(|| format!("{}", case.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("fields.npz").is_file())
        .collect();
    images.sort();
    anyhow::ensure!(!images.is_empty(), "{}: no <image>/fields.npz inside", case.display());
    let mut times = Vec::with_capacity(images.len());
    for image in &images {
        let meta_path = image.join("meta.json");
        let text = std::fs::read_to_string(&meta_path).with_context(|| format!("{}", meta_path.display()))?;
        let meta: CaseMeta = serde_json::from_str(&text).with_context(|| format!("{}", meta_path.display()))?;
        let mut config = CifCafConfig { parallel: bench.parallel, ..CifCafConfig::default() };
        if meta.force_complete_pose {
            config = config.with_force_complete(0.001);
        }
        let decoder = decoder(Dataset::CocoKp, meta.stride, false, config)?;
        let fields = pifpaf::fields::read_npz(&image.join("fields.npz"), &["cif", "caf"])?;
        let mut best = f64::INFINITY;
        for _ in 0..bench.repeat.max(1) {
            let start = Instant::now();
            let poses = decoder.decode(fields[0].view(), &[fields[1].view()])?;
            best = best.min(start.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(poses);
        }
        times.push(best);
    }
    times.sort_by(f64::total_cmp);
    let n = times.len();
    let median = 0.5 * (times[(n - 1) / 2] + times[n / 2]);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    if bench.json {
        println!("{}", serde_json::json!({"case": case, "images": times.len(), "median_ms": median, "mean_ms": mean}));
    } else {
        println!("{}: {} images, median {median:.3} ms, mean {mean:.3} ms per image", case.display(), times.len());
    }
    Ok(())
}
