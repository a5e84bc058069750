//! The matrix product of the 1x1 and banded convolutions on AVX2 + FMA: the weights packed
//! once, when the network is loaded, the bias, residual and ReLU applied as each tile of the
//! result is stored.
//!
//! A product `weights (m x k) times rhs (k x n)` goes in blocks of up to [`NC`] columns over
//! rayon's threads, each block's rows of weights in groups where the blocks are too few for
//! the threads ([`Tasks`]). Each block packs its columns of up to [`KC`] rows of `rhs` at a
//! time into panels of [`NR`] columns (a panel's rows are consecutive, in cache for the rows
//! of weights), then, for each block of rows of weights small enough to stay in the L2 cache
//! ([`MC_VALUES`]), runs the [`MR`] x [`NR`] register tile over every panel of weights and of
//! columns: twelve 8-wide accumulators, two loads and six broadcasts for each of the `k`
//! steps, the tile's rows of the result fetched into the cache meanwhile ([`prefetch`], as
//! BLIS's kernels fetch theirs), as are the rows of `rhs` ahead of the packing ([`fetch`])
//! (BLIS's loop nest: Van Zee and van de Geijn, "BLIS: A Framework for Rapidly Instantiating
//! BLAS Functionality", ACM TOMS 41(3), 2015). Machines without AVX2 and FMA, and those with
//! AVX-512 where it is faster there, use the `gemm` crate ([`super::MatrixKernel`]).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

#[cfg(target_arch = "x86_64")]
use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
use pifpaf::cache::fetch;

/// Rows of weights in a register tile.
const MR: usize = 6;
/// Columns in a register tile: two 8-wide vectors.
const NR: usize = 16;
/// The most rows of `rhs` packed at a time (a `KC x NR` panel, 16 KiB, stays in the L1
/// cache); `k` is cut into blocks of equal size up to this.
const KC: usize = 256;
/// The most columns per task (their packed rows, 256 KiB, stay in the L2 cache): long runs of
/// each row of `rhs` are read at once, fewer where that leaves the threads too few tasks.
const NC: usize = 16 * NR;
/// The most weights a block of rows holds for one block of `k` (128 KiB): they stay in the L2
/// cache beside a task's packed rows of `rhs` while each panel of those passes them, where all
/// the weights of a wide layer (1392 rows of 232 columns in ShuffleNetV2K16's last 1x1
/// convolution, 1.3 MiB) would come from the L3 cache for every panel (BLIS's `MC`).
const MC_VALUES: usize = 32 * 1024;

/// Weights packed for the register tile: for each panel of [`MR`] rows (the last one padded
/// with zero rows), the `k` columns in order, each as its `MR` values.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PackedWeights {
    m: usize,
    k: usize,
    data: Vec<f32>,
}

impl PackedWeights {
    /// Packs `weight` (`m x k`, row-major).
    pub(super) fn new(weight: &[f32], m: usize, k: usize) -> Self {
        assert_eq!(weight.len(), m * k, "{m} x {k} weights");
        let panels = m.div_ceil(MR);
        let mut data = vec![0.0; panels * k * MR];
        for (panel, packed) in data.chunks_exact_mut((k * MR).max(1)).enumerate().take(panels) {
            for (p, column) in packed.chunks_exact_mut(MR).enumerate() {
                for (r, value) in column.iter_mut().enumerate() {
                    let row = panel * MR + r;
                    if row < m {
                        *value = weight[row * k + p];
                    }
                }
            }
        }
        Self { m, k, data }
    }

    /// `(m, k)`.
    pub(super) fn shape(&self) -> (usize, usize) {
        (self.m, self.k)
    }

    /// The `kc` columns from `p0` of row panel `panel`.
    fn panel(&self, panel: usize, p0: usize, kc: usize) -> &[f32] {
        &self.data[(panel * self.k + p0) * MR..][..kc * MR]
    }
}

/// Whether this CPU runs [`product`].
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// What is done with a finished tile of the product.
#[derive(Debug, Clone, Copy)]
pub(super) struct Epilogue<'a> {
    /// Added to each row.
    pub bias: &'a [f32],
    /// Whether the product is added to what the destination holds.
    pub residual: bool,
    /// Whether ReLU follows.
    pub relu: bool,
}

/// Where the rows of a matrix lie in a buffer: row `i` at `i * stride`, or, with a `table`, at
/// `table[i] * stride` (the planes of a channel order).
#[derive(Debug, Clone, Copy)]
pub(super) struct Rows<'a> {
    pub stride: usize,
    pub table: Option<&'a [usize]>,
}

