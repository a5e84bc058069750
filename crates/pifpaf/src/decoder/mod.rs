//! The CIF/CAF decoder of paper Sec. IV-A: seeds from the high-resolution CIF map, poses grown
//! along the skeleton through the best CAF associations from a priority frontier, keypoint
//! NMS and the instance score (openpifpaf 0.13.11 `decoder.CifCaf` and its C++ core).
//!
//! Every step keeps the reference's order of operations and its mix of single and double
//! precision. Work per keypoint type and per connection runs in parallel when asked; the
//! frontier is sequential, and the result is the same either way.

pub mod caf_scored;
pub mod cif_hr;
pub mod cif_seeds;
pub mod connection;
pub mod frontier;
mod introsort;
pub mod nms;
pub mod occupancy;
mod options;

use ndarray::ArrayView4;
use rayon::prelude::*;

use crate::annotation::{Annotation, InstanceScore, Keypoint};
use crate::fields::FieldView;
use crate::headmeta::{CafMeta, CifMeta, FieldLayout, TcafMeta};
use crate::metadata::Connection;
use crate::{Error, Result};
use caf_scored::{CafScoreConfig, CafScored};
use cif_hr::{CifHr, CifHrConfig, CifHrField};
use cif_seeds::{Seed, SeedConfig};
pub use connection::ConnectionMethod;
use connection::Joint;
use frontier::{GrowConfig, Grower};
use nms::NmsConfig;
use occupancy::Occupancy;
pub use options::DecoderOptions;

/// Every setting of the decoder, with openpifpaf's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct CifCafConfig {
    /// High-resolution CIF accumulation (`--cif-th`).
    pub cif_hr: CifHrConfig,
    /// Seeds (`--seed-threshold`, seed ablations).
    pub seeds: SeedConfig,
    /// CAF scoring (`--caf-th`, `--ablation-caf-no-rescore`).
    pub caf: CafScoreConfig,
    /// Growth along the frontier (keypoint thresholds, `--greedy`, `--no-reverse-match`,
    /// `--connection-method`).
    pub grow: GrowConfig,
    /// Keypoint NMS and the instance threshold.
    pub nms: NmsConfig,
    /// Force-complete pose (`--force-complete-pose`): after decoding, grow every pose again
    /// through associations above this CAF threshold (`--force-complete-caf-th`, 0.001),
    /// without reverse match and with a four times wider search, then flood-fill what is still
    /// missing.
    pub force_complete: Option<f64>,
    /// Occupancy grid reduction (2) and minimum blocked scale in pixels (4).
    pub occupancy: (f64, f64),
    /// Spread the per-keypoint and per-connection work over rayon's threads; the result is the
    /// same. At COCO image sizes the threads cost more than they save (`pifpaf bench decoder
    /// --parallel`); decoding several images at once pays instead.
    pub parallel: bool,
}

impl Default for CifCafConfig {
    fn default() -> Self {
        let caf_threshold = 0.3;
        Self {
            cif_hr: CifHrConfig::default(),
            seeds: SeedConfig::default(),
            caf: CafScoreConfig { threshold: caf_threshold, cif_floor: 0.1, rescore: true },
            grow: GrowConfig {
                keypoint_threshold: 0.15,
                keypoint_threshold_rel: 0.5,
                greedy: false,
                reverse_match: true,
                connection_method: ConnectionMethod::Blend,
                filter_sigmas: 1.0,
            },
            nms: NmsConfig { suppression: 0.00001, keypoint_threshold: 0.15, instance_threshold: 0.15 },
            force_complete: None,
            occupancy: (2.0, 4.0),
            parallel: false,
        }
    }
}

impl CifCafConfig {
    /// Turns on force-complete pose as openpifpaf's `--force-complete-pose` does: keypoint
    /// thresholds (absolute, relative and in NMS) and the instance threshold become 0.
    pub fn with_force_complete(mut self, caf_threshold: f64) -> Self {
        self.force_complete = Some(caf_threshold);
        self.grow.keypoint_threshold = 0.0;
        self.grow.keypoint_threshold_rel = 0.0;
        self.nms.keypoint_threshold = 0.0;
        self.nms.instance_threshold = 0.0;
        self
    }

