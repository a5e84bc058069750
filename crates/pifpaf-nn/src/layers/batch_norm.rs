//! BatchNorm in training on the CPU, with the ReLU that follows it, as one operation forward
//! and one backward.
//!
//! burn's BatchNorm in training (`batch_norm_train` and its backward pass, written with tensor
//! operations) swaps the batch and channel axes of its input, and of the centred squares, the
//! output gradient and its product with the normalized input, with a copy each, and runs about
//! ten more passes over the activation; the ReLU after it is two more (forward and backward).
//! Here the statistics are summed over each channel's planes where they lie, the output and
//! its ReLU are written in one pass, and the backward pass is one pass of sums per channel and
//! one of input gradients: [`BatchNormReluBackend::batch_norm_relu_train`], a burn backend
//! extension on the `flex` device, with its own backward pass under autodiff. In a
//! ShuffleNetV2K16 training step (batch 4, 321 px) the transposes (burn-flex's `copy_2d_tiled`,
//! 9% of the step after [`super::depthwise`]) are gone, and these kernels take 6%.
//!
//! The running statistics of every training BatchNorm ([`batch_norm_train`], on every device)
//! are updated as PyTorch's are, the variance unbiased; burn's `BatchNorm` keeps the biased one.

use std::ops::Range;

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::BatchNorm;
use burn::tensor::{DType, Tensor};
use multiversion::multiversion;
use rayon::prelude::*;

use super::flex_tensor;

/// BatchNorm with the batch's statistics, then a ReLU where asked, as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait BatchNormReluBackend: Backend {
    /// `(output, mean, variance)`: the output `relu?((x - mean) / sqrt(variance + epsilon) *
    /// gamma + beta)` with the mean and biased variance of each channel over the batch and the
    /// planes (what burn's `batch_norm_train` returns).
    fn batch_norm_relu_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

impl BatchNormReluBackend for Flex {
    fn batch_norm_relu_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
        relu: bool,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let forward = Forward::new(&x, &gamma, &beta, epsilon, relu);
        (forward.output, forward.mean, forward.variance)
    }
}

impl<C: CheckpointStrategy> BatchNormReluBackend for Autodiff<Flex, C> {
    fn batch_norm_relu_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let prep = BatchNormReluBackward.prepare::<C>([x.node(), gamma.node(), beta.node()]).compute_bound().stateful();
        let forward = Forward::new(x.primitive(), gamma.primitive(), beta.primitive(), epsilon, relu);
        let statistics = (Self::from_inner(forward.mean.clone()), Self::from_inner(forward.variance.clone()));
        let output = match prep {
            OpsKind::Tracked(mut prep) => {
                let state = State {
                    x: prep.checkpoint(&x),
                    gamma: prep.checkpoint(&gamma),
                    mean: forward.mean,
                    inv_std: forward.inv_std,
                    output: relu.then(|| forward.output.clone()),
                };
                prep.finish(state, forward.output)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward.output),
        };
        (output, statistics.0, statistics.1)
    }
}

/// The forward pass's results: the output, the statistics, and `1 / sqrt(variance + epsilon)`
/// per channel for the backward pass.
struct Forward {
    output: FlexTensor,
    mean: FlexTensor,
    variance: FlexTensor,
    inv_std: Vec<f32>,
}

