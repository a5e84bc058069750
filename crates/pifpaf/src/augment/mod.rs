//! Training augmentations (paper Sec. V-C; openpifpaf's keypoint data modules' training
//! transforms, in their order): `NormalizeAnnotations`, `AnnotationJitter` (CrowdPose only),
//! `HFlip` (p 0.5, keypoints swapped by the pose's flip pairs), `RescaleRelative` (scale
//! 2^U(log2 lo, log2 hi), CocoKp's 0.4 to 2, with a horizontal stretch U(0.75, 1.33)), `Blur`
//! (`--*-blur`, off by default), the rotations (`RotateBy90` with `--*-orientation-invariant`,
//! `RotateUniform(30)` with the data module's probability, [`Rotations`]), `Crop` to
//! the square edge around the annotations' area of interest, `CenterPad` with a random grey,
//! `MinSize` (ApolloCar3D only: small annotations become crowds), then colour jitter
//! (brightness and saturation ±40%, contrast ±10%, hue ±0.1), JPEG artefacts (p 0.1, quality 50)
//! and grayscale (p 0.01). Every random choice comes from the generator passed in, so a sample
//! is reproducible from its seed. [`AugmentConfig::for_dataset`] takes a dataset's settings
//! from [`TrainingDefaults`].

use image::RgbImage;
use rand::{Rng, RngExt};

use crate::encoder::rescaler::GroundTruth;
use crate::metadata::{PoseMeta, Rotations, TrainingDefaults};
use crate::preprocess::{Geometry, Padding, Preprocess};
use crate::{Error, Result};

mod blur;
#[cfg(test)]
mod fixtures;
pub mod pair;
mod rotate;

/// The augmentation settings, with openpifpaf's CocoKp defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentConfig {
    /// `--cocokp-square-edge`: the side of the training images.
    pub square_edge: u32,
    /// Probability of a horizontal flip.
    pub hflip: f64,
    /// Range of the relative rescale (sampled uniformly in log2), times `--cocokp-rescale-images`.
    pub scale_range: (f64, f64),
    /// Range of the horizontal stretch.
    pub stretch_range: (f64, f64),
    /// Whether to jitter colours, add JPEG artefacts and turn some images grayscale.
    pub colour: bool,
    /// `AnnotationJitter(epsilon)` first: every keypoint moved by up to this many pixels per
    /// axis, every box corner and size by half of it; 0: none.
    pub annotation_jitter: f64,
    /// `MinSize(min_side)` after the pad: annotations whose box is not wider and taller than
    /// this become crowds.
    pub min_size: Option<f32>,
    /// `RescaleRelative(absolute_reference)`: the rescale is relative to the image resized to
    /// this long edge, not to the image (PoseTrack's 801); `None`: to the image.
    pub absolute_reference: Option<u32>,
    /// The rotations after the rescale.
    pub rotations: Rotations,
    /// Probability of `Blur` (sigma `5 U` pixels) before the rotations (single images; frame
    /// pairs blur after the pad, see [`pair::PairConfig::blur`]).
    pub blur: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            square_edge: 385,
            hflip: 0.5,
            scale_range: (0.4, 2.0),
            stretch_range: (0.75, 1.33),
            colour: true,
            annotation_jitter: 0.0,
            min_size: None,
            absolute_reference: None,
            rotations: Rotations { uniform: 0.4, ..Rotations::NONE },
            blur: 0.0,
        }
    }
}

impl AugmentConfig {
    /// A dataset's augmentation with its data module's defaults (without the extended scale).
    pub fn for_dataset(defaults: &TrainingDefaults) -> Self {
        Self {
            square_edge: defaults.square_edge,
            hflip: defaults.hflip,
            scale_range: defaults.scale_range,
            stretch_range: defaults.stretch_range,
            colour: true,
            annotation_jitter: defaults.annotation_jitter,
            min_size: defaults.min_size,
            absolute_reference: defaults.absolute_reference,
            rotations: defaults.rotations,
            blur: 0.0,
        }
    }
}

/// An image with its annotations and valid area (`[x, y, w, h]`, pixels) as the transforms
/// pass them on (openpifpaf's `image, anns, meta`).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The image.
    pub image: RgbImage,
    /// The annotations in the image's pixels.
    pub annotations: Vec<GroundTruth>,
    /// Where the image has content (outside it: padding).
    pub valid_area: [f64; 4],
    /// For a frame of a tracking pair, the track of each annotation (empty otherwise).
    pub track_ids: Vec<i64>,
}

