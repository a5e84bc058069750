//! The matrix product of the 1x1 and banded convolutions on AVX2 + FMA or AVX-512: the weights
//! packed once, when the network is loaded, the bias, residual and ReLU applied as each tile of
//! the result is stored.
//!
//! A product `weights (m x k) times rhs (k x n)` goes in blocks of up to [`NC`] columns over
//! rayon's threads, each block's rows of weights in groups where the blocks are too few for
//! the threads ([`Tasks`]). Each block packs its columns of up to [`KC`] rows of `rhs` at a
//! time into panels of `NR` columns (a panel's rows are consecutive, in cache for the rows
//! of weights), then, for each block of rows of weights small enough to stay in the L2 cache
//! ([`MC_VALUES`]), runs the [`MR`] x `NR` register tile over every panel of weights and of
//! columns ([`Isa`]): with AVX2, `NR` 16, twelve 8-wide accumulators, two loads and six
//! broadcasts for each of the `k` steps; with AVX-512, `NR` 64, twenty-four 16-wide
//! accumulators, four loads and six broadcasts (the `gemm` crate's tile, in its terms 64 x 6).
//! The packed panels start at a cache line, so that no vector load reads two; the tile's rows
//! of the result are fetched into the cache meanwhile ([`prefetch`], as BLIS's kernels fetch
//! theirs), as are the rows of `rhs` ahead of the packing ([`fetch`])
//! (BLIS's loop nest: Van Zee and van de Geijn, "BLIS: A Framework for Rapidly Instantiating
//! BLAS Functionality", ACM TOMS 41(3), 2015). Machines without AVX2 and FMA, and those with
//! AVX-512 where the `gemm` crate is faster there, use it ([`super::MatrixKernel`]).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

#[cfg(target_arch = "x86_64")]
use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
use pifpaf::cache::fetch;

/// Rows of weights in a register tile.
const MR: usize = 6;
/// The most rows of `rhs` packed at a time (a `KC x NR` panel: 16 KiB with AVX2's 16 columns,
/// in the L1 cache; with AVX-512's 64, ShuffleNetV2K16's blocks of 174 and 232 rows take 44
/// and 58 KiB, and blocks of up to 192 rows were no faster); `k` is cut into blocks of equal
/// size up to this.
const KC: usize = 256;
/// The most columns per task (their packed rows, 256 KiB, stay in the L2 cache): long runs of
/// each row of `rhs` are read at once, fewer where that leaves the threads too few tasks.
const NC: usize = 256;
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

/// The vector instructions a register tile runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Isa {
    /// AVX2 and FMA: 8-wide vectors, tiles of [`MR`] x 16 (two vectors a row).
    Avx2,
    /// AVX-512 (F): 16-wide vectors, tiles of [`MR`] x 64 (four vectors a row).
    Avx512,
}

impl Isa {
    /// The widest this CPU has, `None` without AVX2 and FMA.
    pub(super) fn widest() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if !(has!("avx2") && has!("fma")) {
                return None;
            }
            Some(if has!("avx512f") { Self::Avx512 } else { Self::Avx2 })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            None
        }
    }

    /// Columns in a register tile, `NR`.
    fn nr(self) -> usize {
        match self {
            Self::Avx2 => 16,
            Self::Avx512 => 64,
        }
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
/// Where the CPU has no tile ([`Isa::widest`]), or the sizes do not fit.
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
    let isa = Isa::widest().expect("the matrix product on a CPU without AVX2 and FMA");
    let tasks = Tasks::new(weights.m, n, rayon::current_num_threads(), isa.nr());
    product_in::<true>(isa, tasks, weights, rhs, n, dst, epilogue);
}

