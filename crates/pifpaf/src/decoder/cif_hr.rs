//! The high-resolution confidence map of paper eq. 1 (openpifpaf `utils::CifHr`).
//!
//! Every CIF cell whose confidence reaches the threshold spreads `c / neighbors` over the input
//! pixels around its regressed position with a Gaussian of width `max(1, s * stride / 2)`,
//! truncated at one sigma; the map is clamped at 1. openpifpaf renders the whole map; the
//! decoder only reads it at seed positions and CAF endpoints, so this map keeps the Gaussians
//! ("splats") in a bucket grid and sums the ones covering a pixel when it is read. Each pixel's
//! sum runs over its splats in the order openpifpaf adds them, so the values are the same.

use ndarray::Array3;

use crate::fields::FieldView;

/// Side of a grid bucket in input pixels.
const BUCKET: usize = 32;

/// openpifpaf's `approx_exp`: `(1 + x/8)^8` on `[-2, 2]`, zero outside.
fn approx_exp(x: f32) -> f32 {
    let mut y = 1.0 + x / 8.0;
    y *= y;
    y *= y;
    y *= y;
    if (-2.0..=2.0).contains(&x) { y } else { 0.0 }
}

/// The Gaussian's exponent `-0.5 * d2 / sigma2`. openpifpaf computes it in double precision
/// (its `-0.5` is a double) and rounds to float; one float division gives the same float: the
/// halving is exact, and a correctly rounded double quotient of floats rounded to float is the
/// correctly rounded float quotient (double rounding is innocuous for division when the wider
/// format has at least `2 * 24 + 2` bits).
#[inline]
fn exponent(d2: f32, sigma2: f32) -> f32 {
    -0.5 * (d2 / sigma2)
}

/// One truncated Gaussian.
#[derive(Debug, Clone, Copy, Default)]
struct Splat {
    v: f32,
    x: f32,
    y: f32,
    sigma2: f32,
    /// Pixel box `[x0, x1) x [y0, y1)` that openpifpaf iterates, clamped to the map.
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
}

impl Splat {
    /// This splat's value at pixel `(px, py)` and whether openpifpaf's loop touches that pixel
    /// at all; the value is 0 where it does not. Branch-free, so that a bucket's splats are
    /// summed without mispredicted jumps.
    #[inline]
    fn value_at(&self, px: i32, py: i32) -> (f32, bool) {
        let in_box = (px >= self.x0) & (px < self.x1) & (py >= self.y0) & (py < self.y1);
        let dx2 = (px as f32 - self.x) * (px as f32 - self.x);
        let dy2 = (py as f32 - self.y) * (py as f32 - self.y);
        // truncated at one sigma
        let touched = in_box & (dx2 + dy2 <= self.sigma2);
        // the closest pixel gets the full value
        let closest = (dx2 < 0.25) & (dy2 < 0.25);
        let falloff = approx_exp(exponent(dx2 + dy2, self.sigma2));
        let value = if closest { self.v } else { self.v * falloff };
        (if touched { value } else { 0.0 }, touched)
    }
}

/// Settings of the accumulation (openpifpaf `CifHr::threshold`, `neighbors`, `min_scale`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CifHrConfig {
    /// Cells below this confidence are not accumulated (`--cif-th`, 0.3).
    pub threshold: f64,
    /// The confidence is divided by this number of contributing neighbors (16).
    pub neighbors: f32,
    /// Cells of smaller scale (input pixels) are skipped (`decoder_min_scale`, 0).
    pub min_scale: f64,
}

impl Default for CifHrConfig {
    fn default() -> Self {
        Self { threshold: 0.3, neighbors: 16.0, min_scale: 0.0 }
    }
}

/// The map of one keypoint type: its splats sorted into a bucket grid, a copy in every bucket
/// its box overlaps (compressed rows: `starts[b]..starts[b + 1]` of `members`, in insertion
/// order).
#[derive(Debug, Clone)]
pub struct CifHrField {
    starts: Vec<u32>,
    members: Vec<Splat>,
    /// Per bucket, the sum of its splats' values: no pixel of the bucket exceeds it.
    bounds: Vec<f32>,
    width: usize,
    height: usize,
}

