//! Convolutions with folded BatchNorm for inference on the CPU, on plain buffers of planes.
//!
//! burn-flex runs a 1x1 convolution as a matrix product into a zeroed buffer, then adds the bias,
//! then applies ReLU into a new tensor, and ShuffleNetV2K's concatenations and channel shuffles
//! copy every feature map once more. Here a 1x1 convolution is one matrix product written straight
//! to where its channels belong — every other plane of a shuffled block output, or, on the tile,
//! planes in any order ([`CpuConv::apply_planes`]) — its bias, ReLU and any residual applied as
//! each tile of it is stored (on AVX2 + FMA and on AVX-512, with the weights packed at load,
//! `matmul`; elsewhere, and on AVX-512 where it is faster, the `gemm` crate, which burn-flex also
//! uses, then one pass for the bias and ReLU: [`MatrixKernel`]); a depth-wise convolution copies
//! each plane with its padding (split into row and column phases for a stride), then sums the
//! kernel taps of chunks of the flattened output plane in registers, starting at the bias, and
//! applies ReLU on the way out;
//! any other convolution (groups 1: ResNet's 3x3 and strided ones, the input blocks' 7x7 and 3x3)
//! copies its planes the same way, gathers the taps of a band of output rows as contiguous runs (an
//! im2col without index arithmetic) and makes the band one matrix product written straight to the
//! output planes, where burn-flex's convolution builds the whole im2col matrix and copies the
//! result out of it. A residual block's last convolution adds onto its identity in the same product
//! ([`CpuConv::apply_residual`]). Buffers are reused from layer to layer and, kept by the network,
//! from one forward pass to the next ([`Pool`], [`KeptPool`]). SIMD paths are chosen at run time.

use std::sync::{Mutex, TryLockError};

use burn::tensor::{Device, Tensor, TensorData};
use multiversion::multiversion;
use pifpaf::cache::fetch;
use rayon::prelude::*;

use super::conv_bn::output_length;
use crate::profile;

mod matmul;

/// A batch of feature maps `[batch, channels, height, width]` in one row-major buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct Planes {
    /// `batch * channels * height * width` values.
    pub data: Values,
    /// `[batch, channels, height, width]`.
    pub shape: [usize; 4],
}

impl Planes {
    /// The values of a tensor (without a copy where the tensor is not shared).
    pub fn from_tensor(x: Tensor<4>) -> Self {
        profile::layer(
            || "tensors to planes and back".into(),
            0.0,
            || {
                let shape = x.dims();
                let data = x.into_data().try_into_vec::<f32>().expect("the network's tensors are f32");
                Self { data: data.into(), shape }
            },
        )
    }

    /// Back to a tensor on `device`.
    pub fn into_tensor(self, device: &Device) -> Tensor<4> {
        profile::layer(
            || "tensors to planes and back".into(),
            0.0,
            || Tensor::from_data(TensorData::new(self.data.into_vec(), self.shape), device),
        )
    }

    /// Planes of `shape` whose values are all about to be written.
    pub(crate) fn for_output(shape: [usize; 4]) -> Self {
        Self { data: vec![0.0; shape.iter().product()].into(), shape }
    }

    fn plane(&self) -> usize {
        self.shape[2] * self.shape[3]
    }
}

/// The values of a [`Planes`] buffer: the first `len` of a run of written values that may be
/// longer, the rest kept for a later, longer use. A `Vec` cut to a shorter length forgets what
/// its memory held past it and would be zeroed again to grow back; a [`Pool`] that hands one
/// buffer to layers of several sizes (ShuffleNetV2K16 at 481x641: 27 million values a pass,
/// 6–8 ms on one thread) then zeroes only memory that was never written.
#[derive(Debug, Clone, Default)]
pub struct Values {
    /// Every value written so far (its length is how far the buffer was ever used).
    written: Vec<f32>,
    len: usize,
}

impl Values {
    /// The `len` values, as a `Vec`.
    pub fn into_vec(self) -> Vec<f32> {
        let mut values = self.written;
        values.truncate(self.len);
        values
    }

    /// The buffer as `len` values: those past what it held before zeroed.
    fn resized(mut self, len: usize) -> Self {
        if self.written.len() < len {
            // (not the doubling of `resize`: a buffer only grows to a layer's size)
            self.written.reserve_exact(len - self.written.len());
            self.written.resize(len, 0.0);
        }
        self.len = len;
        self
    }

    /// How many values the buffer holds without zeroing any.
    fn written(&self) -> usize {
        self.written.len()
    }

    fn capacity(&self) -> usize {
        self.written.capacity()
    }
}

impl From<Vec<f32>> for Values {
    fn from(values: Vec<f32>) -> Self {
        Self { len: values.len(), written: values }
    }
}

impl FromIterator<f32> for Values {
    fn from_iter<I: IntoIterator<Item = f32>>(values: I) -> Self {
        Vec::from_iter(values).into()
    }
}

impl std::ops::Deref for Values {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        &self.written[..self.len]
    }
}

impl std::ops::DerefMut for Values {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.written[..self.len]
    }
}

impl PartialEq for Values {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

/// Buffers of finished layers, reused without clearing for the next ones: every value of a
/// layer's output is written before anything reads it, so zeroing fresh memory would be wasted.
#[derive(Debug, Default)]
pub struct Pool(Vec<Values>);

/// The most buffers a [`Pool`] keeps: more than a forward pass has finished at once (the
/// smallest go first).
const POOL_BUFFERS: usize = 16;

impl Pool {
    /// Planes of `shape` (of arbitrary values) for a layer to write.
    pub fn planes(&mut self, shape: [usize; 4]) -> Planes {
        let len = shape.iter().product();
        // the smallest buffer that holds that many values already (nothing to zero), else the
        // smallest that is large enough, else the largest
        let best = (0..self.0.len()).min_by_key(|&i| {
            let buffer = &self.0[i];
            if buffer.written() >= len {
                (0, buffer.written())
            } else if buffer.capacity() >= len {
                (1, buffer.capacity())
            } else {
                (2, usize::MAX - buffer.capacity())
            }
        });
        let data = best.map(|i| self.0.swap_remove(i)).unwrap_or_default();
        Planes { data: data.resized(len), shape }
    }

    /// A copy of `planes` in one of the pool's buffers.
    pub fn copy_of(&mut self, planes: &Planes) -> Planes {
        let mut copy = self.planes(planes.shape);
        copy.data.copy_from_slice(&planes.data);
        copy
    }

    /// Hands `planes`' buffer back for reuse.
    pub fn recycle(&mut self, planes: Planes) {
        self.0.push(planes.data);
        if self.0.len() > POOL_BUFFERS {
            let smallest = (0..self.0.len()).min_by_key(|&i| self.0[i].capacity());
            smallest.map(|i| self.0.swap_remove(i));
        }
    }
}

/// A network's [`Pool`], kept from one forward pass to the next: the buffers of the next
/// pass are already in memory, neither faulted in from the system again nor zeroed. It holds
/// at most what one pass had finished at once. A pass that finds it taken (by a pass on
/// another thread) uses a pool of its own; a clone of the network starts with an empty one.
#[derive(Debug, Default)]
pub struct KeptPool(Mutex<Pool>);

impl Clone for KeptPool {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl KeptPool {
    /// Runs `f` on the kept pool, or on a new one while it is taken.
    pub fn with<T>(&self, f: impl FnOnce(&mut Pool) -> T) -> T {
        match self.0.try_lock() {
            Ok(mut pool) => f(&mut pool),
            // a pass that panicked left buffers of arbitrary values: what a pool holds anyway
            Err(TryLockError::Poisoned(poisoned)) => f(&mut poisoned.into_inner()),
            Err(TryLockError::WouldBlock) => f(&mut Pool::default()),
        }
    }
}

/// Which channels of a [`Planes`] buffer a convolution reads: `channels` consecutive planes of
/// every image, starting at plane `first`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channels {
    /// The first plane read in every image.
    pub first: usize,
    /// How many planes are read.
    pub channels: usize,
}

/// Where a convolution writes: output channel `o` of image `i` is plane
/// `first + stride * (i * channels_out + o)` of the destination (stride 2 fills every other
/// plane, as a channel shuffle of two halves places them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// The plane of image 0's channel 0.
    pub first: usize,
    /// Planes from one output channel to the next.
    pub stride: usize,
}

impl Placement {
    /// Consecutive planes from the start.
    pub const DENSE: Self = Self { first: 0, stride: 1 };
}

