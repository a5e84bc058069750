//! Rotations (openpifpaf's `transforms.rotate`): `RotateUniform(30)` and `RotateBy90`, chosen
//! as each data module's `RandomChoice` chooses them ([`Rotations`]).
//!
//! The image turns about its centre `((w - 1) / 2, (h - 1) / 2)` and keeps its size; what
//! comes in from outside is a random grey. Pixels are sampled as `scipy.ndimage.rotate` samples
//! them (order 3, `mode='constant'`): cubic B-spline coefficients of each channel (a causal and
//! an anti-causal recursive filter per axis with the pole `sqrt(3) - 2`, mirror boundaries),
//! evaluated at the rotated position, the fill outside `[0, w - 1] x [0, h - 1]`, rounded and
//! clamped to 8 bits. Keypoints turn with the image, boxes become the box around their turned
//! corners, and the valid area that, clipped to the image. With `prepad` the image is first
//! padded (centred, random grey) to the size of its turned bounding box, so that no corner is
//! cut off (`_prepad`, not for turns under 0.3 degrees).

use image::RgbImage;
use rand::{Rng, RngExt};

use super::Sample;
use crate::metadata::Rotations;

impl Rotations {
    /// The turn to apply, drawn from `rng`: `(angle in degrees, prepad)`, `None` for none.
    /// Draws as openpifpaf does: the choice, then for `RotateBy90` the quarter turns and the
    /// perturbation, for `RotateUniform` the angle.
    pub fn draw(&self, rng: &mut impl Rng) -> Option<(f64, bool)> {
        let choice = rng.random::<f64>();
        if choice < self.by90 {
            let quarters = (rng.random::<f64>() * 4.0).floor();
            let perturbation = (rng.random::<f64>() - 0.5) * 2.0 * self.by90_perturbation;
            Some((quarters * 90.0 + perturbation, self.by90_prepad))
        } else if choice < self.by90 + self.uniform {
            Some(((rng.random::<f64>() - 0.5) * 2.0 * Self::UNIFORM_MAX, true))
        } else {
            None
        }
    }
}

impl Sample {
    /// The rotation [`Rotations::draw`] picks, with its random greys; the sample as it is
    /// without one.
    pub(super) fn rotations(self, rotations: &Rotations, rng: &mut impl Rng) -> Self {
        let Some((angle, prepad)) = rotations.draw(rng) else {
            return self;
        };
        let sample = if prepad { self.prepad(angle, rng.random_range(0..255u8)) } else { self };
        let fill = rng.random_range(0..255u8);
        sample.rotate(angle, fill)
    }

    /// `_prepad`: pads (centred, `fill`) to the bounding size of the image turned by `angle`
    /// degrees, `(w cos + h sin + 1, h cos + w sin + 1)` truncated; nothing under 0.3 degrees.
    pub(super) fn prepad(self, angle: f64, fill: u8) -> Self {
        if angle.abs() < 0.3 {
            return self;
        }
        let (w, h) = self.image.dimensions();
        let (cos, sin) = (angle.abs().to_radians().cos(), angle.abs().to_radians().sin());
        let (w, h) = (f64::from(w), f64::from(h));
        // truncation towards zero, as Python's int()
        let size = [(w * cos + h * sin) as i64 + 1, (h * cos + w * sin) as i64 + 1];
        self.center_pad_to(size.map(|s| s.clamp(0, i64::from(u32::MAX)) as u32), [fill; 3])
    }

