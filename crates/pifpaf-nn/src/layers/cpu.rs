//! Convolutions with folded BatchNorm for inference on the CPU, on plain buffers of planes.
//!
//! burn-flex runs a 1x1 convolution as a matrix product into a zeroed buffer, then adds the
//! bias, then applies ReLU into a new tensor, and ShuffleNetV2K's concatenations and channel
//! shuffles copy every feature map once more. Here a 1x1 convolution is one matrix product
//! (the `gemm` crate, which burn-flex also uses) written straight to where its channels belong
//! — every other plane of a shuffled block output, say — followed by one pass that adds the bias
//! and applies ReLU; a depth-wise convolution copies each plane with its padding (split into
//! column phases for a stride), then sums the kernel taps of a chunk of output columns in
//! registers, starting at the bias, and applies ReLU on the way out. Buffers are reused from
//! layer to layer ([`Pool`]). SIMD paths are chosen at run time (`multiversion`); the
//! floating-point operations are the same on every path.

use burn::tensor::{Device, Tensor, TensorData};
use multiversion::multiversion;
use rayon::prelude::*;

use super::conv_bn::output_length;

/// A batch of feature maps `[batch, channels, height, width]` in one row-major buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct Planes {
    /// `batch * channels * height * width` values.
    pub data: Vec<f32>,
    /// `[batch, channels, height, width]`.
    pub shape: [usize; 4],
}

impl Planes {
    /// The values of a tensor (without a copy where the tensor is not shared).
    pub fn from_tensor(x: Tensor<4>) -> Self {
        let shape = x.dims();
        let data = x.into_data().try_into_vec::<f32>().expect("the network's tensors are f32");
        Self { data, shape }
    }

    /// Back to a tensor on `device`.
    pub fn into_tensor(self, device: &Device) -> Tensor<4> {
        Tensor::from_data(TensorData::new(self.data, self.shape), device)
    }

    /// Planes of `shape` whose values are all about to be written.
    fn for_output(shape: [usize; 4]) -> Self {
        Self { data: vec![0.0; shape.iter().product()], shape }
    }

    fn plane(&self) -> usize {
        self.shape[2] * self.shape[3]
    }
}

/// Buffers of finished layers, reused without clearing for the next ones: every value of a
/// layer's output is written before anything reads it, so zeroing fresh memory would be wasted.
#[derive(Debug, Default)]
pub struct Pool(Vec<Vec<f32>>);

impl Pool {
    /// Planes of `shape` (of arbitrary values) for a layer to write.
    pub fn planes(&mut self, shape: [usize; 4]) -> Planes {
        let len = shape.iter().product();
        // the smallest buffer that is large enough, else the largest
        let best = (0..self.0.len()).min_by_key(|&i| {
            let capacity = self.0[i].capacity();
            if capacity >= len { (0, capacity) } else { (1, usize::MAX - capacity) }
        });
        let mut data = best.map(|i| self.0.swap_remove(i)).unwrap_or_default();
        data.resize(len, 0.0);
        Planes { data, shape }
    }

    /// Hands `planes`' buffer back for reuse.
    pub fn recycle(&mut self, planes: Planes) {
        self.0.push(planes.data);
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
    /// `[channels_out, channels_in]` row-major.
    weight: Vec<f32>,
    bias: Vec<f32>,
    relu: bool,
}

/// A depth-wise `kh x kw` convolution with zero padding, bias and optional ReLU.
#[derive(Debug, Clone, PartialEq)]
pub struct Depthwise {
    /// `[channels, kh, kw]` row-major.
    weight: Vec<f32>,
    bias: Vec<f32>,
    kernel: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    relu: bool,
}

/// A folded convolution that runs on [`Planes`].
#[derive(Debug, Clone, PartialEq)]
pub enum CpuConv {
    /// 1x1.
    Pointwise(Pointwise),
    /// Depth-wise.
    Depthwise(Depthwise),
}

impl CpuConv {
    /// The kernel for a folded convolution of `weight` (`[out, in / groups, kh, kw]` flattened)
    /// and `bias`, if there is one for its kind: 1x1 with stride 1 and no padding, or
    /// depth-wise with dilation 1.
    pub fn new(
        weight: &[f32],
        bias: &[f32],
        [out_channels, in_channels, groups]: [usize; 3],
        [kernel, stride, padding, dilation]: [[usize; 2]; 4],
        relu: bool,
    ) -> Option<Self> {
        let bias = bias.to_vec();
        if kernel == [1, 1] && stride == [1, 1] && padding == [0, 0] && groups == 1 {
            debug_assert_eq!(weight.len(), out_channels * in_channels);
            return Some(Self::Pointwise(Pointwise { weight: weight.to_vec(), bias, relu }));
        }
        let depthwise = groups == in_channels && groups == out_channels && dilation == [1, 1];
        (depthwise && !kernel.contains(&0) && !stride.contains(&0))
            .then(|| Self::Depthwise(Depthwise { weight: weight.to_vec(), bias, kernel, stride, padding, relu }))
    }

    /// Output channels.
    pub fn channels_out(&self) -> usize {
        match self {
            Self::Pointwise(conv) => conv.bias.len(),
            Self::Depthwise(conv) => conv.bias.len(),
        }
    }

