//! The unstable sort of openpifpaf's C++ decoder: GCC's `std::sort` (libstdc++ introsort),
//! reproduced step for step so that elements that compare equal — seeds of the same score,
//! common wherever confidences saturate — end up in the reference's order. A stable sort
//! keeps them in input order instead, and the decoder then grows other poses first.
//!
//! Introsort: quicksort with a median-of-three pivot down to runs of 16, heapsort where the
//! recursion gets deeper than `2 log2 n`, then one insertion sort over everything.

/// Runs shorter than this are left to the final insertion sort (libstdc++ `_S_threshold`).
const THRESHOLD: usize = 16;

/// Sorts `v` so that `less(a, b)` holds for no `a` after `b`, permuting equal elements as
/// libstdc++'s `std::sort(begin, end, less)` does.
pub fn sort_by<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], mut less: F) {
    if v.len() < 2 {
        return;
    }
    let depth = 2 * v.len().ilog2() as usize;
    introsort_loop(v, depth, &mut less);
    final_insertion_sort(v, &mut less);
}

fn introsort_loop<T, F: FnMut(&T, &T) -> bool>(mut v: &mut [T], mut depth: usize, less: &mut F) {
    while v.len() > THRESHOLD {
        if depth == 0 {
            heap_sort(v, less);
            return;
        }
        depth -= 1;
        let cut = partition_pivot(v, less);
        let (left, right) = v.split_at_mut(cut);
        introsort_loop(right, depth, less);
        v = left;
    }
}

/// Moves the median of `v[1]`, `v[mid]`, `v[last]` to `v[0]` and partitions `v[1..]` around
/// it; returns where the upper part starts.
fn partition_pivot<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], less: &mut F) -> usize {
    let (a, b, c) = (1, v.len() / 2, v.len() - 1);
    let median = if less(&v[a], &v[b]) {
        if less(&v[b], &v[c]) {
            b
        } else if less(&v[a], &v[c]) {
            c
        } else {
            a
        }
    } else if less(&v[a], &v[c]) {
        a
    } else if less(&v[b], &v[c]) {
        c
    } else {
        b
    };
    v.swap(0, median);
    // Hoare partition of v[1..] around the pivot v[0], unguarded: the median bounds both scans.
    let (mut first, mut last) = (1, v.len());
    loop {
        while less(&v[first], &v[0]) {
            first += 1;
        }
        last -= 1;
        while less(&v[0], &v[last]) {
            last -= 1;
        }
        if first >= last {
            return first;
        }
        v.swap(first, last);
        first += 1;
    }
}

fn final_insertion_sort<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], less: &mut F) {
    if v.len() > THRESHOLD {
        insertion_sort(&mut v[..THRESHOLD], less);
        for i in THRESHOLD..v.len() {
            linear_insert(v, i, less);
        }
    } else {
        insertion_sort(v, less);
    }
}

fn insertion_sort<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], less: &mut F) {
    for i in 1..v.len() {
        if less(&v[i], &v[0]) {
            v[..=i].rotate_right(1);
        } else {
            linear_insert(v, i, less);
        }
    }
}

/// Moves `v[i]` left past every element it is less than (an earlier element is not greater,
/// so the scan stops in bounds).
fn linear_insert<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], i: usize, less: &mut F) {
    let mut j = i;
    while j > 0 && less(&v[j], &v[j - 1]) {
        v.swap(j, j - 1);
        j -= 1;
    }
}

/// libstdc++'s `partial_sort(first, last, last)`: `make_heap`, then `sort_heap`.
fn heap_sort<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], less: &mut F) {
    let len = v.len();
    for parent in (0..len / 2).rev() {
        adjust_heap(v, parent, len, less);
    }
    for end in (1..len).rev() {
        v.swap(0, end);
        adjust_heap(v, 0, end, less);
    }
}

/// Sifts the element at `hole` of the heap `v[..len]` down to a leaf along the larger children
/// (the right one on ties), then back up (libstdc++ `__adjust_heap` with `__push_heap`).
fn adjust_heap<T, F: FnMut(&T, &T) -> bool>(v: &mut [T], top: usize, len: usize, less: &mut F) {
    let mut hole = top;
    let mut child = top;
    while child < (len - 1) / 2 {
        child = 2 * (child + 1);
        if less(&v[child], &v[child - 1]) {
            child -= 1;
        }
        v.swap(hole, child);
        hole = child;
    }
    if len.is_multiple_of(2) && child == (len - 2) / 2 {
        child = 2 * (child + 1) - 1;
        v.swap(hole, child);
        hole = child;
    }
    while hole > top {
        let parent = (hole - 1) / 2;
        if !less(&v[parent], &v[hole]) {
            break;
        }
        v.swap(hole, parent);
        hole = parent;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic shuffle of `n` keys with many duplicates, tagged with their position.
    fn keys(n: usize, distinct: u64) -> Vec<(u64, usize)> {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        (0..n)
            .map(|i| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 33) % distinct, i)
            })
            .collect()
    }

    #[test]
    fn sorts_like_any_sort_by_key() {
        for n in [0, 1, 2, 3, 15, 16, 17, 100, 1000] {
            for distinct in [1, 3, 1000] {
                let mut v = keys(n, distinct);
                sort_by(&mut v, |a, b| a.0 < b.0);
                assert!(v.windows(2).all(|w| w[0].0 <= w[1].0), "n {n} distinct {distinct}");
                let mut positions: Vec<usize> = v.iter().map(|k| k.1).collect();
                positions.sort_unstable();
                assert_eq!(positions, (0..n).collect::<Vec<_>>());
            }
        }
    }

    #[test]
    fn heap_sort_sorts() {
        let mut v = keys(200, 7);
        heap_sort(&mut v, &mut |a: &(u64, usize), b: &(u64, usize)| a.0 < b.0);
        assert!(v.windows(2).all(|w| w[0].0 <= w[1].0));
    }

    #[test]
    fn equal_keys_are_not_kept_in_order() {
        // libstdc++ moves equal elements around in quicksort partitions: the reference order
        // is not the input order, which is why this module exists.
        let mut v = keys(40, 2);
        sort_by(&mut v, |a, b| a.0 < b.0);
        let stable = {
            let mut s = keys(40, 2);
            s.sort_by_key(|k| k.0);
            s
        };
        assert_ne!(v, stable);
    }
}
