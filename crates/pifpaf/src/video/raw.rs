//! Frames out of a byte stream: fixed-size `rgb24` frames (`ffmpeg -f rawvideo -pix_fmt
//! rgb24`) or binary PPM images one after another (`ffmpeg -f image2pipe -c:v ppm`), each
//! with its own size. A stream that ends between frames ends the video; one that ends inside
//! a frame is an error naming the frame.

use std::io::{BufRead, BufReader, ErrorKind, Read};
use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::limits::MAX_IMAGE_SIDE as MAX_SIDE;
use crate::{Error, Result};

/// How frames are laid out in the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Layout {
    /// `width * height * 3` bytes per frame, nothing else.
    Rgb24 {
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// `P6 <width> <height> 255` and the `rgb24` pixels, per frame.
    Ppm,
}

/// Reads frames laid out as [`Layout`] says from `reader`.
#[derive(Debug)]
pub(super) struct RawFrames<R> {
    reader: BufReader<R>,
    layout: Layout,
    /// The stream's name in errors.
    name: PathBuf,
    /// Frames read so far (the index of the next one).
    frames: u64,
    /// Whether the stream has ended.
    ended: bool,
}

impl<R: Read> RawFrames<R> {
    pub(super) fn new(reader: R, layout: Layout, name: &Path) -> Self {
        Self {
            reader: BufReader::with_capacity(1 << 16, reader),
            layout,
            name: name.to_owned(),
            frames: 0,
            ended: false,
        }
    }

    /// The next frame, `None` at the end of the stream.
    pub(super) fn next_frame(&mut self) -> Result<Option<RgbImage>> {
        let (width, height) = match self.layout {
            Layout::Rgb24 { width, height } => (width, height),
            Layout::Ppm => match self.ppm_header()? {
                Some(size) => size,
                None => return Ok(None),
            },
        };
        let len = width as usize * height as usize * 3;
        let mut pixels = vec![0u8; len];
        let filled = self.fill(&mut pixels)?;
        let index = self.frames;
        if filled == 0 && self.layout != Layout::Ppm {
            return Ok(None);
        }
        if filled < len {
            return Err(self.truncated(index, format!("{filled} of its {len} bytes")));
        }
        self.frames += 1;
        Ok(Some(RgbImage::from_raw(width, height, pixels).expect("the buffer holds width * height pixels")))
    }

    /// Whether the stream has ended (a writer that exited), as opposed to a frame refused while
    /// the writer still writes.
    pub(super) fn ended(&self) -> bool {
        self.ended
    }