/// A 1x1 convolution (stride 1, no padding), bias and optional ReLU.
#[derive(Debug, Clone, PartialEq)]
pub struct Pointwise {
    /// `[channels_out, channels_in]`.
    weight: Weights,
    bias: Vec<f32>,
    relu: bool,
}

/// A depth-wise `kh x kw` convolution with zero padding, bias and optional ReLU.
#[derive(Debug, Clone, PartialEq)]
pub struct Depthwise {
    /// `[channels, kh, kw]` row-major.
    weight: Vec<f32>,
    bias: Vec<f32>,
    window: Window,
    relu: bool,
}

/// A dense (one group) `kh x kw` convolution with zero padding and any stride, bias and
/// optional ReLU.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// `[channels_out, channels_in * kh * kw]`, PyTorch's order: a row's values are by input
    /// channel, then kernel row, then kernel column.
    weight: Weights,
    bias: Vec<f32>,
    window: Window,
    relu: bool,
}

/// A folded convolution that runs on [`Planes`].
#[derive(Debug, Clone, PartialEq)]
pub enum CpuConv {
    /// 1x1.
    Pointwise(Pointwise),
    /// Depth-wise.
    Depthwise(Depthwise),
    /// Any other kernel, stride and padding of a one-group convolution.
    Dense(Dense),
}

/// A convolution window: kernel size, stride and zero padding on each side, `[height, width]`
/// each (dilation 1).
///
/// The kernels read a zero-padded copy of each input plane split into `stride[0] *
/// stride[1]` phases: phase `(ry, rx)` holds padded rows `ry, ry + stride[0], ...` and of
/// each of them columns `rx, rx + stride[1], ...`, every phase `rows x width` values. Then the
/// inputs of one kernel tap for consecutive output columns are consecutive values, and those
/// for output row `y + 1` follow those for row `y` one phase row (`width` values) later
/// ([`Window::tap_start`]): the taps of a whole output plane, each output row followed by
/// `width - output width` columns of no use, are runs of one flat buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Window {
    pub(super) kernel: [usize; 2],
    pub(super) stride: [usize; 2],
    pub(super) padding: [usize; 2],
}

impl Window {
    /// The output size for an input of `(height, width)`.
    pub(super) fn output_size(&self, (h, w): (usize, usize)) -> (usize, usize) {
        let size = |i: usize, d: usize| output_length(d, self.kernel[i], self.stride[i], 2 * self.padding[i], 1);
        (size(0, h), size(1, w))
    }

    /// `(rows, width)` of each phase of the phased copy of an `(h, w)` plane.
    pub(super) fn phased_size(&self, (h, w): (usize, usize)) -> (usize, usize) {
        let [ph, pw] = self.padding;
        let [sy, sx] = self.stride;
        ((h + 2 * ph).div_ceil(sy), (w + 2 * pw).div_ceil(sx))
    }

    /// The values of the phased copy of an `(h, w)` plane.
    pub(super) fn phased_len(&self, size: (usize, usize)) -> usize {
        let (rows, width) = self.phased_size(size);
        self.stride[0] * self.stride[1] * rows * width
    }

    /// Copies the `(h, w)` plane `input` into its phased copy `phased`, whose padding must
    /// hold zeros (it is not written: a buffer reused for planes of one size stays right).
    #[inline]
    pub(super) fn phase_plane(&self, input: &[f32], (h, w): (usize, usize), phased: &mut [f32]) {
        let [ph, pw] = self.padding;
        let sx = self.stride[1];
        let (rows, width) = self.phased_size((h, w));
        if w == 0 {
            return;
        }
        let phase = rows * width;
        let row_start = |py: usize| self.row_start(py, (rows, width));
        if sx == 1 {
            for (y, row) in input.chunks_exact(w).enumerate() {
                let at = row_start(y + ph) + pw;
                phased[at..at + w].copy_from_slice(row);
            }
            return;
        }
        // each padded row (zeros past its end up to `sx * width`), then its column phases;
        // for stride 2 a de-interleave the compiler vectorizes
        let mut padded_row = vec![0.0f32; sx * width];
        for (y, row) in input.chunks_exact(w).enumerate() {
            padded_row[pw..pw + w].copy_from_slice(row);
            let at = row_start(y + ph);
            if sx == 2 {
                let (even, odd) = phased[at..].split_at_mut(phase);
                let pairs = padded_row.chunks_exact(2).zip(&mut even[..width]).zip(&mut odd[..width]);
                for ((pair, e), o) in pairs {
                    (*e, *o) = (pair[0], pair[1]);
                }
            } else {
                for (q, group) in padded_row.chunks_exact(sx).enumerate() {
                    for (r, &v) in group.iter().enumerate() {
                        phased[at + r * phase + q] = v;
                    }
                }
            }
        }
    }

    /// Where padded row `py`'s first phase (column phase 0) starts in the phased copy (of
    /// phases of `(rows, width)`).
    #[inline]
    fn row_start(&self, py: usize, (rows, width): (usize, usize)) -> usize {
        let [sy, sx] = self.stride;
        ((py % sy) * sx * rows + py / sy) * width
    }

    /// The inverse of [`Window::phase_plane`]: the `(h, w)` plane `output` from its phased
    /// copy `phased`.
    #[inline]
    pub(super) fn unphase_plane(&self, phased: &[f32], (h, w): (usize, usize), output: &mut [f32]) {
        let [ph, pw] = self.padding;
        let sx = self.stride[1];
        let (rows, width) = self.phased_size((h, w));
        for (y, row) in output.chunks_exact_mut(w.max(1)).take(h).enumerate() {
            let at = self.row_start(y + ph, (rows, width));
            for (x, value) in row.iter_mut().enumerate() {
                let px = x + pw;
                *value = phased[at + (px % sx) * rows * width + px / sx];
            }
        }
    }

    /// Where in the phased copy (of phases of `phased_size` `(rows, width)`) the inputs of
    /// kernel tap `(ky, kx)` for output row 0 start; those of output column `x` of row `y` are
    /// `y * width + x` further.
    pub(super) fn tap_start(&self, (ky, kx): (usize, usize), (rows, width): (usize, usize)) -> usize {
        let [sy, sx] = self.stride;
        (((ky % sy) * sx + kx % sx) * rows + ky / sy) * width + kx / sx
    }
}

impl CpuConv {
    /// The kernel for a folded convolution of `weight` (`[out, in / groups, kh, kw]` flattened)
    /// and `bias`, if there is one for its kind (dilation 1): 1x1 with stride 1 and no
    /// padding, depth-wise, or one group.
    pub fn new(
        weight: &[f32],
        bias: &[f32],
        [out_channels, in_channels, groups]: [usize; 3],
        [kernel, stride, padding, dilation]: [[usize; 2]; 4],
        relu: bool,
    ) -> Option<Self> {
        let bias = bias.to_vec();
        if kernel == [1, 1] && stride == [1, 1] && padding == [0, 0] && groups == 1 {
            let weight = Weights::new(weight, out_channels, in_channels);
            return Some(Self::Pointwise(Pointwise { weight, bias, relu }));
        }
        if dilation != [1, 1] || kernel.contains(&0) || stride.contains(&0) {
            return None;
        }
        let window = Window { kernel, stride, padding };
        if groups == in_channels && groups == out_channels {
            return Some(Self::Depthwise(Depthwise { weight: weight.to_vec(), bias, window, relu }));
        }
        (groups == 1).then(|| {
            let weight = Weights::new(weight, out_channels, in_channels * kernel[0] * kernel[1]);
            Self::Dense(Dense { weight, bias, window, relu })
        })
    }

    /// Output channels.
    pub fn channels_out(&self) -> usize {
        match self {
            Self::Pointwise(conv) => conv.bias.len(),
            Self::Depthwise(conv) => conv.bias.len(),
            Self::Dense(conv) => conv.bias.len(),
        }
    }

    /// The output size for an input of `(height, width)`.
    pub fn output_size(&self, size: (usize, usize)) -> (usize, usize) {
        match self {
            Self::Pointwise(_) => size,
            Self::Depthwise(Depthwise { window, .. }) | Self::Dense(Dense { window, .. }) => window.output_size(size),
        }
    }

    /// Applies the convolution to the `channels` of `input` and writes the result to `output`
    /// at `placement`; `output` must hold the placed planes (of the output size) of every image.
    pub fn apply(&self, input: &Planes, channels: Channels, output: &mut Planes, placement: Placement) {
        self.check(input, channels, output, placement);
        let flops = self.flops(input.shape[0], channels, output);
        profile::layer(
            || self.kind(),
            flops,
            || match self {
                Self::Pointwise(conv) => conv.apply(input, channels, output, placement, false),
                Self::Depthwise(conv) => conv.apply(input, channels, output, placement),
                Self::Dense(conv) => conv.apply(input, channels, output, placement, false),
            },
        );
    }