impl CifHrField {
    /// Map size `((H - 1) * stride + 1, (W - 1) * stride + 1)` of a field of `(H, W)` cells.
    pub fn size((h, w): (usize, usize), stride: usize) -> (usize, usize) {
        (h.saturating_sub(1) * stride + 1, w.saturating_sub(1) * stride + 1)
    }

    /// Accumulates the `cells` (row-major indices, ascending) of field `f` of `cif`.
    pub fn new(cif: &FieldView<'_>, f: usize, cells: &[u32], stride: usize, config: &CifHrConfig) -> Self {
        let layout = cif.layout();
        let (height, width) = Self::size(cif.dim(), stride);
        let plane = |component| cif.plane(f, component);
        let (confidence, xs, ys, scales) =
            (plane(layout.confidence(0)), plane(layout.vector_x(0)), plane(layout.vector_y(0)), plane(layout.scale(0)));
        let stride_f = stride as f32;
        let min_scale = (config.min_scale / stride as f64) as f32;
        let mut splats = Vec::with_capacity(cells.len());
        for cell in cells.iter().map(|&cell| cell as usize) {
            if f64::from(confidence[cell]) < config.threshold || scales[cell] < min_scale {
                continue;
            }
            let (x, y) = (xs[cell] * stride_f, ys[cell] * stride_f);
            let sigma = (0.5 * f64::from(scales[cell]) * stride as f64).max(1.0) as f32;
            let x0 = ((x - sigma) as i64).clamp(0, width as i64 - 1);
            let y0 = ((y - sigma) as i64).clamp(0, height as i64 - 1);
            let x1 = ((x + sigma + 1.0) as i64).clamp(x0 + 1, width as i64);
            let y1 = ((y + sigma + 1.0) as i64).clamp(y0 + 1, height as i64);
            // in range: the map is at most `Strides::MAX_BASE` times a field's size
            let [x0, y0, x1, y1] = [x0, y0, x1, y1].map(|v| v as i32);
            splats.push(Splat { v: confidence[cell] / config.neighbors, x, y, sigma2: sigma * sigma, x0, y0, x1, y1 });
        }

        // Copy every splat into the buckets of the grid its box overlaps: the ranges of bucket
        // columns and rows of its box.
        let buckets_x = width.div_ceil(BUCKET);
        let covered: Vec<[u32; 4]> =
            splats.iter().map(|s| [s.x0, s.x1 - 1, s.y0, s.y1 - 1].map(|v| v as u32 / BUCKET as u32)).collect();
        // Counting sort: count the copies per bucket, turn the counts into the end of each
        // bucket's range, then place the splats last to first so that every bucket keeps
        // insertion order; `starts[b]` ends up at the first of bucket `b`.
        let n_buckets = buckets_x * height.div_ceil(BUCKET);
        let mut starts = vec![0u32; n_buckets + 1];
        for &[x0, x1, y0, y1] in &covered {
            for by in y0..=y1 {
                let row = by as usize * buckets_x;
                for count in &mut starts[row + x0 as usize..=row + x1 as usize] {
                    *count += 1;
                }
            }
        }
        let mut end = 0;
        for start in &mut starts {
            end += *start;
            *start = end;
        }
        let mut members = vec![Splat::default(); end as usize];
        let mut bounds = vec![0.0f32; n_buckets];
        // Each splat is copied as a one-element slice: a plain copy of its 32 bytes (copied as
        // a value, it went through the stack in overlapping parts, which stalls the stores).
        for (s, &[x0, x1, y0, y1]) in splats.chunks_exact(1).zip(&covered).rev() {
            for by in y0..=y1 {
                let row = by as usize * buckets_x;
                for b in row + x0 as usize..=row + x1 as usize {
                    starts[b] -= 1;
                    let at = starts[b] as usize;
                    members[at..at + 1].copy_from_slice(s);
                    bounds[b] += s[0].v;
                }
            }
        }
        Self { starts, members, bounds, width, height }
    }

