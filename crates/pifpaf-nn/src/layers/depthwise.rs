//! Depth-wise convolutions in training on the CPU: burn-flex's forward pass and a backward pass
//! of our own.
//!
//! ShuffleNetV2K's units each have one or two depth-wise 5x5 convolutions (one group per
//! channel). burn-flex's forward pass has a depth-wise path of its own, but its backward pass
//! runs them through its generic transposed convolution and weight-gradient kernels, which a
//! `perf` profile of a ShuffleNetV2K16 training step (batch 4, 321 px) put at a fifth to a
//! third of the step, at 1–2 GFLOP/s. Here the operation is a burn backend extension,
//! [`DepthwiseBackend`]: on the `flex` device it is burn-flex's convolution, and under autodiff
//! its backward pass is [`input_gradient`] and [`weight_gradient`], which walk the phased
//! planes of the inference kernels ([`Window`]), each kernel tap one flat run over a whole
//! plane. Their share of that step fell from 18% (burn-flex's `conv_transpose3d` and the weight
//! gradient's products and transposes) to 4%; with the fused BatchNorm of
//! [`super::batch_norm`], the step went from 0.99x openpifpaf's time to 0.56–0.76x
//! (`reference/bench_train.sh`, AMD EPYC, 2 threads).

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::{ConvOptions, ModuleOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::Tensor;
use multiversion::multiversion;
use rayon::prelude::*;

use super::cpu::Window;
use super::flex_tensor;

/// A depth-wise convolution as a backend operation, so that its backward pass can be ours.
#[backend_extension(Flex, Autodiff)]
pub trait DepthwiseBackend: Backend {
    /// A depth-wise convolution without bias: `options.groups` equals the channels, and the
    /// weight is `[channels, 1, kernel_h, kernel_w]`.
    fn depthwise_conv2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, options: ConvOptions<2>) -> FloatTensor<Self>;
}

impl DepthwiseBackend for Flex {
    fn depthwise_conv2d(x: FlexTensor, weight: FlexTensor, options: ConvOptions<2>) -> FlexTensor {
        Flex::conv2d(x, weight, None, options)
    }
}

impl<C: CheckpointStrategy> DepthwiseBackend for Autodiff<Flex, C> {
    fn depthwise_conv2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, options: ConvOptions<2>) -> FloatTensor<Self> {
        match DepthwiseBackward.prepare::<C>([x.node(), weight.node()]).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let weight_state = prep.checkpoint(&weight);
                let y = Flex::depthwise_conv2d(x.into_primitive(), weight.into_primitive(), options.clone());
                prep.finish((x_state, weight_state, options), y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(Flex::depthwise_conv2d(x.into_primitive(), weight.into_primitive(), options))
            }
        }
    }
}

/// The backward pass of [`DepthwiseBackend::depthwise_conv2d`] on the `flex` device.
#[derive(Debug)]
struct DepthwiseBackward;

impl Backward<Flex, 2> for DepthwiseBackward {
    type State = (NodeId, NodeId, ConvOptions<2>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_weight] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node).to_contiguous();
        let (x_state, weight_state, options) = ops.state;
        let x = checkpointer.retrieve_node_output::<FlexTensor>(x_state).to_contiguous();
        let weight = checkpointer.retrieve_node_output::<FlexTensor>(weight_state).to_contiguous();
        let planes = DepthwiseGeometry::new(&x.layout().shape().to_vec(), &weight.layout().shape().to_vec(), &options);
        let slices = (x.as_slice::<f32>(), weight.as_slice::<f32>(), grad.as_slice::<f32>());
        // ours for f32 (what training runs in), burn-flex's generic gradients otherwise
        let ours = match (planes, slices) {
            (Some(planes), (Some(x), Some(weight), Some(grad))) => Some((planes, x, weight, grad)),
            _ => None,
        };
        if let Some(node) = node_x {
            let dx = match ours {
                Some((planes, _, weight, grad)) => {
                    flex_tensor(input_gradient(&planes, weight, grad), planes.input_shape())
                }
                None => Flex::conv2d_x_backward(x.clone(), weight.clone(), grad.clone(), options.clone()),
            };
            grads.register::<Flex>(node.id, dx);
        }
        if let Some(node) = node_weight {
            let dw = match ours {
                Some((planes, x, _, grad)) => flex_tensor(weight_gradient(&planes, x, grad), planes.weight_shape()),
                None => Flex::conv2d_weight_backward(x.clone(), weight.clone(), grad.clone(), options),
            };
            grads.register::<Flex>(node.id, dw);
        }
    }
}