    /// The output size for an input of `(height, width)`.
    pub fn output_size(&self, (h, w): (usize, usize)) -> (usize, usize) {
        match self {
            Self::Pointwise(_) => (h, w),
            Self::Depthwise(conv) => {
                let size =
                    |i: usize, d: usize| output_length(d, conv.kernel[i], conv.stride[i], 2 * conv.padding[i], 1);
                (size(0, h), size(1, w))
            }
        }
    }

    /// Applies the convolution to the `channels` of `input` and writes the result to `output`
    /// at `placement`; `output` must hold the placed planes (of the output size) of every image.
    pub fn apply(&self, input: &Planes, channels: Channels, output: &mut Planes, placement: Placement) {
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
        match self {
            Self::Pointwise(conv) => conv.apply(input, channels, output, placement),
            Self::Depthwise(conv) => conv.apply(input, channels, output, placement),
        }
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

impl Pointwise {
    fn apply(&self, input: &Planes, channels: Channels, output: &mut Planes, placement: Placement) {
        let (n, c_in, plane) = (input.shape[0], input.shape[1], input.plane());
        let (m, k) = (self.bias.len(), channels.channels);
        assert_eq!(self.weight.len(), m * k, "1x1 weights for {k} -> {m} channels");
        if m == 0 || plane == 0 {
            return;
        }
        // As burn-flex: split the product over threads when it is large.
        let parallelism =
            if m * plane * k >= 192 * 192 * 192 { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
        for image in 0..n {
            let rhs = &input.data[(image * c_in + channels.first) * plane..][..k * plane];
            let dst_first = placement.first + placement.stride * image * m;
            let dst = &mut output.data[dst_first * plane..];
            assert!(dst.len() >= (placement.stride * (m - 1) + 1) * plane);
            // SAFETY: the destination holds `m` rows of `plane` values `stride * plane` apart,
            // the weights `m x k` values and the input `k` rows of `plane` values, as checked
            // above; the three do not overlap (`output` is borrowed mutably, the others not).
            unsafe {
                gemm::gemm(
                    m,
                    plane,
                    k,
                    dst.as_mut_ptr(),
                    1,
                    (placement.stride * plane) as isize,
                    false,
                    self.weight.as_ptr(),
                    1,
                    k as isize,
                    rhs.as_ptr(),
                    1,
                    plane as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    parallelism,
                );
            }
            dst.par_chunks_mut(placement.stride * plane).zip(&self.bias).for_each(|(row, &bias)| {
                bias_relu(&mut row[..plane], bias, self.relu);
            });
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
        let (n, c_in, plane) = (input.shape[0], input.shape[1], input.plane());
        let c = self.bias.len();
        assert_eq!(channels.channels, c, "depth-wise convolution of {c} channels");
        let size = (input.shape[2], input.shape[3]);
        let (oh, ow) = (output.shape[2], output.shape[3]);
        let out_plane = oh * ow;
        if out_plane == 0 {
            return;
        }
        let placed = &mut output.data[placement.first * out_plane..];
        placed.par_chunks_mut(placement.stride * out_plane).take(n * c).enumerate().for_each(|(index, out)| {
            let (image, channel) = (index / c, index % c);
            let source = &input.data[(image * c_in + channels.first + channel) * plane..][..plane];
            let [kh, kw] = self.kernel;
            let weights = &self.weight[channel * kh * kw..(channel + 1) * kh * kw];
            depthwise_plane(self, source, size, &mut out[..out_plane], ow, weights, self.bias[channel]);
        });
    }
}

/// Output columns summed in registers at a time (then chunks of 16, then the rest).
const CHUNK: usize = 64;

/// One depth-wise convolution of an `(h, w)` input plane into its output plane of width `ow`,
/// compiled for the best SIMD instructions at hand. The plane is first copied with its zero
/// padding and, for a column stride `s`, with each padded row split into its `s` column phases,
/// so that every kernel tap reads a contiguous run; then each chunk of output columns starts
/// at the bias and sums the taps (kernel row, then column) in registers.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn depthwise_plane(
    conv: &Depthwise,
    input: &[f32],
    (h, w): (usize, usize),
    out: &mut [f32],
    ow: usize,
    weights: &[f32],
    bias: f32,
) {
    let [kh, kw] = conv.kernel;
    let [ph, pw] = conv.padding;
    let [sy, sx] = conv.stride;
    let (padded_h, padded_w) = (h + 2 * ph, w + 2 * pw);
    // phase `r` holds padded columns `r, r + sx, ...` of every padded row
    let widths: Vec<usize> = (0..sx).map(|r| (padded_w + sx - 1 - r) / sx).collect();
    let starts: Vec<usize> =
        widths.iter().scan(0, |start, &width| Some(std::mem::replace(start, *start + padded_h * width))).collect();
    // (and 16 more values: the last columns of a row are summed as a chunk of 16 too)
    let mut padded = vec![0.0f32; padded_h * padded_w + 16];
    if sx == 1 {
        for (y, row) in input.chunks_exact(w).enumerate() {
            let at = (y + ph) * padded_w + pw;
            padded[at..at + w].copy_from_slice(row);
        }
    } else {
        // each padded row, then its phases (for stride 2 a de-interleave the compiler
        // vectorizes)
        let mut padded_row = vec![0.0f32; padded_w];
        for (y, row) in input.chunks_exact(w).enumerate() {
            padded_row[pw..pw + w].copy_from_slice(row);
            if sx == 2 {
                // phase 0 starts at 0, phase 1 at `starts[1]`
                let (phase0, phase1) = padded.split_at_mut(starts[1]);
                let even = &mut phase0[(y + ph) * widths[0]..][..widths[0]];
                let odd = &mut phase1[(y + ph) * widths[1]..][..widths[1]];
                for ((pair, e), o) in padded_row.chunks_exact(2).zip(even.iter_mut()).zip(odd.iter_mut()) {
                    (*e, *o) = (pair[0], pair[1]);
                }
                if padded_w % 2 == 1 {
                    even[widths[0] - 1] = padded_row[padded_w - 1];
                }
            } else {
                for (r, (&start, &width)) in starts.iter().zip(&widths).enumerate() {
                    let phase_row = &mut padded[start + (y + ph) * width..][..width];
                    for (p, &v) in phase_row.iter_mut().zip(padded_row.iter().skip(r).step_by(sx)) {
                        *p = v;
                    }
                }
            }
        }
    }
    // per tap (kernel row, then column): its weight, where its run starts for output column 0
    // of output row 0, and the width of its phase (output row `y` reads `sy * y` rows further)
    let taps: Vec<(f32, usize, usize)> = (0..kh)
        .flat_map(|ky| (0..kw).map(move |kx| (ky, kx)))
        .map(|(ky, kx)| {
            let width = widths[kx % sx];
            (weights[ky * kw + kx], starts[kx % sx] + ky * width + kx / sx, width)
        })
        .collect();
    for (y, out_row) in out.chunks_exact_mut(ow).enumerate() {
        let runs = taps.iter().map(|&(weight, start, width)| (weight, start + sy * y * width));
        let (wide, rest) = out_row.split_at_mut(ow / CHUNK * CHUNK);
        for (i, chunk) in wide.chunks_exact_mut(CHUNK).enumerate() {
            chunk.copy_from_slice(&sum_taps::<CHUNK>(&padded, runs.clone(), i * CHUNK, bias, conv.relu));
        }
        let (narrow, rest) = rest.split_at_mut(rest.len() / 16 * 16);
        for (i, chunk) in narrow.chunks_exact_mut(16).enumerate() {
            chunk.copy_from_slice(&sum_taps::<16>(&padded, runs.clone(), wide.len() + i * 16, bias, conv.relu));
        }
        if !rest.is_empty() {
            let sum = sum_taps::<16>(&padded, runs, ow - rest.len(), bias, conv.relu);
            rest.copy_from_slice(&sum[..rest.len()]);
        }
    }
}

/// `bias + sum of weight * run[x0..x0 + N]` over the taps' `(weight, run start)`, then ReLU if
/// `relu`: `N` output columns of a depth-wise convolution, summed in registers.
#[inline(always)]
fn sum_taps<const N: usize>(
    padded: &[f32],
    runs: impl Iterator<Item = (f32, usize)>,
    x0: usize,
    bias: f32,
    relu: bool,
) -> [f32; N] {
    let mut sum = [bias; N];
    for (weight, first) in runs {
        let run: &[f32; N] = padded[first + x0..].first_chunk().expect("the padded plane holds every run");
        for j in 0..N {
            sum[j] += weight * run[j];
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

    /// burn's convolution of a random `[2, c_in, h, w]` input.
    fn burn_conv(weight: &[f32], bias: &[f32], x: &Planes, groups: usize, k: usize, s: usize, p: usize) -> Planes {
        let device = Device::flex();
        let c_out = bias.len();
        let c_in = x.shape[1];
        let conv = Conv2d {
            weight: Param::from_tensor(Tensor::from_data(
                TensorData::new(weight.to_vec(), [c_out, c_in / groups, k, k]),
                &device,
            )),
            bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(bias.to_vec(), [c_out]), &device))),
            stride: [s, s],
            kernel_size: [k, k],
            dilation: [1, 1],
            groups,
            padding: PaddingConfig2d::Explicit(p, p, p, p),
        };
        Planes::from_tensor(relu(conv.forward(x.clone().into_tensor(&device))))
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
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
        let mut output = Planes { data: vec![f32::NAN; n * 2 * m * h * w], shape: [n, 2 * m, h, w] };
        conv.apply(&x, Channels { first: 3, channels: 3 }, &mut output, Placement { first: 1, stride: 2 });
        let planes: Vec<&[f32]> = output.data.chunks_exact(h * w).collect();
        let odd: Vec<f32> = planes.iter().skip(1).step_by(2).flat_map(|p| p.to_vec()).collect();
        assert!(max_diff(&odd, &expected.data) < 1e-5);
        assert!(planes.iter().step_by(2).all(|p| p.iter().all(|v| v.is_nan())));
    }
}
