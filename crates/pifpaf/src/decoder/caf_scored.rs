//! CAF associations above threshold, rescored with the high-resolution CIF map and split into
//! forward and backward lists per connection (openpifpaf `utils::CafScored`).

use super::cif_hr::{CifHr, CifHrField, PixelMemo, Reading};
use super::for_each_field;
use crate::Result;
use crate::fields::FieldView;
use crate::metadata::Connection;

/// One association in input pixels: confidence, source `(x1, y1)`, target `(x2, y2)`, and their
/// scales.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Association {
    /// Confidence after rescoring.
    pub c: f32,
    /// Confidence as predicted, before rescoring.
    pub raw: f32,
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

/// The associations of every connection, `forward[k]` from `skeleton[k].0` to `skeleton[k].1`
/// and `backward[k]` the other way, each in row-major cell order.
#[derive(Debug, Clone, Default)]
pub struct CafScored {
    /// Per connection, source = first keypoint.
    pub forward: Vec<Vec<Association>>,
    /// Per connection, source = second keypoint.
    pub backward: Vec<Vec<Association>>,
}

impl CafScored {
    /// Scores the CAF heads `cafs`, whose fields, in order, are the connections of `skeleton`.
    pub fn new(
        cafs: &[FieldView<'_>],
        stride: usize,
        skeleton: &[Connection],
        hr: &CifHr,
        config: &CafScoreConfig,
        parallel: bool,
    ) -> Result<Self> {
        let fields: Vec<(&FieldView<'_>, usize)> =
            cafs.iter().flat_map(|caf| (0..caf.layout().n_fields).map(move |f| (caf, f))).collect();
        debug_assert_eq!(fields.len(), skeleton.len());
        let stride_f = stride as f32;
        // The rescored confidence, or `None` where it does not exceed the threshold or the map
        // is too low for it to (then the map is not summed); `min` is the map value that
        // `c * (floor + (1 - floor) * hr) > threshold` needs hr to exceed.
        let rescore = |target: Option<&CifHrField>, memo: &mut PixelMemo, x: f32, y: f32, c: f32, min: f64| {
            let score =
                |hr_value: f64| (f64::from(c) * (config.cif_floor + (1.0 - config.cif_floor) * hr_value)) as f32;
            let c = if !config.rescore {
                c
            } else if let Some(hr) = target {
                match hr.read(x, y, min - 1e-6, memo) {
                    Reading::Below => return None,
                    Reading::Value(value) => score(value.map_or(0.0, f64::from)),
                }
            } else {
                score(0.0)
            };
            Some(c).filter(|&c| f64::from(c) > config.threshold)
        };
        let lists = for_each_field(fields.len(), parallel, |k| -> Result<_> {
            let (caf, f) = fields[k];
            let layout = caf.layout();
            let (from, to) = skeleton[k];
            let plane = |component| caf.plane(f, component);
            let confidence = plane(layout.confidence(0));
            let [x1, y1, x2, y2] =
                [layout.vector_x(0), layout.vector_y(0), layout.vector_x(1), layout.vector_y(1)].map(plane);
            // The scales are read (and checked) only where an association is kept.
            let cells = caf.active_cells(f, config.threshold as f32, layout.vectors())?;
            let (mut forward, mut backward) = (Vec::with_capacity(cells.len()), Vec::with_capacity(cells.len()));
            let (hr_from, hr_to) = (hr.field(from), hr.field(to));
            let (mut memo_from, mut memo_to) = (PixelMemo::default(), PixelMemo::default());
            for cell in cells {
                let cell = cell as usize;
                let c = confidence[cell];
                if f64::from(c) < config.threshold {
                    continue;
                }
                let min = (config.threshold / f64::from(c) - config.cif_floor) / (1.0 - config.cif_floor);
                let (x1, y1, x2, y2) =
                    (x1[cell] * stride_f, y1[cell] * stride_f, x2[cell] * stride_f, y2[cell] * stride_f);
                let back = rescore(hr_from, &mut memo_from, x1, y1, c, min);
                let ahead = rescore(hr_to, &mut memo_to, x2, y2, c, min);
                if back.is_none() && ahead.is_none() {
                    continue;
                }
                let s1 = caf.value_at(f, layout.scale(0), cell)? * stride_f;
                let s2 = caf.value_at(f, layout.scale(1), cell)? * stride_f;
                let association = Association { c, raw: c, x1, y1, x2, y2, s1, s2 };
                if let Some(c) = back {
                    backward.push(Association { c, ..association.reversed() });
                }
                if let Some(c) = ahead {
                    forward.push(Association { c, ..association });
                }
            }
            Ok((forward, backward))
        });
        let (forward, backward) = lists.into_iter().collect::<Result<Vec<_>>>()?.into_iter().unzip();
        Ok(Self { forward, backward })
    }

    /// The associations that scoring at the higher `threshold` keeps, in the same order:
    /// scoring once at the lower force-complete threshold serves both passes.
    pub fn above(&self, threshold: f64) -> Self {
        let keep = |list: &Vec<Association>| -> Vec<Association> {
            list.iter().filter(|a| f64::from(a.raw) >= threshold && f64::from(a.c) > threshold).copied().collect()
        };
        Self { forward: self.forward.iter().map(keep).collect(), backward: self.backward.iter().map(keep).collect() }
    }
}

#[cfg(test)]
mod tests {
    use ndarray::Array4;

    use super::*;
    use crate::headmeta::FieldLayout;

    #[test]
    fn a_scale_is_checked_where_an_association_is_kept() {
        let config = CafScoreConfig { threshold: 0.3, cif_floor: 0.1, rescore: false };
        let score = |caf: &Array4<f32>| {
            let view = FieldView::new(caf.view(), FieldLayout::caf(1), "caf").unwrap();
            CafScored::new(&[view], 8, &[(0, 1)], &CifHr::new(Vec::new()), &config, false)
        };
        let mut caf = Array4::<f32>::zeros((1, 8, 4, 4));
        caf[[0, 1, 1, 2]] = 0.8;
        caf[[0, 6, 1, 2]] = 2.0;
        caf[[0, 7, 1, 2]] = 3.0;
        // below threshold: never read
        caf[[0, 6, 3, 3]] = f32::NAN;
        let scored = score(&caf).unwrap();
        assert_eq!(scored.forward[0].len(), 1);
        assert_eq!((scored.forward[0][0].s1, scored.forward[0][0].s2), (16.0, 24.0));
        assert_eq!(scored.backward[0][0].s1, 24.0);
        caf[[0, 7, 1, 2]] = f32::INFINITY;
        let err = score(&caf).unwrap_err().to_string();
        assert!(err.contains("inf") && err.contains("[0, 7, 1, 2]"), "{err}");
    }
}
