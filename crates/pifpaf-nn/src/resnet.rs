//! ResNet (openpifpaf `basenetworks.Resnet`): torchvision's ResNet18/50/101/152 without the
//! input max-pool by default (`pool0_stride = 0`), output stride 16, read block by block from the
//! checkpoint (`input_block`, `block2`..`block5`, torchvision's `conv1`, `bn1`, ...,
//! `downsample` inside the blocks).

use burn::module::Module;
use burn::nn::PaddingConfig2d;
use burn::nn::pool::MaxPool2d;
use burn::tensor::Tensor;
use burn::tensor::activation::relu;

use crate::Result;
use crate::layers::cpu::{Channels, KeptPool, Placement, Planes, Pool, apply_chain};
use crate::layers::{ConvBn, CpuConv, chain_channels, chain_size, cpu_chain, forward_chain, leaves};
use crate::loader::Loader;

/// torchvision's `BasicBlock` (two 3x3 convs) or `Bottleneck` (1x1, 3x3, 1x1).
#[derive(Module, Debug)]
pub struct ResidualBlock {
    /// The residual branch; the last unit has no ReLU of its own.
    pub convs: Vec<ConvBn>,
    /// The projection of the identity when the shape changes.
    pub downsample: Option<ConvBn>,
}

impl ResidualBlock {
    /// `relu(branch(x) + identity(x))`.
    ///
    /// # Shapes
    /// - `x`: `[batch, channels_in, height, width]`
    /// - output: `[batch, channels_out, height / stride, width / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(downsample) => downsample.forward(x.clone()),
            None => x.clone(),
        };
        relu(forward_chain(&self.convs, x) + identity)
    }

    /// Whether every convolution has a [`CpuConv`], the last one adding residuals (folded for
    /// inference on the CPU), so that the block runs on [`Planes`].
    fn runs_on_planes(&self) -> bool {
        self.convs.last().and_then(|unit| unit.cpu.as_ref()).is_some_and(CpuConv::adds_residuals)
            && cpu_chain(&self.convs).is_some()
            && self.downsample.as_ref().is_none_or(|unit| unit.cpu.is_some())
    }

    /// [`ResidualBlock::forward`] on [`Planes`] where every convolution has a [`CpuConv`]
    /// (else `None`): the branch up to its last convolution into buffers of `pool`; the
    /// identity is `x`'s own buffer (or the projection's output), onto which the last
    /// convolution adds its product, with the ReLU in the same pass, so that no sum is made
    /// in a buffer of its own.
    pub fn forward_planes(&self, x: Planes, pool: &mut Pool) -> Option<Planes> {
        let (last, first) = self.convs.split_last()?;
        let (branch, last) = (cpu_chain(first)?, last.cpu.as_ref().filter(|c| c.adds_residuals())?);
        let downsample = match &self.downsample {
            Some(unit) => Some(unit.cpu.as_ref()?),
            None => None,
        };
        let [n, c, h, w] = x.shape;
        let all = Channels { first: 0, channels: c };
        let (mh, mw) = chain_size(first, (h, w));
        let mid_channels = branch.last().map_or(c, |unit| unit.channels_out());
        let mut mid = pool.planes([n, mid_channels, mh, mw]);
        apply_chain(&branch, &x, all, &mut mid, Placement::DENSE, pool);
        let mut out = match downsample {
            Some(projection) => {
                let (oh, ow) = projection.output_size((h, w));
                let mut identity = pool.planes([n, projection.channels_out(), oh, ow]);
                projection.apply(&x, all, &mut identity, Placement::DENSE);
                pool.recycle(x);
                identity
            }
            None => x,
        };
        last.apply_residual(&mid, Channels { first: 0, channels: mid_channels }, &mut out);
        pool.recycle(mid);
        Some(out)
    }

    /// The output channels for `channels` in, if the branch and the identity fit together
    /// (equal channels, and equal sizes for every input size up to 256).
    fn output_channels(&self, channels: usize) -> Option<usize> {
        let out = chain_channels(&self.convs, channels)?;
        let branch_size = |d| chain_size(&self.convs, (d, d));
        let fits = match &self.downsample {
            Some(unit) => {
                chain_channels(std::slice::from_ref(unit), channels)? == out
                    && (1..=256).all(|d| unit.output_size((d, d)) == branch_size(d))
            }
            None => out == channels && (1..=256).all(|d| branch_size(d) == (d, d)),
        };
        fits.then_some(out)
    }

    fn load(loader: &mut Loader, path: &str) -> Result<Self> {
        let class = loader.class(path)?;
        let n_convs = match class.as_str() {
            "BasicBlock" => 2,
            "Bottleneck" => 3,
            other => return Err(loader.fail(path, format!("expected a BasicBlock or Bottleneck, found {other}"))),
        };
        let convs = (1..=n_convs)
            .map(|i| {
                let (conv, bn) = (format!("{path}.conv{i}"), format!("{path}.bn{i}"));
                ConvBn::load(loader, &conv, Some(&bn), i < n_convs, true)
            })
            .collect::<Result<Vec<_>>>()?;
        let downsample = match loader.exists(&format!("{path}.downsample")) {
            true => {
                let mut units = ConvBn::load_sequential(loader, &format!("{path}.downsample"))?;
                match (units.pop(), units.is_empty()) {
                    (Some(unit), true) => Some(unit),
                    _ => return Err(loader.fail(path, "downsample is not one conv and BatchNorm")),
                }
            }
            false => None,
        };
        Ok(Self { convs, downsample })
    }
}