impl Rows<'_> {
    /// Rows `stride` apart.
    pub(super) fn strided(stride: usize) -> Self {
        Self { stride, table: None }
    }

    /// Where row `i` starts.
    #[inline]
    pub(super) fn start(&self, i: usize) -> usize {
        self.table.map_or(i, |table| table[i]) * self.stride
    }

    /// The end of the furthest of `count` rows of `len` values, checking that a table names no
    /// row twice: the tasks of a product write disjoint rows of `dst`, and a table of rows of
    /// `rhs` is a channel order, which names each plane once.
    fn extent(&self, count: usize, len: usize) -> usize {
        if count == 0 {
            return 0;
        }
        match self.table {
            None => (count - 1) * self.stride + len,
            Some(table) => {
                let table = &table[..count];
                let mut seen = vec![false; table.iter().max().map_or(0, |&r| r + 1)];
                for &row in table {
                    assert!(!std::mem::replace(&mut seen[row], true), "row {row} twice in a row table");
                }
                seen.len().saturating_sub(1) * self.stride + len
            }
        }
    }
}

/// `dst[i][j] (+)= sum_p weights[i][p] * rhs[p][j] + bias[i]`, then ReLU, for the `m` rows of
/// `dst` (`row_stride` apart, `n` values each) and `rhs`'s `k` rows of `n` values.
///
/// # Panics
/// Where [`available`] is false, or the sizes do not fit.
pub(super) fn product(
    weights: &PackedWeights,
    rhs: &[f32],
    n: usize,
    dst: &mut [f32],
    row_stride: usize,
    epilogue: Epilogue,
) {
    product_rows(weights, (rhs, Rows::strided(n)), n, (dst, Rows::strided(row_stride)), epilogue);
}

/// [`product`] with the rows of `rhs` and of `dst` where [`Rows`] put them.
pub(super) fn product_rows(
    weights: &PackedWeights,
    rhs: (&[f32], Rows),
    n: usize,
    dst: (&mut [f32], Rows),
    epilogue: Epilogue,
) {
    let tasks = Tasks::new(weights.m, n, rayon::current_num_threads());
    product_in::<true>(tasks, weights, rhs, n, dst, epilogue);
}

/// [`product`] cut into `tasks`, run over rayon's threads; the rows of `rhs` and of `dst`
/// fetched ahead ([`fetch`], [`prefetch`]) if `PREFETCH` (always but in a benchmark of them).
fn product_in<const PREFETCH: bool>(
    tasks: Tasks,
    weights: &PackedWeights,
    (rhs, rhs_rows): (&[f32], Rows),
    n: usize,
    (dst, dst_rows): (&mut [f32], Rows),
    epilogue: Epilogue,
) {
    let (m, k) = (weights.m, weights.k);
    assert!(available(), "the AVX2 + FMA matrix product on a CPU without them");
    assert_eq!(epilogue.bias.len(), m);
    if m == 0 || n == 0 {
        return;
    }
    assert!(rhs_rows.stride >= n && rhs.len() >= rhs_rows.extent(k, n));
    assert!(dst_rows.stride >= n && dst.len() >= dst_rows.extent(m, n));
    #[cfg(target_arch = "x86_64")]
    {
        let dst = Destination { ptr: dst.as_mut_ptr(), rows: dst_rows };
        let kc = k.div_ceil(k.div_ceil(KC).max(1));
        (0..tasks.count()).into_par_iter().for_each(|task| {
            let (columns, rows) = tasks.task(task, n);
            PACKED.with_borrow_mut(|packed| {
                if packed.len() < kc * tasks.columns {
                    packed.resize(kc * tasks.columns, 0.0);
                }
                // SAFETY: AVX2 and FMA are available (asserted above); the task writes only its
                // own columns of its own rows of `dst`, which holds them (checked above).
                unsafe { column_block::<PREFETCH>(weights, (rhs, rhs_rows), columns, rows, kc, packed, dst, epilogue) }
            });
        });
    }
}

/// The fewest row panels of weights in one task: its packed columns serve 24 rows at least.
const GROUP_PANELS: usize = 4;