    /// The kind of layer in a [`profile`]: `1x1/1 conv`, `depth-wise 5x5/2 conv`, `3x3/1 conv`.
    fn kind(&self) -> String {
        match self {
            Self::Pointwise(_) => profile::conv_kind("", [1, 1], [1, 1]),
            Self::Depthwise(Depthwise { window, .. }) => {
                profile::conv_kind("depth-wise ", window.kernel, window.stride)
            }
            Self::Dense(Dense { window, .. }) => profile::conv_kind("", window.kernel, window.stride),
        }
    }

    /// The floating-point operations of a batch of `n` images read at `channels`, written
    /// to the planes of `output`'s size.
    fn flops(&self, n: usize, channels: Channels, output: &Planes) -> f64 {
        let per_output = match self {
            Self::Pointwise(_) => channels.channels,
            Self::Depthwise(Depthwise { window, .. }) => window.kernel[0] * window.kernel[1],
            Self::Dense(Dense { window, .. }) => channels.channels * window.kernel[0] * window.kernel[1],
        };
        2.0 * (n * self.channels_out() * output.plane() * per_output) as f64
    }

    /// Whether [`CpuConv::apply_residual`] runs this convolution (1x1 and dense ones).
    pub fn adds_residuals(&self) -> bool {
        !matches!(self, Self::Depthwise(_))
    }

    /// Whether [`CpuConv::apply_planes`] runs this convolution: a depth-wise one, or a 1x1 one
    /// on the tile, whose product reads and writes its rows wherever they lie (the
    /// `gemm` crate's needs them a stride apart).
    pub fn applies_between_planes(&self) -> bool {
        matches!(self, Self::Depthwise(_) | Self::Pointwise(Pointwise { weight: Weights::Packed(_), .. }))
    }

    /// The convolution of each image's planes `from` of `input`, in that order, written over
    /// its planes `to` of `output`, the other planes left as they are: a channel order kept as a
    /// table of planes instead of copies (ShuffleNetV2K's channel shuffle).
    ///
    /// # Panics
    /// Where [`CpuConv::applies_between_planes`] is false, `from` and `to` do not have the
    /// convolution's counts, a plane is out of range, or `to` names one twice.
    pub fn apply_planes(&self, input: &Planes, from: &[usize], output: &mut Planes, to: &[usize]) {
        let ([n, c_in, h, w], [_, c_out, oh, ow]) = (input.shape, output.shape);
        assert_eq!(output.shape[0], n);
        assert_eq!((oh, ow), self.output_size((h, w)));
        assert!(
            to.len() == self.channels_out(),
            "{} planes written by {} output channels",
            to.len(),
            self.channels_out()
        );
        assert!(from.iter().all(|&c| c < c_in) && to.iter().all(|&c| c < c_out), "planes in range");
        let flops = self.flops(n, Channels { first: 0, channels: from.len() }, output);
        profile::layer(
            || self.kind(),
            flops,
            || match self {
                Self::Pointwise(Pointwise { weight: Weights::Packed(packed), bias, relu }) => {
                    assert_eq!(packed.shape(), (to.len(), from.len()), "1x1 weights");
                    let epilogue = matmul::Epilogue { bias, residual: false, relu: *relu };
                    let plane = h * w;
                    for image in 0..n {
                        let from: Vec<usize> = from.iter().map(|c| image * c_in + c).collect();
                        let to: Vec<usize> = to.iter().map(|c| image * c_out + c).collect();
                        let rhs = (&input.data[..], matmul::Rows { stride: plane, table: Some(&from) });
                        let dst = (&mut output.data[..], matmul::Rows { stride: plane, table: Some(&to) });
                        matmul::product_rows(packed, rhs, plane, dst, epilogue);
                    }
                }
                Self::Depthwise(conv) => {
                    assert_eq!(from.len(), to.len(), "a depth-wise convolution's planes");
                    if oh * ow == 0 {
                        return;
                    }
                    let mut planes: Vec<Option<&mut [f32]>> = output.data.chunks_mut(oh * ow).map(Some).collect();
                    let written = (0..n)
                        .flat_map(|image| to.iter().map(move |&c| image * c_out + c))
                        .map(|plane| planes[plane].take().expect("a plane written once"))
                        .collect();
                    conv.apply_to(input, |index| (index / from.len()) * c_in + from[index % from.len()], written);
                }
                _ => panic!("apply_planes on a convolution that is not depth-wise or a 1x1 one on the tile"),
            },
        );
    }

    /// A residual block's end, `relu(output + conv(input))` (torchvision's `relu(out +
    /// identity)`, the convolution's own ReLU setting aside): the convolution of the
    /// `channels` of `input` is added to the values `output` holds, all its planes, in the
    /// matrix product itself.
    ///
    /// # Panics
    /// For a depth-wise convolution (see [`CpuConv::adds_residuals`]).
    pub fn apply_residual(&self, input: &Planes, channels: Channels, output: &mut Planes) {
        self.check(input, channels, output, Placement::DENSE);
        assert_eq!(output.shape[1], self.channels_out(), "a residual of {} channels", output.shape[1]);
        let flops = self.flops(input.shape[0], channels, output);
        profile::layer(
            || self.kind(),
            flops,
            || match self {
                Self::Pointwise(conv) => conv.apply(input, channels, output, Placement::DENSE, true),
                Self::Dense(conv) => conv.apply(input, channels, output, Placement::DENSE, true),
                Self::Depthwise(_) => panic!("a depth-wise convolution does not add residuals"),
            },
        );
    }

    fn check(&self, input: &Planes, channels: Channels, output: &Planes, placement: Placement) {
        let [n, c, h, w] = input.shape;
        assert!(channels.first + channels.channels <= c, "channels {channels:?} of {c}");
        assert_eq!(output.shape[0], n);
        assert_eq!((output.shape[2], output.shape[3]), self.output_size((h, w)));
        let last = placement.first + placement.stride * (n * self.channels_out()).saturating_sub(1);
        assert!(
            placement.stride > 0 && last < output.shape[1] * n,
            "placement {placement:?} of {} x {} planes",
            n,
            output.shape[1]
        );
    }

    /// [`CpuConv::apply`] to a whole tensor.
    ///
    /// # Shapes
    /// - `x`: `[batch, channels_in, height, width]`
    /// - output: `[batch, channels_out, height_out, width_out]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let device = x.device();
        let input = Planes::from_tensor(x);
        let [n, c, h, w] = input.shape;
        let (oh, ow) = self.output_size((h, w));
        let mut output = Planes::for_output([n, self.channels_out(), oh, ow]);
        self.apply(&input, Channels { first: 0, channels: c }, &mut output, Placement::DENSE);
        output.into_tensor(&device)
    }
}

/// Applies a chain of convolutions to the `channels` of `input`, the last writing to `output`
/// at `placement`; the intermediate outputs come from `pool` and go back there.
pub fn apply_chain(
    units: &[&CpuConv],
    input: &Planes,
    channels: Channels,
    output: &mut Planes,
    placement: Placement,
    pool: &mut Pool,
) {
    let Some((last, first)) = units.split_last() else { return };
    // the given channels of the input, then all of each intermediate output
    fn source<'a>(current: &'a Option<Planes>, input: &'a Planes, channels: Channels) -> (&'a Planes, Channels) {
        match current {
            Some(planes) => (planes, Channels { first: 0, channels: planes.shape[1] }),
            None => (input, channels),
        }
    }
    let mut current: Option<Planes> = None;
    for unit in first {
        let (source, read) = source(&current, input, channels);
        let [n, _, h, w] = source.shape;
        let (oh, ow) = unit.output_size((h, w));
        let mut next = pool.planes([n, unit.channels_out(), oh, ow]);
        unit.apply(source, read, &mut next, Placement::DENSE);
        if let Some(done) = current.replace(next) {
            pool.recycle(done);
        }
    }
    let (source, read) = source(&current, input, channels);
    last.apply(source, read, output, placement);
    if let Some(done) = current {
        pool.recycle(done);
    }
}

/// As burn-flex: a matrix product is split over threads when it is large.
fn parallelism(m: usize, n: usize, k: usize) -> gemm::Parallelism {
    if m * n * k >= 192 * 192 * 192 { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None }
}