impl Sample {
    /// `NormalizeAnnotations`: the whole image is valid, `[0, 0, w - 1, h - 1]`.
    pub fn new(image: RgbImage, annotations: Vec<GroundTruth>) -> Self {
        let (w, h) = image.dimensions();
        let valid_area = [0.0, 0.0, f64::from(w) - 1.0, f64::from(h) - 1.0];
        Self { image, annotations, valid_area, track_ids: Vec::new() }
    }

    /// `AnnotationJitter(epsilon)`: keypoints moved by `epsilon` U(-1, 1) per coordinate, boxes
    /// by half that.
    fn jitter(mut self, epsilon: f64, rng: &mut impl Rng) -> Self {
        let mut draw = |scale: f64| (scale * (rng.random::<f64>() - 0.5) * 2.0) as f32;
        for ann in &mut self.annotations {
            for k in &mut ann.keypoints {
                k[0] += draw(epsilon);
                k[1] += draw(epsilon);
            }
            for v in &mut ann.bbox {
                *v += draw(0.5 * epsilon);
            }
        }
        self
    }

    /// `MinSize(min_side)`: annotations whose box is not larger than `min_side` both ways
    /// become crowds.
    fn min_size(mut self, min_side: f32) -> Self {
        for ann in &mut self.annotations {
            if ann.bbox[2] <= min_side || ann.bbox[3] <= min_side {
                ann.iscrowd = true;
            }
        }
        self
    }

    /// `HFlip`: mirrors image, keypoints (swapped by `flip`, except in crowds), boxes and
    /// valid area.
    fn hflip(mut self, flip: &[usize]) -> Self {
        let w = self.image.width() as f32;
        image::imageops::flip_horizontal_in_place(&mut self.image);
        for ann in &mut self.annotations {
            for k in &mut ann.keypoints {
                k[0] = -k[0] - 1.0 + w;
            }
            if !ann.iscrowd && flip.len() == ann.keypoints.len() {
                let flipped: Vec<[f32; 3]> = (0..flip.len()).map(|i| ann.keypoints[flip[i]]).collect();
                ann.keypoints = flipped;
            }
            ann.bbox[0] = -(ann.bbox[0] + ann.bbox[2]) - 1.0 + w;
        }
        self.valid_area[0] = -(self.valid_area[0] + self.valid_area[2]) - 1.0 + f64::from(w);
        self
    }

    /// `_scale`: resizes to `(tw, th)` ([`zoom`](crate::preprocess::zoom)); annotations and valid area scale by
    /// `(tw - 1) / (w - 1)` per axis.
    fn rescale(mut self, tw: u32, th: u32) -> Result<Self> {
        let (w, h) = self.image.dimensions();
        if w < 2 || h < 2 || tw < 2 || th < 2 {
            return Err(Error::invalid("image", format!("{w}x{h} cannot be rescaled to {tw}x{th}")));
        }
        let scale = [f64::from(tw - 1) / f64::from(w - 1), f64::from(th - 1) / f64::from(h - 1)];
        let geometry = Geometry { rescaled: (tw, th), padded: (tw, th), scale, shift: [0, 0] };
        self.image = crate::preprocess::zoom(&self.image, tw, th);
        self.annotations = self.annotations.iter().map(|a| a.transformed(&geometry)).collect();
        for (i, v) in self.valid_area.iter_mut().enumerate() {
            *v *= scale[i % 2];
        }
        Ok(self)
    }

    /// `Crop(edge, use_area_of_interest=True)`: a random `edge`-sided window near the
    /// annotated people; boxes clipped to the new valid area, annotations without box left out.
    fn crop(self, edge: u32, rng: &mut impl Rng) -> Self {
        let (w, h) = self.image.dimensions();
        let interest = area_of_interest(&self.annotations, self.valid_area);
        let mut sticky = [0.0; 2];
        for (d, size) in [w, h].into_iter().enumerate() {
            // drawn where `random_location` draws: only when the window is smaller
            if size > edge + 1 {
                sticky[d] = rng.random::<f64>();
            }
        }
        let window = Window { edge, valid_area: self.valid_area, interest, sticky, shift: [0.0; 2] };
        self.crop_at(&window)
    }

