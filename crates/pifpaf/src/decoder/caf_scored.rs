//! CAF associations above threshold, rescored with the high-resolution CIF map and split into
//! forward and backward lists per connection (openpifpaf `utils::CafScored`).

use std::cell::{Cell, RefCell};

use super::cif_hr::{CifHr, CifHrField, PixelMemo, Reading};
use super::for_each_field;
use crate::Result;
use crate::fields::FieldView;
use crate::metadata::Connection;

/// One association in input pixels: confidence, source `(x1, y1)`, target `(x2, y2)`, and their
/// scales.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Association {
    /// Confidence as predicted, before rescoring ([`Associations::score`]).
    pub c: f32,
    /// Source position.
    pub x1: f32,
    /// Source position.
    pub y1: f32,
    /// Target position.
    pub x2: f32,
    /// Target position.
    pub y2: f32,
    /// Source scale.
    pub s1: f32,
    /// Target scale.
    pub s2: f32,
}

impl Association {
    fn reversed(self) -> Self {
        Self { x1: self.x2, y1: self.y2, x2: self.x1, y2: self.y1, s1: self.s2, s2: self.s1, ..self }
    }
}

/// CAF scoring settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CafScoreConfig {
    /// Associations must exceed this confidence (`--caf-th`, 0.3; 0.001 for force-complete).
    pub threshold: f64,
    /// Share of the confidence kept where the CIF map is zero (`cif_floor`, 0.1).
    pub cif_floor: f64,
    /// Rescore with the CIF map; off is `--ablation-caf-no-rescore`.
    pub rescore: bool,
}

/// The associations of one connection in one direction, in row-major cell order: those whose
/// predicted confidence passes the threshold, each rescored with the CIF map at its target the
/// first time the decoder looks at it. openpifpaf rescores all of them up front; the decoder
/// only reads the ones near a keypoint it connects from, and a rescoring is the same whenever
/// it happens, so the poses are the same.
#[derive(Debug)]
pub struct Associations<'a> {
    list: Vec<Association>,
    /// Per association, [`UNSCORED`], [`REJECTED`] or its rescored confidence.
    scores: Vec<Cell<f32>>,
    /// The map of the target keypoint type.
    target: Option<&'a CifHrField>,
    memo: RefCell<PixelMemo>,
    config: CafScoreConfig,
}

/// Not rescored yet.
const UNSCORED: f32 = f32::NAN;
/// Rescored to the threshold or below (rescored confidences are positive).
const REJECTED: f32 = -1.0;

impl<'a> Associations<'a> {
    fn new(list: Vec<Association>, target: Option<&'a CifHrField>, config: CafScoreConfig) -> Self {
        let scores = vec![Cell::new(UNSCORED); list.len()];
        Self { list, scores, target, memo: RefCell::default(), config }
    }

    /// Associations already scored, without rescoring.
    #[cfg(test)]
    pub(crate) fn scored(list: Vec<Association>) -> Self {
        let config = CafScoreConfig { threshold: 0.0, cif_floor: 0.0, rescore: false };
        Self::new(list, None, config)
    }

    /// The associations, each with its predicted confidence in `c`, whether it passes
    /// rescoring or not (see [`score`](Self::score)).
    pub fn list(&self) -> &[Association] {
        &self.list
    }

    /// The rescored confidence of association `i` (openpifpaf: the predicted confidence times
    /// `cif_floor + (1 - cif_floor) * cifhr(x2, y2)`), `None` where it does not exceed the
    /// threshold (openpifpaf drops those).
    pub fn score(&self, i: usize) -> Option<f32> {
        let known = self.scores[i].get();
        if !known.is_nan() {
            return (known != REJECTED).then_some(known);
        }
        let a = &self.list[i];
        let score = self.rescore(a.x2, a.y2, a.c).filter(|&c| f64::from(c) > self.config.threshold);
        self.scores[i].set(score.unwrap_or(REJECTED));
        score
    }