/// A depth-wise convolution of `x` with `weight` (`[channels, 1, kernel_h, kernel_w]`) on the
/// CPU device, with or without autodiff: burn-flex's forward pass, and ours backward.
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`
/// - output: `[batch, channels, out_height, out_width]`
pub(crate) fn depthwise_conv2d(x: Tensor<4>, weight: Tensor<4>, options: ConvOptions<2>) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as DepthwiseBackend>::depthwise_conv2d(
        x.into_dispatch(),
        weight.into_dispatch(),
        options,
    ))
}

/// A depth-wise convolution's planes: `[batch, channels, height, width]` in, and the
/// [`Window`] (symmetric padding, dilation 1) whose phased planes the backward pass walks.
#[derive(Debug, Clone, Copy)]
struct DepthwiseGeometry {
    batch: usize,
    channels: usize,
    input: (usize, usize),
    output: (usize, usize),
    window: Window,
}

impl DepthwiseGeometry {
    /// `None` where the shapes are not a depth-wise convolution's, or the padding is uneven,
    /// or the dilation is not 1 (which the backward pass leaves to burn).
    fn new(x: &[usize], weight: &[usize], options: &ConvOptions<2>) -> Option<Self> {
        let (&[batch, channels, h, w], &[wc, 1, kh, kw]) = (x, weight) else { return None };
        let [(top, bottom), (left, right)] = options.padding;
        let depthwise = wc == channels && options.groups == channels;
        if !depthwise || top != bottom || left != right || options.dilation != [1, 1] {
            return None;
        }
        let window = Window { kernel: [kh, kw], stride: options.stride, padding: [top, left] };
        let output = window.output_size((h, w));
        Some(Self { batch, channels, input: (h, w), output, window })
    }

    fn input_shape(&self) -> [usize; 4] {
        [self.batch, self.channels, self.input.0, self.input.1]
    }

    fn weight_shape(&self) -> [usize; 4] {
        [self.channels, 1, self.window.kernel[0], self.window.kernel[1]]
    }

    fn taps(&self) -> usize {
        self.window.kernel[0] * self.window.kernel[1]
    }

    /// Where each tap's run starts in a phased plane, kernel row, then column.
    fn tap_starts(&self) -> Vec<usize> {
        let [kh, kw] = self.window.kernel;
        let size = self.window.phased_size(self.input);
        (0..kh).flat_map(|ky| (0..kw).map(move |kx| (ky, kx))).map(|tap| self.window.tap_start(tap, size)).collect()
    }

    /// A task's buffers: a phased plane (the runs of the last taps reach one phase row past
    /// its end) and an output-gradient plane with rows as wide as a phase row, whose columns
    /// past the output width hold zeros.
    fn scratch(&self) -> (Vec<f32>, Vec<f32>) {
        let width = self.window.phased_size(self.input).1;
        (vec![0.0; self.window.phased_len(self.input) + width], vec![0.0; self.output.0 * width])
    }

    /// Copies the output-gradient plane `grad` into the phase-wide rows of `wide`.
    fn widen(&self, grad: &[f32], wide: &mut [f32]) {
        let ow = self.output.1;
        let width = self.window.phased_size(self.input).1;
        for (grad, wide) in grad.chunks_exact(ow.max(1)).zip(wide.chunks_exact_mut(width)) {
            wide[..ow].copy_from_slice(grad);
        }
    }
}

/// The gradient of the input: for each tap, the phase-wide output gradient times the tap's
/// weight, summed into a phased plane at the tap's run, then copied out of the phases
/// (burn's `conv2d_x_backward` for a depth-wise convolution).
///
/// # Shapes
/// - `weight`: `[channels, 1, kernel_h, kernel_w]`, `grad`: `[batch, channels, out_h, out_w]`
/// - output: `[batch, channels, height, width]`
fn input_gradient(planes: &DepthwiseGeometry, weight: &[f32], grad: &[f32]) -> Vec<f32> {
    let ((h, w), (oh, ow), taps) = (planes.input, planes.output, planes.taps());
    let starts = planes.tap_starts();
    let mut dx = vec![0.0; planes.batch * planes.channels * h * w];
    dx.par_chunks_mut((h * w).max(1)).zip(grad.par_chunks((oh * ow).max(1))).enumerate().for_each_init(
        || planes.scratch(),
        |(phased, wide), (plane, (dx, grad))| {
            let weight = &weight[plane % planes.channels * taps..][..taps];
            planes.widen(grad, wide);
            phased.fill(0.0);
            scatter_taps(phased, wide, weight, &starts);
            planes.window.unphase_plane(phased, planes.input, dx);
        },
    );
    dx
}

/// `phased[start..] += weight * wide` for each tap's weight and run start.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn scatter_taps(phased: &mut [f32], wide: &[f32], weight: &[f32], starts: &[usize]) {
    for (&weight, &start) in weight.iter().zip(starts) {
        for (p, &g) in phased[start..][..wide.len()].iter_mut().zip(wide) {
            *p += weight * g;
        }
    }
}

/// The gradient of the weights: for each channel and tap, the sum over images of the dot
/// product of the phase-wide output gradient with the tap's run of the phased input (burn's
/// `conv2d_weight_backward` for a depth-wise convolution).
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`, `grad`: `[batch, channels, out_h, out_w]`
/// - output: `[channels, 1, kernel_h, kernel_w]`
fn weight_gradient(planes: &DepthwiseGeometry, x: &[f32], grad: &[f32]) -> Vec<f32> {
    let ((h, w), (oh, ow), taps) = (planes.input, planes.output, planes.taps());
    let starts = planes.tap_starts();
    let mut dw = vec![0.0; planes.channels * taps];
    dw.par_chunks_mut(taps).enumerate().for_each_init(
        || (planes.scratch(), vec![[0.0; LANES]; taps]),
        |((phased, wide), sums), (c, dw)| {
            sums.fill([0.0; LANES]);
            for image in 0..planes.batch {
                let plane = image * planes.channels + c;
                // the padding of `phased` stays zero: only the plane is written
                planes.window.phase_plane(&x[plane * h * w..][..h * w], planes.input, phased);
                planes.widen(&grad[plane * oh * ow..][..oh * ow], wide);
                dot_taps(phased, wide, &starts, sums);
            }
            for (d, lanes) in dw.iter_mut().zip(sums.iter()) {
                *d = lanes.iter().sum();
            }
        },
    );
    dw
}

