//! The `ffmpeg` and `ffprobe` programs as child processes: probing a video, the process guard
//! that kills and reaps a child when its reader or writer goes away, and the capture of what
//! a child writes to its standard error.

use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;

use serde::Deserialize;

use crate::limits::MAX_IMAGE_SIDE as MAX_SIDE;
use crate::{Error, Result};

/// The programs to run: `ffmpeg` and `ffprobe` found on `PATH` by default.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ffmpeg {
    /// The decoder and encoder.
    pub ffmpeg: PathBuf,
    /// The prober.
    pub ffprobe: PathBuf,
}

impl Default for Ffmpeg {
    fn default() -> Self {
        Self { ffmpeg: "ffmpeg".into(), ffprobe: "ffprobe".into() }
    }
}

/// What `ffprobe` says about a video's first video stream, as the decoder delivers its frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoInfo {
    /// Frame width in pixels, after the rotation ffmpeg applies.
    pub width: u32,
    /// Frame height in pixels, after the rotation ffmpeg applies.
    pub height: u32,
    /// Frames per second (`avg_frame_rate`, else `r_frame_rate`); `None` when the stream
    /// gives neither (`0/0`).
    pub fps: Option<f64>,
    /// The frame count the container records (`nb_frames`), when it records one.
    pub frame_count: Option<u64>,
}

#[derive(Deserialize)]
struct ProbeOutput {
    #[serde(default)]
    streams: Vec<ProbeStream>,
}

#[derive(Deserialize)]
struct ProbeStream {
    width: Option<u32>,
    height: Option<u32>,
    avg_frame_rate: Option<String>,
    r_frame_rate: Option<String>,
    nb_frames: Option<String>,
    #[serde(default)]
    side_data_list: Vec<SideData>,
    #[serde(default)]
    tags: Tags,
}

#[derive(Deserialize)]
struct SideData {
    rotation: Option<f64>,
}

#[derive(Default, Deserialize)]
struct Tags {
    rotate: Option<String>,
}

impl Ffmpeg {
    /// Probes `path` with `ffprobe -v error -select_streams v:0 -show_entries
    /// stream=width,height,avg_frame_rate,... -of json`. A file ffprobe cannot read is an error
    /// with its message; so is one without a video stream. Width and height are swapped when
    /// the stream carries a quarter-turn rotation, which ffmpeg applies when decoding.
    pub fn probe(&self, path: &Path) -> Result<VideoInfo> {
        let output = Command::new(&self.ffprobe)
            .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
            .arg("stream=width,height,avg_frame_rate,r_frame_rate,nb_frames:stream_side_data=rotation:stream_tags=rotate")
            .args(["-of", "json"])
            .arg(path)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| spawn_error(&self.ffprobe, path, e))?;
        if !output.status.success() {
            let message = String::from_utf8_lossy(&output.stderr);
            return Err(Error::video(path, failure("ffprobe", output.status, &message)));
        }
        let probe: ProbeOutput = serde_json::from_slice(&output.stdout)
            .map_err(|e| Error::video(path, format!("unexpected ffprobe output: {e}")))?;
        let stream = probe.streams.into_iter().next().ok_or_else(|| Error::video(path, "no video stream"))?;
        let (Some(width), Some(height)) = (stream.width, stream.height) else {
            return Err(Error::video(path, "the video stream has no frame size"));
        };
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(Error::video(
                path,
                format!("the video stream is {width}x{height} pixels (at most {MAX_SIDE} a side)"),
            ));
        }
        let rotation = stream
            .side_data_list
            .iter()
            .find_map(|s| s.rotation)
            .or_else(|| stream.tags.rotate.as_deref().and_then(|r| r.trim().parse().ok()))
            .unwrap_or(0.0);
        let quarter_turn = (rotation.round() as i64).rem_euclid(180) == 90;
        let (width, height) = if quarter_turn { (height, width) } else { (width, height) };
        let fps = [stream.avg_frame_rate, stream.r_frame_rate].iter().flatten().find_map(|r| parse_rate(r));
        let frame_count = stream.nb_frames.and_then(|n| n.parse().ok());
        Ok(VideoInfo { width, height, fps, frame_count })
    }
}

/// A rate as ffprobe writes it, `30000/1001` or `25`; `None` for `0/0` and other non-rates.
pub(super) fn parse_rate(rate: &str) -> Option<f64> {
    let value = match rate.split_once('/') {
        Some((num, den)) => num.trim().parse::<f64>().ok()? / den.trim().parse::<f64>().ok()?,
        None => rate.trim().parse().ok()?,
    };
    (value.is_finite() && value > 0.0).then_some(value)
}

