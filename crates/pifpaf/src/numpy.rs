//! numpy's arithmetic where the reference's numbers depend on it: `sum`'s pairwise summation,
//! `around`'s rounding and `argsort`'s order of ties, so that scores compared with
//! thresholds, and metrics compared to the bit, come out as openpifpaf's, poseval's and the
//! COCO tools' do.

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

#[cfg(feature = "eval")]
/// numpy's `argsort` (its default `quicksort`) of float64 values in numpy's portable
/// implementation (`aquicksort`: introsort with a median-of-three pivot, insertion sort
/// below 16 elements, heap sort past `2 log2 n` levels; NaN last), which orders equal values
/// the same way on every machine.
///
/// numpy 1.25 and later use another sort on CPUs with AVX-512 (x86-simd-sort), which orders
/// ties differently; values without ties sort the same.
pub(crate) fn argsort(values: &[f64]) -> Vec<usize> {
    const SMALL: usize = 15;
    let less = |a: usize, b: usize| {
        let (a, b) = (values[a], values[b]);
        a < b || (b.is_nan() && !a.is_nan())
    };
    let mut order: Vec<usize> = (0..values.len()).collect();
    if order.len() < 2 {
        return order;
    }
    // inclusive bounds and the depth left, as numpy's explicit stack
    let mut stack: Vec<(usize, usize, i64)> = Vec::new();
    let (mut lo, mut hi) = (0, order.len() - 1);
    let mut depth = 2 * i64::from(order.len().ilog2());
    loop {
        if depth < 0 {
            heap_sort(&mut order[lo..=hi], &less);
        } else {
            while hi - lo > SMALL {
                let mid = lo + ((hi - lo) >> 1);
                if less(order[mid], order[lo]) {
                    order.swap(mid, lo);
                }
                if less(order[hi], order[mid]) {
                    order.swap(hi, mid);
                }
                if less(order[mid], order[lo]) {
                    order.swap(mid, lo);
                }
                let pivot = order[mid];
                let (mut i, mut j) = (lo, hi - 1);
                order.swap(mid, j);
                loop {
                    i += 1;
                    while less(order[i], pivot) {
                        i += 1;
                    }
                    j -= 1;
                    while less(pivot, order[j]) {
                        j -= 1;
                    }
                    if i >= j {
                        break;
                    }
                    order.swap(i, j);
                }
                order.swap(i, hi - 1);
                depth -= 1;
                // the larger part waits on the stack
                if i - lo < hi - i {
                    stack.push((i + 1, hi, depth));
                    hi = i - 1;
                } else {
                    stack.push((lo, i - 1, depth));
                    lo = i + 1;
                }
            }
            for i in lo + 1..=hi {
                let moving = order[i];
                let mut j = i;
                while j > lo && less(moving, order[j - 1]) {
                    order[j] = order[j - 1];
                    j -= 1;
                }
                order[j] = moving;
            }
        }
        let Some((l, h, d)) = stack.pop() else { break };
        (lo, hi, depth) = (l, h, d);
    }
    order
}

#[cfg(feature = "eval")]
/// numpy's `aheapsort` of the indices `order` by `less`.
fn heap_sort(order: &mut [usize], less: &impl Fn(usize, usize) -> bool) {
    // 1-based heap positions, as numpy's
    fn sift(order: &mut [usize], mut i: usize, n: usize, moving: usize, less: &impl Fn(usize, usize) -> bool) {
        let mut j = 2 * i;
        while j <= n {
            if j < n && less(order[j - 1], order[j]) {
                j += 1;
            }
            if !less(moving, order[j - 1]) {
                break;
            }
            order[i - 1] = order[j - 1];
            i = j;
            j += j;
        }
        order[i - 1] = moving;
    }
    let mut n = order.len();
    for l in (1..=n / 2).rev() {
        sift(order, l, n, order[l - 1], less);
    }
    while n > 1 {
        let moving = order[n - 1];
        order[n - 1] = order[0];
        n -= 1;
        sift(order, 1, n, moving, less);
    }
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

    /// numpy 1.26's `v.argsort()` with `NPY_DISABLE_CPU_FEATURES` naming the AVX-512 features.
    #[cfg(feature = "eval")]
    #[test]
    fn argsorts_ties_like_numpy() {
        let numpy: [(usize, &[usize]); 3] = [
            (17, &[0, 13, 7, 1, 14, 8, 15, 2, 9, 3, 16, 10, 4, 11, 5, 12, 6]),
            (
                40,
                &[
                    39, 26, 13, 20, 7, 1, 27, 14, 21, 34, 8, 28, 2, 15, 35, 9, 16, 29, 3, 23, 10, 36, 17, 30, 4, 24,
                    37, 18, 31, 5, 38, 25, 12, 19, 32, 6, 22, 11, 33, 0,
                ],
            ),
            (
                100,
                &[
                    0, 26, 39, 91, 52, 78, 13, 65, 46, 20, 98, 59, 33, 72, 7, 85, 27, 53, 79, 40, 92, 1, 66, 14, 60,
                    73, 47, 86, 34, 99, 21, 8, 15, 54, 80, 41, 2, 67, 28, 93, 61, 35, 87, 9, 22, 48, 74, 68, 16, 55,
                    94, 3, 81, 29, 42, 75, 10, 23, 62, 88, 36, 49, 82, 4, 69, 95, 30, 43, 56, 17, 63, 24, 11, 89, 50,
                    76, 37, 5, 83, 18, 57, 31, 70, 96, 44, 38, 90, 25, 12, 51, 77, 64, 45, 19, 6, 32, 71, 58, 97, 84,
                ],
            ),
        ];
        for (n, want) in numpy {
            // thirteen values, many ties; NaN at every 11th for n = 40
            let mut values: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 / 4.0).collect();
            if n == 40 {
                values.iter_mut().step_by(11).for_each(|v| *v = f64::NAN);
            }
            assert_eq!(argsort(&values), want, "{n}");
        }
        assert_eq!(argsort(&[]), Vec::<usize>::new());
    }

    #[cfg(feature = "eval")]
    #[test]
    fn heap_sort_sorts() {
        let values = [3.0, 1.0, 2.0, 3.0, 0.5, 2.0, 9.0];
        let mut order: Vec<usize> = (0..values.len()).collect();
        heap_sort(&mut order, &|a: usize, b: usize| values[a] < values[b]);
        let sorted: Vec<f64> = order.iter().map(|&i| values[i]).collect();
        assert_eq!(sorted, [0.5, 1.0, 2.0, 2.0, 3.0, 3.0, 9.0]);
    }

    #[test]
    fn rounds_half_to_even() {
        assert_eq!(around(0.34435, 4), 0.3444);
        assert_eq!(around(0.000_25, 4), 0.0002);
        assert_eq!(around(2.5, 0), 2.0);
    }
}