impl Pointwise {
    /// The product, written to `output` at `placement` or, with `residual`, added to it
    /// (then ReLU whatever the convolution's own setting).
    fn apply(&self, input: &Planes, channels: Channels, output: &mut Planes, placement: Placement, residual: bool) {
        let (n, c_in, plane) = (input.shape[0], input.shape[1], input.plane());
        let (m, k) = (self.bias.len(), channels.channels);
        assert_eq!(self.weight.shape(), (m, k), "1x1 weights for {k} -> {m} channels");
        if m == 0 || plane == 0 {
            return;
        }
        let product = Product { weight: &self.weight, bias: &self.bias, relu: self.relu || residual };
        for image in 0..n {
            let rhs = &input.data[(image * c_in + channels.first) * plane..][..k * plane];
            let dst_first = placement.first + placement.stride * image * m;
            let dst = &mut output.data[dst_first * plane..];
            product.write(rhs, plane, dst, placement.stride * plane, residual);
        }
    }
}

/// The matrix product that the 1x1 and banded convolutions run, chosen once per process, when
/// the first weights are packed ([`MatrixKernel::chosen`]).
///
/// Without AVX2 and FMA only the `gemm` crate runs. With them and without AVX-512, the tile:
/// in ShuffleNetV2K16's forward pass it is about 10% faster than the `gemm` crate, whose
/// sums are as fast but which adds the bias and ReLU in a second pass over the result and
/// does not fetch the rows ahead. With AVX-512 both run 16 lanes wide, in tiles of the same
/// shape, and which is faster depends on the CPU and on what the `gemm` crate's blocking does
/// with its caches. So there the two race on one core, on one product of the shape of
/// ShuffleNetV2K16's stage 3, and the `gemm` crate runs where it takes at most 85% of the
/// tile's time. On the AMD EPYC (Zen 5, two 512-bit FMA units) of the development machine the
/// two took 2.8 ms each there, and ShuffleNetV2K16's pass at 481x641 on 2 threads was 1.11x
/// as fast with the tile (8 paired passes), whose 1x1 convolutions also write their channels
/// where the shuffle puts them (with an 8-lane tile only, the race chose the `gemm` crate
/// there).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatrixKernel {
    /// pifpaf's register tile (the `matmul` module), 8 lanes wide with AVX2 + FMA, 16 with
    /// AVX-512: bias, ReLU and residual stored with each tile.
    Tile,
    /// The `gemm` crate (its AVX-512, AVX2 or SSE kernels, whichever the CPU has), then one
    /// pass for the bias and ReLU.
    Gemm,
}

/// How much faster than the tile the `gemm` crate must be in [`MatrixKernel::race`] to run
/// instead (its time at most this share of the tile's), so that two kernels about as fast
/// do not swap from one process to the next.
const RACE_MARGIN: f64 = 0.85;

impl MatrixKernel {
    /// The kernel of this process (decided at the first call: see [`MatrixKernel`]).
    pub fn chosen() -> Self {
        static CHOSEN: std::sync::OnceLock<MatrixKernel> = std::sync::OnceLock::new();
        *CHOSEN.get_or_init(|| Self::choose(CpuSimd::detect(), Self::race))
    }

    /// The kernel for a CPU with `simd`, where `race` gives the seconds of the tile and of the
    /// `gemm` crate on one product (called only with AVX-512).
    fn choose(simd: CpuSimd, race: impl FnOnce() -> (f64, f64)) -> Self {
        match simd {
            CpuSimd::Other => Self::Gemm,
            CpuSimd::Avx2Fma => Self::Tile,
            CpuSimd::Avx512 => {
                let (tile, gemm) = race();
                if gemm <= tile * RACE_MARGIN { Self::Gemm } else { Self::Tile }
            }
        }
    }

    /// The fastest of three alternated runs of each kernel, in seconds, on one core: a
    /// product of the shape of ShuffleNetV2K16's stage 3 (348 channels in and out) over 2048
    /// pixels (0.5 GFLOP), with bias and ReLU. It runs on a thread of its own in a pool of
    /// one thread, so that the caller (a rayon task, say) takes on no other task meanwhile,
    /// none that might ask for the kernel while it is being chosen. Only on a CPU with AVX2
    /// and FMA.
    fn race() -> (f64, f64) {
        let body = || {
            let (m, k, n) = (348, 348, 2048);
            let weight: Vec<f32> = (0..m * k).map(|i| (i % 97) as f32 / 97.0 - 0.5).collect();
            let rhs: Vec<f32> = (0..k * n).map(|i| (i % 89) as f32 / 89.0 - 0.5).collect();
            let bias = vec![0.25; m];
            let kernels = [
                Weights::Packed(matmul::PackedWeights::new(&weight, m, k)),
                Weights::RowMajor { values: weight, m, k },
            ];
            let mut dst = vec![0.0; m * n];
            let mut fastest = [f64::INFINITY; 2];
            for _ in 0..3 {
                for (weights, fastest) in kernels.iter().zip(&mut fastest) {
                    let start = std::time::Instant::now();
                    Product { weight: weights, bias: &bias, relu: true }.write(&rhs, n, &mut dst, n, false);
                    *fastest = fastest.min(start.elapsed().as_secs_f64());
                }
            }
            (fastest[0], fastest[1])
        };
        let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().ok();
        let raced = std::thread::scope(|scope| {
            let racer = std::thread::Builder::new().name("pifpaf-kernel-race".into());
            let racer = racer.spawn_scoped(scope, || one_thread.map(|pool| pool.install(body))).ok()?;
            racer.join().ok().flatten()
        });
        // where no thread could be had for it, the tile
        raced.unwrap_or((0.0, f64::INFINITY))
    }
}

impl std::fmt::Display for MatrixKernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Tile => match matmul::Isa::widest() {
                Some(matmul::Isa::Avx512) => "the AVX-512 tile",
                _ => "the AVX2 + FMA tile",
            },
            Self::Gemm => "the gemm crate",
        })
    }
}

/// What the CPU offers the matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CpuSimd {
    /// AVX-512 (F), with AVX2 and FMA.
    Avx512,
    /// AVX2 and FMA, no AVX-512.
    Avx2Fma,
    /// Neither AVX2 nor FMA (or not x86-64).
    Other,
}

impl CpuSimd {
    /// From the widest tile this CPU runs.
    fn detect() -> Self {
        match matmul::Isa::widest() {
            None => Self::Other,
            Some(matmul::Isa::Avx2) => Self::Avx2Fma,
            Some(matmul::Isa::Avx512) => Self::Avx512,
        }
    }
}

/// A convolution's `m x k` weights as the matrix product takes them: packed once for the
/// register tile ([`matmul`]), or row-major for the `gemm` crate, whichever
/// [`MatrixKernel::chosen`] runs.
#[derive(Debug, Clone, PartialEq)]
enum Weights {
    Packed(matmul::PackedWeights),
    RowMajor { values: Vec<f32>, m: usize, k: usize },
}

impl Weights {
    fn new(weight: &[f32], m: usize, k: usize) -> Self {
        assert_eq!(weight.len(), m * k, "{m} x {k} weights");
        match MatrixKernel::chosen() {
            MatrixKernel::Tile => Self::Packed(matmul::PackedWeights::new(weight, m, k)),
            MatrixKernel::Gemm => Self::RowMajor { values: weight.to_vec(), m, k },
        }
    }

    /// `(m, k)`.
    fn shape(&self) -> (usize, usize) {
        match self {
            Self::Packed(packed) => packed.shape(),
            Self::RowMajor { m, k, .. } => (*m, *k),
        }
    }
}

/// `weight` (`m x k`) times a matrix of `k` rows, plus `bias` (`m` values), then ReLU if
/// `relu`.
struct Product<'a> {
    weight: &'a Weights,
    bias: &'a [f32],
    relu: bool,
}