    /// Checks ranges and applies openpifpaf's consistency rule: the keypoint threshold is at
    /// most the seed threshold.
    pub fn validated(mut self) -> Result<Self> {
        let thresholds = [
            ("cif threshold", self.cif_hr.threshold),
            ("seed threshold", self.seeds.threshold),
            ("caf threshold", self.caf.threshold),
            ("keypoint threshold", self.grow.keypoint_threshold),
            ("relative keypoint threshold", self.grow.keypoint_threshold_rel),
            ("instance threshold", self.nms.instance_threshold),
            ("force-complete caf threshold", self.force_complete.unwrap_or(0.0)),
        ];
        for (what, value) in thresholds {
            if !(0.0..=1.0).contains(&value) {
                return Err(Error::invalid(what, format!("{value} is not in [0, 1]")));
            }
        }
        if !(self.cif_hr.neighbors.is_finite() && self.cif_hr.neighbors > 0.0) {
            return Err(Error::invalid("cif neighbors", "must be positive"));
        }
        self.grow.keypoint_threshold = self.grow.keypoint_threshold.min(self.seeds.threshold);
        Ok(self)
    }
}

/// The decoder for one CIF head and one or more CAF heads read as one skeleton (several for the
/// dense-connection variant: openpifpaf `CifCafDense` concatenates the CAF heads; the dense
/// coupling factor it sets is not read by its C++ decoder, so every connection counts alike).
#[derive(Debug, Clone)]
pub struct CifCaf {
    config: CifCafConfig,
    cif: CifMeta,
    /// Name and layout of each association head, in the order their fields join the skeleton.
    caf_heads: Vec<(String, FieldLayout)>,
    caf_stride: usize,
    skeleton: Vec<Connection>,
    /// Joints per pose: the CIF's keypoint types, or twice as many for spatio-temporal poses.
    n_joints: usize,
    score: InstanceScore,
}

/// A pose the decoder completes before it grows any seed (openpifpaf's `initial_annotations`):
/// its known joints, `confidence == 0` where unknown.
pub type InitialPose = Vec<Keypoint>;

impl CifCaf {
    /// A decoder reading the fields of `cif` and `cafs`.
    pub fn new(cif: &CifMeta, cafs: &[&CafMeta], config: CifCafConfig) -> Result<Self> {
        let caf = CafMeta::concatenate(cafs)?;
        let heads = cafs.iter().map(|m| (m.name.clone(), m.layout())).collect();
        Self::with_skeleton(cif, heads, caf.strides.stride(), caf.skeleton, &cif.score_weights, config)
    }

    /// The decoder of spatio-temporal poses (paper Sec. IV-B "Spatio-Temporal Poses"; the pose
    /// generator of openpifpaf's `TrackingPose`): `2 K` joints, the first `K` in the current
    /// frame and the next `K` in the previous one, connected by the single-frame skeleton of
    /// `caf` and the `K` temporal connections of `tcaf`, whose fields follow the CAF's. The CIF
    /// map, the seeds, the occupancy and the reverse match cover the current frame only; every
    /// joint weighs alike in the instance score.
    pub fn spatio_temporal(cif: &CifMeta, caf: &CafMeta, tcaf: &TcafMeta, config: CifCafConfig) -> Result<Self> {
        let k = cif.keypoints.len();
        if caf.keypoints != cif.keypoints || tcaf.keypoints != cif.keypoints {
            return Err(Error::invalid(
                "tracking heads",
                format!("`{}`, `{}` and `{}` differ in keypoints", cif.name, caf.name, tcaf.name),
            ));
        }
        if caf.strides != tcaf.strides {
            return Err(Error::invalid(
                "tracking heads",
                format!("`{}` and `{}` differ in strides", caf.name, tcaf.name),
            ));
        }
        let skeleton = caf.skeleton.iter().copied().chain(tcaf.skeleton()).collect();
        let heads = vec![(caf.name.clone(), caf.layout()), (tcaf.name.clone(), tcaf.layout())];
        Self::with_skeleton(cif, heads, caf.strides.stride(), skeleton, &vec![1.0; 2 * k], config)
    }

