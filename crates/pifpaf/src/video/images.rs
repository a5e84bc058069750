//! A directory of images as a video: its JPEG and PNG files in file-name order, as PoseTrack
//! stores its sequences (`images/val/000342_mpii_test/000001.jpg`, ...).

use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::preprocess::read_image;
use crate::{Error, Result};

/// File extensions taken as images, compared without case.
pub const IMAGE_EXTENSIONS: [&str; 3] = ["jpg", "jpeg", "png"];

/// The image files of a directory, sorted by file name, read one at a time.
#[derive(Debug, Clone)]
pub(super) struct ImageSequence {
    files: Vec<PathBuf>,
    next: usize,
}

impl ImageSequence {
    /// Lists `dir`'s images (not its subdirectories'); a directory without any is an error.
    pub(super) fn open(dir: &Path) -> Result<Self> {
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut files = Vec::new();
        for entry in entries {
            let path = entry.map_err(|e| Error::io(dir, e))?.path();
            let is_image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
            if is_image && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(Error::video(dir, "the directory holds no .jpg, .jpeg or .png image"));
        }
        files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
        Ok(Self { files, next: 0 })
    }

    /// The number of images.
    pub(super) fn len(&self) -> usize {
        self.files.len()
    }

    /// Passes over the next image without decoding it; `false` at the end.
    pub(super) fn skip(&mut self) -> bool {
        let more = self.next < self.files.len();
        self.next += usize::from(more);
        more
    }

    /// The next image, decoded as `pifpaf predict` decodes its inputs, and its file.
    pub(super) fn next_image(&mut self) -> Result<Option<(RgbImage, PathBuf)>> {
        let Some(path) = self.files.get(self.next) else { return Ok(None) };
        self.next += 1;
        Ok(Some((read_image(path)?, path.clone())))
    }
}
