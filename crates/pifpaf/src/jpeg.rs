//! JPEG through libjpeg-turbo (the `mozjpeg` crate), the library Pillow and OpenCV decode and
//! encode with, so that pixels equal openpifpaf's exactly: the predictor's and the datasets'
//! images, the training's JPEG artefacts, `--image-output` files.
//!
//! libjpeg is C code, compiled by the `jpeg` feature (on by default). Without it every
//! function here fails with [`NOT_BUILT`]: PNG images, fields, the decoder and the tracker work
//! as before, and a JPEG is refused with that message and the file named.

use image::RgbImage;

/// The error of every function here in a build without the `jpeg` feature.
pub const NOT_BUILT: &str = "JPEG support is not built in (pifpaf's `jpeg` feature)";

/// Whether `bytes` start as a JPEG (its start-of-image marker).
pub fn is_jpeg(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0xFF, 0xD8])
}

/// Decodes a JPEG as RGB, refusing images beyond `max_side` pixels a side. A JPEG that ends
/// before its end-of-image marker is an error, as in Pillow (libjpeg itself pads it with grey).
pub fn decode_rgb(bytes: &[u8], max_side: u32) -> Result<RgbImage, String> {
    // In entropy-coded data every 0xFF is followed by 0x00 or a restart marker, so the last
    // end-of-image marker after the last start-of-scan is the file's own.
    let last_scan = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]).ok_or("no image data in the JPEG")?;
    if !bytes[last_scan..].windows(2).any(|w| w == [0xFF, 0xD9]) {
        return Err("the JPEG is truncated (no end-of-image marker)".into());
    }
    let (w, h, pixels) = libjpeg::decode(bytes, false, max_side)?;
    let (w, h) = (u32::try_from(w).map_err(|e| e.to_string())?, u32::try_from(h).map_err(|e| e.to_string())?);
    RgbImage::from_raw(w, h, pixels).ok_or_else(|| "libjpeg returned fewer pixels than the image has".into())
}

/// Decodes a JPEG as libjpeg's grey output (OpenCV's `IMREAD_GRAYSCALE`): width, height and
/// one byte a pixel.
pub fn decode_gray(bytes: &[u8], max_side: u32) -> Result<(usize, usize, Vec<u8>), String> {
    let (w, h, pixels) = libjpeg::decode(bytes, true, max_side)?;
    if pixels.len() != w * h {
        return Err("libjpeg returned fewer pixels than the image has".into());
    }
    Ok((w, h, pixels))
}

/// The width and height in a JPEG's header (PIL's `Image.open(...).size`).
pub fn size(bytes: &[u8]) -> Result<(usize, usize), String> {
    libjpeg::size(bytes)
}

/// Encodes `image` as a JPEG of `quality` (0 to 100, Pillow's scale).
pub fn encode(image: &RgbImage, quality: u8) -> Result<Vec<u8>, String> {
    libjpeg::encode(image, quality)
}

#[cfg(feature = "jpeg")]
mod libjpeg {
    use image::RgbImage;

    /// Runs `f`, turning libjpeg's fatal errors (which it reports by unwinding, with
    /// `resume_unwind` and no panic message) and I/O errors into messages.
    fn catching<T>(f: impl FnOnce() -> std::io::Result<T> + std::panic::UnwindSafe) -> Result<T, String> {
        match std::panic::catch_unwind(f) {
            Ok(result) => result.map_err(|e| e.to_string()),
            Err(payload) => Err(payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "libjpeg failed".into())),
        }
    }

    pub fn decode(bytes: &[u8], gray: bool, max_side: u32) -> Result<(usize, usize, Vec<u8>), String> {
        catching(|| {
            let decompress = mozjpeg::Decompress::new_mem(bytes)?;
            let (w, h) = decompress.size();
            if w > max_side as usize || h > max_side as usize {
                return Err(std::io::Error::other(format!(
                    "{w}x{h} pixels is beyond the {max_side} pixels a side accepted"
                )));
            }
            let mut started = if gray { decompress.grayscale()? } else { decompress.rgb()? };
            let pixels = started.read_scanlines::<u8>()?;
            started.finish()?;
            Ok((w, h, pixels))
        })
    }

    pub fn size(bytes: &[u8]) -> Result<(usize, usize), String> {
        catching(|| Ok(mozjpeg::Decompress::new_mem(bytes)?.size()))
    }

    pub fn encode(image: &RgbImage, quality: u8) -> Result<Vec<u8>, String> {
        catching(|| {
            let mut compress = mozjpeg::Compress::new(mozjpeg::ColorSpace::JCS_RGB);
            compress.set_size(image.width() as usize, image.height() as usize);
            compress.set_quality(f32::from(quality));
            let mut started = compress.start_compress(Vec::new())?;
            started.write_scanlines(image.as_raw())?;
            started.finish()
        })
    }
}

#[cfg(not(feature = "jpeg"))]
mod libjpeg {
    use image::RgbImage;

    use super::NOT_BUILT;

    pub fn decode(_: &[u8], _: bool, _: u32) -> Result<(usize, usize, Vec<u8>), String> {
        Err(NOT_BUILT.into())
    }

    pub fn size(_: &[u8]) -> Result<(usize, usize), String> {
        Err(NOT_BUILT.into())
    }

    pub fn encode(_: &RgbImage, _: u8) -> Result<Vec<u8>, String> {
        Err(NOT_BUILT.into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "jpeg")]
    #[test]
    fn encoded_images_decode_to_their_size_and_truncated_ones_are_refused() {
        let image = RgbImage::from_fn(40, 24, |x, y| image::Rgb([(x * 6) as u8, (y * 10) as u8, 128]));
        let bytes = encode(&image, 90).unwrap();
        assert!(is_jpeg(&bytes));
        assert_eq!(size(&bytes).unwrap(), (40, 24));
        let decoded = decode_rgb(&bytes, 1 << 14).unwrap();
        assert_eq!(decoded.dimensions(), (40, 24));
        let (w, h, gray) = decode_gray(&bytes, 1 << 14).unwrap();
        assert_eq!((w, h, gray.len()), (40, 24, 40 * 24));
        assert!(decode_rgb(&bytes, 30).unwrap_err().contains("beyond the 30 pixels"));
        let error = decode_rgb(&bytes[..bytes.len() - 2], 1 << 14).unwrap_err();
        assert!(error.contains("truncated"), "{error}");
        assert!(decode_rgb(&bytes[..200], 1 << 14).is_err());
    }

    #[cfg(not(feature = "jpeg"))]
    #[test]
    fn without_the_feature_jpegs_are_refused_by_name() {
        let image = RgbImage::new(4, 4);
        assert_eq!(encode(&image, 90).unwrap_err(), NOT_BUILT);
        assert_eq!(size(&[0xFF, 0xD8]).unwrap_err(), NOT_BUILT);
        assert_eq!(decode_gray(&[0xFF, 0xD8], 64).unwrap_err(), NOT_BUILT);
    }
}
