//! A convolution, its BatchNorm and ReLU as one unit, loaded from PyTorch modules and, for
//! inference, with the BatchNorm folded into the convolution's weights and bias.

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor};

use super::CpuConv;
use super::batch_norm::{batch_norm_train, in_training};
use super::depthwise::depthwise_conv2d;
use crate::loader::Loader;
use crate::{Result, profile};

/// `Conv2d` -> optional `BatchNorm2d` -> optional `ReLU`, as openpifpaf's networks chain them.
///
/// Exactly one of `conv` and `cpu` holds the weights: a network folded for inference on the
/// CPU keeps its convolutions (1x1, depth-wise and one-group ones) once, in the [`CpuConv`]
/// that runs them.
#[derive(Module, Debug)]
pub struct ConvBn {
    /// burn's convolution (with the folded BatchNorm's bias when `bn` is `None` after
    /// folding); `None` where `cpu` runs instead.
    pub conv: Option<Conv2d>,
    /// The BatchNorm, absent when folded or when the PyTorch module had none.
    pub bn: Option<BatchNorm>,
    /// Whether a ReLU follows.
    pub relu: bool,
    /// For inference on the CPU with the BatchNorm folded: the 1x1, depth-wise or one-group
    /// convolution (with its ReLU) as a [`CpuConv`], which runs instead of burn's convolution.
    #[module(skip)]
    pub cpu: Option<CpuConv>,
    /// The convolution's channels, kernel, stride, padding and dilation.
    #[module(skip)]
    pub geometry: ConvGeometry,
}

/// A convolution's shape, as PyTorch's `Conv2d` attributes give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Groups.
    pub groups: usize,
    /// `[height, width]` of the kernel.
    pub kernel: [usize; 2],
    /// `[height, width]` stride.
    pub stride: [usize; 2],
    /// `[height, width]` zero padding on each side.
    pub padding: [usize; 2],
    /// `[height, width]` dilation.
    pub dilation: [usize; 2],
}

