//! openpifpaf's `Predictor` preprocessing: RGB, optional `RescaleAbsolute(long_edge)` (Pillow's
//! bilinear resampling), `CenterPadTight(16)` for single images or `CenterPad(long_edge)` for
//! batches, `ToTensor` and ImageNet normalization — and the [`InverseTransform`] that maps
//! poses back to the original pixels.

use std::ops::Deref;
use std::path::Path;

mod bilinear;
mod inverse;

use image::{GenericImageView, ImageBuffer, Rgb, RgbImage};

pub use inverse::InverseTransform;

use crate::limits::MAX_IMAGE_SIDE as MAX_SIDE;
use crate::{Error, Result};

/// ImageNet channel means (openpifpaf `transforms.EVAL_TRANSFORM`).
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// The padding colour of `CenterPadTight`.
pub const PAD_FILL: [u8; 3] = [124, 116, 104];

/// How the image is padded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// `CenterPadTight(multiple)`: to the next `k * multiple + 1` per side.
    Tight {
        /// The multiple, 16 in openpifpaf's predictor.
        multiple: u32,
    },
    /// `CenterPad(size)`: to a `size x size` square, so that a batch stacks. openpifpaf fills
    /// with a random grey; we fill with [`PAD_FILL`] so results are reproducible.
    Square {
        /// The side.
        size: u32,
    },
}

/// How images are resized.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resample {
    /// Pillow's bilinear resize, as openpifpaf's `Predictor` (`fast_rescaling`, its default).
    Pillow,
    /// `scipy.ndimage.zoom` ([`zoom`]), as openpifpaf's evaluation and training datasets.
    Zoom,
}

/// The predictor's preprocessing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Preprocess {
    /// `--long-edge`: rescale so that the longer side has this many pixels.
    pub long_edge: Option<u32>,
    /// The padding.
    pub padding: Padding,
    /// The resize.
    pub resample: Resample,
}

/// Where a preprocessing puts an image of a given size: openpifpaf's `meta` after
/// `RescaleAbsolute` and the padding, which the annotations of training data follow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Size after rescaling, before padding.
    pub rescaled: (u32, u32),
    /// Size after padding.
    pub padded: (u32, u32),
    /// Rescale factors per axis, from the corner pixels' centres (openpifpaf `_scale`).
    pub scale: [f64; 2],
    /// Padding on the left and top.
    pub shift: [u32; 2],
}

impl Geometry {
    /// openpifpaf's `valid_area` after the preprocessing: `[x, y, w, h]` of the image content
    /// in padded pixels (`NormalizeAnnotations` starts it at `[0, 0, w - 1, h - 1]`).
    pub fn valid_area(&self, (w, h): (u32, u32)) -> [f64; 4] {
        [
            f64::from(self.shift[0]),
            f64::from(self.shift[1]),
            f64::from(w - 1) * self.scale[0],
            f64::from(h - 1) * self.scale[1],
        ]
    }

    /// A point of the original image in padded pixels, in openpifpaf's precision (the float32
    /// coordinate multiplied in double precision, then shifted in single precision).
    pub fn point(&self, [x, y]: [f32; 2]) -> [f32; 2] {
        [
            (f64::from(x) * self.scale[0]) as f32 + self.shift[0] as f32,
            (f64::from(y) * self.scale[1]) as f32 + self.shift[1] as f32,
        ]
    }
}

/// A preprocessed image.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// Normalized values, `(3, height, width)` row-major.
    pub values: Vec<f32>,
    /// Height after padding.
    pub height: usize,
    /// Width after padding.
    pub width: usize,
    /// Maps coordinates of this tensor back to the original image.
    pub transform: InverseTransform,
}

impl Preprocess {
    /// openpifpaf's `Predictor` preprocessing for `--long-edge` and `--batch-size`: batches need
    /// a long edge, to which they are padded square.
    pub fn predictor(long_edge: Option<u32>, batch_size: usize) -> Result<Self> {
        let padding = Self::padding(long_edge, batch_size)?;
        Self::checked(Self { long_edge, padding, resample: Resample::Pillow })
    }

