//! Where a forward pass spends its time: the time and floating-point operations of each kind
//! of layer ([`record`]), next to the machine's measured FMA peak ([`fma_peak`]), so that the
//! distance to the physical limit is printed, not guessed (`pifpaf bench forward --profile`).
//!
//! Recording is scoped to one call on one thread: the convolutions (pifpaf's CPU kernels and
//! burn's) time themselves when a recording is active on the thread that calls them, which is
//! the thread that runs the network (their own work may spread over rayon's threads). Outside
//! a recording a layer pays one thread-local read.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use rayon::prelude::*;

/// The time and work of one kind of layer in a recording.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LayerStats {
    /// Calls.
    pub calls: usize,
    /// Wall-clock time in them.
    pub time: Duration,
    /// Floating-point operations done (a multiply-add counts two).
    pub flops: f64,
}

impl LayerStats {
    /// Achieved GFLOP/s.
    pub fn gflops_per_second(&self) -> f64 {
        self.flops / self.time.as_secs_f64().max(1e-12) / 1e9
    }
}

/// A recording: the layers by kind (e.g. `1x1 conv`, `depth-wise 5x5/2 conv`, `3x3/1 conv`,
/// `burn 1x1 conv`), the whole call's time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Profile {
    /// Per kind of layer.
    pub layers: BTreeMap<String, LayerStats>,
    /// The recorded call's wall-clock time: the layers' and all else (copies, additions,
    /// the heads' reshaping, moving data to and from burn's tensors).
    pub total: Duration,
}

impl Profile {
    /// Adds another recording (of the same work) to this one.
    pub fn add(&mut self, other: &Profile) {
        for (kind, stats) in &other.layers {
            let sum = self.layers.entry(kind.clone()).or_default();
            sum.calls += stats.calls;
            sum.time += stats.time;
            sum.flops += stats.flops;
        }
        self.total += other.total;
    }

    /// The time outside the recorded layers.
    pub fn other(&self) -> Duration {
        self.total.saturating_sub(self.layers.values().map(|s| s.time).sum())
    }
}

thread_local! {
    static RECORDING: RefCell<Option<Profile>> = const { RefCell::new(None) };
}

/// Runs `f` with the layers it calls on this thread recorded.
pub fn record<T>(f: impl FnOnce() -> T) -> (T, Profile) {
    let outer = RECORDING.with(|r| r.borrow_mut().replace(Profile::default()));
    let start = Instant::now();
    let value = f();
    let total = start.elapsed();
    let mut profile = RECORDING.with(|r| std::mem::replace(&mut *r.borrow_mut(), outer)).unwrap_or_default();
    profile.total = total;
    (value, profile)
}

/// Runs `f` on one of rayon's threads (the calling one where it is one), a recording on the
/// calling thread recording the layers `f` runs there too. A forward pass's parallel loops
/// then start from a rayon thread, which takes part in them, where a call from outside the
/// pool hands each loop to the pool and sleeps until it ends, to be woken again for the
/// next: ShuffleNetV2K16 at 481x641 on 2 threads ran 1.04x as fast (two runs of paired
/// passes, `pifpaf bench forward`), with a third of the context switches, and its buffers,
/// allocated on a rayon thread, stopped faulting in fresh pages every pass (5,455 page faults
/// a pass before, none after the first: `perf stat -e page-faults` over 2 and 10 passes).
pub(crate) fn in_pool<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    if RECORDING.with(|r| r.borrow().is_none()) {
        return rayon::scope(|_| f());
    }
    let (value, mut inner) = rayon::scope(|_| record(f));
    inner.total = Duration::ZERO;
    RECORDING.with(|r| r.borrow_mut().as_mut().map(|outer| outer.add(&inner)));
    value
}

/// Runs the layer `f` and, in a recording, adds its time and `flops` to its `kind`.
pub(crate) fn layer<T>(kind: impl FnOnce() -> String, flops: f64, f: impl FnOnce() -> T) -> T {
    if RECORDING.with(|r| r.borrow().is_none()) {
        return f();
    }
    let start = Instant::now();
    let value = f();
    let time = start.elapsed();
    RECORDING.with(|r| {
        if let Some(profile) = r.borrow_mut().as_mut() {
            let stats = profile.layers.entry(kind()).or_default();
            stats.calls += 1;
            stats.time += time;
            stats.flops += flops;
        }
    });
    value
}

/// A convolution layer's name: `1x1`, `3x3/2` (kernel and stride), `depth-wise 5x5/1`, and
/// so on.
pub(crate) fn conv_kind(prefix: &str, kernel: [usize; 2], stride: [usize; 2]) -> String {
    let stride = if stride[0] == stride[1] { stride[0].to_string() } else { format!("{}x{}", stride[0], stride[1]) };
    format!("{prefix}{}x{}/{stride} conv", kernel[0], kernel[1])
}

