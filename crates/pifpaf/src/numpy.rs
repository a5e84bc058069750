//! numpy's arithmetic where the reference's numbers depend on it: `sum`'s pairwise summation
//! and `around`'s rounding, so that scores compared with thresholds, and metrics compared to
//! the bit, come out as openpifpaf's, poseval's and the COCO tools' do.

use std::ops::Add;

/// numpy's `sum` of a one-dimensional array: below 8 values in order; up to 128 in eight
/// interleaved partial sums combined pairwise, the rest added in order; above, the two halves
/// (at a multiple of 8) summed so and added (numpy's `pairwise_sum`).
pub(crate) fn sum<T: Copy + Default + Add<Output = T>>(values: &[T]) -> T {
    const BLOCK: usize = 128;
    let n = values.len();
    if n < 8 {
        return values.iter().fold(T::default(), |acc, &v| acc + v);
    }
    if n > BLOCK {
        let half = n / 2 - (n / 2) % 8;
        return sum(&values[..half]) + sum(&values[half..]);
    }
    let mut p = [T::default(); 8];
    p.copy_from_slice(&values[..8]);
    let whole = n - n % 8;
    for chunk in values[8..whole].chunks_exact(8) {
        for (lane, &v) in p.iter_mut().zip(chunk) {
            *lane = *lane + v;
        }
    }
    let total = ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7]));
    values[whole..].iter().fold(total, |acc, &v| acc + v)
}

/// Rounds half to even at `digits` decimals, as numpy's `around` (and `round` of a numpy
/// float) does.
pub(crate) fn around(value: f64, digits: i32) -> f64 {
    let factor = 10f64.powi(digits);
    (value * factor).round_ties_even() / factor
}

#[cfg(test)]
mod tests {
    use super::*;

    /// numpy's `v[:n].sum()`, bit for bit.
    #[test]
    fn sums_like_numpy() {
        let values: Vec<f64> = (0..300).map(|i| 0.1 * f64::from(i) + 1e-3 / f64::from(i + 1)).collect();
        let numpy: [(usize, u64); 6] = [
            (9, 0x400cd297fe7ddb95),
            (16, 0x402801bb1e70ecd4),
            (127, 0x408900d7e93ce1f6),
            (128, 0x4089667186ef0f04),
            (129, 0x4089ccd7f165e7fa),
            (300, 0x40b185019bbd9be6),
        ];
        for (n, bits) in numpy {
            assert_eq!(sum(&values[..n]), f64::from_bits(bits), "{n}");
        }
        assert_eq!(sum::<f64>(&[]), 0.0);
    }

    #[test]
    fn rounds_half_to_even() {
        assert_eq!(around(0.34435, 4), 0.3444);
        assert_eq!(around(0.000_25, 4), 0.0002);
        assert_eq!(around(2.5, 0), 2.0);
    }
}