/// How a product is cut into tasks: blocks of columns of `rhs`, and where they are too few for
/// the threads, each block's row panels of weights in groups of nearly equal size (a small
/// plane: ShuffleNetV2K16's last stage has 336 columns at 481x641 and 25 at 129x129, but 696
/// rows).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tasks {
    /// Columns in a block (the last block may have fewer).
    columns: usize,
    blocks: usize,
    /// Row panels of weights.
    panels: usize,
    /// Groups of row panels in a block.
    groups: usize,
}

impl Tasks {
    /// Four tasks a thread at least, where blocks of four column panels or more give them;
    /// else as many groups of rows as make four a thread, their number a multiple of the
    /// threads, as far as [`GROUP_PANELS`] allows.
    fn new(m: usize, n: usize, threads: usize) -> Self {
        let wanted = 4 * threads;
        let columns = n.div_ceil(wanted).next_multiple_of(NR).clamp(4 * NR, NC);
        let blocks = n.div_ceil(columns);
        let panels = m.div_ceil(MR);
        let most = (panels / GROUP_PANELS).max(1);
        let mut groups = wanted.div_ceil(blocks.max(1)).min(most);
        while groups > 1 && groups < most && !(groups * blocks).is_multiple_of(threads) {
            groups += 1;
        }
        Self { columns, blocks, panels, groups }
    }

    fn count(&self) -> usize {
        self.blocks * self.groups
    }

    /// The columns `(first, count)` of `rhs`'s `n` and the row panels of task `task`.
    fn task(&self, task: usize, n: usize) -> ((usize, usize), std::ops::Range<usize>) {
        let (block, group) = (task / self.groups, task % self.groups);
        let first = block * self.columns;
        let (base, extra) = (self.panels / self.groups, self.panels % self.groups);
        let start = group * base + group.min(extra);
        ((first, self.columns.min(n - first)), start..start + base + usize::from(group < extra))
    }
}

#[cfg(target_arch = "x86_64")]
thread_local! {
    /// Each thread's packed rows of `rhs` ([`KC`] x [`NC`] values at most), kept from task to
    /// task and product to product.
    static PACKED: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The rows of the destination, shared by the tasks, each writing its own columns of its own
/// rows.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Destination<'a> {
    ptr: *mut f32,
    rows: Rows<'a>,
}

// SAFETY: the tasks of one product write disjoint tiles of the destination.
#[cfg(target_arch = "x86_64")]
unsafe impl Send for Destination<'_> {}
#[cfg(target_arch = "x86_64")]
unsafe impl Sync for Destination<'_> {}

/// One block of `nc` columns from `j0` in the rows of the weights' row panels `rows`: `rhs`
/// packed `block_k` rows at a time into `packed` (`block_k x nc` values at least; what it holds
/// is overwritten), every tile of it.
///
/// # Safety
/// AVX2 and FMA must be available; `dst` must hold `weights.m` rows of `j0 + nc` values.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
unsafe fn column_block<const PREFETCH: bool>(
    weights: &PackedWeights,
    (rhs, rhs_rows): (&[f32], Rows),
    (j0, nc): (usize, usize),
    rows: std::ops::Range<usize>,
    block_k: usize,
    packed: &mut [f32],
    dst: Destination,
    epilogue: Epilogue,
) {
    let (m, k) = (weights.m, weights.k);
    let panels = nc.div_ceil(NR);
    let mut p0 = 0;
    // k = 0: one pass over no rows, for the epilogue
    loop {
        let kc = block_k.min(k - p0);
        // pack: panel q holds columns j0 + q * NR.. of rows p0..p0 + kc, zeros past the end;
        // row by row, each row's columns read as one run while a row [`PACK_AHEAD`] rows on
        // is fetched (rows lie a plane apart, where the hardware's prefetchers do not follow)
        let full = nc / NR;
        for p in 0..kc {
            if PREFETCH && p + PACK_AHEAD < kc {
                fetch(&rhs[rhs_rows.start(p0 + p + PACK_AHEAD) + j0..][..nc]);
            }
            let source = &rhs[rhs_rows.start(p0 + p) + j0..][..nc];
            for (q, values) in source.chunks_exact(NR).enumerate() {
                // (copies of a known length: two vector moves, not a call to memcpy)
                let row: &mut [f32; NR] = (&mut packed[(q * block_k + p) * NR..][..NR]).try_into().expect("NR");
                *row = values.try_into().expect("NR");
            }
            let rest = &source[full * NR..];
            if !rest.is_empty() {
                let row = &mut packed[(full * block_k + p) * NR..][..NR];
                row[..rest.len()].copy_from_slice(rest);
                row[rest.len()..].fill(0.0);
            }
        }
        let (first, last) = (p0 == 0, p0 + kc == k);
        // the weights of `mc` row panels at a time, which stay in the L2 cache while every
        // panel of columns passes them
        let mc = (MC_VALUES / (kc * MR).max(1)).clamp(1, rows.len().max(1));
        for r0 in rows.clone().step_by(mc) {
            for q in 0..panels {
                let (c0, width) = (j0 + q * NR, NR.min(nc - q * NR));
                let panel = &packed[q * block_k * NR..][..kc * NR];
                for r in r0..(r0 + mc).min(rows.end) {
                    let (i0, height) = (r * MR, MR.min(m - r * MR));
                    if PREFETCH {
                        // SAFETY: as below
                        unsafe { prefetch(dst, i0, c0, height, width) };
                    }
                    let tile = tile(weights.panel(r, p0, kc), panel);
                    // SAFETY: rows i0..i0 + height and columns c0..c0 + width are in `dst`
                    unsafe { store(&tile, dst, i0, c0, height, width, first, last, epilogue) };
                }
            }
        }
        p0 += kc;
        if p0 >= k {
            break;
        }
    }
}