    /// The map at `(x, y)` rounded to the nearest pixel (openpifpaf `cifhr_value`): `None`
    /// outside the map or where no Gaussian reaches.
    pub fn value(&self, x: f32, y: f32) -> Option<f32> {
        let (px, py) = self.nearest_pixel(x, y)?;
        self.pixel(px, py)
    }

    /// [`CifHrField::value`] for a reader that can only use values of at least `min`, through
    /// `memo`, which remembers recent pixels (the CAF associations of one connection mostly
    /// point at the same few pixels): [`Reading::Below`] without summing the Gaussians where
    /// the pixel's bucket cannot reach `min`. Every Gaussian's value is at most its `v`, so the
    /// sum of the `v` of a bucket's splats, with a margin for rounding, bounds its pixels.
    pub fn read(&self, x: f32, y: f32, min: f64, memo: &mut PixelMemo) -> Reading {
        let Some((px, py)) = self.nearest_pixel(x, y) else { return Reading::Value(None) };
        let bound = f64::from(self.bounds[self.bucket(px, py)]) * (1.0 + 1e-3) + 1e-7;
        if bound < min {
            return Reading::Below;
        }
        let key = (py as usize * self.width + px as usize) as u32;
        let slot = &mut memo.slots[(key as usize).wrapping_mul(0x9e37_79b9) >> 26 & (MEMO_SLOTS - 1)];
        if slot.0 != key {
            *slot = (key, self.pixel(px, py));
        }
        Reading::Value(slot.1)
    }

    /// The pixel nearest to `(x, y)` inside the map (openpifpaf's `int(x + 0.5)` after its
    /// bounds test).
    fn nearest_pixel(&self, x: f32, y: f32) -> Option<(i32, i32)> {
        let max_x = (self.width as f64 - 0.51) as f32;
        let max_y = (self.height as f64 - 0.51) as f32;
        if x < -0.49 || y < -0.49 || x > max_x || y > max_y {
            return None;
        }
        Some(((f64::from(x) + 0.5) as i32, (f64::from(y) + 0.5) as i32))
    }

    fn bucket(&self, px: i32, py: i32) -> usize {
        (py as usize / BUCKET) * self.width.div_ceil(BUCKET) + px as usize / BUCKET
    }

    fn pixel(&self, px: i32, py: i32) -> Option<f32> {
        let b = self.bucket(px, py);
        let members = &self.members[self.starts[b] as usize..self.starts[b + 1] as usize];
        // Adding the 0 of an untouched splat leaves the sum as it is, so the sum runs over the
        // touched ones in openpifpaf's order. The values of a chunk are independent and are
        // computed before the sequential sum. openpifpaf clamps at 1 after every add; the
        // values are non-negative and float addition is monotone, so the running sum equals
        // the clamped one until it reaches 1, and both stay at or above 1 from there: one
        // clamp at the end gives the same value (and keeps the clamp out of the chain of adds).
        let (mut sum, mut touched) = (0.0f32, false);
        for chunk in members.chunks(8) {
            let mut values = [0.0f32; 8];
            for (value, splat) in values.iter_mut().zip(chunk) {
                let (v, hit) = splat.value_at(px, py);
                *value = v;
                touched |= hit;
            }
            for value in &values[..chunk.len()] {
                sum += value;
            }
        }
        touched.then_some(sum.min(1.0))
    }
}

/// What [`CifHrField::read`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reading {
    /// The map is below the reader's minimum there.
    Below,
    /// The map's value, `None` outside it or where no Gaussian reaches.
    Value(Option<f32>),
}

/// Slots of a [`PixelMemo`].
const MEMO_SLOTS: usize = 64;

/// A direct-mapped memo of recently read pixels of one [`CifHrField`].
#[derive(Debug, Clone)]
pub struct PixelMemo {
    slots: [(u32, Option<f32>); MEMO_SLOTS],
}