    /// The rescored confidence, or `None` where the map is too low for it to exceed the
    /// threshold (then the map is not summed).
    fn rescore(&self, x: f32, y: f32, c: f32) -> Option<f32> {
        let config = &self.config;
        if !config.rescore {
            return Some(c);
        }
        let score = |hr_value: f64| (f64::from(c) * (config.cif_floor + (1.0 - config.cif_floor) * hr_value)) as f32;
        let Some(hr) = self.target else { return Some(score(0.0)) };
        // c * (floor + (1 - floor) * hr) > threshold needs hr above this
        let min = (config.threshold / f64::from(c) - config.cif_floor) / (1.0 - config.cif_floor);
        match hr.read(x, y, min - 1e-6, &mut self.memo.borrow_mut()) {
            Reading::Below => None,
            Reading::Value(value) => Some(score(value.map_or(0.0, f64::from))),
        }
    }

    /// The associations a higher `threshold` keeps, in the same order: scoring once at the
    /// lower force-complete threshold serves both passes.
    fn above(&self, threshold: f64) -> Self {
        let list = self.list.iter().filter(|a| f64::from(a.c) >= threshold).copied().collect();
        Self::new(list, self.target, CafScoreConfig { threshold, ..self.config })
    }
}

/// The associations of every connection, `forward[k]` from `skeleton[k].0` to `skeleton[k].1`
/// and `backward[k]` the other way.
#[derive(Debug, Default)]
pub struct CafScored<'a> {
    /// Per connection, source = first keypoint.
    pub forward: Vec<Associations<'a>>,
    /// Per connection, source = second keypoint.
    pub backward: Vec<Associations<'a>>,
}

impl<'a> CafScored<'a> {
    /// The associations of the CAF heads `cafs`, whose fields, in order, are the connections of
    /// `skeleton`, to be rescored with `hr`.
    pub fn new(
        cafs: &[FieldView<'_>],
        stride: usize,
        skeleton: &[Connection],
        hr: &'a CifHr,
        config: &CafScoreConfig,
        parallel: bool,
    ) -> Result<Self> {
        let fields: Vec<(&FieldView<'_>, usize)> =
            cafs.iter().flat_map(|caf| (0..caf.layout().n_fields).map(move |f| (caf, f))).collect();
        debug_assert_eq!(fields.len(), skeleton.len());
        let stride_f = stride as f32;
        let lists = for_each_field(fields.len(), parallel, |k| -> Result<_> {
            let (caf, f) = fields[k];
            let layout = caf.layout();
            let plane = |component| caf.plane(f, component);
            let confidence = plane(layout.confidence(0));
            let (x1, y1, x2, y2) = (
                plane(layout.vector_x(0)),
                plane(layout.vector_y(0)),
                plane(layout.vector_x(1)),
                plane(layout.vector_y(1)),
            );
            let (s1, s2) = (plane(layout.scale(0)), plane(layout.scale(1)));
            let cells = caf.active_cells(f, config.threshold as f32)?;
            let forward: Vec<Association> = cells
                .into_iter()
                .map(|cell| cell as usize)
                .filter(|&cell| f64::from(confidence[cell]) >= config.threshold)
                .map(|cell| Association {
                    c: confidence[cell],
                    x1: x1[cell] * stride_f,
                    y1: y1[cell] * stride_f,
                    x2: x2[cell] * stride_f,
                    y2: y2[cell] * stride_f,
                    s1: s1[cell] * stride_f,
                    s2: s2[cell] * stride_f,
                })
                .collect();
            let backward = forward.iter().map(|a| a.reversed()).collect();
            Ok((forward, backward))
        });
        let mut scored = Self::default();
        for ((forward, backward), &(from, to)) in
            lists.into_iter().collect::<Result<Vec<_>>>()?.into_iter().zip(skeleton)
        {
            scored.forward.push(Associations::new(forward, hr.field(to), *config));
            scored.backward.push(Associations::new(backward, hr.field(from), *config));
        }
        Ok(scored)
    }

    /// The associations that scoring at the higher `threshold` keeps ([`Associations::above`]).
    pub fn above(&self, threshold: f64) -> Self {
        let above = |lists: &[Associations<'a>]| lists.iter().map(|list| list.above(threshold)).collect();
        Self { forward: above(&self.forward), backward: above(&self.backward) }
    }
}
