//! The occupancy map (openpifpaf `utils::Occupancy`): which positions a decoded keypoint already
//! covers, on a grid reduced by 2, each keypoint blocking a square of half-side
//! `max(min_scale, s) / reduction` cells.
//!
//! openpifpaf fills a dense grid; this keeps the blocked rectangles per keypoint type and
//! answers a query by scanning them, with the same cell arithmetic and clamping.

/// A blocked rectangle `[x0, x1) x [y0, y1)` in reduced cells.
#[derive(Debug, Clone, Copy)]
struct Rect {
    x0: i64,
    x1: i64,
    y0: i64,
    y1: i64,
}

/// Occupancy of one image.
#[derive(Debug, Clone)]
pub struct Occupancy {
    rects: Vec<Vec<Rect>>,
    width: i64,
    height: i64,
    reduction: f64,
    min_scale_reduced: f64,
}

impl Occupancy {
    /// An empty occupancy for a CIF map of `(n_fields, height, width)` pixels; the decoder uses
    /// `reduction` 2 and `min_scale` 4.
    pub fn new((n_fields, height, width): (usize, usize, usize), reduction: f64, min_scale: f64) -> Self {
        Self {
            rects: vec![Vec::new(); n_fields],
            width: (width as f64 / reduction) as i64 + 1,
            height: (height as f64 / reduction) as i64 + 1,
            reduction,
            min_scale_reduced: min_scale / reduction,
        }
    }

    /// Number of keypoint types covered.
    pub fn n_fields(&self) -> usize {
        self.rects.len()
    }

    /// Blocks the square around `(x, y)` of half-side `sigma` (input pixels) for type `f`.
    pub fn set(&mut self, f: usize, x: f64, y: f64, sigma: f64) {
        let (x, y) = (x / self.reduction, y / self.reduction);
        let sigma = self.min_scale_reduced.max(sigma / self.reduction);
        let x0 = ((x - sigma) as i64).clamp(0, self.width - 1);
        let y0 = ((y - sigma) as i64).clamp(0, self.height - 1);
        // exclusive bounds without rounding up: queries round down too
        let x1 = ((x + sigma) as i64).clamp(x0 + 1, self.width);
        let y1 = ((y + sigma) as i64).clamp(y0 + 1, self.height);
        if let Some(rects) = self.rects.get_mut(f) {
            rects.push(Rect { x0, x1, y0, y1 });
        }
    }

    /// Whether `(x, y)` is blocked for type `f`; types beyond the map count as blocked.
    pub fn get(&self, f: usize, x: f64, y: f64) -> bool {
        let Some(rects) = self.rects.get(f) else { return true };
        let xi = ((x / self.reduction) as i64).clamp(0, self.width - 1);
        let yi = ((y / self.reduction) as i64).clamp(0, self.height - 1);
        rects.iter().any(|r| r.x0 <= xi && xi < r.x1 && r.y0 <= yi && yi < r.y1)
    }

    /// Unblocks everything.
    pub fn clear(&mut self) {
        self.rects.iter_mut().for_each(Vec::clear);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_a_square_of_at_least_min_scale() {
        let mut occupancy = Occupancy::new((2, 101, 101), 2.0, 4.0);
        occupancy.set(0, 50.0, 50.0, 1.0);
        assert!(occupancy.get(0, 50.0, 50.0));
        assert!(occupancy.get(0, 47.0, 47.0));
        assert!(!occupancy.get(0, 54.0, 50.0), "x1 is exclusive: cell 27");
        assert!(!occupancy.get(1, 50.0, 50.0));
        assert!(occupancy.get(2, 0.0, 0.0), "unknown types are blocked");
        occupancy.set(1, -30.0, 500.0, 2.0);
        assert!(occupancy.get(1, 0.0, 100.0), "clamped into the map");
        occupancy.clear();
        assert!(!occupancy.get(0, 50.0, 50.0));
    }
}