/// The error for a program that could not be started; a missing one says how to install it.
pub(super) fn spawn_error(program: &Path, path: &Path, error: std::io::Error) -> Error {
    if error.kind() == std::io::ErrorKind::NotFound {
        Error::video(
            path,
            format!(
                "the `{}` program was not found; pifpaf reads and writes videos through ffmpeg: \
                 install it (`apt install ffmpeg`, `brew install ffmpeg`, or from ffmpeg.org)",
                program.display()
            ),
        )
    } else {
        Error::video(path, format!("cannot start `{}`: {error}", program.display()))
    }
}

/// `ffmpeg failed (exit status: 1): <its message>`.
pub(super) fn failure(program: &str, status: ExitStatus, stderr: &str) -> String {
    let message = stderr.trim();
    if message.is_empty() {
        format!("{program} failed ({status})")
    } else {
        format!("{program} failed ({status}): {message}")
    }
}

/// The most of a child's standard error kept: its end, where the reason usually is.
const STDERR_KEEP: usize = 16 * 1024;

/// A running child whose standard error a thread drains (so that a chatty child never blocks
/// on a full pipe) and that is killed and reaped when dropped.
#[derive(Debug)]
pub(super) struct ChildGuard {
    child: Child,
    stderr: Option<JoinHandle<Vec<u8>>>,
    program: &'static str,
}

impl ChildGuard {
    /// Starts `program` with `args`, its standard error piped and captured; `path` is the
    /// video the errors name.
    pub(super) fn spawn(
        program_path: &Path,
        program: &'static str,
        args: &[OsString],
        stdin: Stdio,
        stdout: Stdio,
        path: &Path,
    ) -> Result<Self> {
        let mut child = Command::new(program_path)
            .args(args)
            .stdin(stdin)
            .stdout(stdout)
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| spawn_error(program_path, path, e))?;
        let stderr = child.stderr.take().map(|mut pipe| {
            std::thread::spawn(move || {
                let mut kept = Vec::new();
                let mut chunk = [0u8; 4096];
                while let Ok(n @ 1..) = pipe.read(&mut chunk) {
                    kept.extend_from_slice(&chunk[..n]);
                    if kept.len() > 2 * STDERR_KEEP {
                        kept.drain(..kept.len() - STDERR_KEEP);
                    }
                }
                kept
            })
        });
        Ok(Self { child, stderr, program })
    }

    /// The child itself, to take its pipes.
    pub(super) fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }

    /// The child's process id.
    #[cfg(test)]
    pub(super) fn id(&self) -> u32 {
        self.child.id()
    }

    /// Waits for the child to exit (its input pipe must be closed first): what it wrote to
    /// standard error (the end of it), as the error message when it failed.
    pub(super) fn finish(&mut self) -> std::result::Result<String, String> {
        let status = self.child.wait().map_err(|e| format!("waiting for {}: {e}", self.program))?;
        let stderr = self.stderr.take().and_then(|t| t.join().ok()).unwrap_or_default();
        let tail = String::from_utf8_lossy(&stderr[stderr.len().saturating_sub(STDERR_KEEP)..]).trim().to_owned();
        match status.success() {
            true => Ok(tail),
            false => Err(failure(self.program, status, &tail)),
        }
    }

    /// Kills the child (harmless when it already exited) and reaps it.
    pub(super) fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if let Some(thread) = self.stderr.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_parse_as_ffprobe_writes_them() {
        assert_eq!(parse_rate("5/1"), Some(5.0));
        assert!((parse_rate("30000/1001").unwrap() - 29.97).abs() < 1e-3);
        assert_eq!(parse_rate("25"), Some(25.0));
        assert_eq!(parse_rate("0/0"), None);
        assert_eq!(parse_rate("n/a"), None);
    }

    #[test]
    fn a_missing_program_says_how_to_install_it() {
        let ffmpeg = Ffmpeg { ffmpeg: "pifpaf-no-such-ffmpeg".into(), ffprobe: "pifpaf-no-such-ffprobe".into() };
        let message = ffmpeg.probe(Path::new("clip.mp4")).unwrap_err().to_string();
        assert!(message.starts_with("clip.mp4: the `pifpaf-no-such-ffprobe` program was not found"), "{message}");
        assert!(message.contains("apt install ffmpeg"), "{message}");
    }

    #[test]
    fn a_failed_child_reports_its_stderr() {
        let args: Vec<OsString> = ["-c", "echo broken >&2; exit 3"].map(OsString::from).into();
        let mut child =
            ChildGuard::spawn(Path::new("sh"), "sh", &args, Stdio::null(), Stdio::null(), Path::new("x")).unwrap();
        let message = child.finish().unwrap_err();
        assert!(message.starts_with("sh failed (exit status: 3): broken"), "{message}");
    }
}