/// Partial sums per vector lane: a dot product's terms summed in this many independent
/// accumulators, which the compiler keeps in one vector register.
const LANES: usize = 8;

/// `sums[tap] += wide . phased[start..]` lane by lane, for each tap's run start.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn dot_taps(phased: &[f32], wide: &[f32], starts: &[usize], sums: &mut [[f32; LANES]]) {
    let (wide_chunks, wide_tail) = wide.as_chunks::<LANES>();
    for (&start, lanes) in starts.iter().zip(sums.iter_mut()) {
        let (run_chunks, run_tail) = phased[start..][..wide.len()].as_chunks::<LANES>();
        for (g, r) in wide_chunks.iter().zip(run_chunks) {
            for lane in 0..LANES {
                lanes[lane] += g[lane] * r[lane];
            }
        }
        for (lane, (g, r)) in wide_tail.iter().zip(run_tail).enumerate() {
            lanes[lane] += g * r;
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Distribution, Tolerance};

    use super::*;

    /// Outputs and the gradients of input and weights equal burn's convolution's, for the
    /// strides and paddings of ShuffleNetV2K and beyond, down to a kernel that just fits, and where
    /// burn's backward pass runs instead.
    #[test]
    fn gradients_are_burns() {
        let device = Device::flex().autodiff();
        // the last two (uneven padding, dilation 2) are left to burn's backward pass
        let cases = [
            ([2, 3, 9, 11], [5, 5], [1, 1], [(2, 2), (2, 2)], [1, 1], true),
            ([2, 3, 9, 11], [5, 5], [2, 2], [(2, 2), (2, 2)], [1, 1], true),
            ([1, 4, 20, 13], [3, 5], [1, 2], [(1, 1), (0, 0)], [1, 1], true),
            ([3, 2, 12, 12], [3, 3], [2, 1], [(2, 2), (2, 2)], [1, 1], true),
            ([1, 2, 5, 6], [5, 5], [1, 1], [(0, 0), (0, 0)], [1, 1], true),
            ([1, 4, 20, 13], [3, 3], [1, 2], [(1, 0), (0, 2)], [1, 1], false),
            ([3, 2, 12, 12], [3, 3], [2, 1], [(2, 2), (2, 2)], [2, 2], false),
        ];
        for (shape, kernel, stride, padding, dilation, ours) in cases {
            let channels = shape[1];
            let options = ConvOptions::new_with_padding(stride, padding, dilation, channels);
            assert_eq!(DepthwiseGeometry::new(&shape, &[channels, 1, kernel[0], kernel[1]], &options).is_some(), ours);
            let x: Tensor<4> = Tensor::random(shape, Distribution::Normal(0.0, 1.0), &device).require_grad();
            let weight: Tensor<4> =
                Tensor::random([channels, 1, kernel[0], kernel[1]], Distribution::Normal(0.0, 1.0), &device)
                    .require_grad();
            let ours = depthwise_conv2d(x.clone(), weight.clone(), options.clone());
            let theirs = burn::tensor::module::conv2d(x.clone(), weight.clone(), None, options.clone());
            assert_eq!(ours.dims(), theirs.dims(), "{shape:?} {options:?}");
            ours.to_data().assert_approx_eq::<f32>(&theirs.to_data(), Tolerance::absolute(1e-5));
            let upstream: Tensor<4> = Tensor::random(ours.dims(), Distribution::Normal(0.0, 1.0), &device);
            let gradients = |y: Tensor<4>| {
                let grads = (y * upstream.clone()).sum().backward();
                [x.grad(&grads).unwrap().into_data(), weight.grad(&grads).unwrap().into_data()]
            };
            let [ours, theirs] = [gradients(ours), gradients(theirs)];
            for (ours, theirs) in ours.iter().zip(&theirs) {
                ours.assert_approx_eq::<f32>(theirs, Tolerance::absolute(1e-4));
                assert!(ours.iter::<f32>().any(|v| v != 0.0), "{shape:?} {options:?}: all-zero gradient");
            }
        }
    }

    /// On the device without autodiff the operation is burn-flex's convolution.
    #[test]
    fn forward_without_autodiff() {
        let device = Device::flex();
        let options = ConvOptions::new([2, 2], [2, 2], [1, 1], 3);
        let x: Tensor<4> = Tensor::random([1, 3, 8, 8], Distribution::Normal(0.0, 1.0), &device);
        let weight: Tensor<4> = Tensor::random([3, 1, 5, 5], Distribution::Normal(0.0, 1.0), &device);
        let ours = depthwise_conv2d(x.clone(), weight.clone(), options.clone());
        let theirs = burn::tensor::module::conv2d(x, weight, None, options);
        assert_eq!(ours.into_data(), theirs.into_data());
    }
}
