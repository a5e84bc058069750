//! [`FrameSource`]: the frames of a video file, a stream URL, standard input or an image
//! directory, with openpifpaf's `--start-frame` and `--max-frames` and pifpaf's
//! `--skip-frames` applied (openpifpaf 0.13.11 `Stream.__iter__`).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Stdio;

use image::RgbImage;

use super::decode::{FfmpegDecoder, Input};
use super::ffmpeg::Ffmpeg;
use super::images::ImageSequence;
use super::raw::{Layout, RawFrames};
use crate::limits::MAX_IMAGE_SIDE as MAX_SIDE;
use crate::{Error, Result};

/// The frame rate of sources that carry none (image directories, standard input, raw
/// streams, a video stream without one).
pub const DEFAULT_FPS: f64 = 30.0;

/// Which frames to take from a source, and how to decode it.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceOptions {
    /// The 0-based index of the first frame taken (openpifpaf `--start-frame`, which seeks the
    /// capture to that position); the frames before it are passed over, exactly (a video's
    /// are decoded and dropped, an image directory's are not read).
    pub start_frame: u64,
    /// At most this many frames are yielded (openpifpaf `--max-frames`, which counts from the
    /// start frame); `None` for all of them. With skipping, yielded frames are counted.
    pub max_frames: Option<u64>,
    /// After each yielded frame, this many are dropped: `N` keeps every `N + 1`-th frame
    /// (pifpaf's `--skip-frames`; openpifpaf has none). Yielded frames keep their index in the
    /// source.
    pub skip_frames: u64,
    /// The frame rate of sources that carry none ([`DEFAULT_FPS`]); a video's own rate wins.
    pub fps: f64,
    /// The `ffmpeg` and `ffprobe` programs.
    pub programs: Ffmpeg,
}

impl Default for SourceOptions {
    fn default() -> Self {
        Self { start_frame: 0, max_frames: None, skip_frames: 0, fps: DEFAULT_FPS, programs: Ffmpeg::default() }
    }
}

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Its 0-based index in the source (openpifpaf's 1-based `frame_i` is `index + 1`).
    pub index: u64,
    /// Its pixels.
    pub image: RgbImage,
    /// `index / fps`: the time of the frame in a constant-rate source.
    pub timestamp_s: f64,
    /// The image file, for a frame of an image directory.
    pub path: Option<PathBuf>,
}

/// What kind of source a [`FrameSource`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceKind {
    /// A video file or stream URL, decoded by ffmpeg.
    Video,
    /// Standard input (`-`), decoded by ffmpeg.
    Stdin,
    /// A directory of images.
    Images,
    /// Raw `rgb24` frames from a reader ([`FrameSource::raw`]).
    Raw,
}

/// What is known about a source before its frames are read.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceInfo {
    /// The file, directory or URL (`<stdin>` for standard input), as errors name it.
    pub name: PathBuf,
    /// Its kind.
    pub kind: SourceKind,
    /// Frames per second: the video's, else [`SourceOptions::fps`].
    pub fps: f64,
    /// The frame size `(width, height)` where it is known up front (videos and raw streams;
    /// an image directory's images may differ).
    pub size: Option<(u32, u32)>,
    /// The number of frames in the source, where it is known up front.
    pub frame_count: Option<u64>,
}

enum Backend {
    Ffmpeg(FfmpegDecoder),
    Images(ImageSequence),
    Raw(RawFrames<Box<dyn Read + Send>>),
}

impl Backend {
    /// The next frame and its file.
    fn next(&mut self) -> Result<Option<(RgbImage, Option<PathBuf>)>> {
        Ok(match self {
            Backend::Ffmpeg(decoder) => decoder.next_frame()?.map(|image| (image, None)),
            Backend::Images(images) => images.next_image()?.map(|(image, path)| (image, Some(path))),
            Backend::Raw(frames) => frames.next_frame()?.map(|image| (image, None)),
        })
    }

    /// Passes over the next frame (without decoding it where that can be avoided); `false`
    /// at the end.
    fn skip(&mut self) -> Result<bool> {
        match self {
            Backend::Images(images) => Ok(images.skip()),
            _ => Ok(self.next()?.is_some()),
        }
    }
}