impl ConvBn {
    /// Applies convolution, BatchNorm and ReLU.
    ///
    /// # Shapes
    /// - `x`: `[batch, channels_in, height, width]`
    /// - output: `[batch, channels_out, height_out, width_out]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let conv = match (&self.cpu, &self.conv) {
            (Some(cpu), _) => return cpu.forward(x),
            (None, Some(conv)) => conv,
            (None, None) => unreachable!("a unit without CPU kernel keeps burn's convolution"),
        };
        let [n, _, h, w] = x.dims();
        let (oh, ow) = self.output_size((h, w));
        let ConvGeometry { in_channels, out_channels, groups, kernel, stride, .. } = self.geometry;
        let flops = 2.0 * (n * out_channels * oh * ow * in_channels / groups * kernel[0] * kernel[1]) as f64;
        let kind = || profile::conv_kind(if groups == 1 { "burn " } else { "burn grouped " }, kernel, stride);
        let x = profile::layer(kind, flops, || convolve(conv, x));
        let x = match &self.bn {
            Some(bn) if in_training(bn, &x) => return batch_norm_train(bn, x, self.relu),
            Some(bn) => bn.forward(x),
            None => x,
        };
        if self.relu { relu(x) } else { x }
    }

    /// Loads the PyTorch `Conv2d` at `conv` and the `BatchNorm2d` at `bn`; folds the BatchNorm
    /// (`w' = w γ / sqrt(σ² + ε)`, `b' = β + (b - μ) γ / sqrt(σ² + ε)`, in f64) when the loader
    /// is set to, and then, on the CPU and where `cpu_kernels` allows, hands the weights to a
    /// [`CpuConv`].
    pub(crate) fn load(
        loader: &mut Loader,
        conv: &str,
        bn: Option<&str>,
        relu: bool,
        cpu_kernels: bool,
    ) -> Result<Self> {
        let out_channels = loader.int(conv, "out_channels")?;
        let in_channels = loader.int(conv, "in_channels")?;
        let groups = loader.int(conv, "groups")?;
        let kernel_size = loader.pair(conv, "kernel_size")?;
        let stride = loader.pair(conv, "stride")?;
        let dilation = loader.pair(conv, "dilation")?;
        let padding = loader
            .pair(conv, "padding")
            .map_err(|_| loader.fail(conv, "only explicit integer padding is supported"))?;
        let padding_mode = loader.string(conv, "padding_mode")?;
        if padding_mode != "zeros" {
            return Err(loader.fail(conv, format!("padding mode {padding_mode} is not supported")));
        }
        if groups == 0 || !in_channels.is_multiple_of(groups) || !out_channels.is_multiple_of(groups) {
            return Err(
                loader.fail(conv, format!("{groups} groups do not divide {in_channels} -> {out_channels} channels"))
            );
        }
        if stride.contains(&0) || dilation.contains(&0) || kernel_size.contains(&0) {
            return Err(loader.fail(conv, "zero stride, dilation or kernel size"));
        }
        let shape = [out_channels, in_channels / groups, kernel_size[0], kernel_size[1]];
        let mut weight = loader.values(&format!("{conv}.weight"), &shape)?;
        let bias_name = format!("{conv}.bias");
        let mut bias = match loader.has_tensor(&bias_name) {
            true => Some(loader.values(&bias_name, &[out_channels])?),
            false => None,
        };

        let bn = match bn {
            None => None,
            Some(path) => {
                let read = |loader: &mut Loader, name: &str| loader.values(&format!("{path}.{name}"), &[out_channels]);
                let (gamma, beta) = (read(loader, "weight")?, read(loader, "bias")?);
                let (mean, var) = (read(loader, "running_mean")?, read(loader, "running_var")?);
                // openpifpaf's `model_defaults`, applied to every loaded model: eps at least 1e-3.
                let epsilon = loader.float(path, "eps")?.max(1e-3);
                if var.iter().any(|&v| f64::from(v) + epsilon <= 0.0) {
                    return Err(loader.fail(path, "running variance plus epsilon is not positive"));
                }
                if loader.fold_batchnorm {
                    let per_out = weight.len() / out_channels;
                    let folded: Vec<f32> = (0..out_channels)
                        .map(|o| {
                            let scale = f64::from(gamma[o]) / (f64::from(var[o]) + epsilon).sqrt();
                            for w in &mut weight[o * per_out..(o + 1) * per_out] {
                                *w = (f64::from(*w) * scale) as f32;
                            }
                            let b = bias.as_ref().map_or(0.0, |b| f64::from(b[o]));
                            (f64::from(beta[o]) + (b - f64::from(mean[o])) * scale) as f32
                        })
                        .collect();
                    bias = Some(folded);
                    None
                } else {
                    // openpifpaf's `model_defaults` sets the running-statistics momentum to 0.01.
                    let momentum = 0.01;
                    let device = loader.device().clone();
                    let mut module =
                        BatchNormConfig::new(out_channels).with_epsilon(epsilon).with_momentum(momentum).init(&device);
                    module.gamma = loader.param(&format!("{path}.weight"), gamma, [out_channels]);
                    module.beta = loader.param(&format!("{path}.bias"), beta, [out_channels]);
                    module.running_mean = loader.running(&format!("{path}.running_mean"), mean, [out_channels]);
                    module.running_var = loader.running(&format!("{path}.running_var"), var, [out_channels]);
                    Some(module)
                }
            }
        };
        let geometry =
            ConvGeometry { in_channels, out_channels, groups, kernel: kernel_size, stride, padding, dilation };
        let cpu = (cpu_kernels && bn.is_none() && loader.fold_batchnorm && *loader.device() == Device::flex())
            .then(|| {
                let bias = bias.clone().unwrap_or_else(|| vec![0.0; out_channels]);
                let sizes = [out_channels, in_channels, groups];
                CpuConv::new(&weight, &bias, sizes, [kernel_size, stride, padding, dilation], relu)
            })
            .flatten();
        let conv = cpu.is_none().then(|| Conv2d {
            weight: loader.param(&format!("{conv}.weight"), weight, shape),
            bias: bias.map(|b| loader.param(&bias_name, b, [out_channels])),
            stride,
            kernel_size,
            dilation,
            groups,
            padding: PaddingConfig2d::Explicit(padding[0], padding[1], padding[0], padding[1]),
        });
        Ok(Self { conv, bn, relu, cpu, geometry })
    }

    /// Loads a PyTorch `Sequential` of `Conv2d`, `BatchNorm2d` and `ReLU` modules (nested
    /// `Sequential`s flattened) as a chain of units.
    pub(crate) fn load_sequential(loader: &mut Loader, path: &str) -> Result<Vec<Self>> {
        let flat = leaves(loader, path)?;
        Self::load_leaves(loader, &flat)
    }

    /// Loads leaf modules `(path, class)` of `Conv2d`, `BatchNorm2d` and `ReLU` as units.
    pub(crate) fn load_leaves(loader: &mut Loader, flat: &[(String, String)]) -> Result<Vec<Self>> {
        let mut units = Vec::new();
        let mut i = 0;
        while i < flat.len() {
            let (conv, class) = &flat[i];
            if class != "Conv2d" {
                return Err(loader.fail(conv, format!("expected a Conv2d, found {class}")));
            }
            let bn = flat.get(i + 1).filter(|(_, c)| c == "BatchNorm2d").map(|(p, _)| p.clone());
            i += 1 + usize::from(bn.is_some());
            let relu = flat.get(i).is_some_and(|(_, c)| c == "ReLU");
            i += usize::from(relu);
            units.push(Self::load(loader, conv, bn.as_deref(), relu, true)?);
        }
        Ok(units)
    }
}

