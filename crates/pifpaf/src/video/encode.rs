//! Encoding frames into a video file with the `ffmpeg` program (openpifpaf.video's
//! `--video-output`, which records its matplotlib animation through ffmpeg too).

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Stdio};

use image::RgbImage;

use super::ffmpeg::{ChildGuard, Ffmpeg};
use crate::{Error, Result};

/// Pipes `rgb24` frames into `ffmpeg -f rawvideo -pix_fmt rgb24 -s WxH -r FPS -i -
/// -pix_fmt yuv420p OUT`, which picks the container and codec from `OUT`'s extension. ffmpeg
/// writes `OUT` with `.partial` before its extension (`clip.partial.mp4`), renamed into place
/// on [`VideoWriter::finish`]; a failed or dropped writer removes it.
#[derive(Debug)]
pub struct VideoWriter {
    stdin: Option<ChildStdin>,
    child: ChildGuard,
    path: PathBuf,
    partial: PathBuf,
    width: u32,
    height: u32,
    frames: u64,
    finished: bool,
}

/// `dir/clip.mp4` -> `dir/clip.partial.mp4`; `dir/clip` -> `dir/clip.partial`.
fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.file_stem().unwrap_or_default().to_owned();
    name.push(".partial");
    if let Some(extension) = path.extension() {
        name.push(".");
        name.push(extension);
    }
    path.with_file_name(name)
}

impl VideoWriter {
    /// Starts ffmpeg writing `path` from frames of `width x height` at `fps` frames per second.
    /// yuv420p needs even sides: an odd side is padded by one pixel.
    pub fn create(path: &Path, width: u32, height: u32, fps: f64, programs: &Ffmpeg) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::invalid("video size", format!("{width}x{height} has no pixels")));
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::invalid("fps", format!("{fps} is not a positive frame rate")));
        }
        let partial = partial_path(path);
        let size = format!("{width}x{height}");
        let rate = fps.to_string();
        let mut args: Vec<OsString> = ["-nostdin", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"]
            .into_iter()
            .chain(["-s", &size, "-r", &rate, "-i", "-"])
            .chain(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p"])
            .map(OsString::from)
            .collect();
        args.push(partial.clone().into_os_string());
        let mut child = ChildGuard::spawn(&programs.ffmpeg, "ffmpeg", &args, Stdio::piped(), Stdio::null(), path)?;
        let stdin = child.child_mut().stdin.take();
        Ok(Self { stdin, child, path: path.to_owned(), partial, width, height, frames: 0, finished: false })
    }

    /// Appends a frame; it must have the size the writer was created with.
    pub fn write_frame(&mut self, image: &RgbImage) -> Result<()> {
        if image.dimensions() != (self.width, self.height) {
            return Err(Error::video(
                &self.path,
                format!(
                    "frame {} is {}x{}, the video {}x{}",
                    self.frames,
                    image.width(),
                    image.height(),
                    self.width,
                    self.height
                ),
            ));
        }
        let stdin = self.stdin.as_mut().ok_or_else(|| Error::video(&self.path, "the writer has failed"))?;
        if let Err(error) = stdin.write_all(image.as_raw()) {
            // ffmpeg stopped reading: its own message says why.
            self.stdin = None;
            let reason = match self.child.finish() {
                Err(failed) => failed,
                Ok(_) => format!("ffmpeg stopped reading frames: {error}"),
            };
            return Err(Error::video(&self.path, reason));
        }
        self.frames += 1;
        Ok(())
    }

    /// Closes ffmpeg's input, waits for it to write the file, and renames that into place.
    pub fn finish(mut self) -> Result<()> {
        self.stdin = None;
        self.child.finish().map_err(|failed| Error::video(&self.path, failed))?;
        std::fs::rename(&self.partial, &self.path).map_err(|e| Error::io(&self.path, e))?;
        self.finished = true;
        Ok(())
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if !self.finished {
            // Once ffmpeg is gone, nothing can create the partial file again.
            self.stdin = None;
            self.child.kill();
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_names_keep_the_extension_ffmpeg_reads() {
        assert_eq!(partial_path(Path::new("out/clip.mp4")), Path::new("out/clip.partial.mp4"));
        assert_eq!(partial_path(Path::new("clip")), Path::new("clip.partial"));
    }
}