    /// `rotate`: turns image, keypoints, boxes and valid area by `angle` degrees
    /// (counter-clockwise on the screen) about the image centre, `fill` where the image had
    /// nothing.
    pub(super) fn rotate(mut self, angle: f64, fill: u8) -> Self {
        let (w, h) = self.image.dimensions();
        let (cos, sin) = cos_sin_degrees(angle);
        if angle != 0.0 {
            self.image = rotate_image(&self.image, cos, sin, fill);
        }
        let (cx, cy) = ((f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0);
        let turn = |x: f64, y: f64| {
            let (dx, dy) = (x - cx, y - cy);
            (cx + cos * dx + sin * dy, cy - sin * dx + cos * dy)
        };
        for ann in &mut self.annotations {
            for k in &mut ann.keypoints {
                let (x, y) = turn(f64::from(k[0]), f64::from(k[1]));
                (k[0], k[1]) = (x as f32, y as f32);
            }
            ann.bbox = turned_box(ann.bbox.map(f64::from), &turn).map(|v| v as f32);
        }
        let va = turned_box(self.valid_area, &turn);
        let (right, bottom) = (f64::from(w) - 1.0, f64::from(h) - 1.0);
        let (x, y) = (va[0].clamp(0.0, right), va[1].clamp(0.0, bottom));
        let corner = ((va[0] + va[2]).clamp(0.0, right), (va[1] + va[3]).clamp(0.0, bottom));
        self.valid_area = [x, y, corner.0 - x, corner.1 - y];
        self
    }
}

/// `utils.rotate_box`: the box `[x, y, w, h]` around the four corners of `bbox` turned.
fn turned_box(bbox: [f64; 4], turn: &impl Fn(f64, f64) -> (f64, f64)) -> [f64; 4] {
    let [x, y, w, h] = bbox;
    let corners = [(x, y), (x + w, y), (x, y + h), (x + w, y + h)].map(|(x, y)| turn(x, y));
    let min_x = corners.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    let max_x = corners.iter().map(|c| c.0).fold(f64::NEG_INFINITY, f64::max);
    let min_y = corners.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    let max_y = corners.iter().map(|c| c.1).fold(f64::NEG_INFINITY, f64::max);
    [min_x, min_y, max_x - min_x, max_y - min_y]
}

/// Cosine and sine of `degrees`, exact at multiples of 90 (as scipy's `cosdg`, `sindg`).
fn cos_sin_degrees(degrees: f64) -> (f64, f64) {
    let turn = degrees.rem_euclid(360.0);
    match turn {
        0.0 => (1.0, 0.0),
        90.0 => (0.0, 1.0),
        180.0 => (-1.0, 0.0),
        270.0 => (0.0, -1.0),
        _ => (degrees.to_radians().cos(), degrees.to_radians().sin()),
    }
}

/// The pole of the cubic B-spline's prefilter.
const POLE: f64 = -0.267_949_192_431_122_7; // sqrt(3) - 2

/// `image` turned by the angle of `(cos, sin)` about its centre, same size, `fill` outside.
fn rotate_image(image: &RgbImage, cos: f64, sin: f64, fill: u8) -> RgbImage {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    // input (row, column) = matrix (row, column) + offset, as scipy's affine transform
    let offset = (cy - (cos * cy + sin * cx), cx - (-sin * cy + cos * cx));
    let mut out = RgbImage::new(w as u32, h as u32);
    let mut coefficients = vec![0.0f64; w * h];
    for channel in 0..3 {
        for (c, p) in coefficients.iter_mut().zip(image.pixels()) {
            *c = f64::from(p.0[channel]);
        }
        spline_coefficients(&mut coefficients, w, h);
        for (index, p) in out.pixels_mut().enumerate() {
            let (row, column) = ((index / w) as f64, (index % w) as f64);
            let y = cos * row + sin * column + offset.0;
            let x = -sin * row + cos * column + offset.1;
            p.0[channel] = if (0.0..=h as f64 - 1.0).contains(&y) && (0.0..=w as f64 - 1.0).contains(&x) {
                let value = spline_at(&coefficients, w, h, y, x);
                // scipy's cast to an unsigned output: + 0.5, clamped, truncated
                (value + 0.5).clamp(0.0, 255.0) as u8
            } else {
                fill
            };
        }
    }
    out
}

/// Replaces the `w x h` row-major samples of `plane` by their cubic B-spline coefficients
/// (scipy's `spline_filter`, order 3, along each axis).
fn spline_coefficients(plane: &mut [f64], w: usize, h: usize) {
    let mut line = vec![0.0; h.max(w)];
    if h > 1 {
        for x in 0..w {
            let column = &mut line[..h];
            column.iter_mut().enumerate().for_each(|(y, v)| *v = plane[y * w + x]);
            prefilter(column);
            column.iter().enumerate().for_each(|(y, v)| plane[y * w + x] = *v);
        }
    }
    if w > 1 {
        plane.chunks_exact_mut(w).for_each(prefilter);
    }
}

/// The cubic B-spline prefilter of one line (gain 6, causal pass from the mirrored start,
/// anti-causal pass from the mirrored end).
fn prefilter(line: &mut [f64]) {
    let n = line.len();
    if n < 2 {
        return;
    }
    let z = POLE;
    let gain = (1.0 - z) * (1.0 - 1.0 / z);
    line.iter_mut().for_each(|v| *v *= gain);
    // causal start: the sum over the mirrored line
    let z_n1 = z.powi(n as i32 - 1);
    let mut start = line[0] + z_n1 * line[n - 1];
    let mut z_i = z;
    for i in 1..n - 1 {
        start += z_i * (line[i] + z_n1 * line[n - 1 - i]);
        z_i *= z;
    }
    line[0] = start / (1.0 - z_n1 * z_n1);
    for i in 1..n {
        line[i] += z * line[i - 1];
    }
    line[n - 1] = (z * line[n - 2] + line[n - 1]) * z / (z * z - 1.0);
    for i in (0..n - 1).rev() {
        line[i] = z * (line[i + 1] - line[i]);
    }
}

/// The cubic B-spline of `coefficients` (`w x h`, row-major) at row `y`, column `x`, with
/// mirrored coefficients beyond the edges.
fn spline_at(coefficients: &[f64], w: usize, h: usize, y: f64, x: f64) -> f64 {
    let (ys, wy) = taps(y, h);
    let (xs, wx) = taps(x, w);
    let mut sum = 0.0;
    for (row, weight_y) in ys.iter().zip(wy) {
        let line = &coefficients[row * w..(row + 1) * w];
        let across: f64 = xs.iter().zip(wx).map(|(&column, weight_x)| line[column] * weight_x).sum();
        sum += weight_y * across;
    }
    sum
}

/// The four sample indices (mirrored into `0..len`) and cubic B-spline weights at `at`.
fn taps(at: f64, len: usize) -> ([usize; 4], [f64; 4]) {
    let floor = at.floor();
    let t = at - floor;
    let u = 1.0 - t;
    let weights = [
        u * u * u / 6.0,
        (t * t * (t - 2.0) * 3.0 + 4.0) / 6.0,
        (u * u * (u - 2.0) * 3.0 + 4.0) / 6.0,
        t * t * t / 6.0,
    ];
    let start = floor as i64 - 1;
    let indices = [0, 1, 2, 3].map(|k| mirror(start + k, len));
    (indices, weights)
}

/// `index` mirrored into `0..len` about the first and last sample (whole-sample symmetry).
fn mirror(index: i64, len: usize) -> usize {
    if len <= 1 {
        return 0;
    }
    let period = 2 * (len as i64 - 1);
    let folded = index.rem_euclid(period);
    (if folded >= len as i64 { period - folded } else { folded }) as usize
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use serde_json::Value;

    use super::*;
    use crate::augment::fixtures::{cases, compare, expected, input};
    use crate::encoder::rescaler::GroundTruth;

    fn numbers(value: &Value) -> Vec<f64> {
        value.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    }

    fn annotations(value: &Value) -> Vec<GroundTruth> {
        let anns = value.as_array().unwrap();
        anns.iter()
            .map(|a| {
                let keypoints = a["keypoints"].as_array().unwrap().iter().map(|k| {
                    let k = numbers(k);
                    [k[0] as f32, k[1] as f32, k[2] as f32]
                });
                let b = numbers(&a["bbox"]);
                GroundTruth { keypoints: keypoints.collect(), bbox: [0, 1, 2, 3].map(|i| b[i] as f32), iscrowd: false }
            })
            .collect()
    }

    #[test]
    fn rotations_match_openpifpafs_images_keypoints_boxes_and_valid_areas() {
        let cases = cases("rotate");
        assert_eq!(cases.len(), 10);
        for case in cases {
            let name = case["name"].as_str().unwrap();
            let angle = case["angle"].as_f64().unwrap();
            let mut sample = Sample::new(input(&case), annotations(&case["anns_in"]));
            assert_eq!(sample.valid_area.to_vec(), numbers(&case["valid_area_in"]), "{name}");
            if case["prepad"].as_bool().unwrap() {
                let pad_fill = case["pad_fill"].as_u64().map_or(0, |f| f as u8);
                sample = sample.prepad(angle, pad_fill);
            }
            let fill = case["fill"].as_u64().map_or(0, |f| f as u8);
            let sample = sample.rotate(angle, fill);

            let (max, share) = compare(&sample.image, &expected(&case));
            assert_eq!((max, share), (0, 0.0), "{name}: the image differs");
            let va = numbers(&case["valid_area_out"]);
            for (ours, theirs) in sample.valid_area.iter().zip(&va) {
                assert!((ours - theirs).abs() < 1e-6, "{name}: valid area {:?} vs {va:?}", sample.valid_area);
            }
            let theirs = annotations(&case["anns_out"]);
            assert_eq!(sample.annotations.len(), theirs.len(), "{name}");
            for (a, b) in sample.annotations.iter().zip(&theirs) {
                for (k, l) in a.keypoints.iter().zip(&b.keypoints) {
                    assert!(
                        (k[0] - l[0]).abs() < 1e-3 && (k[1] - l[1]).abs() < 1e-3 && k[2] == l[2],
                        "{name}: {k:?} vs {l:?}"
                    );
                }
                for (u, v) in a.bbox.iter().zip(&b.bbox) {
                    assert!((u - v).abs() < 1e-3, "{name}: box {:?} vs {:?}", a.bbox, b.bbox);
                }
            }
        }
    }

    #[test]
    fn splines_reproduce_the_samples_they_were_fitted_to() {
        let mut line: Vec<f64> = (0..9).map(|i| f64::from(i * i % 7)).collect();
        let samples = line.clone();
        prefilter(&mut line);
        for (i, s) in samples.iter().enumerate() {
            let (indices, weights) = taps(i as f64, line.len());
            let value: f64 = indices.iter().zip(weights).map(|(&k, w)| line[k] * w).sum();
            assert!((value - s).abs() < 1e-9, "{i}: {value} vs {s}");
        }
    }

    #[test]
    fn draws_follow_the_data_modules_choice() {
        let mut rng = StdRng::seed_from_u64(5);
        let posetrack = Rotations { by90: 0.25, by90_perturbation: 30.0, by90_prepad: true, uniform: 0.75 };
        let draws: Vec<_> = (0..2000).map(|_| posetrack.draw(&mut rng)).collect();
        assert!(draws.iter().all(Option::is_some));
        let near_quarter = |a: f64| (a - 90.0 * (a / 90.0).round()).abs() <= 30.0;
        assert!(draws.iter().flatten().all(|&(a, prepad)| prepad && near_quarter(a)));
        let beyond_uniform = draws.iter().flatten().filter(|(a, _)| a.abs() > 30.0).count();
        assert!((300..700).contains(&beyond_uniform), "{beyond_uniform} turns beyond 30 degrees");

        let cocokp = Rotations { uniform: 0.4, ..Rotations::NONE };
        let turned: Vec<_> = (0..2000).filter_map(|_| cocokp.draw(&mut rng)).collect();
        assert!((700..900).contains(&turned.len()), "{} of 2000 turned", turned.len());
        assert!(turned.iter().all(|&(a, prepad)| prepad && a.abs() <= 30.0));
        assert!((0..100).all(|_| Rotations::NONE.draw(&mut rng).is_none()));
    }

    #[test]
    fn mirrored_indices_stay_inside() {
        assert_eq!([-2, -1, 0, 4, 5, 6, 9].map(|i| mirror(i, 5)), [2, 1, 0, 4, 3, 2, 1]);
        assert_eq!([-1, 0, 1, 2, 3].map(|i| mirror(i, 2)), [1, 0, 1, 0, 1]);
        assert_eq!(mirror(7, 1), 0);
    }
}