impl Forward {
    fn new(x: &FlexTensor, gamma: &FlexTensor, beta: &FlexTensor, epsilon: f64, relu: bool) -> Self {
        let x = x.to_contiguous();
        let (gamma, beta) = (gamma.to_contiguous(), beta.to_contiguous());
        let planes = ChannelPlanes::of(&x);
        let (x, gamma, beta) = (f32s(&x), f32s(&gamma), f32s(&beta));
        let (mean, variance): (Vec<f32>, Vec<f32>) = (0..planes.channels)
            .into_par_iter()
            .map(|c| {
                let mean = planes.channel(c).map(|at| sum(&x[at]) as f64).sum::<f64>() / planes.count() as f64;
                let squares = planes.channel(c).map(|at| centred_squares(&x[at], mean as f32) as f64);
                (mean as f32, (squares.sum::<f64>() / planes.count() as f64) as f32)
            })
            .unzip();
        let inv_std: Vec<f32> = variance.iter().map(|&v| 1.0 / (v as f64 + epsilon).sqrt() as f32).collect();
        let mut output = vec![0.0; x.len()];
        output.par_chunks_mut(planes.plane).zip(x.par_chunks(planes.plane)).enumerate().for_each(|(p, (y, x))| {
            let c = p % planes.channels;
            let scale = gamma[c] * inv_std[c];
            normalize_plane(x, y, scale, beta[c] - mean[c] * scale, relu);
        });
        let channels = [planes.channels];
        Self {
            output: flex_tensor(output, planes.shape.clone()),
            mean: flex_tensor(mean, channels.to_vec()),
            variance: flex_tensor(variance, channels.to_vec()),
            inv_std,
        }
    }
}

/// The backward pass of [`BatchNormReluBackend::batch_norm_relu_train`] on the `flex` device.
#[derive(Debug)]
struct BatchNormReluBackward;

/// What the backward pass keeps: the input and gamma, the batch's mean and `1 / sqrt(variance
/// + epsilon)`, and where a ReLU followed, the output (whose zeros stop the gradient).
#[derive(Debug, Clone)]
struct State {
    x: NodeId,
    gamma: NodeId,
    mean: FlexTensor,
    inv_std: Vec<f32>,
    output: Option<FlexTensor>,
}

impl Backward<Flex, 3> for BatchNormReluBackward {
    type State = State;

    fn backward(self, ops: Ops<State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node).to_contiguous();
        let State { x, gamma, mean, inv_std, output } = ops.state;
        let x = checkpointer.retrieve_node_output::<FlexTensor>(x).to_contiguous();
        let gamma = checkpointer.retrieve_node_output::<FlexTensor>(gamma).to_contiguous();
        let output = output.map(|y| y.to_contiguous());
        let planes = ChannelPlanes::of(&x);
        let (x, grad, gamma, mean) = (f32s(&x), f32s(&grad), f32s(&gamma), f32s(&mean));
        let output = output.as_ref().map(f32s);
        // per channel: the sums of the gradient past the ReLU, and of it times the normalized input
        let (beta_grad, gamma_grad): (Vec<f32>, Vec<f32>) = (0..planes.channels)
            .into_par_iter()
            .map(|c| {
                let (mut dy, mut dy_x) = (0.0f64, 0.0f64);
                for at in planes.channel(c) {
                    let y = output.map(|o| &o[at.clone()]);
                    let (a, b) = gradient_sums(&x[at.clone()], &grad[at], y, mean[c]);
                    (dy, dy_x) = (dy + a as f64, dy_x + b as f64);
                }
                (dy as f32, (dy_x * inv_std[c] as f64) as f32)
            })
            .unzip();
        if let Some(node) = node_x {
            let count = planes.count() as f32;
            let mut dx = vec![0.0; x.len()];
            dx.par_chunks_mut(planes.plane).enumerate().for_each(|(p, dx)| {
                let c = p % planes.channels;
                let at = p * planes.plane..(p + 1) * planes.plane;
                let coefficients = InputGradient {
                    mean: mean[c],
                    inv_std: inv_std[c],
                    scale: gamma[c] * inv_std[c],
                    mean_grad: beta_grad[c] / count,
                    mean_grad_x: gamma_grad[c] / count,
                };
                let y = output.map(|o| &o[at.clone()]);
                input_gradient_plane(&x[at.clone()], &grad[at], y, dx, coefficients);
            });
            grads.register::<Flex>(node.id, flex_tensor(dx, planes.shape.clone()));
        }
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, flex_tensor(gamma_grad, vec![planes.channels]));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, flex_tensor(beta_grad, vec![planes.channels]));
        }
    }
}

/// `[batch, channels, ...]` as `batch * channels` planes.
struct ChannelPlanes {
    shape: Vec<usize>,
    channels: usize,
    plane: usize,
    batch: usize,
}

