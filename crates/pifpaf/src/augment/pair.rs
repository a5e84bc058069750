//! Frame pairs from single images for tracking training (paper Sec. V-C: "COCO single images
//! turned into pairs by synthetic shifts"; openpifpaf `plugins.posetrack.CocoKpSt`'s training
//! transforms, in their order): `ImageToTracking` (the image twice, each person its own track),
//! `RandomizeOneFrame` (p 0.2: one frame replaced by another image, whose people get other
//! tracks, a negative pair), `HFlip` and `RescaleRelative` applied alike to both frames, the pair
//! `Crop` (one window for both, the second frame's shifted by up to `max_shift` pixels a side, a
//! synthetic camera move), the pair `Pad` (shifted alike), then a blur (`Blur` or
//! `HorizontalBlur`, [`PairConfig::blur`]) and the colour transforms, alike. The rotations
//! come after the rescale, alike: the data module's [`crate::metadata::Rotations`] (PoseTrack
//! 2018's, or for single images [`crate::metadata::Rotations::single_image_pairs`]).
//!
//! Two differences from openpifpaf, both for reproducibility: its `RandomizeOneFrame` uses the
//! image its data-loader worker read before, here the replacing image is given (the data loader
//! picks a random other image from the sample's seed); and "alike" means drawn from copies of
//! one random generator, as openpifpaf restores its generators' states between the frames.

use rand::{Rng, RngExt, SeedableRng};

use super::{AugmentConfig, Sample, Window, area_of_interest, blur, flip_and_rescale, photometric};
use crate::Result;
use crate::metadata::PoseMeta;
use crate::preprocess::PAD_FILL;

/// Track ids of the replacing image's people start here (openpifpaf adds 10000 to the tracks
/// of an image from another annotation file, which a single-image dataset's always is).
const OTHER_TRACKS: i64 = 10000;

/// The pair settings, with openpifpaf's `CocoKpSt` defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct PairConfig {
    /// The single-image transforms (`CocoKp`'s).
    pub augment: AugmentConfig,
    /// Probability that one frame is replaced by another image (`RandomizeOneFrame`, 0.2).
    pub randomize_one_frame: f64,
    /// The largest synthetic camera shift per axis, in pixels (`--cocokpst-max-shift`, 30).
    pub max_shift: f64,
    /// Probability of a blur after the pad, half `Blur`, half `HorizontalBlur` (CocoKpSt's
    /// `--cocokp-blur`; PoseTrack 2018 has none).
    pub blur: f64,
}

impl Default for PairConfig {
    fn default() -> Self {
        Self { augment: AugmentConfig::default(), randomize_one_frame: 0.2, max_shift: 30.0, blur: 0.0 }
    }
}

/// The training pair of `sample`: `[current frame A, previous frame B]`, each with its people's
/// `track_ids`. `other` reads another image of the dataset, which replaces one frame with
/// probability [`PairConfig::randomize_one_frame`] (read only then).
pub fn single_image_pair(
    sample: Sample,
    other: Option<&dyn Fn() -> Result<Sample>>,
    pose: &PoseMeta,
    config: &PairConfig,
    rng: &mut impl Rng,
) -> Result<[Sample; 2]> {
    let tracked = |mut s: Sample| {
        s.track_ids = (0..).take(s.annotations.len()).collect();
        s
    };
    let other = other.map(|read| move || read().map(|o| other_tracks(tracked(o))));
    let other = other.as_ref().map(|read| read as &dyn Fn() -> Result<Sample>);
    frame_pair([tracked(sample.clone()), tracked(sample)], other, pose, config, rng)
}

/// `sample`'s track ids moved out of the way of another sequence's (openpifpaf adds 10000 to
/// the tracks of a replacing frame from another annotation file).
pub fn other_tracks(mut sample: Sample) -> Sample {
    sample.track_ids.iter_mut().for_each(|t| *t += OTHER_TRACKS);
    sample
}