    fn with_skeleton(
        cif: &CifMeta,
        caf_heads: Vec<(String, FieldLayout)>,
        caf_stride: usize,
        skeleton: Vec<Connection>,
        score_weights: &[f32],
        config: CifCafConfig,
    ) -> Result<Self> {
        let n_joints = score_weights.len();
        if let Some(&(a, b)) = skeleton.iter().find(|&&(a, b)| a >= n_joints || b >= n_joints) {
            return Err(Error::invalid("skeleton", format!("connection ({a}, {b}) beyond {n_joints} keypoints")));
        }
        if cif.score_weights.len() != cif.keypoints.len() {
            return Err(Error::invalid(
                "score weights",
                format!("{} for {} keypoints", cif.score_weights.len(), cif.keypoints.len()),
            ));
        }
        Ok(Self {
            config: config.validated()?,
            score: InstanceScore::new(score_weights),
            caf_heads,
            caf_stride,
            skeleton,
            n_joints,
            cif: cif.clone(),
        })
    }

    /// The settings in use.
    pub fn config(&self) -> &CifCafConfig {
        &self.config
    }

    /// The CIF head read: the poses' keypoint names, sigmas and score weights.
    pub fn cif(&self) -> &CifMeta {
        &self.cif
    }

    /// The connections the poses are grown along, 0-based, every CAF head's in order.
    pub fn skeleton(&self) -> &[Connection] {
        &self.skeleton
    }

