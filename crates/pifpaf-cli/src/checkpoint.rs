//! `pifpaf checkpoint-info`: what an openpifpaf checkpoint holds, read without running it.

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::checkpoint::Checkpoint;

/// List the tensors and head metas of an openpifpaf checkpoint (.pkl), read without executing
/// any of its pickle code.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The checkpoint.
    checkpoint: PathBuf,
    /// Print one JSON object {"tensors": [{"name", "dtype", "shape"}], "head_metas": [...]}.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let checkpoint = Checkpoint::open(&args.checkpoint)?;
    let metas = checkpoint.head_metas()?;
    if args.json {
        let tensors: Vec<_> = checkpoint
            .tensors()
            .iter()
            .map(|(name, t)| serde_json::json!({"name": name, "dtype": format!("{:?}", t.dtype), "shape": t.shape}))
            .collect();
        println!("{}", serde_json::json!({"tensors": tensors, "head_metas": metas}));
        return Ok(());
    }
    for (name, t) in checkpoint.tensors() {
        println!("{name}\t{:?}\t{:?}", t.dtype, t.shape);
    }
    let values: usize = checkpoint.tensors().iter().map(|(_, t)| t.shape.iter().product::<usize>()).sum();
    println!("{} tensors, {values} values", checkpoint.tensors().len());
    for meta in &metas {
        let field = |key: &str| meta[key].as_str().unwrap_or("?").to_owned();
        let n = |key: &str| meta[key].as_array().map_or(0, Vec::len);
        println!(
            "head {}: {} {} ({} keypoints, {} connections), base stride {}, upsample {}",
            meta["head_index"],
            field("class"),
            field("name"),
            n("keypoints"),
            n("skeleton"),
            meta["base_stride"],
            meta["upsample_stride"]
        );
    }
    Ok(())
}
