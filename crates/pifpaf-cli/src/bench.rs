//! `pifpaf bench`: timings of the pipeline's parts.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use pifpaf::metadata::Dataset;

use pifpaf::decoder::CifCafConfig;
use pifpaf_nn::{DeviceName, LoadOptions, Network, Tensor, TensorData, profile};

use crate::decode::decoder;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Median decoder time per image over fixture cases (directories of `<image>/fields.npz` with
    /// meta.json), single-threaded unless --parallel, reading excluded.
    Decoder(DecoderBench),
    /// Median network forward time (eval mode, BatchNorm folded) on one input, the fields
    /// copied to the host.
    Forward(ForwardBench),
    /// Training steps per second (forward, composite loss, backward, SGD step, average) of a
    /// checkpoint's network on synthetic images and targets.
    TrainStep(TrainStepBench),
    /// Median time to load networks for inference, each file in turn, with the ratio to the
    /// first (e.g. a .pkl and its `pifpaf convert` .safetensors).
    Load(LoadBench),
    /// A load test of a running `pifpaf serve`: concurrent clients posting images, latency
    /// percentiles, throughput, errors and lost responses, the server's memory over a soak.
    Serve(crate::load::ServeBench),
}

#[derive(Debug, clap::Args)]
pub struct LoadBench {
    /// Local checkpoint files (.pkl or .safetensors).
    #[arg(required = true)]
    checkpoints: Vec<PathBuf>,
    /// Loads per file, alternating between the files.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// The device to load onto (see `pifpaf predict --help`).
    #[arg(long, default_value = "auto")]
    device: String,
}

fn load(bench: &LoadBench) -> Result<()> {
    let device = bench.device.parse::<DeviceName>()?.device()?;
    let mut times = vec![Vec::with_capacity(bench.repeat); bench.checkpoints.len()];
    for _ in 0..bench.repeat.max(1) {
        for (path, times) in bench.checkpoints.iter().zip(&mut times) {
            let start = Instant::now();
            let network = Network::from_checkpoint(path, &device, LoadOptions::default())?;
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
    /// Images of the synthetic input per forward pass.
    #[arg(long, default_value_t = 1, requires = "size", value_parser = clap::value_parser!(u16).range(1..=1024))]
    batch_size: u16,
    /// Timed forward passes (after two untimed ones).
    #[arg(long, default_value_t = 10)]
    repeat: usize,
    /// Also the time and GFLOP/s of each kind of layer in the timed passes, next to the
    /// machine's FMA peak (measured first, for half a second).
    #[arg(long)]
    profile: bool,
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
            let n = usize::from(bench.batch_size);
            (synthetic_images(n, h, w), [n, 3, h, w])
        }
        (None, None) => anyhow::bail!("give --input or --size"),
    };
    let peak = bench.profile.then(|| profile::fma_peak(Duration::from_millis(500)));
    let mut times = Vec::with_capacity(bench.repeat);
    let mut layers = profile::Profile::default();
    for run in 0..bench.repeat.max(1) + 2 {
        let start = Instant::now();
        let (fields, recorded) = profile::record(|| network.fields_of(values.clone(), shape));
        std::hint::black_box(fields?);
        if run >= 2 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
            layers.add(&recorded);
        }
    }
    let n = times.len();
    let median = median(&mut times);
    let rows = peak.map(|peak| profile_rows(&layers, n, peak));
    if bench.json {
        let mut json = serde_json::json!({
            "input": shape,
            "device": bench.network.device,
            "median_ms": median,
            "min_ms": times[0],
            "per_image_ms": median / shape[0] as f64,
        });
        if let (Some(rows), Some(peak)) = (&rows, peak) {
            json["profile"] = serde_json::json!({
                "layers": rows,
                "fma_peak_gflops_per_s": peak.gflops_per_second,
                "fma_peak_threads": peak.threads,
                "fma_instructions": peak.instructions,
                "matrix_kernel": pifpaf_nn::layers::MatrixKernel::chosen().to_string(),
            });
        }
        println!("{json}");
    } else {
        println!("forward {shape:?}: median {median:.1} ms, fastest {:.1} ms over {n} runs", times[0]);
        if let (Some(rows), Some(peak)) = (&rows, peak) {
            print_profile(rows, peak);
        }
    }
    Ok(())
}

