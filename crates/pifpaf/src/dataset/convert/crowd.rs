//! ApolloCar3D's ignore masks as crowd annotations (`_process_mask` of openpifpaf's
//! `apollo_to_coco.py`).
//!
//! openpifpaf blurs the grey mask (`cv2.GaussianBlur`, sigma 3: a 19-tap kernel for 8-bit
//! images, reflected borders) and writes the bounding rectangle of every contour
//! `cv2.findContours(..., RETR_TREE, ...)` finds in it. Here the blur is a float separable
//! Gaussian rounded to 8 bits (OpenCV's fixed-point arithmetic may differ by one grey level,
//! so a box edge may differ by a pixel), and the regions are the 8-connected components of the
//! non-zero pixels, outer borders only: `RETR_TREE` also lists the border of each hole, which
//! this leaves out. Components come in OpenCV's list order for top-level contours, the reverse
//! of their raster-scan discovery.

use std::path::Path;

use super::AnnotationRecord;
use crate::{Error, Result};

/// `cv2.GaussianBlur`'s kernel radius for sigma 3 on 8-bit images: `round(3 * 3 * 2 + 1) | 1`
/// taps.
const RADIUS: usize = 9;
const SIGMA: f64 = 3.0;

/// The crowd annotations of image `image_id` from its mask file: `iscrowd` 1, no keypoints,
/// id `<image id>00<index>`.
pub(super) fn crowd_annotations(mask: &Path, image_id: u64) -> Result<Vec<AnnotationRecord>> {
    let (width, height, pixels) = read_gray(mask)?;
    let blurred = blur(width, height, &pixels);
    regions(width, height, &blurred)
        .into_iter()
        .enumerate()
        .map(|(index, bbox)| {
            let id = format!("{image_id}00{index}")
                .parse()
                .map_err(|_| Error::dataset(mask, format!("the crowd id {image_id}00{index} is too large")))?;
            Ok(AnnotationRecord {
                image_id,
                category_id: 1,
                iscrowd: 1,
                id,
                area: bbox[2] * bbox[3],
                bbox,
                num_keypoints: 0,
                keypoints: Vec::new(),
                segmentation: Vec::new(),
            })
        })
        .collect()
}

/// `cv2.imread(path, cv2.IMREAD_GRAYSCALE)`: libjpeg's grey output for a JPEG, luma otherwise.
fn read_gray(path: &Path) -> Result<(usize, usize, Vec<u8>)> {
    let bytes = crate::limits::read(path, crate::limits::MAX_IMAGE_BYTES)?;
    let fail = |reason: String| Error::Image { path: path.to_owned(), reason };
    if crate::jpeg::is_jpeg(&bytes) {
        return crate::jpeg::decode_gray(&bytes, crate::limits::MAX_IMAGE_SIDE).map_err(fail);
    }
    let image = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| fail(e.to_string()))?
        .decode()
        .map_err(|e| fail(e.to_string()))?
        .into_luma8();
    Ok((image.width() as usize, image.height() as usize, image.into_raw()))
}

/// `BORDER_REFLECT_101` index: `-1 -> 1`, `n -> n - 2`.
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let i = i.rem_euclid(period);
    (if i < n { i } else { period - i }) as usize
}

/// The separable Gaussian blur, rounded to 8 bits: rows, then columns, each output row on
/// its own thread (ApolloCar3D's masks are 3384 x 2710).
fn blur(width: usize, height: usize, pixels: &[u8]) -> Vec<u8> {
    use rayon::prelude::*;
    let kernel: Vec<f64> = (0..=2 * RADIUS)
        .map(|i| {
            let d = i as f64 - RADIUS as f64;
            (-d * d / (2.0 * SIGMA * SIGMA)).exp()
        })
        .collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    let offset = |i: usize, k: usize| i as isize + k as isize - RADIUS as isize;
    let mut rows = vec![0.0; width * height];
    rows.par_chunks_mut(width).enumerate().for_each(|(y, out)| {
        let row = &pixels[y * width..(y + 1) * width];
        for (x, value) in out.iter_mut().enumerate() {
            *value = kernel.iter().enumerate().map(|(k, w)| w * f64::from(row[reflect(offset(x, k), width)])).sum();
        }
    });
    let mut blurred = vec![0u8; width * height];
    blurred.par_chunks_mut(width).enumerate().for_each(|(y, out)| {
        let mut sum = vec![0.0; width];
        for (k, w) in kernel.iter().enumerate() {
            let source = reflect(offset(y, k), height);
            for (s, v) in sum.iter_mut().zip(&rows[source * width..(source + 1) * width]) {
                *s += w * v;
            }
        }
        for (o, s) in out.iter_mut().zip(&sum) {
            *o = s.round().clamp(0.0, 255.0) as u8;
        }
    });
    blurred
}

/// The bounding rectangles `[x, y, w, h]` of the 8-connected non-zero regions, in the reverse
/// of the order a raster scan meets them.
fn regions(width: usize, height: usize, pixels: &[u8]) -> Vec<[i64; 4]> {
    let mut seen = vec![false; pixels.len()];
    let mut boxes = Vec::new();
    let mut stack = Vec::new();
    for start in 0..pixels.len() {
        if pixels[start] == 0 || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % width, i / width);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            for ny in y.saturating_sub(1)..=(y + 1).min(height - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(width - 1) {
                    let j = ny * width + nx;
                    if pixels[j] != 0 && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        boxes.push([x0 as i64, y0 as i64, (x1 - x0 + 1) as i64, (y1 - y0 + 1) as i64]);
    }
    boxes.reverse();
    boxes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect_101_mirrors_without_repeating_the_edge() {
        assert_eq!([-2, -1, 0, 4, 5, 6].map(|i| reflect(i, 5)), [2, 1, 0, 4, 3, 2]);
    }

    #[test]
    fn a_square_grows_by_the_blur_and_regions_come_last_found_first() {
        let (w, h) = (80, 40);
        let mut mask = vec![0u8; w * h];
        for y in 10..20 {
            for x in 10..20 {
                mask[y * w + x] = 255;
            }
        }
        mask[30 * w + 60] = 255;
        let blurred = blur(w, h, &mask);
        let boxes = regions(w, h, &blurred);
        // the lone pixel, found second, is listed first; along an axis 255 g(0) g(d) / Z^2
        // (g(d) = e^(-d^2 / 18), Z = 7.52) is 0.61 at d = 6, rounding to 1, and 0.30 at d = 7
        assert_eq!(boxes[0], [54, 24, 13, 13]);
        // a block grows by 8 pixels a side: the taps 8 and 9 away sum to 255 * 0.0053 = 1.35,
        // the tap 9 away alone to 0.38 (as OpenCV's blur grows the fixture's mask blocks)
        assert_eq!(boxes[1], [2, 2, 26, 26]);
        assert_eq!(boxes.len(), 2);
    }
}