    /// The poses in `cif` and `cafs` (one array per CAF head, in the order given to
    /// [`CifCaf::new`]), in the fields' input pixels, best first.
    ///
    /// # Shapes
    /// - `cif`: `(n_keypoints, 5, H, W)`
    /// - `cafs[k]`: `(n_connections_k, 8, H', W')`
    pub fn decode(&self, cif: ArrayView4<'_, f32>, cafs: &[ArrayView4<'_, f32>]) -> Result<Vec<Annotation>> {
        Ok(self.decode_from(cif, cafs, &[])?.into_iter().map(|(annotation, _)| annotation).collect())
    }

    /// [`CifCaf::decode`] that first completes the `initial` poses, in order, before any seed
    /// (openpifpaf `call_with_initial_annotations`). Each pose comes with the index of the
    /// initial pose it completes, `None` for poses grown from seeds.
    pub fn decode_from(
        &self,
        cif: ArrayView4<'_, f32>,
        cafs: &[ArrayView4<'_, f32>],
        initial: &[InitialPose],
    ) -> Result<Vec<(Annotation, Option<usize>)>> {
        if cafs.len() != self.caf_heads.len() {
            return Err(Error::invalid(
                "CAF heads",
                format!("{} given, the decoder reads {}", cafs.len(), self.caf_heads.len()),
            ));
        }
        if let Some(pose) = initial.iter().find(|pose| pose.len() != self.n_joints) {
            return Err(Error::invalid(
                "initial poses",
                format!("one has {} keypoints, the decoder's poses {}", pose.len(), self.n_joints),
            ));
        }
        let cif = cif.as_standard_layout();
        let cif = FieldView::new(cif.view(), self.cif.layout(), &self.cif.name)?;
        let cafs_standard: Vec<_> = cafs.iter().map(|caf| caf.as_standard_layout()).collect();
        let cafs = cafs_standard
            .iter()
            .zip(&self.caf_heads)
            .map(|(caf, (name, layout))| FieldView::new(caf.view(), *layout, name))
            .collect::<Result<Vec<_>>>()?;
        let config = &self.config;
        let n_keypoints = self.cif.keypoints.len();
        let stride = self.cif.strides.stride();

        // One pass over each CIF confidence plane finds the cells of both the map and the seeds.
        let read_threshold = config.cif_hr.threshold.min(config.seeds.threshold) as f32;
        let per_field = for_each_field(n_keypoints, config.parallel, |f| -> Result<_> {
            let cells = cif.active_cells(f, read_threshold, cif.layout().regressions())?;
            let hr = CifHrField::new(&cif, f, &cells, stride, &config.cif_hr);
            let seeds = cif_seeds::field_seeds(&cif, f, &cells, stride, &hr, &config.seeds);
            Ok((hr, seeds))
        });
        let (hr, seeds): (Vec<_>, Vec<_>) = per_field.into_iter().collect::<Result<Vec<_>>>()?.into_iter().unzip();
        let hr = CifHr::new(hr);
        let mut seeds: Vec<_> = seeds.into_iter().flatten().collect();
        cif_seeds::sort(&mut seeds);
        let score_above = |threshold| {
            let caf_config = CafScoreConfig { threshold, ..config.caf };
            CafScored::new(&cafs, self.caf_stride, &self.skeleton, &hr, &caf_config, config.parallel)
        };
        // Force-complete reads associations down to its lower threshold: scoring once there
        // serves both passes.
        let (caf, complete_caf) = match config.force_complete {
            Some(low) if low < config.caf.threshold => {
                let all = score_above(low)?;
                (all.above(config.caf.threshold), Some(all))
            }
            Some(low) => (score_above(config.caf.threshold)?, Some(score_above(low)?)),
            None => (score_above(config.caf.threshold)?, None),
        };

        let (height, width) = CifHrField::size(cif.dim(), stride);
        let mut occupancy = Occupancy::new((n_keypoints, height, width), config.occupancy.0, config.occupancy.1);
        let mut grower = Grower::new(&self.skeleton, self.n_joints);
        let mut poses = Vec::with_capacity(initial.len());
        for (i, pose) in initial.iter().enumerate() {
            let joints = pose
                .iter()
                .map(|k| Joint {
                    v: f64::from(k.confidence),
                    x: f64::from(k.x),
                    y: f64::from(k.y),
                    s: f64::from(k.scale),
                })
                .collect();
            poses.push(self.grow_and_occupy(Pose { joints, origin: Some(i) }, &caf, &mut occupancy, &mut grower));
        }
        self.grow_seeds(&seeds, &caf, &mut occupancy, &mut grower, &mut poses);
        if let Some(complete_caf) = complete_caf {
            let grow_config = GrowConfig { reverse_match: false, filter_sigmas: 4.0, ..config.grow };
            for pose in &mut poses {
                grower.grow(&mut pose.joints, &complete_caf, &grow_config, occupancy.n_fields());
            }
            for pose in &mut poses {
                grower.flood_fill(&mut pose.joints);
            }
        }
        let poses = nms::suppress(&mut occupancy, poses, &config.nms);
        Ok(poses.into_iter().map(|pose| (self.annotation(&pose.joints), pose.origin)).collect())
    }

    /// A pose grown from every seed, best first, that no earlier pose occupies.
    fn grow_seeds(
        &self,
        seeds: &[Seed],
        caf: &CafScored,
        occupancy: &mut Occupancy,
        grower: &mut Grower<'_>,
        poses: &mut Vec<Pose>,
    ) {
        for seed in seeds {
            if occupancy.get(seed.field, f64::from(seed.x), f64::from(seed.y)) {
                continue;
            }
            let mut joints = vec![Joint::default(); self.n_joints];
            joints[seed.field] =
                Joint { v: f64::from(seed.v), x: f64::from(seed.x), y: f64::from(seed.y), s: f64::from(seed.s) };
            poses.push(self.grow_and_occupy(Pose { joints, origin: None }, caf, occupancy, grower));
        }
    }

    /// `pose` completed along the frontier; it then occupies its keypoints' surroundings.
    fn grow_and_occupy(
        &self,
        mut pose: Pose,
        caf: &CafScored,
        occupancy: &mut Occupancy,
        grower: &mut Grower<'_>,
    ) -> Pose {
        grower.grow(&mut pose.joints, caf, &self.config.grow, occupancy.n_fields());
        for (f, joint) in pose.joints.iter().enumerate().take(occupancy.n_fields()) {
            if joint.v != 0.0 {
                occupancy.set(f, joint.x, joint.y, joint.s);
            }
        }
        pose
    }

    fn annotation(&self, joints: &[Joint]) -> Annotation {
        let keypoints: Vec<Keypoint> = joints
            .iter()
            .map(|j| Keypoint { x: j.x as f32, y: j.y as f32, confidence: j.v as f32, scale: j.s as f32 })
            .collect();
        Annotation { score: self.score.score(&keypoints), keypoints, category_id: 1 }
    }
}

/// A pose while it is decoded: its joints and the initial pose it started from, if any.
#[derive(Debug, Clone)]
struct Pose {
    joints: Vec<Joint>,
    origin: Option<usize>,
}

/// `work(f)` for every field `f` in order, on rayon's threads when `parallel`.
fn for_each_field<T: Send>(n: usize, parallel: bool, work: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    if parallel { (0..n).into_par_iter().map(work).collect() } else { (0..n).map(work).collect() }
}