impl ChannelPlanes {
    fn of(x: &FlexTensor) -> Self {
        let shape = x.layout().shape().to_vec();
        let (batch, channels) = (shape[0], shape[1]);
        Self { plane: shape[2..].iter().product(), shape, channels, batch }
    }

    /// The values each channel's statistics are over.
    fn count(&self) -> usize {
        self.batch * self.plane
    }

    /// Where channel `c`'s planes lie, one per image.
    fn channel(&self, c: usize) -> impl Iterator<Item = Range<usize>> + use<> {
        let (plane, channels) = (self.plane, self.channels);
        (0..self.batch).map(move |image| (image * channels + c) * plane..(image * channels + c + 1) * plane)
    }
}

fn f32s(tensor: &FlexTensor) -> &[f32] {
    tensor.as_slice::<f32>().expect("the CPU training path runs in f32 on contiguous tensors")
}

/// Partial sums per vector lane, kept in one vector register.
const LANES: usize = 8;

#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn sum(values: &[f32]) -> f32 {
    let (chunks, tail) = values.as_chunks::<LANES>();
    let mut lanes = [0.0f32; LANES];
    for chunk in chunks {
        for lane in 0..LANES {
            lanes[lane] += chunk[lane];
        }
    }
    lanes.iter().sum::<f32>() + tail.iter().sum::<f32>()
}

#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn centred_squares(values: &[f32], mean: f32) -> f32 {
    let (chunks, tail) = values.as_chunks::<LANES>();
    let mut lanes = [0.0f32; LANES];
    for chunk in chunks {
        for lane in 0..LANES {
            let d = chunk[lane] - mean;
            lanes[lane] += d * d;
        }
    }
    lanes.iter().sum::<f32>() + tail.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>()
}

#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn normalize_plane(x: &[f32], y: &mut [f32], scale: f32, shift: f32, relu: bool) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = x * scale + shift;
    }
    if relu {
        for y in y.iter_mut() {
            *y = y.max(0.0);
        }
    }
}

/// A plane's sums of the gradient past the ReLU (where `y` is the ReLU's output), and of it
/// times the centred input.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn gradient_sums(x: &[f32], grad: &[f32], y: Option<&[f32]>, mean: f32) -> (f32, f32) {
    let (relu, y) = (y.is_some(), y.unwrap_or(grad));
    let (mut dy, mut dy_x) = ([0.0f32; LANES], [0.0f32; LANES]);
    let ((xc, xt), (gc, gt), (yc, yt)) = (x.as_chunks::<LANES>(), grad.as_chunks::<LANES>(), y.as_chunks::<LANES>());
    for ((x, g), y) in xc.iter().zip(gc).zip(yc) {
        for lane in 0..LANES {
            let g = past_relu(g[lane], y[lane], relu);
            dy[lane] += g;
            dy_x[lane] += g * (x[lane] - mean);
        }
    }
    for (lane, ((x, &g), &y)) in xt.iter().zip(gt).zip(yt).enumerate() {
        let g = past_relu(g, y, relu);
        dy[lane] += g;
        dy_x[lane] += g * (x - mean);
    }
    (dy.iter().sum(), dy_x.iter().sum())
}

/// The gradient `g` of a ReLU's output `y` past the ReLU, if there is one.
#[inline(always)]
fn past_relu(g: f32, y: f32, relu: bool) -> f32 {
    if relu && y <= 0.0 { 0.0 } else { g }
}

/// Per channel: `dx = scale * (dy - mean_grad - x̂ * mean_grad_x)` with `x̂ = (x - mean) *
/// inv_std`, `mean_grad` the mean of `dy` and `mean_grad_x` that of `dy * x̂`.
#[derive(Clone, Copy)]
struct InputGradient {
    mean: f32,
    inv_std: f32,
    scale: f32,
    mean_grad: f32,
    mean_grad_x: f32,
}