    /// The crop of [`Sample::crop`] at a window chosen already (a pair's frames share one).
    fn crop_at(mut self, window: &Window) -> Self {
        let (w, h) = self.image.dimensions();
        let edge = window.edge;
        let mut offset = [0u32; 2];
        for (d, size) in [w, h].into_iter().enumerate() {
            if size > edge {
                let valid = (window.valid_area[d], window.valid_area[d + 2]);
                let interest = (window.interest[d], window.interest[d + 2]);
                offset[d] = random_location(
                    f64::from(size - 1),
                    valid,
                    interest,
                    f64::from(edge),
                    window.sticky[d],
                    window.shift[d],
                );
            }
        }
        let (new_w, new_h) = (edge.min(w - offset[0]), edge.min(h - offset[1]));
        self.image = image::imageops::crop_imm(&self.image, offset[0], offset[1], new_w, new_h).to_image();
        let off = offset.map(|o| o as f32);
        for ann in &mut self.annotations {
            for k in &mut ann.keypoints {
                k[0] -= off[0];
                k[1] -= off[1];
            }
            ann.bbox[0] -= off[0];
            ann.bbox[1] -= off[1];
        }
        let original = self.valid_area;
        let off = offset.map(f64::from);
        let new_size = [f64::from(new_w), f64::from(new_h)];
        for d in 0..2 {
            self.valid_area[d] = (original[d] - off[d]).max(0.0);
            let corner = (original[d] + original[d + 2] - off[d]).max(self.valid_area[d]).min(new_size[d]);
            self.valid_area[d + 2] = corner - self.valid_area[d];
        }
        let va = self.valid_area.map(|v| v as f32);
        for ann in &mut self.annotations {
            let unclipped = ann.bbox;
            for d in 0..2 {
                ann.bbox[d] = va[d].max(unclipped[d]);
                let corner = (unclipped[d] + unclipped[d + 2]).max(ann.bbox[d]).min(va[d] + va[d + 2]);
                ann.bbox[d + 2] = corner - ann.bbox[d];
            }
        }
        let kept: Vec<bool> = self.annotations.iter().map(|a| a.bbox[2] > 0.0 && a.bbox[3] > 0.0).collect();
        let mut keep = kept.iter();
        self.annotations.retain(|_| *keep.next().unwrap_or(&false));
        if self.track_ids.len() == kept.len() {
            let mut keep = kept.iter();
            self.track_ids.retain(|_| *keep.next().unwrap_or(&false));
        }
        self
    }

    /// `CenterPad(edge)`: pads to at least `edge` a side, centred, with colour `fill`.
    fn center_pad(self, edge: u32, fill: [u8; 3]) -> Self {
        self.center_pad_to([edge, edge], fill)
    }

    /// `CenterPad((width, height))`: pads to at least `width x height`, centred, with colour
    /// `fill`.
    fn center_pad_to(self, size: [u32; 2], fill: [u8; 3]) -> Self {
        let (w, h) = self.image.dimensions();
        let (left, top) = (size[0].saturating_sub(w) / 2, size[1].saturating_sub(h) / 2);
        self.pad_at(size, [left, top], fill)
    }

    /// Pads to at least `width x height` with the image at `[left, top]`.
    fn pad_at(mut self, [width, height]: [u32; 2], [left, top]: [u32; 2], fill: [u8; 3]) -> Self {
        let (w, h) = self.image.dimensions();
        let mut padded = RgbImage::from_pixel(w.max(width), h.max(height), image::Rgb(fill));
        image::imageops::replace(&mut padded, &self.image, i64::from(left), i64::from(top));
        self.image = padded;
        for ann in &mut self.annotations {
            for k in &mut ann.keypoints {
                k[0] += left as f32;
                k[1] += top as f32;
            }
            ann.bbox[0] += left as f32;
            ann.bbox[1] += top as f32;
        }
        self.valid_area[0] += f64::from(left);
        self.valid_area[1] += f64::from(top);
        self
    }
}