impl Default for PixelMemo {
    fn default() -> Self {
        Self { slots: [(u32::MAX, None); MEMO_SLOTS] }
    }
}

/// The high-resolution CIF map of one image, one [`CifHrField`] per keypoint type.
#[derive(Debug, Clone)]
pub struct CifHr {
    fields: Vec<CifHrField>,
}

impl CifHr {
    /// The map made of its per-type parts, which must share one size.
    pub fn new(fields: Vec<CifHrField>) -> Self {
        debug_assert!(fields.windows(2).all(|w| (w[0].width, w[0].height) == (w[1].width, w[1].height)));
        Self { fields }
    }

    /// Size of the map: `(n_keypoints, height, width)`.
    pub fn dim(&self) -> (usize, usize, usize) {
        self.fields.first().map_or((0, 0, 0), |f| (self.fields.len(), f.height, f.width))
    }

    /// Keypoint type `f`'s map.
    pub fn field(&self, f: usize) -> Option<&CifHrField> {
        self.fields.get(f)
    }

    /// The value of type `f` at `(x, y)` ([`CifHrField::value`]).
    pub fn value(&self, f: usize, x: f32, y: f32) -> Option<f32> {
        self.fields.get(f)?.value(x, y)
    }

    /// The whole map, zero where no Gaussian reaches (for drawing and tests).
    pub fn render(&self) -> Array3<f32> {
        Array3::from_shape_fn(self.dim(), |(f, y, x)| self.fields[f].pixel(x as i32, y as i32).unwrap_or(0.0))
    }
}

#[cfg(test)]
mod tests {
    use ndarray::Array4;

    use super::*;
    use crate::headmeta::FieldLayout;

    /// openpifpaf's dense accumulation, written out directly, to check the bucketed map.
    fn dense_reference(cif: &Array4<f32>, stride: usize) -> Array3<f32> {
        let (n, _, h, w) = cif.dim();
        let mut map = Array3::<f32>::zeros((n, (h - 1) * stride + 1, (w - 1) * stride + 1));
        let (height, width) = (map.dim().1 as i64, map.dim().2 as i64);
        for f in 0..n {
            for j in 0..h {
                for i in 0..w {
                    let c = cif[[f, 1, j, i]];
                    if c < 0.3 {
                        continue;
                    }
                    let (x, y) = (cif[[f, 2, j, i]] * stride as f32, cif[[f, 3, j, i]] * stride as f32);
                    let sigma = (0.5 * cif[[f, 4, j, i]] * stride as f32).max(1.0);
                    let x0 = ((x - sigma) as i64).clamp(0, width - 1);
                    let y0 = ((y - sigma) as i64).clamp(0, height - 1);
                    for yy in y0..((y + sigma + 1.0) as i64).clamp(y0 + 1, height) {
                        for xx in x0..((x + sigma + 1.0) as i64).clamp(x0 + 1, width) {
                            let d2 = (xx as f32 - x).powi(2) + (yy as f32 - y).powi(2);
                            if d2 > sigma * sigma {
                                continue;
                            }
                            let near = (xx as f32 - x).powi(2) < 0.25 && (yy as f32 - y).powi(2) < 0.25;
                            let g = if near { 1.0 } else { approx_exp(-0.5 * d2 / (sigma * sigma)) };
                            let e = &mut map[[f, yy as usize, xx as usize]];
                            *e = (*e + c / 16.0 * g).min(1.0);
                        }
                    }
                }
            }
        }
        map
    }