impl Product<'_> {
    /// The product with `rhs` (`k` rows of `columns` values) written to, or with `residual`
    /// added to, the first `columns` values of `m` rows of `dst`, `row_stride` apart.
    fn write(&self, rhs: &[f32], columns: usize, dst: &mut [f32], row_stride: usize, residual: bool) {
        let m = self.bias.len();
        let (rows, k) = self.weight.shape();
        assert_eq!(rows, m);
        assert_eq!(rhs.len(), k * columns);
        if m == 0 || columns == 0 {
            return;
        }
        assert!(row_stride >= columns && dst.len() >= row_stride * (m - 1) + columns);
        let values = match self.weight {
            Weights::Packed(packed) => {
                let epilogue = matmul::Epilogue { bias: self.bias, residual, relu: self.relu };
                return matmul::product(packed, rhs, columns, dst, row_stride, epilogue);
            }
            Weights::RowMajor { values, .. } => values,
        };
        if k == 0 {
            if !residual {
                dst.chunks_mut(row_stride).take(m).for_each(|row| row[..columns].fill(0.0));
            }
        } else {
            // SAFETY: the destination holds `m` rows of `columns` values `row_stride` apart,
            // the weights `m x k` values and `rhs` `k` rows of `columns` values, as checked
            // above; the three do not overlap (`dst` is borrowed mutably, the others not).
            unsafe {
                gemm::gemm(
                    m,
                    columns,
                    k,
                    dst.as_mut_ptr(),
                    1,
                    row_stride as isize,
                    residual,
                    values.as_ptr(),
                    1,
                    k as isize,
                    rhs.as_ptr(),
                    1,
                    columns as isize,
                    if residual { 1.0 } else { 0.0 },
                    1.0,
                    false,
                    false,
                    false,
                    parallelism(m, columns, k),
                );
            }
        }
        dst.par_chunks_mut(row_stride).take(m).zip(self.bias).for_each(|(row, &bias)| {
            bias_relu(&mut row[..columns], bias, self.relu);
        });
    }
}

/// Values of gathered kernel taps in one band of a [`Dense`] convolution (4 MiB): bands of
/// output rows are as tall as this allows, one row at least.
const BAND_VALUES: usize = 1 << 20;

impl Dense {
    /// Per image: the input planes copied with their padding in phases (in
    /// parallel), then, band of output rows by band, the taps gathered (row `(channel, ky,
    /// kx)` of the band's matrix: for each output row of the band, a contiguous run of the
    /// phased copy) and multiplied by the weights straight into the output planes, written or,
    /// with `residual`, added to; then the bias and ReLU (with `residual` always).
    fn apply(&self, input: &Planes, channels: Channels, output: &mut Planes, placement: Placement, residual: bool) {
        let (n, c_in, plane) = (input.shape[0], input.shape[1], input.plane());
        let (m, c) = (self.bias.len(), channels.channels);
        let window = self.window;
        let [kh, kw] = window.kernel;
        let taps = kh * kw;
        let k = c * taps;
        assert_eq!(self.weight.shape(), (m, k), "{kh}x{kw} weights for {c} -> {m} channels");
        let size = (input.shape[2], input.shape[3]);
        let (oh, ow) = (output.shape[2], output.shape[3]);
        let out_plane = oh * ow;
        if m == 0 || out_plane == 0 {
            return;
        }
        let phased_size = window.phased_size(size);
        let phased_len = window.phased_len(size);
        let band_rows = (BAND_VALUES / (k * ow).max(1)).clamp(1, oh);
        // the padding stays zero from image to image: only the planes' values are rewritten
        let mut phased = vec![0.0f32; c * phased_len];
        let mut band = vec![0.0f32; k * band_rows * ow];
        let product = Product { weight: &self.weight, bias: &self.bias, relu: self.relu || residual };
        for image in 0..n {
            let planes = &input.data[(image * c_in + channels.first) * plane..][..c * plane];
            phased
                .par_chunks_mut(phased_len.max(1))
                .zip(planes.par_chunks(plane.max(1)))
                .for_each(|(phased, plane)| window.phase_plane(plane, size, phased));
            let dst_first = (placement.first + placement.stride * image * m) * out_plane;
            for y0 in (0..oh).step_by(band_rows) {
                let rows = band_rows.min(oh - y0);
                let columns = rows * ow;
                let band = &mut band[..k * columns];
                band.par_chunks_mut(columns).enumerate().for_each(|(row, gathered)| {
                    let (channel, tap) = (row / taps, row % taps);
                    let source = &phased[channel * phased_len..][..phased_len];
                    let start = window.tap_start((tap / kw, tap % kw), phased_size);
                    for (y, run) in (y0..).zip(gathered.chunks_exact_mut(ow)) {
                        let at = start + y * phased_size.1;
                        run.copy_from_slice(&source[at..at + ow]);
                    }
                });
                let dst = &mut output.data[dst_first + y0 * ow..];
                product.write(band, columns, dst, placement.stride * out_plane, residual);
            }
        }
    }
}

/// `v + bias`, then ReLU if `relu`, in place.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn bias_relu(row: &mut [f32], bias: f32, relu: bool) {
    if relu {
        row.iter_mut().for_each(|v| *v = (*v + bias).max(0.0));
    } else {
        row.iter_mut().for_each(|v| *v += bias);
    }
}

impl Depthwise {
    fn apply(&self, input: &Planes, channels: Channels, output: &mut Planes, placement: Placement) {
        let (n, c_in, c) = (input.shape[0], input.shape[1], self.bias.len());
        assert_eq!(channels.channels, c, "depth-wise convolution of {c} channels");
        let out_plane = output.plane();
        if out_plane == 0 {
            return;
        }
        let placed = output.data[placement.first * out_plane..].chunks_mut(placement.stride * out_plane);
        let written = placed.take(n * c).map(|planes| &mut planes[..out_plane]).collect();
        self.apply_to(input, |index| (index / c) * c_in + channels.first + index % c, written);
    }

    /// The convolution of input plane `plane(index)` (of `input`'s planes, counted over the
    /// images) to `written[index]`, each of `written` being channel `index % channels` of an
    /// image.
    fn apply_to(&self, input: &Planes, plane: impl Fn(usize) -> usize + Sync, written: Vec<&mut [f32]>) {
        let c = self.bias.len();
        let size = (input.shape[2], input.shape[3]);
        let (oh, ow) = self.window.output_size(size);
        let input_plane = |index: usize| &input.data[plane(index) * input.plane()..][..input.plane()];
        let planes = written.len();
        written.into_par_iter().enumerate().for_each(|(index, out)| {
            DEPTHWISE_SCRATCH.with_borrow_mut(|scratch| {
                let (phased, sums) = scratch.prepare(self.window, size, oh);
                let plane = PlaneIo { input: input_plane(index), size, output: out, ow };
                // a thread's planes mostly follow one another (rayon splits the range)
                let next = (index + 1 < planes).then(|| input_plane(index + 1));
                depthwise_plane(self, index % c, plane, next, phased, sums);
            })
        });
    }
}

/// One plane a depth-wise convolution reads, of `size`, and the one it writes, `ow` wide.
struct PlaneIo<'a> {
    input: &'a [f32],
    size: (usize, usize),
    output: &'a mut [f32],
    ow: usize,
}

thread_local! {
    /// Each thread's depth-wise buffers, kept from plane to plane and layer to layer.
    static DEPTHWISE_SCRATCH: std::cell::RefCell<DepthwiseScratch> =
        std::cell::RefCell::new(DepthwiseScratch::default());
}

/// A thread's depth-wise buffers, zeroed only where the planes' window or size changes.
#[derive(Debug, Default)]
struct DepthwiseScratch {
    /// The window and input size that `phased` is laid out for.
    layout: Option<(Window, (usize, usize))>,
    /// The phased copy of the input plane ([`Window`]): its padding stays zero from plane to
    /// plane of one layout. A phase row and a [`CHUNK`] more values: the last chunk of the
    /// output reads that far.
    phased: Vec<f32>,
    /// The sums of every phase-wide output row, a whole number of chunks.
    sums: Vec<f32>,
}

impl DepthwiseScratch {
    /// The phased copy and the sums for `(h, w)` input planes through `window` and `oh` output
    /// rows: the phased copy zeroed where the layout changes.
    fn prepare(&mut self, window: Window, size: (usize, usize), oh: usize) -> (&mut [f32], &mut [f32]) {
        let width = window.phased_size(size).1;
        let phased = window.phased_len(size) + width + CHUNK;
        let sums = (oh * width).next_multiple_of(CHUNK);
        if self.layout != Some((window, size)) {
            self.phased.clear();
            self.phased.resize(phased, 0.0);
            self.layout = Some((window, size));
        }
        if self.sums.len() < sums {
            self.sums.resize(sums, 0.0);
        }
        (&mut self.phased[..phased], &mut self.sums[..sums])
    }
}

/// Output values summed in registers at a time.
const CHUNK: usize = 64;