    /// openpifpaf's evaluation preprocessing (`common_eval_preprocess` of its data modules):
    /// `RescaleAbsolute(long_edge)` with [`zoom`], then `CenterPadTight(16)` for single images
    /// or `CenterPad(long_edge)` for batches.
    pub fn eval(long_edge: Option<u32>, padding: Padding) -> Result<Self> {
        Self::checked(Self { long_edge, padding, resample: Resample::Zoom })
    }

    /// The padding of `--long-edge` and `--batch-size`: batches need a long edge, to which
    /// they are padded square.
    pub fn padding(long_edge: Option<u32>, batch_size: usize) -> Result<Padding> {
        Ok(match (batch_size, long_edge) {
            (0, _) => return Err(Error::invalid("batch size", "must be at least 1")),
            (1, _) => Padding::Tight { multiple: 16 },
            (_, Some(size)) => Padding::Square { size },
            (_, None) => {
                return Err(Error::invalid(
                    "batch size",
                    "above 1 needs a long edge, to which the batch is padded square",
                ));
            }
        })
    }

    fn checked(self) -> Result<Self> {
        if self.long_edge.is_some_and(|e| !(2..=MAX_SIDE).contains(&e)) {
            return Err(Error::invalid("long edge", format!("must be between 2 and {MAX_SIDE}")));
        }
        Ok(self)
    }

    /// Where this preprocessing puts an image of `(w, h)` pixels.
    pub fn geometry(&self, (w, h): (u32, u32)) -> Result<Geometry> {
        if w == 0 || h == 0 {
            return Err(Error::invalid("image", "it has no pixels"));
        }
        let (rescaled, scale) = match self.long_edge {
            Some(edge) => {
                let (tw, th) = rescaled_size(w, h, edge);
                if w < 2 || h < 2 || tw < 1 || th < 1 {
                    return Err(Error::invalid(
                        "image",
                        format!("{w}x{h} is too small to rescale to long edge {edge}"),
                    ));
                }
                ((tw, th), [f64::from(tw - 1) / f64::from(w - 1), f64::from(th - 1) / f64::from(h - 1)])
            }
            None => ((w, h), [1.0, 1.0]),
        };
        let (w, h) = rescaled;
        let padded = match self.padding {
            Padding::Tight { multiple } => (tight(w, multiple), tight(h, multiple)),
            Padding::Square { size } => (size.max(w), size.max(h)),
        };
        Ok(Geometry { rescaled, padded, scale, shift: [(padded.0 - w) / 2, (padded.1 - h) / 2] })
    }

    /// Rescales, pads and normalizes `image`, whose pixels may lie in any buffer (an
    /// [`RgbImage`], or borrowed from elsewhere: a numpy array, say).
    pub fn apply<C: Deref<Target = [u8]>>(&self, image: &ImageBuffer<Rgb<u8>, C>) -> Result<Prepared> {
        let geometry = self.geometry(image.dimensions())?;
        if geometry.rescaled == image.dimensions() {
            return Ok(padded(&geometry, image));
        }
        let (tw, th) = geometry.rescaled;
        let rescaled = match self.resample {
            Resample::Pillow => bilinear::resize(image, tw, th),
            Resample::Zoom => zoom(image, tw, th),
        };
        Ok(padded(&geometry, &rescaled))
    }
}

/// `image`, of the rescaled size of `geometry`, padded and normalized.
fn padded<I: GenericImageView<Pixel = Rgb<u8>>>(geometry: &Geometry, image: &I) -> Prepared {
    let transform =
        InverseTransform { offset: geometry.shift.map(|s| -(s as f32)), scale: geometry.scale.map(|s| s as f32) };
    let (tw, th) = geometry.padded;
    let mut padded = RgbImage::from_pixel(tw, th, Rgb(PAD_FILL));
    image::imageops::replace(&mut padded, image, i64::from(geometry.shift[0]), i64::from(geometry.shift[1]));
    let values = normalize(&padded);
    let (tw, th) = (tw as usize, th as usize);
    Prepared { values, height: th, width: tw, transform }
}