/// The register tile: the sum over the `kc` steps of `a`'s [`MR`] values (broadcast) times
/// `b`'s [`NR`] values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn tile(a: &[f32], b: &[f32]) -> [[__m256; 2]; MR] {
    let mut c = [[_mm256_setzero_ps(); 2]; MR];
    for (a, b) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
        let b: &[f32; NR] = b.try_into().expect("chunks of NR");
        // SAFETY: `b` holds 16 values
        let (b0, b1) = unsafe { (_mm256_loadu_ps(b.as_ptr()), _mm256_loadu_ps(b.as_ptr().add(8))) };
        for (row, &a) in c.iter_mut().zip(a) {
            let a = _mm256_set1_ps(a);
            row[0] = _mm256_fmadd_ps(a, b0, row[0]);
            row[1] = _mm256_fmadd_ps(a, b1, row[1]);
        }
    }
    c
}

/// Rows of `rhs` between the one being packed and the one fetched meanwhile.
const PACK_AHEAD: usize = 4;

/// Fetches the `height` rows of `width` values at row `i0`, column `c0` of `dst` into the L1
/// cache while the tile for them is summed: rows of the destination lie a plane apart, where
/// the hardware's prefetchers do not follow, and [`store`] would wait for each of them (the
/// lines are needed even where it only writes).
///
/// # Safety
/// `dst` must hold rows `i0..i0 + height` of `c0 + width` values, `width` > 0.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn prefetch(dst: Destination, i0: usize, c0: usize, height: usize, width: usize) {
    for i in i0..i0 + height {
        // SAFETY: the row's first and last values are in `dst` (the caller's promise)
        let (first, last) = unsafe {
            let first = dst.ptr.add(dst.rows.start(i) + c0);
            (first.cast::<i8>(), first.add(width - 1).cast::<i8>())
        };
        _mm_prefetch::<_MM_HINT_T0>(first);
        _mm_prefetch::<_MM_HINT_T0>(last);
    }
}