/// One kind of layer in `bench forward --profile`, per forward pass.
#[derive(Debug, serde::Serialize)]
struct ProfileRow {
    kind: String,
    calls: f64,
    ms: f64,
    share: f64,
    gflop: f64,
    gflops_per_s: f64,
    of_peak: f64,
}

/// The recorded layers of `runs` passes, per pass and by time (the most first), then the
/// time outside them and the whole.
fn profile_rows(profile: &profile::Profile, runs: usize, peak: profile::FmaPeak) -> Vec<ProfileRow> {
    let runs = runs.max(1) as f64;
    let total_ms = profile.total.as_secs_f64() * 1e3 / runs;
    let row = |kind: &str, calls: f64, time: Duration, flops: f64| {
        let ms = time.as_secs_f64() * 1e3 / runs;
        let gflops_per_s = if ms > 0.0 { flops / runs / (ms * 1e-3) / 1e9 } else { 0.0 };
        ProfileRow {
            kind: kind.to_owned(),
            calls: calls / runs,
            ms,
            share: ms / total_ms.max(1e-12),
            gflop: flops / runs / 1e9,
            gflops_per_s,
            of_peak: gflops_per_s / peak.gflops_per_second,
        }
    };
    let mut rows: Vec<ProfileRow> =
        profile.layers.iter().map(|(kind, s)| row(kind, s.calls as f64, s.time, s.flops)).collect();
    rows.sort_by(|a, b| b.ms.total_cmp(&a.ms));
    rows.push(row("other (copies, additions, reshapes, tensors)", 0.0, profile.other(), 0.0));
    let flops = profile.layers.values().map(|s| s.flops).sum();
    rows.push(row("total", 0.0, profile.total, flops));
    rows
}

