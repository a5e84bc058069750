//! `pifpaf`: OpenPifPaf in Rust. A thin binary over the `pifpaf` crate: argument parsing and
//! wiring only.

mod bench;
mod checkpoint;
mod convert;
mod convert_dataset;
mod dataset_spec;
mod decode;
mod decode_tracking;
mod decoder_args;
mod devices;
mod encode;
mod eval;
mod eval_apollo;
mod eval_posetrack;
mod evaluate;
mod fields;
mod load;
mod network;
mod plot_log;
mod predict;
mod serve;
mod train;
mod train_data;
mod video;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

/// OpenPifPaf in Rust: composite fields for semantic keypoint detection.
#[derive(Debug, Parser)]
#[command(name = "pifpaf", version, about)]
struct Cli {
    /// More log output (-v: debug, -vv: trace).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Predict poses on images with an openpifpaf checkpoint.
    Predict(predict::Args),
    /// Write a network's eval-mode head outputs (composite fields) for one input.
    Fields(fields::Args),
    /// Decode composite fields (`.npz` with arrays `cif`, `caf`) into poses.
    Decode(decode::Args),
    /// Decode a sequence of composite fields (`frame<N>/fields.npz` with `cif`, `caf`, `tcaf`)
    /// into tracked poses, online.
    DecodeTracking(decode_tracking::Args),
    /// Training targets (CIF, CAF) of one annotated image, as openpifpaf's encoders make them.
    Encode(encode::Args),
    /// Track the poses in a video or image sequence, online (openpifpaf.video with tracking).
    Video(Box<video::Args>),
    /// Serve poses and tracks over HTTP and WebSocket, with a page (openpifpafwebdemo's API too).
    Serve(Box<serve::Args>),
    /// Train a network on a keypoint dataset (openpifpaf's recipe and flags).
    Train(Box<train::Args>),
    /// Plot the loss curves of training logs to a PNG (openpifpaf.logs).
    PlotLog(plot_log::Args),
    /// Evaluate a checkpoint on a dataset's validation images (openpifpaf.eval).
    Eval(Box<evaluate::Args>),
    /// COCO keypoint AP/AR of a results file against a ground truth.
    EvalCoco(eval::Args),
    /// PoseTrack tracking MOTA/MOTP/precision/recall (poseval) of prediction annolist files.
    EvalPosetrack(eval_posetrack::Args),
    /// ApolloCar3D detection rate and mean pixel error (openpifpaf's MeanPixelError).
    EvalApollo(eval_apollo::Args),
    /// List the tensors and head metas of an openpifpaf checkpoint.
    CheckpointInfo(checkpoint::Args),
    /// Convert a checkpoint to pifpaf's safetensors format (no pickle; standard tooling).
    Convert(convert::Args),
    /// Convert the raw Animal-Pose download into COCO keypoint files (openpifpaf's voc_to_coco.py).
    ConvertAnimalpose(convert_dataset::AnimalPoseArgs),
    /// Convert the raw ApolloCar3D keypoint files into COCO keypoint files (apollo_to_coco.py).
    ConvertApollo(convert_dataset::ApolloArgs),
    /// List the devices this build can run networks on (`--device` names).
    Devices(devices::Args),
    /// Time parts of the pipeline.
    #[command(subcommand)]
    Bench(bench::Command),
}

/// Writes `text` to `path`, or to standard output without one.
fn write_output(path: Option<&std::path::Path>, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    match path {
        Some(path) => std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display())),
        None => {
            println!("{text}");
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    // Output piped into a program that stops reading (`pifpaf video ... | head`) ends the
    // process quietly, as for other Unix tools, instead of a "broken pipe" panic of `println!`.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) if !err.use_stderr() => {
            // --help, --version
            let _ = err.print();
            return ExitCode::SUCCESS;
        }
        Err(err) => {
            // clap's message on one line, without its usage block
            let text = err.to_string();
            let message = text.split("\nUsage:").next().unwrap_or(&text);
            let message = message.split_whitespace().collect::<Vec<_>>().join(" ");
            eprintln!("pifpaf: {message}");
            return ExitCode::from(2);
        }
    };
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "debug",
        (false, _) => "trace",
    };
    // wgpu's hardware layer logs errors while it probes graphics APIs a machine lacks (EGL on a
    // headless server when listing adapters): not pifpaf's errors, which come as its own
    let filter =
        EnvFilter::try_from_env("PIFPAF_LOG").unwrap_or_else(|_| EnvFilter::new(format!("{level},wgpu_hal=off")));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    let result = match cli.command {
        Command::Predict(args) => predict::run(&args, cli.quiet),
        Command::Fields(args) => fields::run(&args, cli.quiet),
        Command::Decode(args) => decode::run(&args, cli.quiet),
        Command::DecodeTracking(args) => decode_tracking::run(&args),
        Command::Encode(args) => encode::run(&args),
        Command::Train(args) => train::run(&args, cli.quiet),
        Command::PlotLog(args) => plot_log::run(&args),
        Command::Video(args) => video::run(&args, cli.quiet),
        Command::Serve(args) => serve::run(&args, cli.quiet),
        Command::Eval(args) => evaluate::run(&args, cli.quiet),
        Command::EvalCoco(args) => eval::run(&args),
        Command::EvalPosetrack(args) => eval_posetrack::run(&args),
        Command::EvalApollo(args) => eval_apollo::run(&args),
        Command::CheckpointInfo(args) => checkpoint::run(&args),
        Command::Convert(args) => convert::run(&args, cli.quiet),
        Command::ConvertAnimalpose(args) => convert_dataset::run_animalpose(&args, cli.quiet),
        Command::ConvertApollo(args) => convert_dataset::run_apollo(&args, cli.quiet),
        Command::Devices(args) => devices::run(&args),
        Command::Bench(command) => bench::run(&command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("pifpaf: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