/// `scipy.ndimage.zoom(order=1)`, which openpifpaf's training and evaluation transforms rescale with (`RescaleAbsolute` / `RescaleRelative` without `fast`): linear
/// interpolation with the corner pixels' centres kept in place (output `x` samples input
/// `x (w - 1) / (tw - 1)`), no antialiasing, rounded to 8 bits. The annotations' scaling by
/// `(tw - 1) / (w - 1)` is the same map, so keypoints stay on their pixels.
pub fn zoom<C: Deref<Target = [u8]>>(image: &ImageBuffer<Rgb<u8>, C>, tw: u32, th: u32) -> RgbImage {
    let (w, h) = image.dimensions();
    let taps = |out: u32, n_in: u32, n_out: u32| {
        let x = if n_out > 1 { f64::from(out) * f64::from(n_in - 1) / f64::from(n_out - 1) } else { 0.0 };
        let first = (x.floor() as u32).min(n_in - 1);
        let second = (first + 1).min(n_in - 1);
        (first, second, (x - f64::from(first)) as f32)
    };
    let columns: Vec<_> = (0..tw).map(|x| taps(x, w, tw)).collect();
    let mut out = RgbImage::new(tw, th);
    for y in 0..th {
        let (y0, y1, fy) = taps(y, h, th);
        for (x, &(x0, x1, fx)) in columns.iter().enumerate() {
            let p = |xx, yy| image.get_pixel(xx, yy).0.map(f32::from);
            let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
            let value = std::array::from_fn(|k| {
                let top = a[k] + (b[k] - a[k]) * fx;
                let bottom = c[k] + (d[k] - c[k]) * fx;
                (top + (bottom - top) * fy).round().clamp(0.0, 255.0) as u8
            });
            out.put_pixel(x as u32, y, image::Rgb(value));
        }
    }
    out
}

/// `ToTensor` and ImageNet normalization: `(v / 255 - mean) / std` per channel, as
/// `(3, height, width)` row-major.
pub fn normalize(image: &RgbImage) -> Vec<f32> {
    let n = image.width() as usize * image.height() as usize;
    let mut values = vec![0.0f32; 3 * n];
    for (c, plane) in values.chunks_exact_mut(n).enumerate() {
        for (out, pixel) in plane.iter_mut().zip(image.pixels()) {
            *out = (f32::from(pixel.0[c]) / 255.0 - MEAN[c]) / STD[c];
        }
    }
    values
}

/// `CenterPadTight`'s side: the next `k * multiple + 1` at or above `side`.
fn tight(side: u32, multiple: u32) -> u32 {
    (side - 1).div_ceil(multiple.max(1)) * multiple.max(1) + 1
}

/// `RescaleAbsolute`'s target size (float64 arithmetic, truncated as Python's `int`).
fn rescaled_size(w: u32, h: u32, long_edge: u32) -> (u32, u32) {
    let s = f64::from(long_edge) / f64::from(w.max(h));
    match h > w {
        true => ((f64::from(w) * s) as u32, long_edge),
        false => (long_edge, (f64::from(h) * s) as u32),
    }
}

/// Decodes a JPEG or PNG image file as RGB, refusing images beyond [`MAX_SIDE`] pixels a side.
pub fn read_image(path: &Path) -> Result<RgbImage> {
    let bytes = crate::limits::read(path, crate::limits::MAX_IMAGE_BYTES)?;
    decode_image(&bytes, path)
}