/// openpifpaf's training transforms on `sample` of a dataset with pose `pose`.
pub fn train(sample: Sample, pose: &PoseMeta, config: &AugmentConfig, rng: &mut impl Rng) -> Result<Sample> {
    let sample = match config.annotation_jitter {
        epsilon if epsilon > 0.0 => sample.jitter(epsilon, rng),
        _ => sample,
    };
    let mut sample = flip_and_rescale(sample, pose, config, rng)?;
    if rng.random_bool(config.blur.clamp(0.0, 1.0)) {
        blur::blur(&mut sample.image, blur::BLUR_MAX_SIGMA * rng.random::<f64>());
    }
    let sample = sample.rotations(&config.rotations, rng);
    let sample = sample.crop(config.square_edge, rng);
    let grey = rng.random_range(0..255u8);
    let mut sample = sample.center_pad(config.square_edge, [grey; 3]);
    if let Some(min_side) = config.min_size {
        sample = sample.min_size(min_side);
    }
    photometric(&mut sample.image, config, rng)?;
    Ok(sample)
}

/// `HFlip` and `RescaleRelative`.
fn flip_and_rescale(sample: Sample, pose: &PoseMeta, config: &AugmentConfig, rng: &mut impl Rng) -> Result<Sample> {
    let mut sample = sample;
    if rng.random_bool(config.hflip.clamp(0.0, 1.0)) {
        sample = sample.hflip(&pose.hflip_indices());
    }
    let (lo, hi) = (config.scale_range.0.log2(), config.scale_range.1.log2());
    let scale = 2f64.powf(lo + rng.random::<f64>() * (hi - lo));
    let (s_lo, s_hi) = config.stretch_range;
    let stretch = s_lo + rng.random::<f64>() * (s_hi - s_lo);
    let (w, h) = sample.image.dimensions();
    let (w, h) = match config.absolute_reference.map(f64::from) {
        Some(edge) if w > h => (edge, f64::from(h) * edge / f64::from(w)),
        Some(edge) => (f64::from(w) * edge / f64::from(h), edge),
        None => (f64::from(w), f64::from(h)),
    };
    let (tw, th) = ((w * scale * stretch) as u32, (h * scale) as u32);
    sample.rescale(tw, th)
}

/// The colour transforms: jitter, JPEG artefacts, grayscale (when [`AugmentConfig::colour`]).
fn photometric(image: &mut RgbImage, config: &AugmentConfig, rng: &mut impl Rng) -> Result<()> {
    if config.colour {
        colour_jitter(image, rng);
        if rng.random_bool(0.1) {
            *image = jpeg_artefacts(image, 50)?;
        }
        if rng.random_bool(0.01) {
            grayscale(image);
        }
    }
    Ok(())
}

/// openpifpaf's transforms without augmentation (validation): `RescaleAbsolute(edge)` and
/// `CenterPad(edge)` (with the predictor's padding colour where openpifpaf draws a random
/// grey, so that validation is reproducible).
pub fn eval(sample: Sample, edge: u32) -> Result<Sample> {
    let preprocess = Preprocess::eval(Some(edge), Padding::Square { size: edge })?;
    let (tw, th) = preprocess.geometry(sample.image.dimensions())?.rescaled;
    let sample = if (tw, th) == sample.image.dimensions() { sample } else { sample.rescale(tw, th)? };
    Ok(sample.center_pad(edge, crate::preprocess::PAD_FILL))
}

/// The box around the non-crowd annotations, 50 px larger a side, inside the valid area
/// (`Crop.area_of_interest`).
fn area_of_interest(annotations: &[GroundTruth], va: [f64; 4]) -> [f64; 4] {
    let people: Vec<_> = annotations.iter().filter(|a| !a.iscrowd).map(|a| a.bbox.map(f64::from)).collect();
    if people.is_empty() {
        return va;
    }
    let min = |d: usize| people.iter().map(|b| b[d]).fold(f64::INFINITY, f64::min) - 50.0;
    let max = |d: usize| people.iter().map(|b| b[d] + b[d + 2]).fold(f64::NEG_INFINITY, f64::max) + 50.0;
    let left = min(0).clamp(va[0], (va[0] + va[2] - 1.0).max(va[0]));
    let top = min(1).clamp(va[1], (va[1] + va[3] - 1.0).max(va[1]));
    let right = max(0).clamp(left + 1.0, (va[0] + va[2]).max(left + 1.0));
    let bottom = max(1).clamp(top + 1.0, (va[1] + va[3]).max(top + 1.0));
    [left, top, right - left, bottom - top]
}

