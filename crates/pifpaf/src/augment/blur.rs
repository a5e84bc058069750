//! Blurs (openpifpaf's `transforms.Blur` and `transforms.HorizontalBlur`): Gaussian filters as
//! `scipy.ndimage.gaussian_filter` / `gaussian_filter1d` apply them to an 8-bit image — a
//! kernel of radius `round(4 sigma)` normalised to sum 1, `reflect` borders (half-sample
//! symmetric), one pass per axis (rows first, then columns) each written back to 8 bits, by
//! truncation, before the next.

use image::RgbImage;

/// The largest sigma of `Blur`, in pixels (its `max_sigma`).
pub const BLUR_MAX_SIGMA: f64 = 5.0;

/// The sigma of `HorizontalBlur`, in pixels, before its random factor `0.8 + 0.4 U`.
pub const HORIZONTAL_BLUR_SIGMA: f64 = 5.0;

/// `Blur`: a Gaussian blur of `sigma` pixels along both axes.
pub(super) fn blur(image: &mut RgbImage, sigma: f64) {
    filter_axis(image, sigma, Axis::Y);
    filter_axis(image, sigma, Axis::X);
}

/// `HorizontalBlur`: a Gaussian blur of `sigma` pixels along x only.
pub(super) fn horizontal_blur(image: &mut RgbImage, sigma: f64) {
    filter_axis(image, sigma, Axis::X);
}

/// An image axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Axis {
    X,
    Y,
}

/// One pass of `gaussian_filter1d` along `axis`; nothing for a sigma of (almost) 0, as
/// scipy's `gaussian_filter` skips such axes.
fn filter_axis(image: &mut RgbImage, sigma: f64, axis: Axis) {
    if sigma.is_nan() || sigma <= 1e-15 {
        return;
    }
    let weights = kernel(sigma);
    let (w, h) = (image.width() as usize, image.height() as usize);
    let (len, lines, step, across) = match axis {
        Axis::X => (w, h, 3, 3 * w),
        Axis::Y => (h, w, 3 * w, 3),
    };
    let radius = weights.len() - 1;
    let data: &mut [u8] = image;
    let mut line = vec![0.0f64; len + 2 * radius];
    for l in 0..lines {
        for channel in 0..3 {
            let at = |i: usize| l * across + channel + i * step;
            for (k, v) in line.iter_mut().enumerate() {
                *v = f64::from(data[at(reflect(k as i64 - radius as i64, len))]);
            }
            for i in 0..len {
                let centre = i + radius;
                let mut sum = line[centre] * weights[0];
                for (j, weight) in weights.iter().enumerate().skip(1) {
                    sum += (line[centre + j] + line[centre - j]) * weight;
                }
                // scipy's copy of a float line into an 8-bit array: a C cast
                data[at(i)] = sum.clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// The half kernel of `_gaussian_kernel1d(sigma, 0, radius)`: weights at offsets `0..=radius`,
/// `radius = int(4 sigma + 0.5)`, normalised so that the whole kernel sums to 1 (the sum
/// taken as numpy takes it).
fn kernel(sigma: f64) -> Vec<f64> {
    let radius = (4.0 * sigma + 0.5) as usize;
    let full: Vec<f64> =
        (-(radius as i64)..=radius as i64).map(|x| (-0.5 / (sigma * sigma) * (x * x) as f64).exp()).collect();
    let total = crate::numpy::sum(&full);
    full[radius..].iter().map(|v| v / total).collect()
}

/// `index` reflected into `0..len` about the outer edges of the first and last sample
/// (scipy's `reflect`: `d c b a | a b c d | d c b a`).
fn reflect(index: i64, len: usize) -> usize {
    let period = 2 * len as i64;
    let folded = index.rem_euclid(period);
    (if folded >= len as i64 { period - 1 - folded } else { folded }) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::augment::fixtures::{cases, compare, expected, input};

    #[test]
    fn blurs_match_scipys() {
        for kind in ["blur", "hblur"] {
            let cases = cases(kind);
            assert_eq!(cases.len(), 2);
            for case in cases {
                let sigma = case["sigma"].as_f64().unwrap();
                let mut image = input(&case);
                match kind {
                    "blur" => blur(&mut image, sigma),
                    _ => horizontal_blur(&mut image, sigma),
                }
                let (max, share) = compare(&image, &expected(&case));
                // the truncation to 8 bits meets the last bit of the float sums in a few pixels
                assert!(max <= 1 && share < 0.005, "{kind} {sigma}: differs by up to {max} in {:.2}%", 100.0 * share);
            }
        }
    }

    #[test]
    fn kernels_sum_to_one_and_reflection_stays_inside() {
        for sigma in [0.3, 1.0, 2.5, 5.0] {
            let k = kernel(sigma);
            let total = k[0] + 2.0 * k[1..].iter().sum::<f64>();
            assert!((total - 1.0).abs() < 1e-12, "{sigma}: {total}");
        }
        assert_eq!([-3, -1, 0, 3, 4, 6, 8].map(|i| reflect(i, 4)), [2, 0, 0, 3, 3, 1, 0]);
    }
}
