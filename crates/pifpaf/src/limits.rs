//! The caps that protect pifpaf's readers from hostile or broken files, in one place. Each is
//! far above what a real file needs (the figures in the docs) and low enough that no input can
//! make a reader allocate more than a few GiB or loop without end. A file beyond a cap is an
//! error naming the file and the cap, never a panic or an abort. `fuzz/` checks them.
//!
//! JSON documents also nest at most 128 levels deep (serde_json's recursion limit, an error
//! beyond it).

use std::io::Read;
use std::path::Path;

use crate::{Error, Result};

/// The largest JSON file read whole: annotation, results and PoseTrack files (COCO's
/// `person_keypoints_train2017.json` is 238 MB; COCO-WholeBody's training file about 1.3 GB).
pub const MAX_JSON_BYTES: u64 = 2 << 30;
/// The largest XML annotation read (an Animal-Pose or ApolloCar3D file is a few KiB).
pub const MAX_XML_BYTES: u64 = 16 << 20;
/// The largest training log read (`pifpaf plot-log`; a 150-epoch COCO run of openpifpaf logs
/// tens of MB).
pub const MAX_LOG_BYTES: u64 = 256 << 20;
/// The longest line of a training log read; longer ones are skipped (openpifpaf's `config` line,
/// the longest, is a few KiB).
pub const MAX_LOG_LINE_BYTES: usize = 1 << 20;
/// The largest small JSON document read whole: a fields archive's `meta.json`, a training
/// run's `OUT.state.json`, a network's metadata (all under a few KiB).
pub const MAX_SMALL_JSON_BYTES: u64 = 16 << 20;
/// The largest image file read.
pub const MAX_IMAGE_BYTES: u64 = 1 << 30;
/// The largest image side accepted when decoding, and the largest long edge.
pub const MAX_IMAGE_SIDE: u32 = 1 << 14;
/// The largest dataset spec file.
pub const MAX_SPEC_BYTES: u64 = 1 << 20;
/// The most keypoints a dataset spec may have (COCO-WholeBody has 133).
pub const MAX_SPEC_KEYPOINTS: usize = 1024;
/// The largest `data.pkl` of an openpifpaf checkpoint (the published models' are under
/// 100 KiB).
pub const MAX_PICKLE_BYTES: u64 = 64 << 20;
/// The largest tensor storage read from a checkpoint (the published models' largest are tens
/// of MiB).
pub const MAX_TENSOR_BYTES: u64 = 1 << 30;
/// The largest pifpaf (safetensors) network file.
pub const MAX_NETWORK_BYTES: u64 = 4 << 30;
/// The deepest `MARK` nesting of a pickle.
pub const MAX_PICKLE_MARKS: usize = 10_000;
/// The deepest module nesting walked in a checkpoint, and the deepest pickled value converted
/// to JSON: pickled graphs can be cyclic.
pub const MAX_PICKLE_DEPTH: usize = 64;
/// The most values a pickled object converts to in JSON: shared nodes would otherwise
/// multiply.
pub const MAX_PICKLE_JSON_VALUES: usize = 1 << 20;
/// The most modules a checkpoint's module tree may hold (the published networks have a few
/// hundred); a pickled graph can share one module many times over.
pub const MAX_MODULES: usize = 100_000;
/// The largest array of a fields archive (`.npz`, `.npy`), in bytes: nothing larger is
/// decompressed or allocated (hostile headers, zip bombs).
pub const MAX_ARRAY_BYTES: u64 = 1 << 30;

/// Reads the file `path` whole, refusing one above `max` bytes (a cap of this module) before
/// reading it, and one that grows past it while read.
pub fn read(path: &Path, max: u64) -> Result<Vec<u8>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let too_large = || Error::invalid(path.display().to_string(), format!("larger than {max} bytes"));
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if size > max {
        return Err(too_large());
    }
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(max + 1).read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max {
        return Err(too_large());
    }
    Ok(bytes)
}

/// [`read`] as UTF-8 text.
pub fn read_to_string(path: &Path, max: u64) -> Result<String> {
    String::from_utf8(read(path, max)?)
        .map_err(|e| Error::io(path, std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not UTF-8: {e}"))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_above_its_cap_is_refused_unread() {
        let file = tempfile::Builder::new().prefix("pifpaf-limits-").tempfile().unwrap();
        let path = file.path();
        std::fs::write(path, [b'x'; 100]).unwrap();
        assert_eq!(read(path, 100).unwrap().len(), 100);
        let err = read(path, 99).unwrap_err().to_string();
        assert!(err.contains("larger than 99 bytes") && err.contains("pifpaf-limits"), "{err}");
        std::fs::write(path, [0xff, 0xfe]).unwrap();
        assert!(read_to_string(path, 10).unwrap_err().to_string().contains("not UTF-8"));
    }
}