/// The leaf modules under `path` as `(path, class)`, nested `Sequential`s flattened.
pub(crate) fn leaves(loader: &Loader, path: &str) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    for child in loader.children(path)? {
        match loader.class(&child)?.as_str() {
            "Sequential" => out.extend(leaves(loader, &child)?),
            class => out.push((child, class.to_owned())),
        }
    }
    Ok(out)
}

impl ConvBn {
    /// `(input, output)` channels.
    pub fn channels(&self) -> (usize, usize) {
        (self.geometry.in_channels, self.geometry.out_channels)
    }

    /// The output size for an input of `(height, width)` (zero where the kernel does not fit).
    pub fn output_size(&self, (h, w): (usize, usize)) -> (usize, usize) {
        let ConvGeometry { kernel, stride, padding, dilation, .. } = self.geometry;
        (
            output_length(h, kernel[0], stride[0], 2 * padding[0], dilation[0]),
            output_length(w, kernel[1], stride[1], 2 * padding[1], dilation[1]),
        )
    }
}

/// burn's convolution `conv` of `x`; on the CPU, a 1x1 one (stride 1, no padding, one group)
/// as the matrix product it is ([`pointwise_product`]), and a depth-wise one with the backward
/// pass of [`depthwise_conv2d`].
pub(crate) fn convolve(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    if x.device().without_autodiff() != Device::flex() {
        return conv.forward(x);
    }
    let unpadded =
        matches!(conv.padding, PaddingConfig2d::Valid | PaddingConfig2d::Same | PaddingConfig2d::Explicit(0, 0, 0, 0));
    if conv.kernel_size == [1, 1] && conv.stride == [1, 1] && conv.groups == 1 && unpadded {
        return pointwise_product(conv, x);
    }
    let [out, per_group, ..] = conv.weight.dims();
    let depthwise = conv.groups > 1 && out == conv.groups && per_group == 1;
    match conv.padding {
        PaddingConfig2d::Explicit(top, left, bottom, right) if depthwise => {
            let options =
                ConvOptions::new_with_padding(conv.stride, [(top, bottom), (left, right)], conv.dilation, conv.groups);
            let y = depthwise_conv2d(x, conv.weight.val(), options);
            match &conv.bias {
                Some(bias) => y + bias.val().reshape([1, out, 1, 1]),
                None => y,
            }
        }
        _ => conv.forward(x),
    }
}

