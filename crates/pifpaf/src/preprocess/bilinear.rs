//! Pillow's `Image.resize(size, BILINEAR)` for 8-bit RGB, reproduced exactly (Pillow's
//! `resample.c`): a separable triangle filter whose support widens by the scale when shrinking,
//! coefficients in 22-bit fixed point, the horizontal pass first, each pass rounded to 8 bits.
//! openpifpaf rescales with it, and its networks see the exact pixels.

use std::ops::Deref;

use image::{ImageBuffer, Rgb, RgbImage};

/// Fixed-point precision of the 8-bit coefficients (`PRECISION_BITS = 32 - 8 - 2`).
const PRECISION_BITS: u32 = 22;

/// The coefficients of one output pixel: the first input index and the weights from there.
struct Taps {
    first: usize,
    weights: Vec<i32>,
}

/// `precompute_coeffs` and `normalize_coeffs_8bpc` of `resample.c` for the triangle filter
/// (support 1).
fn taps(in_size: usize, out_size: usize) -> Vec<Taps> {
    let scale = in_size as f64 / out_size as f64;
    let filter_scale = scale.max(1.0);
    let support = filter_scale;
    (0..out_size)
        .map(|out| {
            let center = (out as f64 + 0.5) * scale;
            // C's `(int)` truncates toward zero; negative starts are clamped to 0 anyway.
            let first = ((center - support + 0.5) as i64).max(0) as usize;
            let last = ((center + support + 0.5) as i64).clamp(0, in_size as i64) as usize;
            let raw: Vec<f64> = (first..last)
                .map(|x| {
                    let t = ((x as f64 - center + 0.5) / filter_scale).abs();
                    if t < 1.0 { 1.0 - t } else { 0.0 }
                })
                .collect();
            let total: f64 = raw.iter().sum();
            let weights = raw
                .iter()
                .map(|&w| {
                    let w = if total != 0.0 { w / total } else { w };
                    let fixed = w * f64::from(1u32 << PRECISION_BITS);
                    (if fixed < 0.0 { fixed - 0.5 } else { fixed + 0.5 }) as i32
                })
                .collect();
            Taps { first, weights }
        })
        .collect()
}

/// `clip8`: the rounded fixed-point sum as a byte.
fn clip8(sum: i64) -> u8 {
    (sum >> PRECISION_BITS).clamp(0, 255) as u8
}

/// One pass along rows (`horizontal`) or columns of an interleaved 3-channel buffer.
fn pass(src: &[u8], width: usize, height: usize, taps: &[Taps], horizontal: bool) -> Vec<u8> {
    let (out_w, out_h) = if horizontal { (taps.len(), height) } else { (width, taps.len()) };
    let mut out = vec![0u8; out_w * out_h * 3];
    let rounding = 1i64 << (PRECISION_BITS - 1);
    for y in 0..out_h {
        for x in 0..out_w {
            let tap = &taps[if horizontal { x } else { y }];
            for c in 0..3 {
                let sum = tap.weights.iter().enumerate().fold(rounding, |sum, (i, &w)| {
                    let (sx, sy) = if horizontal { (tap.first + i, y) } else { (x, tap.first + i) };
                    sum + i64::from(src[(sy * width + sx) * 3 + c]) * i64::from(w)
                });
                out[(y * out_w + x) * 3 + c] = clip8(sum);
            }
        }
    }
    out
}

/// Resizes `image` to `width x height` exactly as Pillow's bilinear `resize`.
pub(super) fn resize<C: Deref<Target = [u8]>>(image: &ImageBuffer<Rgb<u8>, C>, width: u32, height: u32) -> RgbImage {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let (tw, th) = (width as usize, height as usize);
    let mut buffer = image.as_raw().to_vec();
    if tw != w {
        buffer = pass(&buffer, w, h, &taps(w, tw), true);
    }
    if th != h {
        buffer = pass(&buffer, tw, h, &taps(h, th), false);
    }
    RgbImage::from_raw(width, height, buffer).expect("the passes produce width x height pixels")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_in_fixed_point() {
        for (input, output) in [(640, 321), (427, 214), (10, 37)] {
            for tap in taps(input, output) {
                let sum: i32 = tap.weights.iter().sum();
                assert!((sum - (1 << PRECISION_BITS)).abs() <= tap.weights.len() as i32, "{sum}");
                assert!(tap.first + tap.weights.len() <= input);
            }
        }
    }

    #[test]
    fn a_flat_image_stays_flat() {
        let image = RgbImage::from_pixel(64, 48, image::Rgb([7, 128, 255]));
        let small = resize(&image, 21, 16);
        assert!(small.pixels().all(|p| p.0 == [7, 128, 255]));
    }
}