/// [`product`] cut into `tasks` (made for `isa`'s tiles), run over rayon's threads with `isa`'s
/// tiles; the rows of `rhs` and of `dst` fetched ahead ([`fetch`], [`prefetch`]) if `PREFETCH`
/// (always but in a benchmark of them).
///
/// # Panics
/// Where the CPU lacks `isa`, or the sizes do not fit.
fn product_in<const PREFETCH: bool>(
    isa: Isa,
    tasks: Tasks,
    weights: &PackedWeights,
    (rhs, rhs_rows): (&[f32], Rows),
    n: usize,
    (dst, dst_rows): (&mut [f32], Rows),
    epilogue: Epilogue,
) {
    let (m, k) = (weights.m, weights.k);
    assert!(
        Isa::widest().is_some_and(|widest| isa == Isa::Avx2 || widest == isa),
        "{isa:?} tiles on a CPU without them"
    );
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
                // from a cache line's start: a vector load then reads one line, not two
                let len = kc * tasks.columns + LINE_VALUES;
                if packed.len() < len {
                    packed.resize(len, 0.0);
                }
                let aligned = packed.as_ptr().align_offset(LINE_VALUES * 4).min(LINE_VALUES);
                let packed = &mut packed[aligned..];
                let block = Block { weights, rhs: (rhs, rhs_rows), columns, rows, block_k: kc, dst, epilogue };
                // SAFETY: the CPU has `isa` (asserted above); the task writes only its own
                // columns of its own rows of `dst`, which holds them (checked above).
                unsafe {
                    match isa {
                        Isa::Avx2 => column_block_avx2::<PREFETCH>(block, packed),
                        Isa::Avx512 => column_block_avx512::<PREFETCH>(block, packed),
                    }
                }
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
    fn new(m: usize, n: usize, threads: usize, nr: usize) -> Self {
        let wanted = 4 * threads;
        let columns = n.div_ceil(wanted).next_multiple_of(nr).clamp(4 * nr, NC);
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

/// The vector operations of a register tile of [`MR`] rows of `NV` vectors, for
/// [`column_block`]: implemented with one instruction set's intrinsics, and compiled into a
/// function of that set ([`column_block_avx2`], [`column_block_avx512`]).
///
/// # Safety
/// Each method is safe to call only where the CPU has the instruction set, and only inlined
/// into a function compiled for it; loads and stores read and write `WIDTH` values at the
/// pointer.
#[cfg(target_arch = "x86_64")]
trait Lanes {
    /// Values in a vector.
    const WIDTH: usize;
    type V: Copy;
    unsafe fn zero() -> Self::V;
    unsafe fn splat(a: f32) -> Self::V;
    unsafe fn load(from: *const f32) -> Self::V;
    unsafe fn store(to: *mut f32, v: Self::V);
    /// `a * b + c`, rounded once.
    unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    /// The lanes' maxima with `b`'s, `b`'s where `a`'s is NaN (as `f32::max` with zero).
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
}

/// A [`Lanes`] named `$name` of vector type `$v`, `$width` values wide, from its instruction
/// set's intrinsics, one for each method in order.
#[cfg(target_arch = "x86_64")]
macro_rules! lanes {
    ($(#[$doc:meta])* $name:ident, $v:ty, $width:literal, $zero:ident, $splat:ident, $load:ident, $store:ident, $fmadd:ident, $add:ident, $max:ident) => {
        $(#[$doc])*
        struct $name;

        impl Lanes for $name {
            const WIDTH: usize = $width;
            type V = $v;
            #[inline(always)]
            unsafe fn zero() -> $v {
                unsafe { $zero() }
            }
            #[inline(always)]
            unsafe fn splat(a: f32) -> $v {
                unsafe { $splat(a) }
            }
            #[inline(always)]
            unsafe fn load(from: *const f32) -> $v {
                unsafe { $load(from) }
            }
            #[inline(always)]
            unsafe fn store(to: *mut f32, v: $v) {
                unsafe { $store(to, v) }
            }
            #[inline(always)]
            unsafe fn fmadd(a: $v, b: $v, c: $v) -> $v {
                unsafe { $fmadd(a, b, c) }
            }
            #[inline(always)]
            unsafe fn add(a: $v, b: $v) -> $v {
                unsafe { $add(a, b) }
            }
            #[inline(always)]
            unsafe fn max(a: $v, b: $v) -> $v {
                unsafe { $max(a, b) }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
lanes!(
    /// AVX2 and FMA's [`Lanes`].
    Avx2, __m256, 8, _mm256_setzero_ps, _mm256_set1_ps, _mm256_loadu_ps, _mm256_storeu_ps, _mm256_fmadd_ps,
    _mm256_add_ps, _mm256_max_ps
);

#[cfg(target_arch = "x86_64")]
lanes!(
    /// AVX-512's [`Lanes`].
    Avx512, __m512, 16, _mm512_setzero_ps, _mm512_set1_ps, _mm512_loadu_ps, _mm512_storeu_ps, _mm512_fmadd_ps,
    _mm512_add_ps, _mm512_max_ps
);

/// One task's share of a product for [`column_block`]: the columns `(j0, nc)` of `rhs` in the
/// weights' row panels `rows`, `rhs` packed `block_k` rows at a time.
#[cfg(target_arch = "x86_64")]
struct Block<'a> {
    weights: &'a PackedWeights,
    rhs: (&'a [f32], Rows<'a>),
    columns: (usize, usize),
    rows: std::ops::Range<usize>,
    block_k: usize,
    dst: Destination<'a>,
    epilogue: Epilogue<'a>,
}

/// [`column_block`] with AVX2 and FMA.
///
/// # Safety
/// As [`column_block`]'s, on a CPU with AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn column_block_avx2<const PREFETCH: bool>(block: Block, packed: &mut [f32]) {
    // SAFETY: the caller's promise
    unsafe { column_block::<Avx2, 2, PREFETCH>(block, packed) }
}

/// [`column_block`] with AVX-512.
///
/// # Safety
/// As [`column_block`]'s, on a CPU with AVX-512 (F).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn column_block_avx512<const PREFETCH: bool>(block: Block, packed: &mut [f32]) {
    // SAFETY: the caller's promise
    unsafe { column_block::<Avx512, 4, PREFETCH>(block, packed) }
}

/// Every tile of one [`Block`], its `rhs` packed into `packed` (`block_k x nc` values at least,
/// in panels of `NV` vectors of columns; what it holds is overwritten).
///
/// # Safety
/// The CPU must have `L`'s instructions, and this be inlined into a function compiled for
/// them; `dst` must hold `weights.m` rows of `j0 + nc` values.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn column_block<L: Lanes, const NV: usize, const PREFETCH: bool>(block: Block, packed: &mut [f32]) {
    let Block { weights, rhs: (rhs, rhs_rows), columns: (j0, nc), rows, block_k, dst, epilogue } = block;
    let (m, k) = (weights.m, weights.k);
    let nr = NV * L::WIDTH;
    let panels = nc.div_ceil(nr);
    let mut p0 = 0;
    // k = 0: one pass over no rows, for the epilogue
    loop {
        let kc = block_k.min(k - p0);
        // pack: panel q holds columns j0 + q * nr.. of rows p0..p0 + kc, zeros past the end;
        // row by row, each row's columns read as one run while a row [`PACK_AHEAD`] rows on
        // is fetched (rows lie a plane apart, where the hardware's prefetchers do not follow)
        let full = nc / nr;
        for p in 0..kc {
            if PREFETCH && p + PACK_AHEAD < kc {
                fetch(&rhs[rhs_rows.start(p0 + p + PACK_AHEAD) + j0..][..nc]);
            }
            let source = &rhs[rhs_rows.start(p0 + p) + j0..][..nc];
            for (q, values) in source.chunks_exact(nr).enumerate() {
                // (copies of a length known once inlined: vector moves, not a call to memcpy)
                packed[(q * block_k + p) * nr..][..nr].copy_from_slice(values);
            }
            let rest = &source[full * nr..];
            if !rest.is_empty() {
                let row = &mut packed[(full * block_k + p) * nr..][..nr];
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
                let (c0, width) = (j0 + q * nr, nr.min(nc - q * nr));
                let panel = &packed[q * block_k * nr..][..kc * nr];
                for r in r0..(r0 + mc).min(rows.end) {
                    let (i0, height) = (r * MR, MR.min(m - r * MR));
                    if PREFETCH {
                        // SAFETY: as below
                        unsafe { prefetch(dst, i0, c0, height, width) };
                    }
                    // SAFETY: the caller's promise of `L`
                    let tile = unsafe { tile::<L, NV>(weights.panel(r, p0, kc), panel) };
                    // SAFETY: rows i0..i0 + height and columns c0..c0 + width are in `dst`, and
                    // the CPU has `L`'s instructions
                    unsafe { store::<L, NV>(&tile, dst, i0, c0, height, width, first, last, epilogue) };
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
/// `b`'s `NV` vectors.
///
/// # Safety
/// As [`column_block`]'s for `L`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn tile<L: Lanes, const NV: usize>(a: &[f32], b: &[f32]) -> [[L::V; NV]; MR] {
    let steps = a.len() / MR;
    assert!(b.len() >= steps * NV * L::WIDTH);
    let (mut a, mut b) = (a.as_ptr(), b.as_ptr());
    // SAFETY: the CPU has `L`'s instructions (the caller's promise); each step reads `MR`
    // values of `a` and `NV` vectors of `b`, which hold them (checked above)
    unsafe {
        let mut c = [[L::zero(); NV]; MR];
        for _ in 0..steps {
            let mut bv = [L::zero(); NV];
            for (v, bv) in bv.iter_mut().enumerate() {
                *bv = L::load(b.add(v * L::WIDTH));
            }
            for (r, row) in c.iter_mut().enumerate() {
                let a = L::splat(*a.add(r));
                for (sum, &b) in row.iter_mut().zip(&bv) {
                    *sum = L::fmadd(a, b, *sum);
                }
            }
            (a, b) = (a.add(MR), b.add(NV * L::WIDTH));
        }
        c
    }
}

/// Values in a cache line.
const LINE_VALUES: usize = 16;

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
#[inline(always)]
unsafe fn prefetch(dst: Destination, i0: usize, c0: usize, height: usize, width: usize) {
    for i in i0..i0 + height {
        // SAFETY: the row's first and last values are in `dst` (the caller's promise)
        let (first, last) = unsafe {
            let first = dst.ptr.add(dst.rows.start(i) + c0);
            (first.cast::<i8>(), first.add(width - 1).cast::<i8>())
        };
        // SAFETY: every x86-64 CPU has SSE
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(first);
            _mm_prefetch::<_MM_HINT_T0>(last);
        }
    }
}

/// Stores `height x width` values of a tile at row `i0`, column `c0` of `dst`: added to what
/// it holds unless this is the `first` block of rows of `rhs` and no residual is asked for;
/// with the bias and ReLU after the `last` block.
///
/// # Safety
/// As [`column_block`]'s for `L`; `dst` must hold rows `i0..i0 + height` of `c0 + width`
/// values, `width` at most `NV` vectors.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn store<L: Lanes, const NV: usize>(
    tile: &[[L::V; NV]; MR],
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
    if width == NV * L::WIDTH {
        // SAFETY: the CPU has `L`'s instructions (the caller's promise)
        let zero = unsafe { L::zero() };
        for (r, row) in tile.iter().enumerate().take(height) {
            let i = i0 + r;
            // SAFETY: row i's columns c0..c0 + width are in `dst` (the caller's promise), and
            // the CPU has `L`'s instructions
            unsafe {
                let out = dst.ptr.add(dst.rows.start(i) + c0);
                let bias = L::splat(epilogue.bias[i]);
                for (v, &sum) in row.iter().enumerate() {
                    let at = out.add(v * L::WIDTH);
                    let mut sum = if accumulate { L::add(sum, L::load(at)) } else { sum };
                    if last {
                        sum = L::add(sum, bias);
                        if epilogue.relu {
                            // (0 for NaN, as f32::max)
                            sum = L::max(sum, zero);
                        }
                    }
                    L::store(at, sum);
                }
            }
        }
        return;
    }
    // the widest tile's values
    let mut values = [0.0f32; 64];
    assert!(NV * L::WIDTH <= values.len());
    for (r, row) in tile.iter().enumerate().take(height) {
        let i = i0 + r;
        // SAFETY: row i's columns c0..c0 + width are in `dst` (the caller's promise)
        let out = unsafe { std::slice::from_raw_parts_mut(dst.ptr.add(dst.rows.start(i) + c0), width) };
        // SAFETY: `values` holds the tile's row (asserted above), and the CPU has `L`'s
        // instructions
        unsafe {
            for (v, &sum) in row.iter().enumerate() {
                L::store(values.as_mut_ptr().add(v * L::WIDTH), sum);
            }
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
        for ((m, n, threads), nr) in
            [(696, 25, 2), (696, 336, 2), (1392, 2795, 2), (97, 200, 2), (7, 5, 16), (131, 21, 3)]
                .into_iter()
                .flat_map(|shape| [(shape, Isa::Avx2.nr()), (shape, Isa::Avx512.nr())])
        {
            let tasks = Tasks::new(m, n, threads, nr);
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

    /// Each tile the CPU has gives the sums, to rounding, on shapes that leave partial tiles in
    /// rows, columns and blocks of `k`: written and added to (a residual), with ReLU, from rows
    /// of `rhs` in any order to rows of `dst` in any order, the values between them kept.
    #[test]
    fn each_tile_gives_the_product() {
        let value = |i: usize| ((i * 7919) % 1009) as f32 / 1009.0 - 0.5;
        let mut ran = 0;
        for isa in [Isa::Avx2, Isa::Avx512] {
            if !Isa::widest().is_some_and(|widest| isa == Isa::Avx2 || widest == isa) {
                println!("{isa:?}: not on this CPU");
                continue;
            }
            ran += 1;
            for (m, k, n) in [
                (1, 1, 1),
                (7, 3, 17),
                (13, 300, 70),
                (5, 0, 9),
                (12, 513, 33),
                (131, 600, 21),
                (6, 16, 64),
                (40, 24, 300),
            ] {
                let weight: Vec<f32> = (0..m * k).map(|i| value(i * 31 + 5)).collect();
                let weights = PackedWeights::new(&weight, m, k);
                let bias: Vec<f32> = (0..m).map(|i| value(i * 7 + 3)).collect();
                // rhs's row p at row k - 1 - p of a buffer of k rows of n + 3 values; dst's row
                // i at row m - i of m + 1 rows of n + 2 (row 0 not written)
                let rhs_table: Vec<usize> = (0..k).map(|p| k - 1 - p).collect();
                let dst_table: Vec<usize> = (0..m).map(|i| m - i).collect();
                let rhs: Vec<f32> = (0..k * (n + 3)).map(|i| value(i * 13 + 1)).collect();
                let initial: Vec<f32> = (0..(m + 1) * (n + 2)).map(|i| value(i * 17 + 11)).collect();
                for (residual, relu) in [(false, false), (false, true), (true, true)] {
                    let mut dst = initial.clone();
                    let tasks = Tasks::new(m, n, 2, isa.nr());
                    let rhs_rows = Rows { stride: n + 3, table: Some(&rhs_table) };
                    let dst_rows = Rows { stride: n + 2, table: Some(&dst_table) };
                    let epilogue = Epilogue { bias: &bias, residual, relu };
                    product_in::<true>(isa, tasks, &weights, (&rhs, rhs_rows), n, (&mut dst, dst_rows), epilogue);
                    let written: std::collections::HashSet<usize> = dst_table.iter().copied().collect();
                    for row in (0..=m).filter(|row| !written.contains(row)) {
                        assert_eq!(dst[row * (n + 2)..][..n + 2], initial[row * (n + 2)..][..n + 2]);
                    }
                    for (i, &row) in dst_table.iter().enumerate() {
                        let (got, before) = (&dst[row * (n + 2)..][..n + 2], &initial[row * (n + 2)..][..n + 2]);
                        assert_eq!(got[n..], before[n..], "columns past the end are kept");
                        for j in 0..n {
                            let sum: f64 = (0..k)
                                .map(|p| f64::from(weight[i * k + p]) * f64::from(rhs[rhs_table[p] * (n + 3) + j]))
                                .sum();
                            let mut expected =
                                sum + f64::from(bias[i]) + if residual { f64::from(before[j]) } else { 0.0 };
                            if relu {
                                expected = expected.max(0.0);
                            }
                            let tolerance = 1e-5 * (k as f64 + 1.0);
                            assert!(
                                (f64::from(got[j]) - expected).abs() <= tolerance,
                                "{isa:?} {m}x{k}x{n} residual {residual} relu {relu} [{i}][{j}]: {} vs {expected}",
                                got[j]
                            );
                        }
                    }
                }
            }
        }
        assert!(ran > 0, "no tile on this CPU");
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
            let isa = Isa::widest().expect("AVX2 and FMA");
            let grouped = Tasks::new(m, n, threads, isa.nr());
            let plain = Tasks { groups: 1, ..grouped };
            let repeat = (2e8 / (2.0 * (m * k * n) as f64)).ceil() as usize;
            let mut seconds = [Vec::new(), Vec::new()];
            for round in 0..27 {
                for (side, tasks) in [plain, grouped].into_iter().enumerate() {
                    let start = std::time::Instant::now();
                    for _ in 0..repeat {
                        product_in::<true>(
                            isa,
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
                    let isa = Isa::widest().expect("AVX2 and FMA");
                    let tasks = Tasks::new(m, n, rayon::current_num_threads(), isa.nr());
                    let (rhs, dst) = ((rhs, Rows::strided(n)), (dst, Rows::strided(stride * n)));
                    match prefetch {
                        true => product_in::<true>(isa, tasks, weights, rhs, n, dst, epilogue),
                        false => product_in::<false>(isa, tasks, weights, rhs, n, dst, epilogue),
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