/// The frames of a source, in order: an iterator of `Result<Frame>` that ends after the last
/// frame, after [`SourceOptions::max_frames`], or after its first error — except that in an
/// image directory an image that does not decode is an error for its frame only. Dropping it early
/// kills and reaps the ffmpeg process it reads.
pub struct FrameSource {
    /// `None` once the source is exhausted or failed.
    backend: Option<Backend>,
    info: SourceInfo,
    start_frame: u64,
    max_frames: Option<u64>,
    skip_frames: u64,
    /// The index of the frame the backend gives next.
    position: u64,
    yielded: u64,
    /// What ffmpeg reported though it succeeded.
    messages: Option<String>,
}

impl std::fmt::Debug for FrameSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameSource").field("info", &self.info).field("position", &self.position).finish()
    }
}

impl FrameSource {
    /// Opens `source` as openpifpaf.video's `--source` (minus webcams and screen grabs): `-` is
    /// standard input, a directory is an image sequence, a `scheme://` URL or any other path a
    /// video that `ffprobe` probes and `ffmpeg` decodes.
    pub fn open(source: &Path, options: &SourceOptions) -> Result<Self> {
        if !(options.fps.is_finite() && options.fps > 0.0) {
            return Err(Error::invalid("fps", format!("{} is not a positive frame rate", options.fps)));
        }
        let info = |name: &Path, kind, fps, size, frame_count| SourceInfo {
            name: name.to_owned(),
            kind,
            fps,
            size,
            frame_count,
        };
        if source == Path::new("-") {
            let name = Path::new("<stdin>");
            let decoder = FfmpegDecoder::spawn(&options.programs, Input::Stdin(Stdio::inherit()), name)?;
            let info = info(name, SourceKind::Stdin, options.fps, None, None);
            return Ok(Self::new(Backend::Ffmpeg(decoder), info, options));
        }
        let is_url = source.to_str().is_some_and(|s| s.contains("://"));
        if !is_url {
            let metadata = std::fs::metadata(source).map_err(|e| Error::io(source, e))?;
            if metadata.is_dir() {
                let images = ImageSequence::open(source)?;
                let info = info(source, SourceKind::Images, options.fps, None, Some(images.len() as u64));
                return Ok(Self::new(Backend::Images(images), info, options));
            }
        }
        let video = options.programs.probe(source)?;
        let decoder = FfmpegDecoder::spawn(&options.programs, Input::File(source, video), source)?;
        let fps = video.fps.unwrap_or(options.fps);
        let info = info(source, SourceKind::Video, fps, Some((video.width, video.height)), video.frame_count);
        Ok(Self::new(Backend::Ffmpeg(decoder), info, options))
    }

    /// Frames of `width * height` `rgb24` pixels back to back in `reader`, as `ffmpeg -f
    /// rawvideo -pix_fmt rgb24 -` writes them, at [`SourceOptions::fps`]; `name` is the
    /// stream's name in errors. A stream that ends inside a frame is an error naming it.
    pub fn raw(
        reader: impl Read + Send + 'static,
        width: u32,
        height: u32,
        name: &Path,
        options: &SourceOptions,
    ) -> Result<Self> {
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(Error::invalid(
                "raw frame size",
                format!("{width}x{height}: each side must be 1 to {MAX_SIDE}"),
            ));
        }
        if !(options.fps.is_finite() && options.fps > 0.0) {
            return Err(Error::invalid("fps", format!("{} is not a positive frame rate", options.fps)));
        }
        let reader: Box<dyn Read + Send> = Box::new(reader);
        let frames = RawFrames::new(reader, Layout::Rgb24 { width, height }, name);
        let info = SourceInfo {
            name: name.to_owned(),
            kind: SourceKind::Raw,
            fps: options.fps,
            size: Some((width, height)),
            frame_count: None,
        };
        Ok(Self::new(Backend::Raw(frames), info, options))
    }

    fn new(backend: Backend, info: SourceInfo, options: &SourceOptions) -> Self {
        Self {
            backend: Some(backend),
            info,
            start_frame: options.start_frame,
            max_frames: options.max_frames,
            skip_frames: options.skip_frames,
            position: 0,
            yielded: 0,
            messages: None,
        }
    }

    /// What is known about the source.
    pub fn info(&self) -> &SourceInfo {
        &self.info
    }

    /// What ffmpeg wrote to its standard error though it decoded the whole video (for a
    /// damaged file, the packets it skipped), once the last frame has been read; `None` when
    /// it reported nothing. Its failures are errors instead.
    pub fn ffmpeg_messages(&self) -> Option<&str> {
        self.messages.as_deref()
    }

    /// The index of the next frame to yield: the start frame, then every `skip_frames + 1`-th.
    fn target(&self) -> u64 {
        match self.yielded {
            0 => self.start_frame,
            _ => self.position.saturating_add(self.skip_frames),
        }
    }

    fn advance(&mut self) -> Result<Option<Frame>> {
        if self.max_frames.is_some_and(|max| self.yielded >= max) {
            return Ok(None);
        }
        let target = self.target();
        let Some(backend) = self.backend.as_mut() else { return Ok(None) };
        while self.position < target {
            if !backend.skip()? {
                return Ok(None);
            }
            self.position += 1;
        }
        let index = self.position;
        let next = backend.next();
        self.position += 1;
        let Some((image, path)) = next? else { return Ok(None) };
        self.yielded += 1;
        Ok(Some(Frame { index, image, timestamp_s: index as f64 / self.info.fps, path }))
    }
}