/// Decodes an encoded image held in memory as [`read_image`] does; `name` is used in errors.
///
/// JPEGs go through libjpeg-turbo ([`crate::jpeg`]), the decoder Pillow uses, so that pixels
/// equal openpifpaf's exactly; a JPEG that ends before its end-of-image marker is an error, as
/// in Pillow. Other formats go through the `image` crate.
pub fn decode_image(bytes: &[u8], name: &Path) -> Result<RgbImage> {
    let fail = |reason: String| Error::Image { path: name.to_owned(), reason };
    if crate::jpeg::is_jpeg(bytes) {
        return crate::jpeg::decode_rgb(bytes, MAX_SIDE).map_err(fail);
    }
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes));
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    reader.limits(limits);
    let reader = reader.with_guessed_format().map_err(|e| fail(e.to_string()))?;
    Ok(reader.decode().map_err(|e| fail(e.to_string()))?.into_rgb8())
}

/// The width and height of an encoded image held in memory, from its header alone (nothing
/// decoded), so that a server can refuse an image too large before decoding it; `name` is used
/// in errors.
pub fn image_size(bytes: &[u8], name: &Path) -> Result<(u32, u32)> {
    let fail = |reason: String| Error::Image { path: name.to_owned(), reason };
    if crate::jpeg::is_jpeg(bytes) {
        let (w, h) = crate::jpeg::size(bytes).map_err(fail)?;
        return Ok((u32::try_from(w).unwrap_or(u32::MAX), u32::try_from(h).unwrap_or(u32::MAX)));
    }
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes));
    let reader = reader.with_guessed_format().map_err(|e| fail(e.to_string()))?;
    reader.into_dimensions().map_err(|e| fail(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tight_padding_reaches_the_next_multiple_plus_one() {
        assert_eq!(tight(640, 16), 641);
        assert_eq!(tight(641, 16), 641);
        assert_eq!(tight(427, 16), 433);
    }

    #[test]
    fn rescale_keeps_the_aspect_ratio_of_the_long_edge() {
        assert_eq!(rescaled_size(640, 427, 321), (321, 214));
        assert_eq!(rescaled_size(427, 640, 321), (214, 321));
    }

    #[test]
    fn padding_shifts_the_inverse_transform() {
        let image = RgbImage::from_pixel(10, 5, image::Rgb([255, 0, 0]));
        let prepared = Preprocess::predictor(None, 1).unwrap().apply(&image).unwrap();
        assert_eq!((prepared.width, prepared.height), (17, 17));
        assert_eq!(prepared.transform.offset, [-3.0, -6.0]);
        let red = (1.0 - MEAN[0]) / STD[0];
        assert_eq!(prepared.values[6 * 17 + 3], red);
        assert_eq!(prepared.values[0], (124.0 / 255.0 - MEAN[0]) / STD[0]);
    }

    #[test]
    fn broken_images_are_errors_not_panics() {
        let name = Path::new("x.jpg");
        let image = RgbImage::from_pixel(32, 24, image::Rgb([10, 200, 30]));
        for bytes in [&b"hello"[..], &[0xFF, 0xD8, 0xFF, 0xDA, 1, 2, 3][..], &[0xFF, 0xD8, 0xFF, 0xDA, 0xFF, 0xD9][..]]
        {
            let error = decode_image(bytes, name).unwrap_err().to_string();
            assert!(error.starts_with("x.jpg: cannot decode the image"), "{error}");
        }
        let mut png = Vec::new();
        image.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        assert_eq!(decode_image(&png, name).unwrap(), image);
        assert!(decode_image(&png[..png.len() / 2], name).is_err());
        assert_eq!(image_size(&png, name).unwrap(), (32, 24));
        assert!(image_size(b"hello", name).is_err());
    }

    #[test]
    fn batches_need_a_long_edge() {
        assert!(Preprocess::predictor(None, 2).is_err());
        assert!(Preprocess::predictor(Some(1), 1).is_err());
        assert_eq!(Preprocess::predictor(Some(321), 4).unwrap().padding, Padding::Square { size: 321 });
    }
}
