//! Seeds: the CIF cells that start a pose, rescored against the high-resolution map (openpifpaf
//! `utils::CifSeeds`).

use super::cif_hr::{CifHrField, PixelMemo, Reading};
use crate::fields::FieldView;

/// A seed: keypoint type, score and position and scale in input pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seed {
    /// Keypoint type.
    pub field: usize,
    /// Score after rescoring.
    pub v: f32,
    /// Horizontal position.
    pub x: f32,
    /// Vertical position.
    pub y: f32,
    /// Scale.
    pub s: f32,
}

/// Seed selection settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeedConfig {
    /// Minimum seed score, before and after rescoring (`--seed-threshold`, 0.2).
    pub threshold: f64,
    /// Keep only cells that are the maximum of their 3x3 neighbourhood
    /// (`--ablation-cifseeds-nms`).
    pub nms: bool,
    /// Rescore as `0.9 * cifhr + 0.1 * c`; off is `--ablation-cifseeds-no-rescore`.
    pub rescore: bool,
}

impl Default for SeedConfig {
    fn default() -> Self {
        Self { threshold: 0.2, nms: false, rescore: true }
    }
}

/// The seeds of keypoint type `f` among the `cells` (row-major, ascending) of `cif`, in cell
/// order.
pub fn field_seeds(
    cif: &FieldView<'_>,
    f: usize,
    cells: &[u32],
    stride: usize,
    hr: &CifHrField,
    config: &SeedConfig,
) -> Vec<Seed> {
    let layout = cif.layout();
    let (h, w) = cif.dim();
    let plane = |component| cif.plane(f, component);
    let (confidence, xs, ys, scales) =
        (plane(layout.confidence(0)), plane(layout.vector_x(0)), plane(layout.vector_y(0)), plane(layout.scale(0)));
    let stride_f = stride as f32;
    let is_local_max = |cell: usize| {
        // max_pool2d(3, stride 1, padding 1)
        let (j, i) = (cell / w, cell % w);
        (j.saturating_sub(1)..(j + 2).min(h))
            .flat_map(|jj| (i.saturating_sub(1)..(i + 2).min(w)).map(move |ii| jj * w + ii))
            .all(|other| confidence[other] <= confidence[cell])
    };
    let mut seeds = Vec::with_capacity(cells.len());
    let mut memo = PixelMemo::default();
    for cell in cells.iter().map(|&cell| cell as usize) {
        let c = confidence[cell];
        if f64::from(c) < config.threshold || (config.nms && !is_local_max(cell)) {
            continue;
        }
        let (x, y) = (xs[cell] * stride_f, ys[cell] * stride_f);
        let v = if config.rescore {
            // 0.9 * hr + 0.1 * c >= threshold needs hr of at least this
            let min = (config.threshold - 0.1 * f64::from(c)) / 0.9;
            match hr.read(x, y, min - 1e-6, &mut memo) {
                Reading::Below => continue,
                Reading::Value(value) => (0.9 * value.map_or(-1.0, f64::from) + 0.1 * f64::from(c)) as f32,
            }
        } else {
            c
        };
        if f64::from(v) >= config.threshold {
            seeds.push(Seed { field: f, v, x, y, s: scales[cell] * stride_f });
        }
    }
    seeds
}

/// All seeds, highest score first, equal scores in the order the reference's unstable sort
/// leaves them (`introsort`) when `seeds` holds them in type, row, column
/// order.
pub fn sort(seeds: &mut [Seed]) {
    super::introsort::sort_by(seeds, |a, b| a.v > b.v);
}
