//! Head metas: the one description each head is built from (openpifpaf `headmeta.py`), and the
//! [`FieldLayout`] that knows where every component of a composite field lives.
//!
//! A meta is complete when built — strides included — and never mutated afterwards.

use crate::metadata::{Connection, Dataset, PoseMeta};
use crate::{Error, Result};

/// Where the components of a composite field live, per field: `[b, c.., x1, y1, (x2, y2).., s..]`.
///
/// openpifpaf's `CompositeField4` lays out `1 + n_confidences + 2 n_vectors + n_scales`
/// components: the regression spread `b`, the confidences, the vectors as `(x, y)` pairs and the
/// scales. This type is the only place that computes those offsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldLayout {
    /// Number of fields (keypoints for CIF, connections for CAF).
    pub n_fields: usize,
    /// Confidence components per field.
    pub n_confidences: usize,
    /// Vector components per field (each an `(x, y)` pair).
    pub n_vectors: usize,
    /// Scale components per field.
    pub n_scales: usize,
}

impl FieldLayout {
    /// The CIF layout for `n_keypoints`: `[b, c, x, y, s]`.
    pub fn cif(n_keypoints: usize) -> Self {
        Self { n_fields: n_keypoints, n_confidences: 1, n_vectors: 1, n_scales: 1 }
    }

    /// The CAF layout for `n_connections`: `[b, c, x1, y1, x2, y2, s1, s2]`.
    pub fn caf(n_connections: usize) -> Self {
        Self { n_fields: n_connections, n_confidences: 1, n_vectors: 2, n_scales: 2 }
    }

    /// Components per field.
    pub fn n_components(&self) -> usize {
        1 + self.n_confidences + 2 * self.n_vectors + self.n_scales
    }

    /// Index of the regression spread `b`.
    pub fn spread(&self) -> usize {
        0
    }

    /// Index of confidence `i`.
    pub fn confidence(&self, i: usize) -> usize {
        debug_assert!(i < self.n_confidences);
        1 + i
    }

    /// Index of the x component of vector `i`; its y component follows.
    pub fn vector_x(&self, i: usize) -> usize {
        debug_assert!(i < self.n_vectors);
        1 + self.n_confidences + 2 * i
    }

    /// Index of the y component of vector `i`.
    pub fn vector_y(&self, i: usize) -> usize {
        self.vector_x(i) + 1
    }

    /// Indices of every vector component, `(x, y)` pair after pair.
    pub fn vectors(&self) -> std::ops::Range<usize> {
        1 + self.n_confidences..1 + self.n_confidences + 2 * self.n_vectors
    }

    /// Indices of every regressed component: the vectors, then the scales.
    pub fn regressions(&self) -> std::ops::Range<usize> {
        1 + self.n_confidences..self.n_components()
    }

    /// Index of scale `i`.
    pub fn scale(&self, i: usize) -> usize {
        debug_assert!(i < self.n_scales);
        1 + self.n_confidences + 2 * self.n_vectors + i
    }

    /// Components per field of the training targets (openpifpaf's encoders):
    /// `[intensity, (dx, dy).., b_min.., scale..]`, one `b_min` per vector.
    pub fn target_components(&self) -> usize {
        1 + 3 * self.n_vectors + self.n_scales
    }

    /// Target index of the intensity (the confidence's target; NaN or negative: ignored).
    pub fn target_intensity(&self) -> usize {
        0
    }

    /// Target index of the x offset of vector `i`; its y offset follows.
    pub fn target_vector_x(&self, i: usize) -> usize {
        debug_assert!(i < self.n_vectors);
        1 + 2 * i
    }

    /// Target index of vector `i`'s `b_min`.
    pub fn target_bmin(&self, i: usize) -> usize {
        debug_assert!(i < self.n_vectors);
        1 + 2 * self.n_vectors + i
    }

    /// Target index of scale `i`.
    pub fn target_scale(&self, i: usize) -> usize {
        debug_assert!(i < self.n_scales);
        1 + 3 * self.n_vectors + i
    }
}

/// The strides of a head: the base network's output stride and the head's sub-pixel upsampling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Strides {
    base: usize,
    upsample: usize,
}