/// A 1x1 convolution (stride 1, no padding, one group) on the CPU as the matrix product it is,
/// `weight [out, in] x input [in, h w]` per image: the same sums as burn-flex's convolution,
/// whose backward pass (in training, unfolded) took 3–3.6x the time of the product's two
/// products for ShuffleNetV2K16's 1x1 layers at batch 4 and 321 px on the AMD EPYC development
/// machine (41 against 12 ms for 174 channels on 41x41, 34 against 12 ms for 348 on 21x21;
/// equal for 696 on 11x11); the whole step went from 1.37–1.45x to 0.99–1.34x (median 1.09x)
/// openpifpaf's time (`reference/bench_train.sh`).
///
/// # Shapes
/// - `x`: `[batch, in, height, width]`
/// - output: `[batch, out, height, width]`
fn pointwise_product(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let out = conv.weight.dims()[0];
    let y = conv.weight.val().reshape([1, out, c]).matmul(x.reshape([n, c, h * w]));
    let y = match &conv.bias {
        Some(bias) => y + bias.val().reshape([1, out, 1]),
        None => y,
    };
    y.reshape([n, out, h, w])
}

/// A convolution's output length along one axis for an input of `length`, with `padding` in
/// all (both sides); zero where the kernel does not fit.
pub(crate) fn output_length(length: usize, kernel: usize, stride: usize, padding: usize, dilation: usize) -> usize {
    let reach = dilation * (kernel.max(1) - 1) + 1;
    (length + padding).checked_sub(reach).map_or(0, |d| d / stride.max(1) + 1)
}

/// The output channels of a chain of units fed `channels`, `None` where a unit expects other
/// input.
pub(crate) fn chain_channels(units: &[ConvBn], channels: usize) -> Option<usize> {
    units.iter().try_fold(channels, |c, unit| (unit.channels().0 == c).then_some(unit.channels().1))
}

/// The output size of a chain of units.
pub(crate) fn chain_size(units: &[ConvBn], size: (usize, usize)) -> (usize, usize) {
    units.iter().fold(size, |size, unit| unit.output_size(size))
}

/// The chain's [`CpuConv`]s, if every unit has one.
pub(crate) fn cpu_chain(units: &[ConvBn]) -> Option<Vec<&CpuConv>> {
    units.iter().map(|unit| unit.cpu.as_ref()).collect()
}

/// Applies a chain of units.
pub fn forward_chain(units: &[ConvBn], x: Tensor<4>) -> Tensor<4> {
    units.iter().fold(x, |x, unit| unit.forward(x))
}

#[cfg(test)]
mod tests {
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::{Distribution, TensorData, Tolerance};

    use super::*;

    /// The product gives burn's convolution's outputs and gradients (of the input, weights and
    /// bias), with and without a bias.
    #[test]
    fn pointwise_product_is_the_convolution() {
        let device = Device::flex().autodiff();
        for bias in [true, false] {
            let conv = Conv2dConfig::new([5, 7], [1, 1]).with_bias(bias).init(&device);
            let x: Tensor<4> = Tensor::random([2, 5, 3, 4], Distribution::Normal(0.0, 1.0), &device).require_grad();
            let weights: Tensor<4> = Tensor::random([2, 7, 3, 4], Distribution::Normal(0.0, 1.0), &device);
            let [ours, theirs] = [pointwise_product(&conv, x.clone()), conv.forward(x.clone())];
            ours.to_data().assert_approx_eq::<f32>(&theirs.to_data(), Tolerance::absolute(1e-5));
            let gradients = |y: Tensor<4>| {
                let grads = (y * weights.clone()).sum().backward();
                let mut out = vec![x.grad(&grads).unwrap().into_data(), conv.weight.grad(&grads).unwrap().into_data()];
                out.extend(conv.bias.as_ref().map(|b| b.grad(&grads).unwrap().into_data()));
                out
            };
            for (ours, theirs) in gradients(ours).iter().zip(&gradients(theirs)) {
                ours.assert_approx_eq::<f32>(theirs, Tolerance::absolute(1e-4));
            }
            assert_ne!(gradients(pointwise_product(&conv, x.clone()))[0], TensorData::zeros::<f32, _>([2, 5, 3, 4]));
            assert_eq!(convolve(&conv, x.clone()).into_data(), pointwise_product(&conv, x.clone()).into_data());
        }
    }
}