/// The pair transforms on `frames` (`[current, previous]`, their people's tracks in
/// `track_ids`): `other` reads a frame (with its tracks, see [`other_tracks`]) that replaces
/// one frame with probability [`PairConfig::randomize_one_frame`] (read only then).
pub fn frame_pair(
    frames: [Sample; 2],
    other: Option<&dyn Fn() -> Result<Sample>>,
    pose: &PoseMeta,
    config: &PairConfig,
    rng: &mut impl Rng,
) -> Result<[Sample; 2]> {
    let mut frames = frames;
    if let Some(other) = other
        && rng.random_bool(config.randomize_one_frame.clamp(0.0, 1.0))
    {
        frames[rng.random_range(0..2usize)] = other()?;
    }

    // HFlip, RescaleRelative and the rotations: the same draws for both frames
    let seed = rng.random::<u64>();
    let frames = frames.map(|frame| {
        let mut rng = fork(seed);
        flip_and_rescale(frame, pose, &config.augment, &mut rng)
            .map(|f| f.rotations(&config.augment.rotations, &mut rng))
    });
    let [a, b] = frames;
    let (a, b) = (a?, b?);

    // one crop window, kept to the previous frame's people (or the current frame's, when only
    // it has people), the previous frame's shifted
    let edge = config.augment.square_edge;
    let guide = if !a.annotations.is_empty() && b.annotations.is_empty() { &a } else { &b };
    let (valid_area, interest) = (guide.valid_area, area_of_interest(&guide.annotations, guide.valid_area));
    let sticky = [rng.random::<f64>(), rng.random::<f64>()];
    let shift = camera_shift(config.max_shift, rng);
    let window = |k: f64| Window { edge, valid_area, interest, sticky, shift: shift.map(|s| s * k) };
    let (a, b) = (a.crop_at(&window(0.0)), b.crop_at(&window(1.0)));

    // the pad, centred, the previous frame's shifted by another camera move
    let shift = camera_shift(config.max_shift, rng);
    let pad = |frame: Sample, k: f64| {
        let (w, h) = frame.image.dimensions();
        let offset = |size: u32, shift: f64| match edge.checked_sub(size) {
            Some(room) if room > 0 => (f64::from(room) / 2.0 + shift * k).clamp(0.0, f64::from(room)) as u32,
            _ => 0,
        };
        let at = [offset(w, shift[0]), offset(h, shift[1])];
        frame.pad_at([edge, edge], at, PAD_FILL)
    };
    let (mut a, mut b) = (pad(a, 0.0), pad(b, 1.0));

    // Blur or HorizontalBlur (p blur / 2 each), then the colours, alike
    let seed = rng.random::<u64>();
    for frame in [&mut a, &mut b] {
        let mut rng = fork(seed);
        let choice = rng.random::<f64>();
        let sigma = rng.random::<f64>();
        if choice < config.blur / 2.0 {
            blur::blur(&mut frame.image, blur::BLUR_MAX_SIGMA * sigma);
        } else if choice < config.blur {
            blur::horizontal_blur(&mut frame.image, blur::HORIZONTAL_BLUR_SIGMA * (0.8 + 0.4 * sigma));
        }
        photometric(&mut frame.image, &config.augment, &mut rng)?;
    }
    Ok([a, b])
}

/// A generator for one frame's share of a transform applied alike to both.
fn fork(seed: u64) -> rand::rngs::StdRng {
    rand::rngs::StdRng::seed_from_u64(seed)
}

/// `(U(0, 1) - 0.5) * 2 * max_shift` per axis.
fn camera_shift(max_shift: f64, rng: &mut impl Rng) -> [f64; 2] {
    [(); 2].map(|_| (rng.random::<f64>() - 0.5) * 2.0 * max_shift)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::rescaler::GroundTruth;
    use image::RgbImage;

    fn person(x: f32, y: f32) -> GroundTruth {
        let keypoints = (0..17).map(|i| [x + i as f32, y + 2.0 * i as f32, 2.0]).collect();
        GroundTruth { keypoints, bbox: [x, y, 20.0, 40.0], iscrowd: false }
    }

    fn sample(w: u32, h: u32) -> Sample {
        let image = RgbImage::from_fn(w, h, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 7]));
        Sample::new(image, vec![person(100.0, 80.0), person(300.0, 120.0)])
    }

    fn config() -> PairConfig {
        let augment = AugmentConfig { colour: false, ..AugmentConfig::default() };
        PairConfig { augment, randomize_one_frame: 0.0, ..PairConfig::default() }
    }

    #[test]
    fn both_frames_show_the_same_people_shifted_by_at_most_twice_the_camera_move() {
        let pose = crate::metadata::Dataset::COCOKP.pose();
        // PoseTrack's rotations: every pair turns, a quarter of them by multiples of 90 degrees
        let posetrack = crate::metadata::Dataset::POSETRACK.training().unwrap();
        let turning = config();
        let turning =
            PairConfig { augment: AugmentConfig { rotations: posetrack.rotations, ..turning.augment }, ..turning };
        for seed in 0..40 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let config = if seed % 2 == 0 { config() } else { turning.clone() };
            let [a, b] = single_image_pair(sample(640, 480), None, pose, &config, &mut rng).unwrap();
            assert_eq!(a.image.dimensions(), (385, 385));
            assert_eq!(b.image.dimensions(), (385, 385));
            assert_eq!(a.track_ids.len(), a.annotations.len());
            for (ann, id) in a.annotations.iter().zip(&a.track_ids) {
                let Some(j) = b.track_ids.iter().position(|t| t == id) else { continue };
                let (p, q) = (ann.keypoints[0], b.annotations[j].keypoints[0]);
                // the crop's and the pad's shifts, each up to 30 px a side
                assert!((p[0] - q[0]).abs() <= 61.0 && (p[1] - q[1]).abs() <= 61.0, "seed {seed}: {p:?} {q:?}");
            }
        }
    }

    #[test]
    fn a_replaced_frame_has_other_tracks() {
        let pose = crate::metadata::Dataset::COCOKP.pose();
        let config = PairConfig { randomize_one_frame: 1.0, ..config() };
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let [a, b] =
            single_image_pair(sample(640, 480), Some(&|| Ok(sample(500, 400))), pose, &config, &mut rng).unwrap();
        let (a_other, b_other) =
            (a.track_ids.iter().any(|&t| t >= OTHER_TRACKS), b.track_ids.iter().any(|&t| t >= OTHER_TRACKS));
        assert!(a_other != b_other, "exactly one frame is the other image: {:?} {:?}", a.track_ids, b.track_ids);
    }

    #[test]
    fn pairs_are_reproducible_from_the_seed() {
        let pose = crate::metadata::Dataset::COCOKP.pose();
        let run = |seed| {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            single_image_pair(sample(640, 480), Some(&|| Ok(sample(500, 400))), pose, &PairConfig::default(), &mut rng)
                .unwrap()
        };
        assert_eq!(run(5), run(5));
    }
}