/// The depth-wise convolution of one plane of `channel`, compiled for the best SIMD
/// instructions at hand. The plane is first copied into its phased copy ([`Window`]), then
/// the whole output plane is summed as one flat run: every output row together with the
/// `phase width - ow` columns after it, which are of no use, so that every chunk of
/// [`CHUNK`] values, however narrow the plane, starts at the bias and sums the taps (kernel
/// row, then column) in registers, with fused multiply-adds where the CPU has them; then the
/// output rows are copied out. (Row by row, a plane 21 wide would have summed 32 columns,
/// the last 16 with too few registers to hide the latency of the additions.) Meanwhile the
/// `next` plane's input is fetched into the cache, a part with each chunk: its first reads
/// would wait on the memory otherwise (with this and the buffers kept by each thread, the
/// stride-2 layers of ShuffleNetV2K16 ran 1.2–1.4x as fast, the stride-1 ones 1.0–1.1x).
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn depthwise_plane(
    conv: &Depthwise,
    channel: usize,
    plane: PlaneIo,
    next: Option<&[f32]>,
    phased: &mut [f32],
    sums: &mut [f32],
) {
    let window = conv.window;
    let [kh, kw] = window.kernel;
    let phased_size = window.phased_size(plane.size);
    window.phase_plane(plane.input, plane.size, phased);
    let fused = multiversion::target::target_cfg_f!(target_feature = "fma");
    let weights = &conv.weight[channel * kh * kw..][..kh * kw];
    let bias = conv.bias[channel];
    // per tap (kernel row, then column): its weight and where its run starts
    let taps: Vec<(f32, usize)> = (0..kh)
        .flat_map(|ky| (0..kw).map(move |kx| (ky, kx)))
        .map(|(ky, kx)| (weights[ky * kw + kx], window.tap_start((ky, kx), phased_size)))
        .collect();
    // the next plane's input fetched into the cache a part with each chunk, while the
    // chunks are summed (its copy would wait on the memory otherwise)
    let chunks = sums.len() / CHUNK;
    let ahead = next.map_or(0, |next| next.len().div_ceil(chunks.max(1)));
    for (i, chunk) in sums.chunks_exact_mut(CHUNK).enumerate() {
        if let Some(next) = next {
            fetch(next.get(i * ahead..((i + 1) * ahead).min(next.len())).unwrap_or_default());
        }
        let sums = sum_taps(phased, taps.iter().copied(), i * CHUNK, bias, conv.relu, fused);
        chunk.copy_from_slice(&sums);
    }
    for (row, sums) in plane.output.chunks_exact_mut(plane.ow).zip(sums.chunks(phased_size.1)) {
        row.copy_from_slice(&sums[..plane.ow]);
    }
}