    #[test]
    fn bucketed_map_equals_dense_accumulation() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/reference/fixtures/decoder/val-noise03/139/fields.npz");
        let cif = crate::fields::read_npz(&path, &["cif"]).unwrap().remove(0);
        let view = FieldView::new(cif.view(), FieldLayout::cif(17), "cif").unwrap();
        let config = CifHrConfig::default();
        let fields = (0..17).map(|f| {
            CifHrField::new(&view, f, &view.active_cells(f, 0.2, view.layout().regressions()).unwrap(), 8, &config)
        });
        let hr = CifHr::new(fields.collect());
        let dense = dense_reference(&cif, 8);
        let rendered = hr.render();
        assert_eq!(rendered.dim(), dense.dim());
        let max_diff = rendered.iter().zip(&dense).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(max_diff < 1e-6, "max diff {max_diff}");
        assert_eq!(hr.value(0, -0.5, 0.0), None);
    }

    #[test]
    fn the_bucket_bounds_hold_every_value() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/reference/fixtures/decoder/val-801-noise05/139/fields.npz");
        let cif = crate::fields::read_npz(&path, &["cif"]).unwrap().remove(0);
        let view = FieldView::new(cif.view(), FieldLayout::cif(17), "cif").unwrap();
        let (mut below, mut read) = (0, 0);
        for f in 0..17 {
            let field = CifHrField::new(
                &view,
                f,
                &view.active_cells(f, 0.2, view.layout().regressions()).unwrap(),
                8,
                &CifHrConfig::default(),
            );
            let mut memo = PixelMemo::default();
            for y in 0..field.height {
                for x in 0..field.width {
                    let (x, y) = (x as f32, y as f32);
                    let value = field.value(x, y);
                    // never below its own value; the same value when read
                    match field.read(x, y, f64::from(value.unwrap_or(0.0)), &mut memo) {
                        Reading::Below => panic!("field {f} at ({x}, {y}): bound below {value:?}"),
                        Reading::Value(v) => assert_eq!(v, value),
                    }
                    below += usize::from(field.read(x, y, 0.05, &mut memo) == Reading::Below);
                    read += 1;
                }
            }
        }
        assert!(below > read / 2, "the bound rules out {below} of {read} pixels at 0.05");
    }

    #[test]
    fn the_map_is_clamped_at_one() {
        // 25 cells of confidence 1 point at cell (2, 2): 25/16 clamps to 1
        let mut cif = Array4::<f32>::zeros((1, 5, 5, 5));
        for j in 0..5 {
            for i in 0..5 {
                cif[[0, 1, j, i]] = 1.0;
                cif[[0, 2, j, i]] = 2.0;
                cif[[0, 3, j, i]] = 2.0;
                cif[[0, 4, j, i]] = 1.0;
            }
        }
        let view = FieldView::new(cif.view(), FieldLayout::cif(1), "cif").unwrap();
        let field = CifHrField::new(
            &view,
            0,
            &view.active_cells(0, 0.3, view.layout().regressions()).unwrap(),
            8,
            &CifHrConfig::default(),
        );
        assert_eq!(field.value(16.0, 16.0), Some(1.0));
        assert_eq!(dense_reference(&cif, 8)[[0, 16, 16]], 1.0);
        assert!(field.value(20.0, 16.0).unwrap() < 1.0, "at one sigma the sum stays below the clamp");
        assert_eq!(field.value(21.0, 16.0), None, "beyond one sigma nothing is added");
    }

    #[test]
    fn the_float_exponent_equals_the_double_one() {
        // random squared distances up to sigma2, as the map evaluates them
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for _ in 0..1_000_000 {
            let sigma = 1.0 + 40.0 * uniform();
            let sigma2 = sigma * sigma;
            let (dx, dy) = (sigma * uniform(), sigma * uniform());
            let d2 = dx * dx + dy * dy;
            let double = (-0.5 * f64::from(d2) / f64::from(sigma2)) as f32;
            assert_eq!(exponent(d2, sigma2).to_bits(), double.to_bits(), "d2 {d2} sigma2 {sigma2}");
        }
    }

    #[test]
    fn approx_exp_is_openpifpafs() {
        assert_eq!(approx_exp(0.0), 1.0);
        assert_eq!(approx_exp(-2.5), 0.0);
        assert!((approx_exp(-0.5) - 0.5f32.exp().recip()).abs() < 0.01);
    }
}
