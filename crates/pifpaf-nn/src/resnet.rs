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
use crate::layers::{ConvBn, forward_chain, leaves};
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
        [&self.block2, &self.block3, &self.block4, &self.block5]
            .into_iter()
            .flatten()
            .fold(x, |x, block| block.forward(x))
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
        Ok(Self { input_block, pool0, block2, block3, block4, block5 })
    }
}