impl Strides {
    /// The largest base stride accepted (openpifpaf's networks have 8 to 32).
    pub const MAX_BASE: usize = 256;

    /// Strides for a base network of output stride `base` and a head upsampling by `upsample`;
    /// `upsample` must divide `base`, and `base` be at most [`Strides::MAX_BASE`].
    pub fn new(base: usize, upsample: usize) -> Result<Self> {
        if base == 0 || upsample == 0 || !base.is_multiple_of(upsample) || base > Self::MAX_BASE {
            return Err(Error::invalid(
                "strides",
                format!(
                    "upsample stride {upsample} must divide base stride {base}, both > 0, base at most {}",
                    Self::MAX_BASE
                ),
            ));
        }
        Ok(Self { base, upsample })
    }

    /// The stride of a field cell in input pixels (openpifpaf `meta.stride`).
    pub fn stride(&self) -> usize {
        self.base / self.upsample
    }

    /// The base network's stride.
    pub fn base(&self) -> usize {
        self.base
    }

    /// The head's upsample stride.
    pub fn upsample(&self) -> usize {
        self.upsample
    }
}

/// A Composite Intensity Field head (openpifpaf `headmeta.Cif`).
#[derive(Debug, Clone, PartialEq)]
pub struct CifMeta {
    /// Head name, e.g. `cif`.
    pub name: String,
    /// Dataset name, e.g. `cocokp`.
    pub dataset: String,
    /// Keypoint names.
    pub keypoints: Vec<String>,
    /// OKS sigmas.
    pub sigmas: Vec<f32>,
    /// Upright pose for drawing.
    pub pose: Vec<[f32; 3]>,
    /// Connections drawn, 0-based.
    pub draw_skeleton: Vec<Connection>,
    /// Unnormalized instance-score weights.
    pub score_weights: Vec<f32>,
    /// Strides.
    pub strides: Strides,
}

impl CifMeta {
    /// The CIF head of `pose`.
    pub fn new(name: &str, dataset: &str, pose: &PoseMeta, strides: Strides) -> Self {
        Self {
            name: name.to_owned(),
            dataset: dataset.to_owned(),
            keypoints: pose.keypoints.iter().map(|s| (*s).to_owned()).collect(),
            sigmas: pose.sigmas.to_vec(),
            pose: pose.upright_pose.to_vec(),
            draw_skeleton: pose.draw_skeleton.to_vec(),
            score_weights: pose.score_weights.to_vec(),
            strides,
        }
    }

    /// The field layout of this head.
    pub fn layout(&self) -> FieldLayout {
        FieldLayout::cif(self.keypoints.len())
    }
}

/// A Composite Association Field head (openpifpaf `headmeta.Caf`).
#[derive(Debug, Clone, PartialEq)]
pub struct CafMeta {
    /// Head name, e.g. `caf`.
    pub name: String,
    /// Dataset name.
    pub dataset: String,
    /// Keypoint names.
    pub keypoints: Vec<String>,
    /// OKS sigmas.
    pub sigmas: Vec<f32>,
    /// The connections this head predicts, 0-based, in field order.
    pub skeleton: Vec<Connection>,
    /// Strides.
    pub strides: Strides,
}

impl CafMeta {
    /// The CAF head over `skeleton` of `pose`.
    pub fn new(name: &str, dataset: &str, pose: &PoseMeta, skeleton: &[Connection], strides: Strides) -> Self {
        Self {
            name: name.to_owned(),
            dataset: dataset.to_owned(),
            keypoints: pose.keypoints.iter().map(|s| (*s).to_owned()).collect(),
            sigmas: pose.sigmas.to_vec(),
            skeleton: skeleton.to_vec(),
            strides,
        }
    }

    /// The field layout of this head.
    pub fn layout(&self) -> FieldLayout {
        FieldLayout::caf(self.skeleton.len())
    }

