//! Decoding a video with the `ffmpeg` program: frames stream from its standard output as
//! `rgb24` pixels, the process is killed and reaped when the decoder is dropped early.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{ChildStdout, Stdio};

use image::RgbImage;

use super::ffmpeg::{ChildGuard, Ffmpeg, VideoInfo};
use super::raw::{Layout, RawFrames};
use crate::{Error, Result};

/// Where ffmpeg reads the video.
#[derive(Debug)]
pub(super) enum Input<'a> {
    /// A file, probed first for its frame size.
    File(&'a Path, VideoInfo),
    /// ffmpeg's standard input (`-i pipe:0`), connected as given; frames come as PPM images
    /// since no size is known up front.
    Stdin(Stdio),
}

/// A running `ffmpeg` and the frames on its standard output.
#[derive(Debug)]
pub(super) struct FfmpegDecoder {
    frames: RawFrames<ChildStdout>,
    child: ChildGuard,
    name: PathBuf,
    /// What a successful ffmpeg wrote to standard error, once it has exited.
    messages: Option<String>,
}

impl FfmpegDecoder {
    /// Starts `ffmpeg -v error -i FILE -map 0:v:0 -f rawvideo -pix_fmt rgb24 -` (with a
    /// `scale` filter pinning the probed size, so that every frame has it), or for standard
    /// input the same into `-f image2pipe -c:v ppm`. `name` is the video the errors name.
    pub(super) fn spawn(programs: &Ffmpeg, input: Input<'_>, name: &Path) -> Result<Self> {
        let words = |items: &[&str]| items.iter().map(OsString::from).collect::<Vec<_>>();
        let (args, stdin, layout) = match input {
            Input::File(path, info) => {
                // No keyboard interaction: ffmpeg would otherwise read the terminal.
                let mut args = words(&["-nostdin", "-v", "error", "-i"]);
                args.push(path.as_os_str().to_owned());
                let scale = format!("scale={}:{}", info.width, info.height);
                args.extend(words(&["-map", "0:v:0", "-vf", &scale, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"]));
                (args, Stdio::null(), Layout::Rgb24 { width: info.width, height: info.height })
            }
            Input::Stdin(stdin) => {
                let mut args = words(&["-v", "error", "-i", "pipe:0", "-map", "0:v:0"]);
                args.extend(words(&["-f", "image2pipe", "-c:v", "ppm", "-pix_fmt", "rgb24", "-"]));
                (args, stdin, Layout::Ppm)
            }
        };
        let mut child = ChildGuard::spawn(&programs.ffmpeg, "ffmpeg", &args, stdin, Stdio::piped(), name)?;
        let stdout = child.child_mut().stdout.take().expect("stdout is piped");
        Ok(Self { frames: RawFrames::new(stdout, layout, name), child, name: name.to_owned(), messages: None })
    }

    /// The next frame; `None` once ffmpeg has exited successfully after its last one. A failed
    /// ffmpeg is an error with its message.
    pub(super) fn next_frame(&mut self) -> Result<Option<RgbImage>> {
        match self.frames.next_frame() {
            Ok(Some(image)) => Ok(Some(image)),
            Ok(None) => {
                let messages = self.child.finish().map_err(|m| Error::video(&self.name, m))?;
                self.messages = (!messages.is_empty()).then_some(messages);
                Ok(None)
            }
            // A frame refused mid-stream (a PPM header out of bounds, say): ffmpeg still writes
            // and would block on the full pipe, so it is stopped first.
            Err(error) if !self.frames.ended() => {
                self.child.kill();
                Err(error)
            }
            Err(error) => Err(match (error, self.child.finish()) {
                (Error::Video { path, reason }, Err(failed)) => Error::video(path, format!("{reason}; {failed}")),
                (error, _) => error,
            }),
        }
    }

    /// What ffmpeg reported though it succeeded (damaged packets it skipped, say), once the
    /// last frame has been read.
    pub(super) fn take_messages(&mut self) -> Option<String> {
        self.messages.take()
    }

    /// The ffmpeg process id.
    #[cfg(test)]
    pub(super) fn pid(&self) -> u32 {
        self.child.id()
    }
}

#[cfg(test)]
mod tests {
    use std::process::Command;

    use super::*;

    /// A 64x48 `testsrc` video of `frames` frames at 25 fps in a fresh temporary directory,
    /// removed when the returned guard drops.
    fn testsrc(name: &str, frames: u32) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::Builder::new().prefix(&format!("pifpaf-video-decode-{name}-")).tempdir().unwrap();
        let path = dir.path().join("testsrc.mkv");
        let status = Command::new("ffmpeg")
            .args(["-nostdin", "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc=size=64x48:rate=25"])
            .args(["-frames:v", &frames.to_string(), "-pix_fmt", "yuv420p"])
            .arg(&path)
            .status()
            .expect("the ffmpeg program is needed for these tests: apt install ffmpeg");
        assert!(status.success());
        (dir, path)
    }

    fn process_exists(pid: u32) -> bool {
        Path::new(&format!("/proc/{pid}")).exists()
    }

    #[test]
    fn dropping_a_decoder_early_kills_and_reaps_ffmpeg() {
        let (_dir, path) = testsrc("drop", 1000);
        let info = Ffmpeg::default().probe(&path).unwrap();
        let mut decoder = FfmpegDecoder::spawn(&Ffmpeg::default(), Input::File(&path, info), &path).unwrap();
        assert!(decoder.next_frame().unwrap().is_some());
        let pid = decoder.pid();
        assert!(process_exists(pid));
        drop(decoder);
        // Reaped: not even a zombie is left.
        assert!(!process_exists(pid), "ffmpeg {pid} outlived its decoder");
    }

    #[test]
    fn standard_input_streams_ppm_frames() {
        let (_dir, path) = testsrc("stdin", 3);
        let stdin = Stdio::from(std::fs::File::open(&path).unwrap());
        let mut decoder = FfmpegDecoder::spawn(&Ffmpeg::default(), Input::Stdin(stdin), Path::new("<stdin>")).unwrap();
        let mut count = 0;
        while let Some(image) = decoder.next_frame().unwrap() {
            assert_eq!(image.dimensions(), (64, 48));
            count += 1;
        }
        assert_eq!(count, 3);
    }

    #[test]
    fn garbage_on_standard_input_is_ffmpegs_error() {
        let dir = tempfile::Builder::new().prefix("pifpaf-video-decode-garbage-").tempdir().unwrap();
        let path = dir.path().join("garbage.bin");
        std::fs::write(&path, b"this is not a video").unwrap();
        let stdin = Stdio::from(std::fs::File::open(&path).unwrap());
        let mut decoder = FfmpegDecoder::spawn(&Ffmpeg::default(), Input::Stdin(stdin), Path::new("<stdin>")).unwrap();
        let message = decoder.next_frame().unwrap_err().to_string();
        assert!(message.starts_with("<stdin>: ffmpeg failed (exit status: 1): pipe:0: "), "{message}");
    }
}
