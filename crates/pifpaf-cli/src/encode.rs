//! `pifpaf encode`: the training targets of one annotated image.

use std::path::PathBuf;

use anyhow::{Context, Result};
use pifpaf::dataset::coco::CocoKeypoints;
use pifpaf::encoder::{CafEncoder, CifEncoder, GroundTruth};
use pifpaf::headmeta::{PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use pifpaf::preprocess::{Preprocess, read_image};

/// Write the CIF and CAF training targets of one image of a COCO keypoint file, after the eval
/// preprocessing (optional --long-edge rescale, CenterPadTight(16)): arrays `cif`
/// `(17, 5, H, W)` = [intensity, dx, dy, bmin, scale] and `caf` `(19, 9, H, W)` =
/// [intensity, dx1, dy1, dx2, dy2, bmin1, bmin2, scale1, scale2] at stride 8, NaN where the loss
/// ignores them (openpifpaf's encoder layout).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The COCO keypoint annotation file.
    #[arg(long)]
    annotations: PathBuf,
    /// The directory of its images.
    #[arg(long)]
    image_dir: PathBuf,
    /// The image to encode.
    #[arg(long)]
    image_id: u64,
    /// Rescale the image's long edge to this many pixels first.
    #[arg(long)]
    long_edge: Option<u32>,
    /// Also write `caf25` `(25, 9, H, W)`: the dense connections (`--cocokp-with-dense`).
    #[arg(long)]
    dense_connections: bool,
    /// The .npz file to write.
    #[arg(long)]
    output: PathBuf,
}

pub fn run(args: &Args) -> Result<()> {
    let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2)?, args.dense_connections)?;
    let coco = CocoKeypoints::open(&args.annotations, 1, heads.cif.keypoints.len())?;
    let entry = coco
        .image(args.image_id)
        .with_context(|| format!("{}: no image {}", args.annotations.display(), args.image_id))?;
    let image = read_image(&args.image_dir.join(&entry.file_name))?;
    let geometry = Preprocess::predictor(args.long_edge, 1)?.geometry(image.dimensions())?;
    let annotations: Vec<GroundTruth> =
        coco.ground_truth(args.image_id).iter().map(|a| a.transformed(&geometry)).collect();
    let (size, valid_area) = (geometry.padded, Some(geometry.valid_area(image.dimensions())));
    let size = (size.0 as usize, size.1 as usize);
    let cif = CifEncoder::new(&heads.cif).encode(&annotations, size, valid_area);
    let caf = CafEncoder::new(&heads.caf, &heads.cif.pose).encode(&annotations, size, valid_area);
    let dense = heads
        .dense
        .as_ref()
        .map(|dense| CafEncoder::dense(dense, &heads.caf, &heads.cif.pose).encode(&annotations, size, valid_area));
    let mut arrays = vec![("cif", cif.view().into_dyn()), ("caf", caf.view().into_dyn())];
    arrays.extend(dense.as_ref().map(|d| ("caf25", d.view().into_dyn())));
    pifpaf::fields::write_npz(&args.output, &arrays)?;
    Ok(())
}