/// Feature maps between blocks: a tensor, or [`Planes`] while blocks run on CPU kernels.
enum Features {
    Tensor(Tensor<4>),
    Planes(Planes),
}

/// The ResNet base network.
#[derive(Module, Debug)]
pub struct Resnet {
    /// 7x7 stride-2 conv, BN, ReLU (and the optional `input_conv2`).
    pub input_block: Vec<ConvBn>,
    /// The input max-pool, when the checkpoint kept it (`pool0_stride`).
    pub pool0: Option<MaxPool2d>,
    /// torchvision `layer1`.
    pub block2: Vec<ResidualBlock>,
    /// torchvision `layer2`.
    pub block3: Vec<ResidualBlock>,
    /// torchvision `layer3`.
    pub block4: Vec<ResidualBlock>,
    /// torchvision `layer4`, empty with `remove_last_block`.
    pub block5: Vec<ResidualBlock>,
    /// The buffers of the blocks on [`Planes`], kept for the next forward pass.
    #[module(skip)]
    pub buffers: KeptPool,
}

impl Resnet {
    /// # Shapes
    /// - `x`: `[batch, 3, height, width]`
    /// - output: `[batch, features, height / stride, width / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = forward_chain(&self.input_block, x);
        if let Some(pool) = &self.pool0 {
            x = pool.forward(x);
        }
        // on planes from block to block while the blocks have CPU kernels
        let device = x.device();
        // the blocks' input is copied into a pool buffer and their output out of one, so that
        // the pool holds the same buffers from pass to pass and zeroes none (the output leaving
        // in a pool buffer and the input entering had one buffer grown each pass, 5 million
        // values for ResNet50 at 481x641)
        let features = self.buffers.with(|pool: &mut Pool| {
            let features =
                self.blocks().fold(Features::Tensor(x), |features, block| match (features, block.runs_on_planes()) {
                    (Features::Tensor(x), false) => Features::Tensor(block.forward(x)),
                    (Features::Planes(x), false) => Features::Tensor(block.forward(x.into_tensor(&device))),
                    (features, true) => {
                        let x = match features {
                            Features::Tensor(x) => pool.copy_of(&Planes::from_tensor(x)),
                            Features::Planes(x) => x,
                        };
                        Features::Planes(block.forward_planes(x, pool).expect("runs_on_planes: CPU kernels"))
                    }
                });
            match features {
                Features::Planes(x) => {
                    let out = Planes { data: x.data.to_vec().into(), shape: x.shape };
                    pool.recycle(x);
                    Features::Planes(out)
                }
                tensor => tensor,
            }
        });
        match features {
            Features::Tensor(x) => x,
            Features::Planes(x) => x.into_tensor(&device),
        }
    }

    fn blocks(&self) -> impl Iterator<Item = &ResidualBlock> {
        [&self.block2, &self.block3, &self.block4, &self.block5].into_iter().flatten()
    }

    /// Checks that the channels of consecutive modules fit, from the 3 image channels on.
    pub(crate) fn check_channels(&self) -> Option<usize> {
        let c = chain_channels(&self.input_block, 3)?;
        self.blocks().try_fold(c, |c, block| block.output_channels(c))
    }

    pub(crate) fn load(loader: &mut Loader, path: &str) -> Result<Self> {
        let input_path = format!("{path}.input_block");
        let mut input = leaves(loader, &input_path)?;
        let pool0 = match input.iter().position(|(_, class)| class == "MaxPool2d") {
            Some(i) => {
                let (pool, _) = input.remove(i);
                if i != 3 {
                    return Err(loader.fail(&pool, "a max-pool is only supported after the input conv, BN, ReLU"));
                }
                let padding = loader.pair(&pool, "padding")?;
                let ceil_mode = loader.boolean(&pool, "ceil_mode")?;
                Some(MaxPool2d {
                    stride: loader.pair(&pool, "stride")?,
                    kernel_size: loader.pair(&pool, "kernel_size")?,
                    padding: PaddingConfig2d::Explicit(padding[0], padding[1], padding[0], padding[1]),
                    dilation: loader.pair(&pool, "dilation")?,
                    ceil_mode,
                })
            }
            None => None,
        };
        // With a max-pool, it sits between the input conv's ReLU and an optional second conv.
        if pool0.is_some() && input.len() > 3 {
            return Err(loader.fail(&input_path, "a max-pool and a second input conv together are not supported"));
        }
        let input_block = ConvBn::load_leaves(loader, &input)?;
        let blocks = |loader: &mut Loader, name: &str| -> Result<Vec<ResidualBlock>> {
            let block_path = format!("{path}.{name}");
            if !loader.exists(&block_path) {
                return Ok(Vec::new());
            }
            loader.children(&block_path)?.iter().map(|b| ResidualBlock::load(loader, b)).collect()
        };
        let block2 = blocks(loader, "block2")?;
        let block3 = blocks(loader, "block3")?;
        let block4 = blocks(loader, "block4")?;
        let block5 = blocks(loader, "block5")?;
        if block2.is_empty() || block3.is_empty() || block4.is_empty() {
            return Err(loader.fail(path, "block2, block3 and block4 must not be empty"));
        }
        let net = Self { input_block, pool0, block2, block3, block4, block5, buffers: KeptPool::default() };
        if net.check_channels().is_none() {
            return Err(loader.fail(path, "the channels or sizes of its modules do not fit together"));
        }
        Ok(net)
    }
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::tensor::{Device, TensorData};

    use super::*;
    use crate::layers::ConvGeometry;

    fn value(i: usize) -> f32 {
        ((i * 7919 % 1000) as f32 / 500.0) - 1.0
    }

    /// A folded unit `in -> out` with a `k x k` kernel, stride `s` and padding `k / 2`, its
    /// weights made from `seed`: burn's convolution, or the CPU kernel (`cpu`).
    fn unit(seed: usize, [c_in, c_out, k, s]: [usize; 4], relu: bool, cpu: bool) -> ConvBn {
        let weight: Vec<f32> = (0..c_out * c_in * k * k).map(|i| 0.3 * value(i * 31 + seed)).collect();
        let bias: Vec<f32> = (0..c_out).map(|i| 0.1 * value(i * 13 + seed)).collect();
        let (kernel, stride, padding) = ([k, k], [s, s], [k / 2, k / 2]);
        let geometry = ConvGeometry {
            in_channels: c_in,
            out_channels: c_out,
            groups: 1,
            kernel,
            stride,
            padding,
            dilation: [1, 1],
        };
        let cpu_conv =
            cpu.then(|| CpuConv::new(&weight, &bias, [c_out, c_in, 1], [kernel, stride, padding, [1, 1]], relu));
        let device = Device::flex();
        let conv = (!cpu).then(|| burn::nn::conv::Conv2d {
            weight: Param::from_tensor(Tensor::from_data(TensorData::new(weight, [c_out, c_in, k, k]), &device)),
            bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(bias, [c_out]), &device))),
            stride,
            kernel_size: kernel,
            dilation: [1, 1],
            groups: 1,
            padding: PaddingConfig2d::Explicit(padding[0], padding[1], padding[0], padding[1]),
        });
        ConvBn { conv, bn: None, relu, cpu: cpu_conv.flatten(), geometry }
    }

    /// A bottleneck `c_in -> 4 * planes` (stride `s` in its 3x3, torchvision v1.5) with a
    /// projection where the shape changes, or a basic block (two 3x3) of `c_in` channels.
    fn block(seed: usize, c_in: usize, planes: usize, s: usize, basic: bool, cpu: bool) -> ResidualBlock {
        if basic {
            let convs = vec![unit(seed, [c_in, c_in, 3, 1], true, cpu), unit(seed + 1, [c_in, c_in, 3, 1], false, cpu)];
            return ResidualBlock { convs, downsample: None };
        }
        let out = 4 * planes;
        let convs = vec![
            unit(seed, [c_in, planes, 1, 1], true, cpu),
            unit(seed + 1, [planes, planes, 3, s], true, cpu),
            unit(seed + 2, [planes, out, 1, 1], false, cpu),
        ];
        let downsample = (c_in != out || s != 1).then(|| unit(seed + 3, [c_in, out, 1, s], false, cpu));
        ResidualBlock { convs, downsample }
    }

    /// A small ResNet whose units run on `cpu(index)`'s kernels (0 the input block, then
    /// the blocks in order).
    fn resnet(cpu: impl Fn(usize) -> bool) -> Resnet {
        Resnet {
            input_block: vec![unit(1, [3, 8, 7, 2], true, cpu(0))],
            pool0: None,
            block2: vec![block(10, 8, 4, 1, false, cpu(1)), block(20, 16, 4, 1, false, cpu(2))],
            block3: vec![block(30, 16, 8, 2, false, cpu(3))],
            block4: vec![block(40, 32, 0, 1, true, cpu(4))],
            block5: vec![block(50, 32, 16, 2, false, cpu(5))],
            buffers: KeptPool::default(),
        }
    }

    fn output(net: &Resnet) -> (Vec<usize>, Vec<f32>) {
        output_of(net, (37, 29))
    }

    fn output_of(net: &Resnet, (h, w): (usize, usize)) -> (Vec<usize>, Vec<f32>) {
        let x: Vec<f32> = (0..2 * 3 * h * w).map(value).collect();
        let y = net.forward(Tensor::from_data(TensorData::new(x, [2, 3, h, w]), &Device::flex()));
        (y.dims().to_vec(), y.into_data().try_into_vec::<f32>().unwrap())
    }

    /// The blocks on the CPU kernels' planes (the residual added in the last convolution's
    /// product) give burn's result, all of them or some, the features moving between planes
    /// and tensors where a block has burn's convolutions.
    #[test]
    fn blocks_on_planes_equal_burns() {
        let burn = resnet(|_| false);
        assert_eq!(burn.check_channels(), Some(64));
        let (shape, expected) = output(&burn);
        assert_eq!(shape, [2, 64, 5, 4]);
        for (case, cpu) in [
            ("all", &(|_| true) as &dyn Fn(usize) -> bool),
            ("from block 3 on", &|i| i >= 3),
            ("all but block 4", &|i| i != 4),
            ("the input block and block 5", &|i| i == 0 || i == 5),
        ] {
            let net = resnet(cpu);
            let (ours_shape, ours) = output(&net);
            assert_eq!(ours_shape, shape, "{case}");
            let diff = ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            let scale = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(diff <= 1e-5 * scale.max(1.0), "{case}: max |diff| {diff} of {scale}");
        }
    }

    /// The buffers a forward pass keeps for the next one (of any values, of any sizes) change
    /// nothing: a pass after passes on other input sizes equals a new network's.
    #[test]
    fn kept_buffers_change_nothing() {
        let net = resnet(|_| true);
        let first = output(&net);
        let other = output_of(&net, (23, 41));
        assert_eq!(output(&net), first);
        assert_eq!(other, output_of(&resnet(|_| true), (23, 41)));
        assert_eq!(output_of(&net, (45, 33)), output_of(&resnet(|_| true), (45, 33)));
    }

    #[test]
    fn blocks_that_do_not_fit_are_found() {
        let mut net = resnet(|_| true);
        assert!(net.check_channels().is_some());
        // a block without projection whose output has other channels than its input
        net.block4[0].convs[1] = unit(7, [32, 16, 3, 1], false, true);
        assert_eq!(net.check_channels(), None);
        let mut net = resnet(|_| true);
        // a projection of another stride than the branch's
        net.block3[0].downsample = Some(unit(7, [16, 32, 1, 1], false, true));
        assert_eq!(net.check_channels(), None);
    }
}