#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn input_gradient_plane(x: &[f32], grad: &[f32], y: Option<&[f32]>, dx: &mut [f32], k: InputGradient) {
    let (relu, y) = (y.is_some(), y.unwrap_or(grad));
    for (d, ((&x, &g), &y)) in dx.iter_mut().zip(x.iter().zip(grad).zip(y)) {
        *d = k.scale * (past_relu(g, y, relu) - k.mean_grad - (x - k.mean) * k.inv_std * k.mean_grad_x);
    }
}

/// Whether `bn` runs in training on `x`, with the batch's statistics (as burn's
/// `BatchNorm::forward` decides: on an autodiff device, unless frozen).
pub(crate) fn in_training(bn: &BatchNorm, x: &Tensor<4>) -> bool {
    x.device().is_autodiff() && bn.training.is_enabled()
}

/// BatchNorm `bn` in training ([`in_training`]), then a ReLU where `relu`: on the CPU device
/// in f32 as one operation ([`BatchNormReluBackend::batch_norm_relu_train`]), elsewhere burn's
/// `batch_norm_train` and ReLU. The running statistics are updated as PyTorch's
/// `BatchNorm2d` (openpifpaf's) updates them, `(1 - momentum) * running + momentum * batch`
/// with the batch's unbiased variance (`n / (n - 1)` times the biased one it normalizes with;
/// burn's `BatchNorm::forward` takes the biased one).
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`
/// - output: `[batch, channels, height, width]`
pub(crate) fn batch_norm_train(bn: &BatchNorm, x: Tensor<4>, relu: bool) -> Tensor<4> {
    let fused = x.device().without_autodiff() == burn::tensor::Device::flex() && x.dtype() == DType::F32;
    batch_norm_train_on(bn, x, relu, fused)
}

/// [`batch_norm_train`] as one operation where `fused`, else with burn's.
fn batch_norm_train_on(bn: &BatchNorm, x: Tensor<4>, relu: bool, fused: bool) -> Tensor<4> {
    let device = x.device();
    let [n, _, h, w] = x.dims();
    let (gamma, beta) = (bn.gamma.val(), bn.beta.val());
    let (output, mean, variance) = if fused {
        let (output, mean, variance) = <Dispatch as BatchNormReluBackend>::batch_norm_relu_train(
            x.into_dispatch(),
            gamma.into_dispatch(),
            beta.into_dispatch(),
            bn.epsilon,
            relu,
        );
        (Tensor::from_dispatch(output), Tensor::from_dispatch(mean), Tensor::from_dispatch(variance))
    } else {
        let result = burn::tensor::module::batch_norm_train(x, gamma, beta, bn.epsilon);
        let output = if relu { burn::tensor::activation::relu(result.output) } else { result.output };
        (output, result.mean, result.variance)
    };
    let count = (n * h * w) as f64;
    let unbiased = variance.detach().mul_scalar(count / (count - 1.0).max(1.0));
    let running = |state: &burn::module::RunningState<Tensor<1>>, batch: Tensor<1>| {
        let updated = state.value_sync().to_device(&device).mul_scalar(1.0 - bn.momentum);
        state.update(updated.add(batch.mul_scalar(bn.momentum)).detach());
    };
    running(&bn.running_mean, mean.detach());
    running(&bn.running_var, unbiased);
    output
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::nn::BatchNormConfig;
    use burn::tensor::activation::relu;
    use burn::tensor::{Device, Distribution, Tolerance};

    use super::*;

    /// The output and the gradients of input, gamma and beta equal burn's BatchNorm's (then
    /// burn's ReLU), with and without the ReLU, fused or with burn's operations (the path of
    /// the other devices); the running mean is burn's, the running variance PyTorch's (the
    /// unbiased batch variance).
    #[test]
    fn batch_norm_train_is_burns_with_pytorchs_running_variance() {
        let device = Device::flex().autodiff();
        let gamma: Tensor<1> = Tensor::random([3], Distribution::Normal(1.0, 0.5), &device);
        let beta: Tensor<1> = Tensor::random([3], Distribution::Normal(0.0, 0.5), &device);
        let bn = || {
            let mut bn = BatchNormConfig::new(3).with_momentum(0.3).init(&device);
            bn.gamma = Param::from_tensor(Tensor::from_data(gamma.to_data(), &device));
            bn.beta = Param::from_tensor(Tensor::from_data(beta.to_data(), &device));
            bn
        };
        for (fused, fused_relu) in [(true, false), (true, true), (false, false), (false, true)] {
            let x: Tensor<4> = Tensor::random([2, 3, 5, 7], Distribution::Normal(0.5, 2.0), &device).require_grad();
            let upstream: Tensor<4> = Tensor::random([2, 3, 5, 7], Distribution::Normal(0.0, 1.0), &device);
            let (ours, theirs) = (bn(), bn());
            assert!(in_training(&ours, &x));
            let y_ours = batch_norm_train_on(&ours, x.clone(), fused_relu, fused);
            let y_theirs = theirs.forward(x.clone());
            let y_theirs = if fused_relu { relu(y_theirs) } else { y_theirs };
            y_ours.to_data().assert_approx_eq::<f32>(&y_theirs.to_data(), Tolerance::absolute(1e-5));
            let mean = ours.running_mean.value_sync().to_data();
            mean.assert_approx_eq::<f32>(&theirs.running_mean.value_sync().to_data(), Tolerance::absolute(1e-6));
            assert!(mean.iter::<f32>().all(|m| m != 0.0), "the running mean moved");
            let gradients = |y: Tensor<4>, bn: &BatchNorm| {
                let grads = (y * upstream.clone()).sum().backward();
                [x.grad(&grads).map(|g| g.into_data()), bn.gamma.grad(&grads).map(|g| g.into_data())]
                    .into_iter()
                    .chain([bn.beta.grad(&grads).map(|g| g.into_data())])
                    .map(|g| g.expect("a gradient"))
                    .collect::<Vec<_>>()
            };
            let gradients = (gradients(y_ours, &ours), gradients(y_theirs, &theirs));
            for (a, b) in gradients.0.iter().zip(&gradients.1) {
                a.assert_approx_eq::<f32>(b, Tolerance::absolute(1e-4));
                assert!(a.iter::<f32>().any(|v| v != 0.0), "all-zero gradient");
            }
            let var = ours.running_var.value_sync().to_data();
            var.assert_approx_eq::<f32>(&running_var(&x, 0.3), Tolerance::absolute(1e-5));
        }
    }

    /// PyTorch's running variance after one step from 1: `0.7 + 0.3 * unbiased variance` of each
    /// channel, in f64.
    fn running_var(x: &Tensor<4>, momentum: f64) -> burn::tensor::TensorData {
        let [n, c, h, w] = x.dims();
        let values = x.to_data().try_into_vec::<f32>().expect("f32 values");
        let per_channel = (0..c).map(|ch| {
            let of = |i: usize| values[(i / (h * w) * c + ch) * h * w + i % (h * w)] as f64;
            let count = n * h * w;
            let mean = (0..count).map(of).sum::<f64>() / count as f64;
            let unbiased = (0..count).map(|i| (of(i) - mean).powi(2)).sum::<f64>() / (count - 1) as f64;
            ((1.0 - momentum) + momentum * unbiased) as f32
        });
        burn::tensor::TensorData::new(per_channel.collect::<Vec<_>>(), [c])
    }

    /// Off an autodiff device, or frozen, a BatchNorm uses its running statistics.
    #[test]
    fn only_in_training() {
        let x = |device: &Device| Tensor::<4>::zeros([1, 2, 3, 3], device);
        let bn = BatchNormConfig::new(2).init(&Device::flex().autodiff());
        assert!(!in_training(&bn, &x(&Device::flex())));
        assert!(in_training(&bn, &x(&Device::flex().autodiff())));
        let mut frozen = bn.clone();
        frozen.training = Param::from_bool(false);
        assert!(!in_training(&frozen, &x(&Device::flex().autodiff())));
    }
}