/// The machine's measured single-precision FMA throughput.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FmaPeak {
    /// GFLOP/s of all of rayon's threads together (a fused multiply-add counts two).
    pub gflops_per_second: f64,
    /// The threads measured at once.
    pub threads: usize,
    /// The instructions measured: `avx512f`, `avx2+fma` or `scalar`.
    pub instructions: &'static str,
}

/// Measures the FMA peak: every rayon thread runs independent chains of fused multiply-adds
/// in registers, on the widest vectors the CPU has, for about `duration`.
pub fn fma_peak(duration: Duration) -> FmaPeak {
    let threads = rayon::current_num_threads();
    let instructions = fma_instructions();
    // a short run to size the measured one
    let probe = 1 << 14;
    let start = Instant::now();
    std::hint::black_box(fma_chains(probe));
    let per_iteration = start.elapsed().as_secs_f64().max(1e-9) / probe as f64;
    let iterations = ((duration.as_secs_f64() / per_iteration) as usize).clamp(probe, 1 << 30);
    let start = Instant::now();
    let flops: f64 = (0..threads).into_par_iter().map(|_| fma_chains(iterations)).sum();
    FmaPeak { gflops_per_second: flops / start.elapsed().as_secs_f64() / 1e9, threads, instructions }
}

fn fma_instructions() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return "avx2+fma";
        }
    }
    "scalar"
}

/// `iterations` rounds of fused multiply-adds on independent accumulators; the operations
/// done.
fn fma_chains(iterations: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            return unsafe { chains_avx512(iterations) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            return unsafe { chains_avx2(iterations) };
        }
    }
    chains::<16>(iterations)
}

/// 8 registers of 16 lanes: enough independent chains for two FMA units of latency 4.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn chains_avx512(iterations: usize) -> f64 {
    chains::<128>(iterations)
}

/// 12 registers of 8 lanes (of 16, the rest for the operands).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn chains_avx2(iterations: usize) -> f64 {
    chains::<96>(iterations)
}

#[inline(always)]
fn chains<const N: usize>(iterations: usize) -> f64 {
    let (a, b) = std::hint::black_box((0.999_999_9f32, 1e-7f32));
    let mut acc = [0.0f32; N];
    for (i, v) in acc.iter_mut().enumerate() {
        *v = i as f32;
    }
    for _ in 0..iterations {
        for v in &mut acc {
            *v = v.mul_add(a, b);
        }
    }
    std::hint::black_box(acc);
    2.0 * (N * iterations) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_are_recorded_only_inside_a_recording() {
        let work = || layer(|| "3x3/1 conv".into(), 10.0, || std::thread::sleep(Duration::from_millis(2)));
        work();
        let ((), profile) = record(|| {
            work();
            work();
            layer(|| "1x1 conv".into(), 4.0, || ());
        });
        let conv = profile.layers["3x3/1 conv"];
        assert_eq!((conv.calls, conv.flops), (2, 20.0));
        assert!(conv.time >= Duration::from_millis(4) && profile.total >= conv.time);
        assert_eq!(profile.layers["1x1 conv"].calls, 1);
        assert_eq!(profile.layers.len(), 2);
        // nothing is left recording
        let ((), empty) = record(|| ());
        assert!(empty.layers.is_empty());
        let mut sum = profile.clone();
        sum.add(&profile);
        assert_eq!(sum.layers["3x3/1 conv"].calls, 4);
        assert_eq!(sum.total, 2 * profile.total);
    }

    /// Work moved to rayon's threads runs on one, and its layers land in the caller's
    /// recording; without a recording nothing is recorded.
    #[test]
    fn work_in_the_pool_is_recorded_where_it_was_called() {
        let work = || {
            assert!(rayon::current_thread_index().is_some(), "the work runs on a rayon thread");
            layer(|| "1x1 conv".into(), 3.0, || 7)
        };
        let (value, profile) = record(|| (in_pool(work), in_pool(work)));
        assert_eq!(value, (7, 7));
        assert_eq!((profile.layers["1x1 conv"].calls, profile.layers["1x1 conv"].flops), (2, 6.0));
        assert_eq!(in_pool(work), 7);
        assert!(RECORDING.with(|r| r.borrow().is_none()));
    }

    #[test]
    fn kinds_are_named_by_kernel_and_stride() {
        assert_eq!(conv_kind("", [3, 3], [2, 2]), "3x3/2 conv");
        assert_eq!(conv_kind("depth-wise ", [5, 5], [1, 2]), "depth-wise 5x5/1x2 conv");
    }

    #[test]
    fn the_fma_peak_is_measured() {
        let peak = fma_peak(Duration::from_millis(20));
        assert!(peak.gflops_per_second > 0.1 && peak.gflops_per_second.is_finite(), "{peak:?}");
        assert_eq!(peak.threads, rayon::current_num_threads());
    }
}
