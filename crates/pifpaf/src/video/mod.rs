//! Video in and out for online pose tracking (`pifpaf video`, openpifpaf 0.13.11's
//! `python -m openpifpaf.video`).
//!
//! - [`FrameSource`] yields the [`Frame`]s of a video file or stream URL (decoded by the
//!   `ffmpeg` program, probed by `ffprobe`), of standard input (`-`), or of a directory of
//!   JPEG/PNG images, with `--start-frame`, `--max-frames` and `--skip-frames`
//!   ([`SourceOptions`]).
//! - [`JsonLinesWriter`] writes openpifpaf.video's `--json-output`, one line per frame.
//! - [`PoseTrackWriter`](crate::posetrack::PoseTrackWriter) writes a PoseTrack 2018 sequence
//!   file as openpifpaf's tracking evaluation does, for PoseTrack's `poseval`.
//! - [`VideoWriter`] encodes frames (drawn elsewhere, see [`crate::draw`]) into a video file
//!   through `ffmpeg` (`--video-output`).
//!
//! ffmpeg runs as a child process, not as a linked library: a missing program is an error
//! saying how to install it, ffmpeg's failures carry its message, and a child is killed and
//! reaped when its reader or writer is dropped.

mod decode;
mod encode;
mod ffmpeg;
mod images;
mod jsonl;
mod raw;
mod source;

pub use encode::VideoWriter;
pub use ffmpeg::{Ffmpeg, VideoInfo};
pub use images::IMAGE_EXTENSIONS;
pub use jsonl::{FramePredictions, JsonLinesWriter, TrackedPoseJson};
pub use source::{DEFAULT_FPS, Frame, FrameSource, SourceInfo, SourceKind, SourceOptions};