    /// Several CAF heads read as one, their skeletons concatenated in order (openpifpaf
    /// `headmeta.Caf.concatenate`, used by the dense-connection decoder).
    pub fn concatenate(metas: &[&CafMeta]) -> Result<Self> {
        let first = metas.first().ok_or_else(|| Error::invalid("CAF heads", "none to concatenate"))?;
        if let Some(other) = metas.iter().find(|m| m.strides != first.strides || m.keypoints != first.keypoints) {
            return Err(Error::invalid(
                "CAF heads",
                format!("`{}` and `{}` differ in strides or keypoints", first.name, other.name),
            ));
        }
        Ok(Self {
            name: metas.iter().map(|m| m.name.as_str()).collect::<Vec<_>>().join("_"),
            skeleton: metas.iter().flat_map(|m| m.skeleton.iter().copied()).collect(),
            ..(*first).clone()
        })
    }
}

/// A Temporal Composite Association Field head (openpifpaf `headmeta.Tcaf`, paper Sec. IV-B):
/// per keypoint type one association from a person's keypoint in this frame to the same
/// keypoint in the previous frame, in the CAF layout.
#[derive(Debug, Clone, PartialEq)]
pub struct TcafMeta {
    /// Head name, e.g. `tcaf`.
    pub name: String,
    /// Dataset name.
    pub dataset: String,
    /// The keypoint names of one frame (openpifpaf `keypoints_single_frame`).
    pub keypoints: Vec<String>,
    /// OKS sigmas of one frame.
    pub sigmas: Vec<f32>,
    /// Strides.
    pub strides: Strides,
}

impl TcafMeta {
    /// The TCAF head of `pose`.
    pub fn new(name: &str, dataset: &str, pose: &PoseMeta, strides: Strides) -> Self {
        Self {
            name: name.to_owned(),
            dataset: dataset.to_owned(),
            keypoints: pose.keypoints.iter().map(|s| (*s).to_owned()).collect(),
            sigmas: pose.sigmas.to_vec(),
            strides,
        }
    }

    /// The field layout of this head: one CAF field per keypoint type.
    pub fn layout(&self) -> FieldLayout {
        FieldLayout::caf(self.keypoints.len())
    }

    /// The connections in the joints of a spatio-temporal pose, whose first `K` joints are this
    /// frame's and the next `K` the previous frame's: `(k, K + k)` in field order
    /// (openpifpaf `Tcaf.skeleton`, 0-based).
    pub fn skeleton(&self) -> Vec<Connection> {
        let n = self.keypoints.len();
        (0..n).map(|k| (k, n + k)).collect()
    }
}

/// One head of a network, as a checkpoint describes it.
#[derive(Debug, Clone, PartialEq)]
pub enum HeadMeta {
    /// A Composite Intensity Field head.
    Cif(CifMeta),
    /// A Composite Association Field head.
    Caf(CafMeta),
    /// A Temporal Composite Association Field head.
    Tcaf(TcafMeta),
}

impl HeadMeta {
    /// The head's name.
    pub fn name(&self) -> &str {
        match self {
            Self::Cif(m) => &m.name,
            Self::Caf(m) => &m.name,
            Self::Tcaf(m) => &m.name,
        }
    }

    /// The dataset the head was made for.
    pub fn dataset(&self) -> &str {
        match self {
            Self::Cif(m) => &m.dataset,
            Self::Caf(m) => &m.dataset,
            Self::Tcaf(m) => &m.dataset,
        }
    }

    /// The head's strides.
    pub fn strides(&self) -> Strides {
        match self {
            Self::Cif(m) => m.strides,
            Self::Caf(m) => m.strides,
            Self::Tcaf(m) => m.strides,
        }
    }

    /// The head's field layout.
    pub fn layout(&self) -> FieldLayout {
        match self {
            Self::Cif(m) => m.layout(),
            Self::Caf(m) => m.layout(),
            Self::Tcaf(m) => m.layout(),
        }
    }
}

/// The heads of a pose dataset as openpifpaf's datamodules build them: `cif`, `caf` and, where
/// the dataset has one, the dense `caf25` head.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseHeads {
    /// The CIF head.
    pub cif: CifMeta,
    /// The CAF head.
    pub caf: CafMeta,
    /// The dense-connection CAF head (paper Fig. 7b), if requested and available.
    pub dense: Option<CafMeta>,
}

