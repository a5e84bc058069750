//! Online tracking from composite fields (paper Sec. IV-B): one fields file per frame through
//! openpifpaf's `TrackingPose`, each frame's poses with their track ids.
//!
//! ```sh
//! cargo run --release -p pifpaf --example track -- SEQUENCE_DIR [STRIDE]
//! ```
//!
//! SEQUENCE_DIR holds `frame0/fields.npz`, `frame1/fields.npz`, ... with `cif`, `caf` and `tcaf`
//! for PoseTrack's people; prints `frame N: track ID score S` lines.

use pifpaf::headmeta::{Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use pifpaf::tracking::{TrackingConfig, TrackingPose};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: track SEQUENCE_DIR [STRIDE]")?;
    let stride: usize = args.next().map_or(Ok(8), |s| s.parse())?;
    let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(stride, 1)?);
    let mut tracker = TrackingPose::new(&heads.cif, &heads.caf, &heads.tcaf, TrackingConfig::default())?;
    for (frame, file) in pifpaf::fields::sequence_frames(dir.as_ref())?.iter().enumerate() {
        let fields = pifpaf::fields::read_npz(file, &["cif", "caf", "tcaf"])?;
        for pose in tracker.decode_frame(fields[0].view(), fields[1].view(), fields[2].view())? {
            println!("frame {frame}: track {} score {:.3}", pose.track_id, pose.annotation.score);
        }
    }
    Ok(())
}
