//! Poses from composite fields computed anywhere (an ONNX or TensorRT network, say): the
//! decoder alone, no network.
//!
//! ```sh
//! cargo run --release -p pifpaf --example decode_fields -- FIELDS.npz [STRIDE]
//! ```
//!
//! FIELDS.npz holds `cif` (17, 5, H, W) and `caf` (19, 8, H, W) in openpifpaf's eval layout for
//! COCO people; prints the poses in the fields' input pixels as openpifpaf's annotation JSON.

use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::headmeta::{PoseHeads, Strides};
use pifpaf::metadata::Dataset;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: decode_fields FIELDS.npz [STRIDE]")?;
    let stride: usize = args.next().map_or(Ok(8), |s| s.parse())?;
    let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(stride, 1)?, false)?;
    let decoder = CifCaf::new(&heads.cif, &[&heads.caf], CifCafConfig::default())?;
    let fields = pifpaf::fields::read_npz(path.as_ref(), &["cif", "caf"])?;
    let poses = decoder.decode(fields[0].view(), &[fields[1].view()])?;
    let json: Vec<_> = poses.iter().map(|pose| pose.to_json()).collect();
    println!("{}", serde_json::to_string(&json)?);
    Ok(())
}
