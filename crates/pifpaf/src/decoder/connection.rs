//! Connecting a keypoint to its neighbour through the best CAF associations (openpifpaf
//! `grow_connection_blend`; the blend follows BlazeFace's weighted post-processing).

use super::caf_scored::Association;

/// How the associations near a source keypoint become the target keypoint (`blend` or `max`,
/// as openpifpaf's `--connection-method`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConnectionMethod {
    /// The best association, blended with the second best when that one is close and strong
    /// (the reference default).
    #[default]
    Blend,
    /// The best association alone. openpifpaf 0.13.11 accepts `--connection-method max` but its
    /// C++ decoder always blends; here it takes effect.
    Max,
}

/// A candidate target keypoint: score, position and scale in input pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Joint {
    /// Score; 0 means no connection.
    pub v: f64,
    /// Horizontal position.
    pub x: f64,
    /// Vertical position.
    pub y: f64,
    /// Scale.
    pub s: f64,
}

/// The target of the associations `caf` whose source lies near `(x, y)`, weighted by a Gaussian
/// of the source distance with sigma `xy_scale / 2` (at least 0.25) and searched within
/// `filter_sigmas * xy_scale / 2` pixels.
pub fn grow(caf: &[Association], x: f64, y: f64, xy_scale: f64, filter_sigmas: f64, method: ConnectionMethod) -> Joint {
    // The mix of single and double precision is openpifpaf's.
    let xy_scale = xy_scale.max(0.5);
    let sigma_filter = f64::from((filter_sigmas * xy_scale / 2.0) as f32);
    let sigma2 = f64::from((0.25 * xy_scale * xy_scale) as f32);
    let (mut best, mut second) = ((0.0f32, 0usize), (0.0f32, 0usize));
    for (i, a) in caf.iter().enumerate() {
        let (x1, y1) = (f64::from(a.x1), f64::from(a.y1));
        if x1 < x - sigma_filter || x1 > x + sigma_filter || y1 < y - sigma_filter || y1 > y + sigma_filter {
            continue;
        }
        let d2 = ((x1 - x).powi(2) + (y1 - y).powi(2)) as f32;
        let score = ((-0.5 * f64::from(d2) / sigma2).exp() * f64::from(a.c)) as f32;
        // on equal scores the later one wins and the earlier one stays second
        if score >= best.0 {
            second = best;
            best = (score, i);
        } else if score > second.0 {
            second = (score, i);
        }
    }
    if best.0 == 0.0 {
        return Joint::default();
    }
    let (score_1, first) = (best.0, &caf[best.1]);
    let s_1 = first.s2.max(0.0);
    let joint = |v: f64, x: f32, y: f32, s: f32| Joint { v, x: f64::from(x), y: f64::from(y), s: f64::from(s) };
    if method == ConnectionMethod::Max {
        return joint(f64::from(score_1), first.x2, first.y2, s_1);
    }
    let halved = joint(0.5 * f64::from(score_1), first.x2, first.y2, s_1);
    let (score_2, other) = (second.0, &caf[second.1]);
    if score_2 < 0.01 || score_2 < 0.5 * score_1 {
        return halved;
    }
    let s_2 = other.s2.max(0.0);
    let d2 = (f64::from(first.x2 - other.x2).powi(2) + f64::from(first.y2 - other.y2).powi(2)) as f32;
    if f64::from(d2) > f64::from(s_1).powi(2) / 4.0 {
        return halved;
    }
    let total = score_1 + score_2;
    joint(
        0.5 * f64::from(score_1 + score_2),
        (score_1 * first.x2 + score_2 * other.x2) / total,
        (score_1 * first.y2 + score_2 * other.y2) / total,
        (score_1 * s_1 + score_2 * s_2) / total,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn association(c: f32, x1: f32, x2: f32) -> Association {
        Association { c, raw: c, x1, y1: 0.0, x2, y2: 10.0, s1: 4.0, s2: 4.0 }
    }

    #[test]
    fn blends_two_close_candidates() {
        let caf = [association(0.8, 0.0, 20.0), association(0.8, 0.0, 21.0)];
        let j = grow(&caf, 0.0, 0.0, 4.0, 1.0, ConnectionMethod::Blend);
        assert!((j.v - 0.8).abs() < 1e-6 && (j.x - 20.5).abs() < 1e-5, "{j:?}");
        let j = grow(&caf, 0.0, 0.0, 4.0, 1.0, ConnectionMethod::Max);
        assert_eq!((j.x, j.v as f32), (21.0, 0.8), "the later of equal scores wins");
    }

    #[test]
    fn lone_or_distant_candidates_are_halved() {
        let caf = [association(0.8, 0.0, 20.0), association(0.8, 0.0, 30.0)];
        let j = grow(&caf, 0.0, 0.0, 4.0, 1.0, ConnectionMethod::Blend);
        assert!((j.v - 0.4).abs() < 1e-6 && j.x == 30.0, "{j:?}");
        assert_eq!(grow(&caf, 100.0, 0.0, 4.0, 1.0, ConnectionMethod::Blend), Joint::default());
    }
}