/// Where a crop goes: its side, the valid area and area of interest it keeps to, the uniform
/// draws that place it (one per axis) and a camera shift in pixels (openpifpaf's pair `Crop`
/// shifts the second frame's window).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    edge: u32,
    valid_area: [f64; 4],
    interest: [f64; 4],
    sticky: [f64; 2],
    shift: [f64; 2],
}

/// `Crop.random_location_1d` with tail 0.1 and `fix_inconsistent`, `uniform` its random draw
/// in `[0, 1)` and `shift` its camera shift.
fn random_location(length: f64, valid: (f64, f64), interest: (f64, f64), crop: f64, uniform: f64, shift: f64) -> u32 {
    if length <= crop {
        return 0;
    }
    let valid_min = valid.0.clamp(0.0, length);
    let valid_len = valid.1.clamp(0.0, length - valid_min);
    let interest_min = interest.0.clamp(0.0, length);
    let interest_len = interest.1.clamp(0.0, length - interest_min);
    let tail = 0.1;
    let sticky = (-tail + 2.0 * tail * uniform).clamp(0.0, 1.0);
    if interest_len > crop {
        let sticky = (sticky + shift / interest_len).clamp(0.0, 1.0);
        return (interest_min + (interest_len - crop) * sticky) as u32;
    }
    let mut min_v = interest_min + interest_len - crop;
    let mut max_v = interest_min;
    if valid_len > crop {
        min_v = min_v.max(valid_min);
        max_v = min_v.max(max_v.min(valid_min + valid_len - crop));
    } else {
        min_v = min_v.max(0.0);
        max_v = min_v.max(max_v.min(length - crop));
    }
    let min_v = min_v.clamp(0.0, length - crop);
    let max_v = max_v.clamp(0.0, length - crop).max(min_v);
    let sticky = (sticky + shift / (max_v - min_v + 1e-3)).clamp(0.0, 1.0);
    (min_v + (max_v - min_v) * sticky) as u32
}

/// torchvision's `ColorJitter(brightness=0.4, contrast=0.1, saturation=0.4, hue=0.1)`: the four
/// adjustments in random order, each factor uniform in its range.
fn colour_jitter(image: &mut RgbImage, rng: &mut impl Rng) {
    let mut order = [0usize, 1, 2, 3];
    for i in (1..4).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let brightness = rng.random_range(0.6..1.4f32);
    let contrast = rng.random_range(0.9..1.1f32);
    let saturation = rng.random_range(0.6..1.4f32);
    let hue = rng.random_range(-0.1..0.1f32);
    for op in order {
        match op {
            0 => blend(image, brightness, |_| 0.0),
            1 => {
                let n = f64::from(image.width()) * f64::from(image.height());
                let mean = image.pixels().map(|p| f64::from(luma(p.0))).sum::<f64>() / n.max(1.0);
                blend(image, contrast, |_| mean as f32);
            }
            2 => blend(image, saturation, luma),
            _ => shift_hue(image, hue),
        }
    }
}

/// ITU-R 601-2 luma, as Pillow's `convert('L')`.
fn luma([r, g, b]: [u8; 3]) -> f32 {
    (f32::from(r) * 299.0 + f32::from(g) * 587.0 + f32::from(b) * 114.0) / 1000.0
}