/// Stores `height x width` values of a tile at row `i0`, column `c0` of `dst`: added to what
/// it holds unless this is the `first` block of rows of `rhs` and no residual is asked for;
/// with the bias and ReLU after the `last` block.
///
/// # Safety
/// `dst` must hold rows `i0..i0 + height` of `c0 + width` values.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
unsafe fn store(
    tile: &[[__m256; 2]; MR],
    dst: Destination,
    i0: usize,
    c0: usize,
    height: usize,
    width: usize,
    first: bool,
    last: bool,
    epilogue: Epilogue,
) {
    let accumulate = !first || epilogue.residual;
    if width == NR {
        let zero = _mm256_setzero_ps();
        for (r, &[mut v0, mut v1]) in tile.iter().enumerate().take(height) {
            let i = i0 + r;
            // SAFETY: row i's columns c0..c0 + 16 are in `dst` (the caller's promise)
            let out = unsafe { dst.ptr.add(dst.rows.start(i) + c0) };
            if accumulate {
                // SAFETY: as above
                unsafe {
                    v0 = _mm256_add_ps(v0, _mm256_loadu_ps(out));
                    v1 = _mm256_add_ps(v1, _mm256_loadu_ps(out.add(8)));
                }
            }
            if last {
                let bias = _mm256_set1_ps(epilogue.bias[i]);
                (v0, v1) = (_mm256_add_ps(v0, bias), _mm256_add_ps(v1, bias));
                if epilogue.relu {
                    // (0 for NaN, as f32::max)
                    (v0, v1) = (_mm256_max_ps(v0, zero), _mm256_max_ps(v1, zero));
                }
            }
            // SAFETY: as above
            unsafe {
                _mm256_storeu_ps(out, v0);
                _mm256_storeu_ps(out.add(8), v1);
            }
        }
        return;
    }
    for (r, row) in tile.iter().enumerate().take(height) {
        let i = i0 + r;
        // SAFETY: row i's columns c0..c0 + width are in `dst` (the caller's promise)
        let out = unsafe { std::slice::from_raw_parts_mut(dst.ptr.add(dst.rows.start(i) + c0), width) };
        let mut values = [0.0f32; NR];
        // SAFETY: `values` holds 16 values
        unsafe {
            _mm256_storeu_ps(values.as_mut_ptr(), row[0]);
            _mm256_storeu_ps(values.as_mut_ptr().add(8), row[1]);
        }
        let values = &mut values[..width];
        if accumulate {
            values.iter_mut().zip(out.iter()).for_each(|(v, o)| *v += o);
        }
        if last {
            let bias = epilogue.bias[i];
            values.iter_mut().for_each(|v| *v += bias);
            if epilogue.relu {
                values.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        out.copy_from_slice(values);
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Every task's tiles lie in the product, and every tile of it is in one task; tasks are
    /// cut into groups of rows only where the columns give too few.
    #[test]
    fn tasks_cover_the_product_once() {
        for (m, n, threads) in [(696, 25, 2), (696, 336, 2), (1392, 2795, 2), (97, 200, 2), (7, 5, 16), (131, 21, 3)] {
            let tasks = Tasks::new(m, n, threads);
            let mut covered = vec![0u8; m.div_ceil(MR) * n];
            for task in 0..tasks.count() {
                let ((first, columns), rows) = tasks.task(task, n);
                assert!(rows.start < rows.end && first + columns <= n && columns > 0);
                for r in rows {
                    covered[r * n + first..][..columns].iter_mut().for_each(|c| *c += 1);
                }
            }
            assert!(covered.iter().all(|&c| c == 1), "{m} x {n} on {threads} threads: {tasks:?}");
            assert_eq!(tasks.groups > 1, tasks.blocks < 4 * threads && m.div_ceil(MR) >= 2 * GROUP_PANELS);
        }
    }

    /// A benchmark, not a test (`cargo test -p pifpaf-nn --lib row_groups_speed -- --ignored
    /// --nocapture`, in a release-like build): ShuffleNetV2K16's 1x1 products at the sizes of
    /// 481x641, 513x337 and 129x129 inputs, cut into tasks as [`Tasks::new`] cuts them and
    /// without groups of rows, alternated 25 times; prints both speeds and the paired ratio's
    /// median and quartiles.
    #[test]
    #[ignore]
    fn row_groups_speed() {
        let threads = rayon::current_num_threads();
        for (m, k, n) in [
            (174, 174, 2795),
            (348, 348, 726),
            (696, 696, 187),
            (1392, 1392, 187),
            (174, 174, 289),
            (348, 348, 81),
            (696, 696, 25),
            (1392, 1392, 25),
            (348, 348, 1271),
            (696, 696, 336),
            (1392, 1392, 336),
        ] {
            let weights = PackedWeights::new(&(0..m * k).map(|i| (i % 7) as f32 * 0.1).collect::<Vec<_>>(), m, k);
            let rhs: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
            let bias = vec![0.0; m];
            let mut dst = vec![0.0; m * n];
            let epilogue = Epilogue { bias: &bias, residual: false, relu: true };
            let grouped = Tasks::new(m, n, threads);
            let plain = Tasks { groups: 1, ..grouped };
            let repeat = (2e8 / (2.0 * (m * k * n) as f64)).ceil() as usize;
            let mut seconds = [Vec::new(), Vec::new()];
            for round in 0..27 {
                for (side, tasks) in [plain, grouped].into_iter().enumerate() {
                    let start = std::time::Instant::now();
                    for _ in 0..repeat {
                        product_in::<true>(
                            tasks,
                            &weights,
                            (&rhs, Rows::strided(n)),
                            n,
                            (&mut dst, Rows::strided(n)),
                            epilogue,
                        );
                    }
                    if round >= 2 {
                        seconds[side].push(start.elapsed().as_secs_f64() / repeat as f64);
                    }
                }
            }
            let median = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                (v[v.len() / 4], v[v.len() / 2], v[3 * v.len() / 4])
            };
            let ratios = median(seconds[0].iter().zip(&seconds[1]).map(|(a, b)| a / b).collect());
            let gflops = |s: f64| 2.0 * (m * k * n) as f64 / s / 1e9;
            println!(
                "{m} x {k} x {n}, {} groups: without {:.1}, with {:.1} GFLOP/s (medians); ratio {:.2} [{:.2}, {:.2}]",
                grouped.groups,
                gflops(median(seconds[0].clone()).1),
                gflops(median(seconds[1].clone()).1),
                ratios.1,
                ratios.0,
                ratios.2
            );
        }
    }

    /// A benchmark, not a test (`cargo test -p pifpaf-nn --lib prefetch_speed -- --ignored
    /// --nocapture`, in a release-like build): the 1x1 products of a ShuffleNetV2K16 pass at
    /// 481x641 in the network's order, each reading and writing buffers the previous ones have
    /// pushed out of the caches, with and without [`fetch`] and [`prefetch`], alternated 22
    /// times; prints
    /// both medians and the paired ratio's median and quartiles.
    #[test]
    #[ignore]
    fn prefetch_speed() {
        // (m, k, n, planes from one output row to the next, products)
        let layers = [
            (174, 24, 77361, 1, 1),
            (174, 24, 19481, 2, 1),
            (174, 174, 19481, 1, 3),
            (174, 174, 19481, 2, 4),
            (348, 348, 19481, 1, 1),
            (348, 348, 4941, 2, 9),
            (348, 348, 4941, 1, 7),
            (696, 696, 4941, 1, 1),
            (696, 696, 1271, 2, 5),
            (696, 696, 1271, 1, 3),
            (1392, 1392, 1271, 1, 1),
        ];
        let weights: Vec<PackedWeights> = layers
            .iter()
            .map(|&(m, k, ..)| PackedWeights::new(&(0..m * k).map(|i| (i % 7) as f32 * 0.1).collect::<Vec<_>>(), m, k))
            .collect();
        let bias = vec![0.0; 1392];
        let length = layers.iter().map(|&(m, k, n, stride, _)| (k * n).max(stride * m * n)).max().unwrap_or(0);
        let mut ring: Vec<Vec<f32>> =
            (0..6).map(|b| (0..length).map(|i| ((b + i) % 7) as f32 * 0.01).collect()).collect();
        let mut pass = |prefetch: bool| {
            let start = std::time::Instant::now();
            let mut slot = 0;
            for (weights, &(m, k, n, stride, count)) in weights.iter().zip(&layers) {
                for _ in 0..count {
                    // the rhs from one buffer of the ring, the result into the next
                    let (head, tail) = ring.split_at_mut(slot % 5 + 1);
                    let (rhs, dst) = (&head[slot % 5][..k * n], &mut tail[0][..stride * m * n]);
                    slot += 1;
                    let epilogue = Epilogue { bias: &bias[..m], residual: false, relu: true };
                    let tasks = Tasks::new(m, n, rayon::current_num_threads());
                    let (rhs, dst) = ((rhs, Rows::strided(n)), (dst, Rows::strided(stride * n)));
                    match prefetch {
                        true => product_in::<true>(tasks, weights, rhs, n, dst, epilogue),
                        false => product_in::<false>(tasks, weights, rhs, n, dst, epilogue),
                    }
                }
            }
            start.elapsed().as_secs_f64() * 1e3
        };
        let mut ms = [Vec::new(), Vec::new()];
        for round in 0..24 {
            for prefetch in [round % 2 == 0, round % 2 == 1] {
                let t = pass(prefetch);
                if round >= 2 {
                    ms[usize::from(prefetch)].push(t);
                }
            }
        }
        let quartiles = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 4], v[v.len() / 2], v[3 * v.len() / 4])
        };
        let ratios = quartiles(ms[0].iter().zip(&ms[1]).map(|(a, b)| a / b).collect());
        println!(
            "1x1 products of a pass: without prefetch {:.1} ms, with {:.1} ms (medians); ratio {:.3} [{:.3}, {:.3}]",
            quartiles(ms[0].clone()).1,
            quartiles(ms[1].clone()).1,
            ratios.1,
            ratios.0,
            ratios.2
        );
    }
}