    /// Reads into `buf` until it is full or the stream ends; the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize> {
        let mut filled = 0;
        while filled < buf.len() {
            match self.reader.read(&mut buf[filled..]) {
                Ok(0) => {
                    self.ended = true;
                    break;
                }
                Ok(n) => filled += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::io(&self.name, e)),
            }
        }
        Ok(filled)
    }

    fn truncated(&self, index: u64, what: String) -> Error {
        Error::video(&self.name, format!("the stream ends inside frame {index} ({what}): the last frame is truncated"))
    }

    /// The size in the next PPM header, `None` when the stream ends before one starts.
    fn ppm_header(&mut self) -> Result<Option<(u32, u32)>> {
        let index = self.frames;
        let mut fields = [0u32; 3];
        let mut magic = [0u8; 2];
        let got = self.fill(&mut magic)?;
        if got == 0 {
            return Ok(None);
        }
        if got < 2 {
            return Err(self.truncated(index, "in its PPM header".into()));
        }
        if magic != *b"P6" {
            return Err(Error::video(&self.name, format!("frame {index}: not a binary PPM image")));
        }
        for field in &mut fields {
            *field = self.ppm_number(index)?;
        }
        // Exactly one whitespace byte separates the header from the pixels.
        let mut separator = [0u8; 1];
        if self.fill(&mut separator)? == 0 {
            return Err(self.truncated(index, "in its PPM header".into()));
        }
        let [width, height, maxval] = fields;
        let sides = 1..=MAX_SIDE;
        if maxval != 255 || !sides.contains(&width) || !sides.contains(&height) || !separator[0].is_ascii_whitespace() {
            return Err(Error::video(
                &self.name,
                format!("frame {index}: unsupported PPM image ({width}x{height}, maximum value {maxval})"),
            ));
        }
        Ok(Some((width, height)))
    }

    /// A decimal number after whitespace (and `#` comments) in a PPM header.
    fn ppm_number(&mut self, index: u64) -> Result<u32> {
        let mut value: Option<u32> = None;
        let mut comment = false;
        loop {
            let byte = match self.reader.fill_buf() {
                Ok([]) => return Err(self.truncated(index, "in its PPM header".into())),
                Ok(buf) => buf[0],
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(Error::io(&self.name, e)),
            };
            match (byte, value) {
                (b'0'..=b'9', _) if !comment => {
                    let digit = u32::from(byte - b'0');
                    value = value.unwrap_or(0).checked_mul(10).and_then(|v| v.checked_add(digit));
                    if value.is_none() {
                        return Err(Error::video(&self.name, format!("frame {index}: PPM header number overflows")));
                    }
                }
                (_, Some(v)) => return Ok(v),
                (b'\n', None) => comment = false,
                (b'#', None) => comment = true,
                (b, None) if comment || b.is_ascii_whitespace() => {}
                _ => return Err(Error::video(&self.name, format!("frame {index}: malformed PPM header"))),
            }
            self.reader.consume(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(bytes: Vec<u8>, layout: Layout) -> RawFrames<std::io::Cursor<Vec<u8>>> {
        RawFrames::new(std::io::Cursor::new(bytes), layout, Path::new("test.rgb"))
    }

    #[test]
    fn rgb24_frames_split_at_the_frame_size() {
        let bytes: Vec<u8> = (0..24).collect();
        let mut reader = frames(bytes, Layout::Rgb24 { width: 2, height: 2 });
        assert_eq!(reader.next_frame().unwrap().unwrap().get_pixel(1, 1).0, [9, 10, 11]);
        assert_eq!(reader.next_frame().unwrap().unwrap().get_pixel(0, 0).0, [12, 13, 14]);
        assert!(reader.next_frame().unwrap().is_none());
    }

    #[test]
    fn a_truncated_rgb24_frame_is_an_error_naming_it() {
        let mut reader = frames(vec![7; 12 + 5], Layout::Rgb24 { width: 2, height: 2 });
        assert!(reader.next_frame().unwrap().is_some());
        let message = reader.next_frame().unwrap_err().to_string();
        assert_eq!(
            message,
            "test.rgb: the stream ends inside frame 1 (5 of its 12 bytes): the last frame is truncated"
        );
    }

    #[test]
    fn ppm_frames_carry_their_size() {
        let mut bytes = b"P6\n2 1\n255\n".to_vec();
        bytes.extend([1, 2, 3, 4, 5, 6]);
        bytes.extend(b"P6 # comment\n1 1 255 ");
        bytes.extend([7, 8, 9]);
        let mut reader = frames(bytes, Layout::Ppm);
        let first = reader.next_frame().unwrap().unwrap();
        assert_eq!((first.width(), first.height(), first.get_pixel(1, 0).0), (2, 1, [4, 5, 6]));
        assert_eq!(reader.next_frame().unwrap().unwrap().get_pixel(0, 0).0, [7, 8, 9]);
        assert!(reader.next_frame().unwrap().is_none());
    }

    #[test]
    fn broken_ppm_streams_are_errors() {
        let message = |bytes: &[u8]| frames(bytes.to_vec(), Layout::Ppm).next_frame().unwrap_err().to_string();
        assert!(message(b"P6\n2 1\n255\n\x01\x02").contains("inside frame 0 (2 of its 6 bytes)"));
        assert!(message(b"P6\n2 1").contains("inside frame 0 (in its PPM header)"));
        assert!(message(b"P5\n2 1\n255\n").contains("not a binary PPM"));
        assert!(message(b"P6\n2 1\n65535\n").contains("unsupported PPM image"));
        assert!(message(b"P6\nx").contains("malformed PPM header"));
    }
}
