//! `pifpaf bench`: timings of the pipeline's parts.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use pifpaf::metadata::Dataset;

use pifpaf::decoder::CifCafConfig;
use pifpaf_nn::{Device, LoadOptions, Network};

use crate::decode::decoder;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Median decoder time per image over fixture cases (directories of <image>/fields.npz with
    /// meta.json), single-threaded unless --parallel, reading excluded.
    Decoder(DecoderBench),
    /// Median network forward time (eval mode, BatchNorm folded) on one input.
    Forward(ForwardBench),
    /// Median time to load networks for inference, each file in turn, with the ratio to the
    /// first (e.g. a .pkl and its `pifpaf convert` .safetensors).
    Load(LoadBench),
}

#[derive(Debug, clap::Args)]
pub struct LoadBench {
    /// Local checkpoint files (.pkl or .safetensors).
    #[arg(required = true)]
    checkpoints: Vec<PathBuf>,
    /// Loads per file, alternating between the files.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
}

fn load(bench: &LoadBench) -> Result<()> {
    let mut times = vec![Vec::with_capacity(bench.repeat); bench.checkpoints.len()];
    for _ in 0..bench.repeat.max(1) {
        for (path, times) in bench.checkpoints.iter().zip(&mut times) {
            let start = Instant::now();
            let network = Network::from_checkpoint(path, &Device::default(), LoadOptions::default())?;
            times.push(start.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(network);
        }
    }
    let medians: Vec<f64> = times.iter_mut().map(|t| median(t)).collect();
    for (path, m) in bench.checkpoints.iter().zip(&medians) {
        println!("{}: median {m:.1} ms, {:.2}x the first's time", path.display(), m / medians[0]);
    }
    Ok(())
}

/// The median of `times` (sorted in place).
fn median(times: &mut [f64]) -> f64 {
    times.sort_by(f64::total_cmp);
    let n = times.len();
    0.5 * (times[(n - 1) / 2] + times[n / 2])
}

#[derive(Debug, clap::Args)]
pub struct ForwardBench {
    #[command(flatten)]
    network: crate::network::NetworkArgs,
    /// A preprocessed input `(batch, 3, H, W)` as .npy.
    #[arg(long, conflicts_with = "size", required_unless_present = "size")]
    input: Option<PathBuf>,
    /// A synthetic input of HEIGHTxWIDTH instead (e.g. 481x641).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// Timed forward passes (after two untimed ones).
    #[arg(long, default_value_t = 10)]
    repeat: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

fn parse_size(text: &str) -> Result<(usize, usize), String> {
    let parse = |s: &str| s.trim().parse::<usize>().ok().filter(|&v| (2..=8192).contains(&v));
    match text.split_once('x').map(|(h, w)| (parse(h), parse(w))) {
        Some((Some(h), Some(w))) => Ok((h, w)),
        _ => Err(format!("{text:?} is not HEIGHTxWIDTH with sides from 2 to 8192")),
    }
}

fn forward(bench: &ForwardBench) -> Result<()> {
    let network = bench.network.load(false)?;
    let (values, shape) = match (&bench.input, bench.size) {
        (Some(input), _) => {
            let array = pifpaf::fields::read_npy(input)?;
            let shape: [usize; 4] = array.shape().try_into()?;
            (array.as_standard_layout().iter().copied().collect::<Vec<f32>>(), shape)
        }
        (None, Some((h, w))) => {
            // A smooth, image-like pattern: the timing does not depend on the values.
            let values =
                (0..3 * h * w).map(|i| ((i % w) as f32 * 0.01).sin() + ((i / w) as f32 * 0.013).cos()).collect();
            (values, [1, 3, h, w])
        }
        (None, None) => anyhow::bail!("give --input or --size"),
    };
    let mut times = Vec::with_capacity(bench.repeat);
    for run in 0..bench.repeat.max(1) + 2 {
        let start = Instant::now();
        std::hint::black_box(network.fields_of(values.clone(), shape)?);
        if run >= 2 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    let median = median(&mut times);
    let n = times.len();
    if bench.json {
        println!("{}", serde_json::json!({"input": shape, "median_ms": median, "min_ms": times[0]}));
    } else {
        println!("forward {shape:?}: median {median:.1} ms, fastest {:.1} ms over {n} runs", times[0]);
    }
    Ok(())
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
        Command::Forward(bench) => forward(bench),
        Command::Load(bench) => load(bench),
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
    let median = median(&mut times);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    if bench.json {
        println!("{}", serde_json::json!({"case": case, "images": times.len(), "median_ms": median, "mean_ms": mean}));
    } else {
        println!("{}: {} images, median {median:.3} ms, mean {mean:.3} ms per image", case.display(), times.len());
    }
    Ok(())
}
