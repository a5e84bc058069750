//! Poses drawn on their image as openpifpaf's `KeypointPainter` draws them by default: each
//! connection in matplotlib's `tab20` colour of its index (`tab20((i % 20 + 0.05) / 20)`),
//! 6 px wide with round caps, solid where both keypoints score above 0.5 and dashed otherwise,
//! and the visible keypoints as small white dots. Tracked poses ([`draw_tracks`]) are drawn as
//! its painter draws annotations with an `id_`: the whole skeleton in the track's `tab20`
//! colour, with the id written beside the pose.

use std::path::Path;

use image::RgbImage;

use crate::annotation::Annotation;
use crate::metadata::Connection;
use crate::tracking::TrackedPose;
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
        draw_pose(image, pose, skeleton, |connection| TAB20[connection % 20]);
    }
}

/// Draws tracked poses (in `image`'s pixels), each in its track's colour, with its track id.
pub fn draw_tracks(image: &mut RgbImage, poses: &[TrackedPose], skeleton: &[Connection]) {
    for pose in poses {
        let color = TAB20[(pose.track_id % 20) as usize];
        draw_pose(image, &pose.annotation, skeleton, |_| color);
        // the id to the upper right of the topmost visible keypoint
        let visible = pose.annotation.keypoints.iter().filter(|k| k.confidence > 0.0);
        if let Some(top) = visible.min_by(|a, b| a.y.total_cmp(&b.y)) {
            draw_number(image, pose.track_id, (top.x + LINE_WIDTH, top.y - 6.0 * DIGIT_SCALE), color);
        }
    }
}

/// One pose's connections in `color(connection index)` and its keypoints.
fn draw_pose(image: &mut RgbImage, pose: &Annotation, skeleton: &[Connection], color: impl Fn(usize) -> [u8; 3]) {
    let k = &pose.keypoints;
    for (i, &(a, b)) in skeleton.iter().enumerate() {
        let (Some(p), Some(q)) = (k.get(a), k.get(b)) else { continue };
        if p.confidence <= 0.0 || q.confidence <= 0.0 {
            continue;
        }
        let solid = p.confidence > SOLID_THRESHOLD && q.confidence > SOLID_THRESHOLD;
        segment(image, (p.x, p.y), (q.x, q.y), LINE_WIDTH, color(i), solid);
    }
    for keypoint in k.iter().filter(|k| k.confidence > 0.0) {
        let at = (keypoint.x, keypoint.y);
        segment(image, at, at, MARKER_SIZE, [255, 255, 255], true);
    }
}

/// Pixels per cell of the digit font.
const DIGIT_SCALE: f32 = 3.0;

/// The digits 0-9 as 3x5 bitmaps, one row per entry, the high bit of three the left column.
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b001, 0b001, 0b001],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

/// Writes `number` with its top left corner at `at`, in `color`, clipped to the image.
fn draw_number(image: &mut RgbImage, number: u64, at: (f32, f32), color: [u8; 3]) {
    let (w, h) = (image.width() as i64, image.height() as i64);
    if !(at.0.is_finite() && at.1.is_finite()) {
        return;
    }
    let cell = DIGIT_SCALE as i64;
    let (mut x0, y0) = (at.0 as i64, at.1 as i64);
    for digit in number.to_string().bytes().map(|b| usize::from(b - b'0')) {
        for (row, bits) in DIGITS[digit].iter().enumerate() {
            for column in 0..3 {
                if bits & (0b100 >> column) == 0 {
                    continue;
                }
                for y in y0 + row as i64 * cell..y0 + (row as i64 + 1) * cell {
                    for x in x0 + column * cell..x0 + (column + 1) * cell {
                        if (0..w).contains(&x) && (0..h).contains(&y) {
                            image.put_pixel(x as u32, y as u32, image::Rgb(color));
                        }
                    }
                }
            }
        }
        x0 += 4 * cell;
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
    let bytes = crate::jpeg::encode(image, 90)
        .map_err(|e| Error::Image { path: path.to_owned(), reason: format!("cannot encode: {e}") })?;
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
    fn tracks_take_their_colour_and_show_their_id() {
        let mut image = RgbImage::new(80, 80);
        let keypoints = vec![keypoint(20.0, 40.0, 0.9), keypoint(60.0, 40.0, 0.9)];
        let pose = Annotation { keypoints, score: 0.9, category_id: 1 };
        draw_tracks(&mut image, &[TrackedPose { track_id: 7, annotation: pose }], &[(0, 1)]);
        assert_eq!(image.get_pixel(40, 40).0, TAB20[7]);
        // the "7": its top row is lit, starting right of the topmost keypoint
        let top = 40 - 18;
        assert_eq!(image.get_pixel(27, top).0, TAB20[7]);
        assert_eq!(image.get_pixel(27, top + 14).0, [0, 0, 0]);
        assert_eq!(image.get_pixel(33, top + 14).0, TAB20[7]);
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
