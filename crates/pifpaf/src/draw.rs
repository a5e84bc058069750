//! Poses drawn on their image as openpifpaf's `KeypointPainter` draws them by default: each
//! connection in matplotlib's `tab20` colour of its index (`tab20((i % 20 + 0.05) / 20)`),
//! 6 px wide with round caps, solid where both keypoints score above 0.5 and dashed otherwise,
//! and the visible keypoints as small white dots.

use std::path::Path;

use image::RgbImage;

use crate::annotation::Annotation;
use crate::metadata::Connection;
use crate::{Error, Result};

/// matplotlib's `tab20` colour map at openpifpaf's sample points, as 8-bit RGB.
pub const TAB20: [[u8; 3]; 20] = [
    [31, 119, 180],
    [174, 199, 232],
    [255, 127, 14],
    [255, 187, 120],
    [44, 160, 44],
    [152, 223, 138],
    [214, 39, 40],
    [255, 152, 150],
    [148, 103, 189],
    [197, 176, 213],
    [140, 86, 75],
    [196, 156, 148],
    [227, 119, 194],
    [247, 182, 210],
    [127, 127, 127],
    [199, 199, 199],
    [188, 189, 34],
    [219, 219, 141],
    [23, 190, 207],
    [158, 218, 229],
];

/// Line width in pixels (`KeypointPainter.line_width` without monocolour connections).
const LINE_WIDTH: f32 = 6.0;
/// Keypoint dot diameter (`marker_size = max(1, int(line_width * 0.5))`).
const MARKER_SIZE: f32 = 3.0;
/// Keypoints above this score make solid connections (`solid_threshold`).
const SOLID_THRESHOLD: f32 = 0.5;
/// matplotlib's dashed pattern for this width: on and off lengths in pixels.
const DASH: (f32, f32) = (3.7 * LINE_WIDTH, 1.6 * LINE_WIDTH);

/// Draws `poses` (in `image`'s pixels) with their `skeleton` (0-based connections).
pub fn draw_poses(image: &mut RgbImage, poses: &[Annotation], skeleton: &[Connection]) {
    for pose in poses {
        let k = &pose.keypoints;
        for (i, &(a, b)) in skeleton.iter().enumerate() {
            let (Some(p), Some(q)) = (k.get(a), k.get(b)) else { continue };
            if p.confidence <= 0.0 || q.confidence <= 0.0 {
                continue;
            }
            let solid = p.confidence > SOLID_THRESHOLD && q.confidence > SOLID_THRESHOLD;
            segment(image, (p.x, p.y), (q.x, q.y), LINE_WIDTH, TAB20[i % 20], solid);
        }
        for keypoint in k.iter().filter(|k| k.confidence > 0.0) {
            let at = (keypoint.x, keypoint.y);
            segment(image, at, at, MARKER_SIZE, [255, 255, 255], true);
        }
    }
}

/// A thick segment with round caps: every pixel centre within `width / 2` of it, skipping the
/// dash gaps unless `solid`.
fn segment(image: &mut RgbImage, from: (f32, f32), to: (f32, f32), width: f32, color: [u8; 3], solid: bool) {
    let radius = width / 2.0;
    if ![from.0, from.1, to.0, to.1].iter().all(|v| v.is_finite()) {
        return;
    }
    let (w, h) = (image.width() as f32, image.height() as f32);
    let x0 = (from.0.min(to.0) - radius).floor().clamp(0.0, w) as u32;
    let x1 = (from.0.max(to.0) + radius).ceil().clamp(0.0, w) as u32;
    let y0 = (from.1.min(to.1) - radius).floor().clamp(0.0, h) as u32;
    let y1 = (from.1.max(to.1) + radius).ceil().clamp(0.0, h) as u32;
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let length2 = dx * dx + dy * dy;
    for y in y0..y1 {
        for x in x0..x1 {
            let (px, py) = (x as f32 + 0.5 - from.0, y as f32 + 0.5 - from.1);
            let t = if length2 > 0.0 { ((px * dx + py * dy) / length2).clamp(0.0, 1.0) } else { 0.0 };
            let (ex, ey) = (px - t * dx, py - t * dy);
            if ex * ex + ey * ey > radius * radius {
                continue;
            }
            if !solid && (t * length2.sqrt()) % (DASH.0 + DASH.1) > DASH.0 {
                continue;
            }
            image.put_pixel(x, y, image::Rgb(color));
        }
    }
}

/// Writes `image` as a JPEG (quality 90, libjpeg-turbo) to `path`.
pub fn write_jpeg(image: &RgbImage, path: &Path) -> Result<()> {
    let encoded = std::panic::catch_unwind(|| -> std::io::Result<Vec<u8>> {
        let mut compress = mozjpeg::Compress::new(mozjpeg::ColorSpace::JCS_RGB);
        compress.set_size(image.width() as usize, image.height() as usize);
        compress.set_quality(90.0);
        let mut started = compress.start_compress(Vec::new())?;
        started.write_scanlines(image.as_raw())?;
        started.finish()
    });
    let bytes = match encoded {
        Ok(Ok(bytes)) => bytes,
        Ok(Err(e)) => return Err(Error::Image { path: path.to_owned(), reason: format!("cannot encode: {e}") }),
        Err(_) => return Err(Error::Image { path: path.to_owned(), reason: "libjpeg failed to encode".into() }),
    };
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotation::Keypoint;

    fn keypoint(x: f32, y: f32, confidence: f32) -> Keypoint {
        Keypoint { x, y, confidence, scale: 1.0 }
    }

    #[test]
    fn connections_take_their_tab20_colour_and_keypoints_are_white() {
        let mut image = RgbImage::new(100, 60);
        let keypoints = vec![keypoint(10.0, 30.0, 0.9), keypoint(90.0, 30.0, 0.8), keypoint(50.0, 5.0, 0.0)];
        let pose = Annotation { keypoints, score: 0.5, category_id: 1 };
        draw_poses(&mut image, &[pose], &[(0, 2), (0, 1)]);
        assert_eq!(image.get_pixel(50, 30).0, TAB20[1], "the second connection");
        assert_eq!(image.get_pixel(50, 32).0, TAB20[1], "6 px wide");
        assert_eq!(image.get_pixel(50, 34).0, [0, 0, 0], "and no wider");
        assert_eq!(image.get_pixel(10, 30).0, [255, 255, 255], "a keypoint");
        assert_eq!(image.get_pixel(50, 10).0, [0, 0, 0], "nothing to an invisible keypoint");
    }

    #[test]
    fn weak_connections_are_dashed() {
        let mut image = RgbImage::new(100, 20);
        let pose = Annotation {
            keypoints: vec![keypoint(0.0, 10.0, 0.3), keypoint(100.0, 10.0, 0.3)],
            score: 0.3,
            category_id: 1,
        };
        draw_poses(&mut image, &[pose], &[(0, 1)]);
        let drawn = (0..100).filter(|&x| image.get_pixel(x, 10).0 == TAB20[0]).count();
        assert!(drawn > 50 && drawn < 90, "{drawn} of 100 pixels drawn");
    }
}