fn print_profile(rows: &[ProfileRow], peak: profile::FmaPeak) {
    println!(
        "FMA peak {:.1} GFLOP/s ({} threads, {}); matrix products: {}; per forward pass:",
        peak.gflops_per_second,
        peak.threads,
        peak.instructions,
        pifpaf_nn::layers::MatrixKernel::chosen()
    );
    println!(
        "{:<46} {:>6} {:>9} {:>6} {:>7} {:>8} {:>7}",
        "layer", "calls", "ms", "share", "GFLOP", "GFLOP/s", "of peak"
    );
    for r in rows {
        let calls = if r.calls > 0.0 { format!("{:.0}", r.calls) } else { String::new() };
        let (gflop, rate, of_peak) = match r.gflop > 0.0 {
            true => (format!("{:.3}", r.gflop), format!("{:.1}", r.gflops_per_s), format!("{:.0}%", 100.0 * r.of_peak)),
            false => Default::default(),
        };
        println!("{:<46} {calls:>6} {:>9.1} {:>5.0}% {gflop:>7} {rate:>8} {of_peak:>7}", r.kind, r.ms, 100.0 * r.share);
    }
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
        Command::TrainStep(bench) => train_step(bench),
        Command::Load(bench) => load(bench),
        Command::Serve(bench) => crate::load::run(bench),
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
        let text = pifpaf::limits::read_to_string(&meta_path, pifpaf::limits::MAX_SMALL_JSON_BYTES)?;
        let meta: CaseMeta = serde_json::from_str(&text).with_context(|| format!("{}", meta_path.display()))?;
        let mut config = CifCafConfig { parallel: bench.parallel, ..CifCafConfig::default() };
        if meta.force_complete_pose {
            config = config.with_force_complete(0.001);
        }
        let decoder = decoder(Dataset::COCOKP, meta.stride, false, config)?;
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

/// `n` images of a smooth, image-like pattern: the timing does not depend on the values.
fn synthetic_images(n: usize, h: usize, w: usize) -> Vec<f32> {
    let image = (0..3 * h * w).map(|i| ((i % w) as f32 * 0.01).sin() + ((i / w) as f32 * 0.013).cos());
    image.cycle().take(n * 3 * h * w).collect()
}

#[derive(Debug, clap::Args)]
pub struct TrainStepBench {
    /// The network to train (its heads get the synthetic targets), on `--device`.
    #[command(flatten)]
    network: crate::network::NetworkArgs,
    /// Images per step.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u16).range(1..=1024))]
    batch_size: u16,
    /// Image size HEIGHTxWIDTH.
    #[arg(long, value_parser = parse_size, default_value = "385x385")]
    size: (usize, usize),
    /// Timed steps (after two untimed ones).
    #[arg(long, default_value_t = 10)]
    steps: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Times [`Trainer::train_step`](pifpaf_nn::train::Trainer::train_step) as `pifpaf train` runs it (openpifpaf's defaults: SGD with
/// Nesterov momentum, EMA), on synthetic images and targets: in every field a sparse grid of
/// keypoint cells with offsets, spreads and scales, the rest background, a strip of ignored
/// cells. The clock stops when the device has finished the last step.
fn train_step(bench: &TrainStepBench) -> Result<()> {
    use ndarray::{Array5, Axis};
    use pifpaf_nn::loss::{CompositeLoss, HeadTargets, LossConfig, MultiHeadLoss};
    use pifpaf_nn::train::{TrainConfig, Trainer};

    let device = bench.network.device()?.autodiff();
    let path = bench.network.resolve(false)?;
    let network = Network::from_checkpoint(&path, &device, LoadOptions { fold_batchnorm: false })?;
    anyhow::ensure!(network.shell.tcaf().is_none(), "{}: a tracking network trains on frame pairs", path.display());
    let (n, (h, w)) = (usize::from(bench.batch_size), bench.size);
    let images = || Tensor::<4>::from_data(TensorData::new(synthetic_images(n, h, w), [n, 3, h, w]), &device);
    let mut targets = Vec::new();
    for (meta, output) in network.heads.iter().zip(network.shell.forward_raw(images(), None)) {
        let [b, f, _, fh, fw] = output.context("every head runs without a mask")?.dims();
        let layout = meta.layout();
        let mut t = Array5::<f32>::from_elem((b, f, layout.target_components(), fh, fw), f32::NAN);
        for ((_, field, y, x), v) in t.index_axis_mut(Axis(2), layout.target_intensity()).indexed_iter_mut() {
            *v = match ((x * 7 + y * 13 + field) % 29, x) {
                (_, 0) => f32::NAN,
                (0, _) => 1.0,
                _ => 0.0,
            };
        }
        let keypoints = t.index_axis(Axis(2), layout.target_intensity()).mapv(|v| v == 1.0);
        let mut fill = |component: usize, value: f32| {
            let mut plane = t.index_axis_mut(Axis(2), component);
            plane.zip_mut_with(&keypoints, |v, &k| *v = if k { value } else { f32::NAN });
        };
        for i in 0..layout.n_vectors {
            fill(layout.target_vector_x(i), 0.3);
            fill(layout.target_vector_x(i) + 1, -0.2);
            fill(layout.target_bmin(i), 1.0);
        }
        for i in 0..layout.n_scales {
            fill(layout.target_scale(i), 2.0);
        }
        targets.push(Some(HeadTargets::new(layout, t.view(), &device)?));
    }
    let losses = network.heads.iter().map(|meta| CompositeLoss::new(meta, None)).collect::<pifpaf_nn::Result<_>>()?;
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None)?;
    let mut trainer = Trainer::new(network, loss, TrainConfig::default(), bench.steps + 2)?;
    let mut last_loss = 0.0;
    for _ in 0..2 {
        last_loss = trainer.train_step(images(), &targets)?.loss;
    }
    device.sync().map_err(|e| anyhow::anyhow!("device {}: {e:?}", bench.network.device))?;
    let start = Instant::now();
    for _ in 0..bench.steps.max(1) {
        last_loss = trainer.train_step(images(), &targets)?.loss;
    }
    device.sync().map_err(|e| anyhow::anyhow!("device {}: {e:?}", bench.network.device))?;
    let per_step_ms = start.elapsed().as_secs_f64() * 1e3 / bench.steps.max(1) as f64;
    anyhow::ensure!(last_loss.is_finite(), "the loss is not finite: {last_loss}");
    if bench.json {
        let json = serde_json::json!({
            "input": [n, 3, h, w],
            "device": bench.network.device,
            "per_step_ms": per_step_ms,
            "steps": bench.steps.max(1),
            "loss": last_loss,
        });
        println!("{json}");
    } else {
        println!(
            "train step [{n}, 3, {h}, {w}] on {}: {per_step_ms:.1} ms a step, loss {last_loss:.3}",
            bench.network.device
        );
    }
    Ok(())
}