/// `factor * pixel + (1 - factor) * other(pixel)`, clamped to 8 bits.
fn blend(image: &mut RgbImage, factor: f32, other: impl Fn([u8; 3]) -> f32) {
    for p in image.pixels_mut() {
        let o = other(p.0);
        for c in &mut p.0 {
            *c = (factor * f32::from(*c) + (1.0 - factor) * o).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Rotates every pixel's hue by `shift` turns (HSV).
fn shift_hue(image: &mut RgbImage, shift: f32) {
    for p in image.pixels_mut() {
        let [r, g, b] = p.0.map(|c| f32::from(c) / 255.0);
        let (max, min) = (r.max(g).max(b), r.min(g).min(b));
        let delta = max - min;
        if delta <= 0.0 {
            continue;
        }
        let h = if max == r {
            ((g - b) / delta).rem_euclid(6.0)
        } else if max == g {
            (b - r) / delta + 2.0
        } else {
            (r - g) / delta + 4.0
        } / 6.0;
        let (s, v) = (delta / max, max);
        let h = (h + shift).rem_euclid(1.0) * 6.0;
        let (i, f) = (h.floor(), h - h.floor());
        let (pv, qv, tv) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
        let rgb = match i as u32 % 6 {
            0 => [v, tv, pv],
            1 => [qv, v, pv],
            2 => [pv, v, tv],
            3 => [pv, qv, v],
            4 => [tv, pv, v],
            _ => [v, pv, qv],
        };
        p.0 = rgb.map(|c| (c * 255.0).round().clamp(0.0, 255.0) as u8);
    }
}

/// `JpegCompression(quality)`: encodes and decodes the image (libjpeg, as Pillow).
fn jpeg_artefacts(image: &RgbImage, quality: u8) -> Result<RgbImage> {
    let bytes = crate::jpeg::encode(image, quality).map_err(|reason| Error::invalid("JPEG artefacts", reason))?;
    crate::preprocess::decode_image(&bytes, std::path::Path::new("<augmented>"))
}

/// `RandomGrayscale`: every channel set to the luma.
fn grayscale(image: &mut RgbImage) {
    for p in image.pixels_mut() {
        let l = luma(p.0).round().clamp(0.0, 255.0) as u8;
        p.0 = [l; 3];
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    use super::*;
    use crate::metadata::Dataset;

    fn person(x: f32, y: f32) -> GroundTruth {
        let pose = Dataset::COCOKP.pose();
        let keypoints = pose.upright_pose.iter().map(|p| [x + 20.0 * p[0], y - 20.0 * p[1], 2.0]).collect();
        GroundTruth { keypoints, bbox: [x - 30.0, y - 60.0, 60.0, 120.0], iscrowd: false }
    }

    /// An image whose pixel at each keypoint's (rounded) position is marked, so that the
    /// augmented keypoints can be checked against where the marks went.
    fn marked(w: u32, h: u32, people: &[GroundTruth]) -> RgbImage {
        let mut image = RgbImage::from_pixel(w, h, image::Rgb([0, 0, 0]));
        for ann in people {
            for k in &ann.keypoints {
                let (x, y) = (k[0].round() as u32, k[1].round() as u32);
                for (dx, dy) in (0..5).flat_map(|dy| (0..5).map(move |dx| (dx, dy))) {
                    image.put_pixel(x + dx - 2, y + dy - 2, image::Rgb([255, 255, 255]));
                }
            }
        }
        image
    }

    #[test]
    fn flips_swap_left_and_right() {
        let pose = Dataset::COCOKP.pose();
        let ann = person(100.0, 100.0);
        let sample = Sample::new(RgbImage::new(200, 200), vec![ann.clone()]).hflip(&pose.hflip_indices());
        let (left_eye, right_eye) = (1, 2);
        let flipped = &sample.annotations[0].keypoints;
        assert_eq!(flipped[right_eye][0], 199.0 - ann.keypoints[left_eye][0]);
        assert_eq!(flipped[right_eye][1], ann.keypoints[left_eye][1]);
        assert_eq!(sample.valid_area, [0.0, 0.0, 199.0, 199.0]);
    }

    #[test]
    fn augmented_keypoints_follow_the_image() {
        let pose = Dataset::COCOKP.pose();
        let people = vec![person(150.0, 200.0), person(420.0, 260.0)];
        let by90 = Rotations { by90: 1.0, by90_perturbation: 30.0, by90_prepad: true, uniform: 0.0 };
        let turning = [Rotations { uniform: 1.0, ..Rotations::NONE }, by90];
        let configs = [AugmentConfig::default()]
            .into_iter()
            .chain(turning.map(|rotations| AugmentConfig { rotations, ..Default::default() }));
        for (seed, config) in (0..30).zip(configs.cycle()) {
            let config = AugmentConfig { colour: false, ..config };
            let mut rng = StdRng::seed_from_u64(seed);
            let sample = Sample::new(marked(640, 480, &people), people.clone());
            let out = train(sample, pose, &config, &mut rng).unwrap();
            assert_eq!(out.image.dimensions(), (385, 385));
            for ann in &out.annotations {
                for k in &ann.keypoints {
                    let (x, y) = (k[0].round() as i64, k[1].round() as i64);
                    if x < 0 || y < 0 || x >= 385 || y >= 385 {
                        continue;
                    }
                    // the keypoint's pixel lies inside its 5x5 mark, at least 1.2 px wide after
                    // the smallest rescale
                    let bright = out.image.get_pixel(x as u32, y as u32).0[0];
                    assert!(bright > 100, "seed {seed}: no mark at keypoint ({x}, {y})");
                }
            }
            let [vx, vy, vw, vh] = out.valid_area;
            assert!(vx >= 0.0 && vy >= 0.0 && vx + vw <= 385.0 && vy + vh <= 385.0, "{:?}", out.valid_area);
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_sample() {
        let pose = Dataset::COCOKP.pose();
        let people = vec![person(150.0, 200.0)];
        let run = |seed| {
            let sample = Sample::new(marked(320, 300, &people), people.clone());
            train(sample, pose, &AugmentConfig::default(), &mut StdRng::seed_from_u64(seed)).unwrap()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3).image, run(4).image);
    }

    #[test]
    fn eval_rescales_the_long_edge_and_pads_square() {
        let people = vec![person(150.0, 200.0)];
        let out = eval(Sample::new(marked(640, 480, &people), people), 385).unwrap();
        assert_eq!(out.image.dimensions(), (385, 385));
        assert!((out.valid_area[2] - 384.0).abs() < 1e-9);
    }

    #[test]
    fn cocokp_defaults_are_the_default_and_the_others_differ() {
        let of = |d: Dataset| AugmentConfig::for_dataset(d.training().unwrap());
        assert_eq!(of(Dataset::COCOKP), AugmentConfig::default());
        let crowdpose = of(Dataset::CROWDPOSE);
        assert_eq!((crowdpose.square_edge, crowdpose.annotation_jitter, crowdpose.min_size), (385, 0.5, None));
        let car = of(Dataset::APOLLOCAR_66);
        assert_eq!((car.square_edge, car.scale_range, car.min_size), (513, (0.33, 1.33), Some(32.0)));
        assert_eq!(of(Dataset::ANIMALPOSE).scale_range, (0.3, 2.0));
    }

    #[test]
    fn jitter_moves_keypoints_by_at_most_epsilon_and_boxes_by_half() {
        let ann = person(100.0, 100.0);
        let mut rng = StdRng::seed_from_u64(1);
        let out = Sample::new(RgbImage::new(200, 200), vec![ann.clone()]).jitter(0.5, &mut rng);
        let moved = &out.annotations[0];
        for (a, b) in ann.keypoints.iter().zip(&moved.keypoints) {
            assert!((a[0] - b[0]).abs() <= 0.5 && (a[1] - b[1]).abs() <= 0.5 && a[2] == b[2]);
        }
        assert!(ann.bbox.iter().zip(&moved.bbox).all(|(a, b)| (a - b).abs() <= 0.25));
        assert_ne!(ann.keypoints, moved.keypoints);
    }

    #[test]
    fn small_annotations_become_crowds() {
        let mut small = person(100.0, 100.0);
        small.bbox = [90.0, 90.0, 40.0, 32.0];
        let out = Sample::new(RgbImage::new(200, 200), vec![person(100.0, 100.0), small]).min_size(32.0);
        assert_eq!(out.annotations.iter().map(|a| a.iscrowd).collect::<Vec<_>>(), [false, true]);
    }

    #[test]
    fn cars_train_at_their_square_edge_with_min_size() {
        let pose = Dataset::APOLLOCAR_24.pose();
        let keypoints = pose.upright_pose.iter().map(|p| [200.0 + 40.0 * p[0], 200.0 - 40.0 * p[1], 2.0]).collect();
        let car = GroundTruth { keypoints, bbox: [150.0, 150.0, 100.0, 100.0], iscrowd: false };
        let config = AugmentConfig::for_dataset(Dataset::APOLLOCAR_24.training().unwrap());
        for seed in 0..5 {
            let sample = Sample::new(RgbImage::new(400, 400), vec![car.clone()]);
            let out = train(sample, pose, &config, &mut StdRng::seed_from_u64(seed)).unwrap();
            assert_eq!(out.image.dimensions(), (513, 513));
            for ann in &out.annotations {
                assert_eq!(ann.keypoints.len(), 24);
                assert_eq!(ann.iscrowd, ann.bbox[2] <= 32.0 || ann.bbox[3] <= 32.0);
            }
        }
    }
}