impl PoseHeads {
    /// The heads of `dataset` at `strides`, with the dense head when `dense` is set; their
    /// dataset is openpifpaf's ([`Dataset::headmeta_dataset`], `apollo` for both cars).
    pub fn new(dataset: Dataset, strides: Strides, dense: bool) -> Result<Self> {
        let pose = dataset.pose();
        let name = dataset.headmeta_dataset();
        let dense = match (dense, dataset.dense_connections()) {
            (false, _) => None,
            (true, Some(connections)) => Some(CafMeta::new("caf25", name, pose, connections, strides)),
            (true, None) => return Err(Error::invalid("dense connections", format!("dataset {name} has none"))),
        };
        Ok(Self {
            cif: CifMeta::new("cif", name, pose, strides),
            caf: CafMeta::new("caf", name, pose, pose.skeleton, strides),
            dense,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_match_openpifpaf_component_order() {
        let cif = FieldLayout::cif(17);
        assert_eq!(cif.n_components(), 5);
        assert_eq!((cif.spread(), cif.confidence(0), cif.vector_x(0), cif.vector_y(0), cif.scale(0)), (0, 1, 2, 3, 4));
        let caf = FieldLayout::caf(19);
        assert_eq!(caf.n_components(), 8);
        assert_eq!((caf.vector_x(0), caf.vector_y(0), caf.vector_x(1), caf.vector_y(1)), (2, 3, 4, 5));
        assert_eq!((caf.scale(0), caf.scale(1)), (6, 7));
        assert_eq!((caf.vectors(), caf.regressions()), (2..6, 2..8));
        assert_eq!((cif.vectors(), cif.regressions()), (2..4, 2..5));
    }

    #[test]
    fn target_layouts_match_openpifpaf_encoders() {
        let cif = FieldLayout::cif(17);
        assert_eq!(cif.target_components(), 5);
        assert_eq!((cif.target_vector_x(0), cif.target_bmin(0), cif.target_scale(0)), (1, 3, 4));
        let caf = FieldLayout::caf(19);
        assert_eq!(caf.target_components(), 9);
        assert_eq!((caf.target_vector_x(0), caf.target_vector_x(1)), (1, 3));
        assert_eq!((caf.target_bmin(0), caf.target_bmin(1), caf.target_scale(0), caf.target_scale(1)), (5, 6, 7, 8));
    }

    #[test]
    fn strides_reject_nonsense() {
        assert_eq!(Strides::new(16, 2).unwrap().stride(), 8);
        assert!(Strides::new(16, 3).is_err());
        assert!(Strides::new(0, 1).is_err());
        assert!(Strides::new(512, 1).is_err());
    }

    #[test]
    fn dense_heads_concatenate_after_the_sparse_skeleton() {
        let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), true).unwrap();
        let dense = heads.dense.as_ref().unwrap();
        let both = CafMeta::concatenate(&[&heads.caf, dense]).unwrap();
        assert_eq!(both.skeleton.len(), 19 + 25);
        assert_eq!(both.skeleton[..19], heads.caf.skeleton[..]);
        assert_eq!(both.name, "caf_caf25");
    }
}

/// The heads of a tracking network (openpifpaf's `posetrack2018` data module with a tracking
/// base network): single-image `cif` and `caf` applied to each frame, and `tcaf` between a
/// frame and the previous one.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingHeads {
    /// The CIF head (openpifpaf `TSingleImageCif`).
    pub cif: CifMeta,
    /// The CAF head (openpifpaf `TSingleImageCaf`).
    pub caf: CafMeta,
    /// The temporal association head.
    pub tcaf: TcafMeta,
}

impl TrackingHeads {
    /// The tracking heads of `dataset` at `strides`.
    pub fn new(dataset: Dataset, strides: Strides) -> Self {
        Self::for_pose(dataset.headmeta_dataset(), dataset.pose(), strides)
    }

    /// The tracking heads of `pose` under the dataset name `name` (openpifpaf trains COCO's
    /// pose as `cocokpst`, its single images turned into pairs).
    pub fn for_pose(name: &str, pose: &PoseMeta, strides: Strides) -> Self {
        Self {
            cif: CifMeta::new("cif", name, pose, strides),
            caf: CafMeta::new("caf", name, pose, pose.skeleton, strides),
            tcaf: TcafMeta::new("tcaf", name, pose, strides),
        }
    }
}
