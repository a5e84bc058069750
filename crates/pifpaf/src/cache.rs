//! Fetching values into the cache ahead of their use.

/// Fetches the cache lines that hold `values` into the L1 cache, where the CPU has the
/// instruction (x86-64); the loads that follow need not wait on the memory.
#[inline]
pub fn fetch(values: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        const LINE: usize = 64;
        let range = values.as_ptr_range();
        let (start, end) = (range.start as usize, range.end as usize);
        let line_start = start & !(LINE - 1);
        let first_line = range.start.cast::<i8>().wrapping_sub(start - line_start);
        for offset in (0..end - line_start).step_by(LINE) {
            // SAFETY: every x86-64 CPU has SSE, and a prefetch reads nothing
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(first_line.wrapping_add(offset))
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = values;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Any slice may be fetched: empty ones, ones not aligned to a line, the last values of an
    /// allocation (the lines are those of the values, no further).
    #[test]
    fn any_slice_is_fetched() {
        let values: Vec<f32> = (0..100).map(|i| i as f32).collect();
        for start in [0, 1, 15, 16, 99, 100] {
            for end in [start, (start + 1).min(100), 100] {
                fetch(&values[start..end]);
            }
        }
        fetch(&[]);
        assert_eq!(values[99], 99.0);
    }
}