/// `bias + sum of weight * run[x0..x0 + CHUNK]` over the taps' `(weight, run start)`, then ReLU
/// if `relu`: a chunk of a depth-wise convolution's flat output plane, summed in registers,
/// with fused multiply-adds if `fused` (a constant of the caller's target: without FMA
/// instructions `mul_add` would call the C library).
#[inline(always)]
fn sum_taps(
    phased: &[f32],
    runs: impl Iterator<Item = (f32, usize)>,
    x0: usize,
    bias: f32,
    relu: bool,
    fused: bool,
) -> [f32; CHUNK] {
    let mut sum = [bias; CHUNK];
    for (weight, first) in runs {
        let run: &[f32; CHUNK] = phased[first + x0..].first_chunk().expect("the phased copy holds every run");
        for j in 0..CHUNK {
            sum[j] = if fused { weight.mul_add(run[j], sum[j]) } else { sum[j] + weight * run[j] };
        }
    }
    if relu {
        sum.iter_mut().for_each(|v| *v = v.max(0.0));
    }
    sum
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::Conv2d;
    use burn::tensor::activation::relu;

    use super::*;

    fn value(i: usize) -> f32 {
        ((i * 7919 % 1000) as f32 / 500.0) - 1.0
    }

    /// burn's convolution of `x`, then ReLU.
    fn burn_conv(weight: &[f32], bias: &[f32], x: &Planes, groups: usize, k: usize, s: usize, p: usize) -> Planes {
        burn_conv_relu(weight, bias, x, groups, [k, k], [s, s], [p, p], true)
    }

    /// burn's convolution of `x`, then ReLU if `relu`.
    #[allow(clippy::too_many_arguments)]
    fn burn_conv_relu(
        weight: &[f32],
        bias: &[f32],
        x: &Planes,
        groups: usize,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        relu_after: bool,
    ) -> Planes {
        let device = Device::flex();
        let c_out = bias.len();
        let c_in = x.shape[1];
        let conv = Conv2d {
            weight: Param::from_tensor(Tensor::from_data(
                TensorData::new(weight.to_vec(), [c_out, c_in / groups, kernel[0], kernel[1]]),
                &device,
            )),
            bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(bias.to_vec(), [c_out]), &device))),
            stride,
            kernel_size: kernel,
            dilation: [1, 1],
            groups,
            padding: PaddingConfig2d::Explicit(padding[0], padding[1], padding[0], padding[1]),
        };
        let y = conv.forward(x.clone().into_tensor(&device));
        Planes::from_tensor(if relu_after { relu(y) } else { y })
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    /// A pool hands out a buffer of the asked length where it has one, and keeps at most
    /// `POOL_BUFFERS`, the largest.
    #[test]
    fn pools_reuse_buffers_of_the_same_length_and_keep_few() {
        let mut pool = Pool::default();
        let (small, large) = (pool.planes([1, 2, 3, 4]), pool.planes([1, 4, 5, 6]));
        let large_at = large.data.as_ptr();
        pool.recycle(small);
        pool.recycle(large);
        let again = pool.planes([2, 2, 5, 6]);
        assert_eq!((again.data.as_ptr(), again.data.len()), (large_at, 120));
        pool.recycle(again);
        for c in 1..=2 * POOL_BUFFERS {
            pool.recycle(Planes::for_output([1, c, 1, 1]));
        }
        assert_eq!(pool.0.len(), POOL_BUFFERS);
        assert!(pool.0.iter().all(|buffer| buffer.capacity() > POOL_BUFFERS), "the largest are kept");
    }

    /// A buffer handed to a shorter use and then a longer one again keeps what the first use
    /// wrote (it is not zeroed again), and only memory never written comes zeroed.
    #[test]
    fn pools_zero_only_memory_never_written() {
        let mut pool = Pool::default();
        let mut long = pool.planes([1, 1, 10, 10]);
        long.data.fill(7.0);
        let at = long.data.as_ptr();
        pool.recycle(long);
        let short = pool.planes([1, 1, 2, 5]);
        assert_eq!((short.data.as_ptr(), short.data.len(), short.data.written()), (at, 10, 100));
        pool.recycle(short);
        let again = pool.planes([1, 1, 10, 10]);
        assert_eq!((again.data.as_ptr(), again.data.len()), (at, 100));
        assert!(again.data.iter().all(|&v| v == 7.0), "not zeroed again");
        pool.recycle(again);
        let longer = pool.planes([1, 1, 10, 12]);
        assert!(longer.data[..100].iter().all(|&v| v == 7.0) && longer.data[100..].iter().all(|&v| v == 0.0));
        assert_eq!(longer.data.clone().into_vec().len(), 120);
    }

    /// The `gemm` crate's product and, where the CPU has AVX2 + FMA, the tile's give the sums
    /// of the products, written and added to a residual, with and without ReLU, for every
    /// size around the register tile's and the blocks' edges, and in groups of rows (the last
    /// two).
    #[test]
    fn both_matrix_products_give_the_sums() {
        for (m, k, n) in [
            (1, 1, 1),
            (6, 16, 16),
            (7, 3, 17),
            (13, 70, 45),
            (13, 300, 70),
            (5, 0, 9),
            (12, 513, 33),
            (2, 257, 130),
            (131, 1000, 21),
            (97, 40, 200),
        ] {
            let row_stride = n + 2;
            let weight: Vec<f32> = (0..m * k).map(|i| value(i * 31 + 5)).collect();
            let rhs: Vec<f32> = (0..k * n).map(|i| value(i * 13 + 1)).collect();
            let bias: Vec<f32> = (0..m).map(|i| value(i * 7 + 3)).collect();
            let initial: Vec<f32> = (0..m * row_stride).map(|i| value(i * 17 + 11)).collect();
            let row_major = Weights::RowMajor { values: weight.clone(), m, k };
            let packed =
                matmul::Isa::widest().is_some().then(|| Weights::Packed(matmul::PackedWeights::new(&weight, m, k)));
            for weights in [Some(&row_major), packed.as_ref()].into_iter().flatten() {
                for (residual, relu) in [(false, false), (false, true), (true, true)] {
                    let mut dst = initial.clone();
                    Product { weight: weights, bias: &bias, relu }.write(&rhs, n, &mut dst, row_stride, residual);
                    for (i, (row, before)) in dst.chunks(row_stride).zip(initial.chunks(row_stride)).enumerate() {
                        assert_eq!(row[n..], before[n..], "columns past the end are kept");
                        for (j, &got) in row[..n].iter().enumerate() {
                            let sum: f64 =
                                (0..k).map(|p| f64::from(weight[i * k + p]) * f64::from(rhs[p * n + j])).sum();
                            let mut expected =
                                sum + f64::from(bias[i]) + if residual { f64::from(before[j]) } else { 0.0 };
                            if relu {
                                expected = expected.max(0.0);
                            }
                            let packed = matches!(weights, Weights::Packed(_));
                            let case =
                                format!("{m}x{k}x{n} packed {packed} residual {residual} relu {relu} [{i}][{j}]");
                            let tolerance = 1e-5 * (k as f64 + 1.0);
                            assert!((f64::from(got) - expected).abs() <= tolerance, "{case}: {got} vs {expected}");
                        }
                    }
                }
            }
        }
    }

    /// Without AVX2 + FMA the `gemm` crate runs and with them the tile, neither racing; with
    /// AVX-512 the race decides, the `gemm` crate only where it wins by the margin.
    #[test]
    fn the_matrix_kernel_is_chosen_by_the_cpu_and_the_race() {
        let no_race = || -> (f64, f64) { panic!("raced without AVX-512") };
        assert_eq!(MatrixKernel::choose(CpuSimd::Other, no_race), MatrixKernel::Gemm);
        assert_eq!(MatrixKernel::choose(CpuSimd::Avx2Fma, no_race), MatrixKernel::Tile);
        assert_eq!(MatrixKernel::choose(CpuSimd::Avx512, || (1.0, 0.5)), MatrixKernel::Gemm);
        assert_eq!(MatrixKernel::choose(CpuSimd::Avx512, || (1.0, 0.9)), MatrixKernel::Tile);
        assert_eq!(MatrixKernel::choose(CpuSimd::Avx512, || (1.0, 1.2)), MatrixKernel::Tile);
        let expected = match CpuSimd::detect() {
            CpuSimd::Other => Some(MatrixKernel::Gemm),
            CpuSimd::Avx2Fma => Some(MatrixKernel::Tile),
            CpuSimd::Avx512 => None,
        };
        if let Some(expected) = expected {
            assert_eq!(MatrixKernel::chosen(), expected);
        }
        if matmul::Isa::widest().is_some() {
            let (tile, gemm) = MatrixKernel::race();
            assert!(tile > 0.0 && gemm > 0.0 && tile.is_finite() && gemm.is_finite(), "{tile} {gemm}");
            println!("race on one core: the tile {:.2} ms, the gemm crate {:.2} ms", tile * 1e3, gemm * 1e3);
        }
    }

    /// A 1x1 convolution between planes in any order (`CpuConv::apply_planes`) gives the sums
    /// of the planes it names, image by image, and leaves the other planes alone; only the
    /// tile runs it.
    #[test]
    fn pointwise_between_planes_in_any_order_gives_the_sums() {
        let (n, m, k, h, w) = (2, 13, 70, 5, 9);
        let plane = h * w;
        let weight: Vec<f32> = (0..m * k).map(|i| value(i * 31 + 5)).collect();
        let bias: Vec<f32> = (0..m).map(|i| value(i * 7 + 3)).collect();
        let row_major = CpuConv::Pointwise(Pointwise {
            weight: Weights::RowMajor { values: weight.clone(), m, k },
            bias: bias.clone(),
            relu: true,
        });
        assert!(!row_major.applies_between_planes());
        if matmul::Isa::widest().is_none() {
            return;
        }
        let conv = CpuConv::Pointwise(Pointwise {
            weight: Weights::Packed(matmul::PackedWeights::new(&weight, m, k)),
            bias: bias.clone(),
            relu: true,
        });
        assert!(conv.applies_between_planes());
        // k planes read from each image's 2k in a shuffled order, m written into its 3m
        let from: Vec<usize> = (0..k).map(|i| (i * 37 + 11) % (2 * k)).collect();
        let to: Vec<usize> = (0..m).map(|i| (i * 7 + 5) % (3 * m)).collect();
        assert!(from.iter().collect::<std::collections::HashSet<_>>().len() == k);
        assert!(to.iter().collect::<std::collections::HashSet<_>>().len() == m);
        let input =
            Planes { data: (0..n * 2 * k * plane).map(|i| value(i * 13 + 1)).collect(), shape: [n, 2 * k, h, w] };
        let mut output = Planes { data: initial_values(n * 3 * m * plane).into(), shape: [n, 3 * m, h, w] };
        conv.apply_planes(&input, &from, &mut output, &to);
        assert_planes_written(&output, &to, |image, i, got| {
            for (j, &g) in got.iter().enumerate() {
                let sum: f64 = (0..k)
                    .map(|p| {
                        f64::from(weight[i * k + p]) * f64::from(input.data[(image * 2 * k + from[p]) * plane + j])
                    })
                    .sum();
                let expected = (sum + f64::from(bias[i])).max(0.0);
                assert!((f64::from(g) - expected).abs() < 1e-4, "image {image}, row {i} [{j}]: {g} vs {expected}");
            }
        });
    }

    /// Distinct values for a convolution's output planes before it writes them.
    fn initial_values(len: usize) -> Vec<f32> {
        (0..len).map(|i| value(i * 17 + 11)).collect()
    }

    /// Each image's planes `to[i]` of `output` pass `check(image, i, plane)`, and its other
    /// planes hold what [`initial_values`] put there.
    fn assert_planes_written(output: &Planes, to: &[usize], check: impl Fn(usize, usize, &[f32])) {
        let [n, c, h, w] = output.shape;
        let (plane, initial) = (h * w, initial_values(output.data.len()));
        for image in 0..n {
            for o in 0..c {
                let at = (image * c + o) * plane;
                let got = &output.data[at..][..plane];
                match to.iter().position(|&t| t == o) {
                    None => assert_eq!(got, &initial[at..][..plane], "image {image}, plane {o} untouched"),
                    Some(i) => check(image, i, got),
                }
            }
        }
    }

    #[test]
    fn depthwise_equals_burns_convolution() {
        for (c, h, w, k, s, p) in [
            (3, 9, 11, 5, 2, 2),
            (4, 10, 12, 5, 2, 2),
            (2, 7, 8, 3, 1, 1),
            (1, 5, 5, 5, 2, 2),
            (3, 6, 13, 3, 2, 0),
            (3, 9, 11, 5, 1, 2),
            (2, 4, 3, 5, 1, 2),
            (2, 8, 9, 3, 3, 1),
            (2, 9, 70, 5, 2, 2),
            (2, 6, 67, 5, 1, 2),
            (1, 3, 100, 3, 1, 0),
        ] {
            let x = Planes { data: (0..2 * c * h * w).map(value).collect(), shape: [2, c, h, w] };
            let weight: Vec<f32> = (0..c * k * k).map(|i| value(i * 31 + 5)).collect();
            let bias: Vec<f32> = (0..c).map(|i| value(i * 13 + 1)).collect();
            let expected = burn_conv(&weight, &bias, &x, c, k, s, p);
            let conv = CpuConv::new(&weight, &bias, [c, c, c], [[k, k], [s, s], [p, p], [1, 1]], true).unwrap();
            let ours = Planes::from_tensor(conv.forward(x.clone().into_tensor(&Device::flex())));
            assert_eq!(ours.shape, expected.shape, "{c}x{h}x{w} k{k} s{s} p{p}");
            let diff = max_diff(&ours.data, &expected.data);
            assert!(diff < 1e-5, "{c}x{h}x{w} k{k} s{s} p{p}: max |diff| {diff}");
        }
    }

    /// A depth-wise convolution between planes in any order (`CpuConv::apply_planes`) equals
    /// the convolution of the planes gathered into that order, written where the table says,
    /// image by image, and leaves the other planes alone.
    #[test]
    fn depthwise_between_planes_in_any_order_equals_it_on_gathered_planes() {
        let (n, c, h, w, k) = (2, 5, 9, 11, 5);
        let x = Planes { data: (0..n * 2 * c * h * w).map(value).collect(), shape: [n, 2 * c, h, w] };
        let weight: Vec<f32> = (0..c * k * k).map(|i| value(i * 31 + 5)).collect();
        let bias: Vec<f32> = (0..c).map(|i| value(i * 13 + 1)).collect();
        let conv = CpuConv::new(&weight, &bias, [c, c, c], [[k, k], [2, 2], [2, 2], [1, 1]], true).unwrap();
        assert!(conv.applies_between_planes());
        let (from, to) = ([7, 2, 9, 0, 4], [3, 8, 0, 5, 1]);
        let plane = h * w;
        let gathered = Planes {
            data: (0..n)
                .flat_map(|image| from.iter().map(move |&f| image * 2 * c + f))
                .flat_map(|p| x.data[p * plane..][..plane].to_vec())
                .collect(),
            shape: [n, c, h, w],
        };
        let expected = Planes::from_tensor(conv.forward(gathered.into_tensor(&Device::flex())));
        let [_, _, oh, ow] = expected.shape;
        let mut output = Planes { data: initial_values(n * 2 * c * oh * ow).into(), shape: [n, 2 * c, oh, ow] };
        conv.apply_planes(&x, &from, &mut output, &to);
        assert_planes_written(&output, &to, |image, i, got| {
            assert_eq!(got, &expected.data[(image * c + i) * oh * ow..][..oh * ow], "image {image}, channel {i}");
        });
    }

    /// A 1x1 convolution of the second half of the channels, written to every other plane as
    /// a channel shuffle places it, equals burn's convolution there and leaves the other
    /// planes alone.
    #[test]
    fn pointwise_writes_its_placement() {
        let (n, c, h, w, m) = (2, 6, 5, 7, 4);
        let x = Planes { data: (0..n * c * h * w).map(value).collect(), shape: [n, c, h, w] };
        let weight: Vec<f32> = (0..m * 3).map(|i| value(i * 31 + 5)).collect();
        let bias: Vec<f32> = (0..m).map(|i| value(i * 13 + 1)).collect();
        let half = Planes {
            data: x
                .data
                .chunks_exact(h * w)
                .enumerate()
                .filter(|(i, _)| i % c >= 3)
                .flat_map(|(_, p)| p.to_vec())
                .collect(),
            shape: [n, 3, h, w],
        };
        let expected = burn_conv(&weight, &bias, &half, 1, 1, 1, 0);
        let conv = CpuConv::new(&weight, &bias, [m, 3, 1], [[1, 1], [1, 1], [0, 0], [1, 1]], true).unwrap();
        let mut output = Planes { data: vec![f32::NAN; n * 2 * m * h * w].into(), shape: [n, 2 * m, h, w] };
        conv.apply(&x, Channels { first: 3, channels: 3 }, &mut output, Placement { first: 1, stride: 2 });
        let planes: Vec<&[f32]> = output.data.chunks_exact(h * w).collect();
        let odd: Vec<f32> = planes.iter().skip(1).step_by(2).flat_map(|p| p.to_vec()).collect();
        assert!(max_diff(&odd, &expected.data) < 1e-5);
        assert!(planes.iter().step_by(2).all(|p| p.iter().all(|v| v.is_nan())));
    }

    /// Dense convolutions of every kind the networks have (ResNet's 3x3 with stride 1 and 2,
    /// its 7x7 stride-2 input conv, a 1x1 stride-2 projection, ShuffleNetV2K's 3x3 stride-2
    /// input conv) and odd ones (rectangular kernels, strides 3, no padding, kernels larger
    /// than the input) equal burn's convolution, each written to its placement.
    #[test]
    fn dense_equals_burns_convolution() {
        for (c_in, c_out, h, w, kernel, stride, padding) in [
            (5, 6, 9, 11, [3, 3], [1, 1], [1, 1]),
            (4, 7, 10, 13, [3, 3], [2, 2], [1, 1]),
            (3, 8, 17, 15, [7, 7], [2, 2], [3, 3]),
            (6, 5, 9, 10, [1, 1], [2, 2], [0, 0]),
            (3, 4, 12, 9, [3, 3], [2, 2], [1, 1]),
            (2, 3, 8, 9, [3, 5], [1, 2], [1, 2]),
            (3, 2, 11, 10, [3, 3], [3, 3], [0, 0]),
            (2, 3, 3, 2, [5, 5], [1, 1], [2, 2]),
            (1, 2, 6, 7, [2, 2], [1, 1], [0, 0]),
        ] {
            let x = Planes { data: (0..2 * c_in * h * w).map(value).collect(), shape: [2, c_in, h, w] };
            let weight: Vec<f32> = (0..c_out * c_in * kernel[0] * kernel[1]).map(|i| value(i * 31 + 5)).collect();
            let bias: Vec<f32> = (0..c_out).map(|i| value(i * 13 + 1)).collect();
            let case = format!("{c_in}->{c_out} {h}x{w} k{kernel:?} s{stride:?} p{padding:?}");
            for relu in [true, false] {
                let expected = burn_conv_relu(&weight, &bias, &x, 1, kernel, stride, padding, relu);
                let conv =
                    CpuConv::new(&weight, &bias, [c_out, c_in, 1], [kernel, stride, padding, [1, 1]], relu).unwrap();
                assert!(matches!(conv, CpuConv::Dense(_) | CpuConv::Pointwise(_)), "{case}");
                let [n, _, oh, ow] = expected.shape;
                assert_eq!(conv.output_size((h, w)), (oh, ow), "{case}");
                // the odd planes of twice the channels, the even ones left alone
                let mut output =
                    Planes { data: vec![f32::NAN; n * 2 * c_out * oh * ow].into(), shape: [n, 2 * c_out, oh, ow] };
                conv.apply(&x, Channels { first: 0, channels: c_in }, &mut output, Placement { first: 1, stride: 2 });
                let planes: Vec<&[f32]> = output.data.chunks_exact(oh * ow).collect();
                let odd: Vec<f32> = planes.iter().skip(1).step_by(2).flat_map(|p| p.to_vec()).collect();
                let diff = max_diff(&odd, &expected.data);
                assert!(diff < 1e-5, "{case}: max |diff| {diff}");
                assert!(planes.iter().step_by(2).all(|p| p.iter().all(|v| v.is_nan())), "{case}");
            }
        }
    }

    /// A band of output rows at a time: a convolution whose gathered taps exceed one band
    /// equals burn's too.
    #[test]
    fn dense_bands_cover_the_output() {
        let (c_in, c_out, h, w) = (64, 3, 70, 90);
        assert!(BAND_VALUES / (c_in * 9 * w) < h / 3, "more than three bands");
        let x = Planes { data: (0..c_in * h * w).map(value).collect(), shape: [1, c_in, h, w] };
        let weight: Vec<f32> = (0..c_out * c_in * 9).map(|i| value(i * 31 + 5) * 0.1).collect();
        let bias: Vec<f32> = (0..c_out).map(|i| value(i * 13 + 1)).collect();
        let expected = burn_conv(&weight, &bias, &x, 1, 3, 1, 1);
        let conv = CpuConv::new(&weight, &bias, [c_out, c_in, 1], [[3, 3], [1, 1], [1, 1], [1, 1]], true).unwrap();
        let ours = Planes::from_tensor(conv.forward(x.clone().into_tensor(&Device::flex())));
        let diff = max_diff(&ours.data, &expected.data);
        assert!(diff < 1e-4, "max |diff| {diff}");
    }

    /// `apply_residual` is torchvision's `relu(conv(x) + identity)`, for 1x1 and dense
    /// convolutions; a depth-wise one does not take residuals.
    #[test]
    fn residuals_are_added_before_the_relu() {
        let (n, c_in, c_out, h, w) = (2, 4, 5, 7, 6);
        let x = Planes { data: (0..n * c_in * h * w).map(value).collect(), shape: [n, c_in, h, w] };
        let identity =
            Planes { data: (0..n * c_out * h * w).map(|i| value(i * 3 + 7)).collect(), shape: [n, c_out, h, w] };
        for k in [1, 3] {
            let weight: Vec<f32> = (0..c_out * c_in * k * k).map(|i| value(i * 31 + 5)).collect();
            let bias: Vec<f32> = (0..c_out).map(|i| value(i * 13 + 1)).collect();
            let conv = burn_conv_relu(&weight, &bias, &x, 1, [k, k], [1, 1], [k / 2, k / 2], false);
            let expected: Vec<f32> =
                conv.data.iter().zip(identity.data.iter()).map(|(a, b)| (a + b).max(0.0)).collect();
            let ours = CpuConv::new(&weight, &bias, [c_out, c_in, 1], [[k, k], [1, 1], [k / 2, k / 2], [1, 1]], false)
                .unwrap();
            assert!(ours.adds_residuals());
            let mut output = identity.clone();
            ours.apply_residual(&x, Channels { first: 0, channels: c_in }, &mut output);
            let diff = max_diff(&output.data, &expected);
            assert!(diff < 1e-5, "{k}x{k}: max |diff| {diff}");
        }
        let depthwise = CpuConv::new(&[0.5; 9], &[0.0], [1, 1, 1], [[3, 3], [1, 1], [1, 1], [1, 1]], true).unwrap();
        assert!(!depthwise.adds_residuals());
    }
}