impl Iterator for FrameSource {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        let frame = self.advance().transpose();
        // An image of a directory that does not decode is that frame's error only; the next
        // call goes on with the next image.
        let recoverable = matches!(frame, Some(Err(_))) && matches!(self.backend, Some(Backend::Images(_)));
        if !matches!(frame, Some(Ok(_))) && !recoverable {
            // Exhausted or failed: stop ffmpeg now rather than when the source is dropped.
            if let Some(Backend::Ffmpeg(decoder)) = self.backend.as_mut() {
                self.messages = decoder.take_messages();
            }
            self.backend = None;
        }
        frame
    }
}

impl std::iter::FusedIterator for FrameSource {}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbered(frames: u8, options: &SourceOptions) -> Vec<u64> {
        let bytes: Vec<u8> = (0..frames).flat_map(|i| [i; 3]).collect();
        let source = FrameSource::raw(std::io::Cursor::new(bytes), 1, 1, Path::new("n.rgb"), options).unwrap();
        source
            .map(|frame| {
                let frame = frame.unwrap();
                assert_eq!(u64::from(frame.image.get_pixel(0, 0).0[0]), frame.index);
                frame.index
            })
            .collect()
    }

    #[test]
    fn start_max_and_skip_select_frames_by_index() {
        let options = |start_frame, max_frames, skip_frames| SourceOptions {
            start_frame,
            max_frames,
            skip_frames,
            ..SourceOptions::default()
        };
        assert_eq!(numbered(5, &options(0, None, 0)), [0, 1, 2, 3, 4]);
        assert_eq!(numbered(5, &options(2, None, 0)), [2, 3, 4]);
        assert_eq!(numbered(5, &options(1, Some(2), 0)), [1, 2]);
        assert_eq!(numbered(8, &options(0, None, 2)), [0, 3, 6]);
        assert_eq!(numbered(8, &options(1, Some(2), 1)), [1, 3]);
        assert_eq!(numbered(5, &options(9, None, 0)), [] as [u64; 0]);
        assert_eq!(numbered(5, &options(0, Some(0), 0)), [] as [u64; 0]);
    }

    #[test]
    fn timestamps_follow_the_frame_rate() {
        let options = SourceOptions { fps: 4.0, start_frame: 2, ..SourceOptions::default() };
        let mut source = FrameSource::raw(std::io::Cursor::new(vec![0; 9]), 1, 1, Path::new("t"), &options).unwrap();
        assert_eq!(source.info().fps, 4.0);
        assert_eq!(source.next().unwrap().unwrap().timestamp_s, 0.5);
    }

    #[test]
    fn iteration_stops_after_an_error() {
        let mut source =
            FrameSource::raw(std::io::Cursor::new(vec![0; 4]), 1, 1, Path::new("t"), &SourceOptions::default())
                .unwrap();
        assert!(source.next().unwrap().is_ok());
        assert!(source.next().unwrap().is_err());
        assert!(source.next().is_none());
    }

    #[test]
    fn sources_move_to_other_threads() {
        fn send<T: Send>() {}
        send::<FrameSource>();
        send::<Frame>();
    }

    #[test]
    fn a_bad_frame_rate_is_rejected() {
        let options = SourceOptions { fps: 0.0, ..SourceOptions::default() };
        let err = FrameSource::raw(std::io::empty(), 1, 1, Path::new("t"), &options).unwrap_err();
        assert_eq!(err.to_string(), "invalid fps: 0 is not a positive frame rate");
    }
}
