//! ShuffleNetV2K (openpifpaf `basenetworks.ShuffleNetV2K`): torchvision's ShuffleNetV2 without
//! the input max-pool and with 5x5 depth-wise convolutions, output stride 16, and a final 1x1
//! `conv5` (or, as `conv5_as_stage`, two more inverted-residual blocks).
//!
//! Module names are the PyTorch keys (`input_block`, `stage2`..`stage4`, `conv5`, `branch1`,
//! `branch2`); every hyper-parameter is read from the checkpoint's modules.

use burn::module::Module;
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::Result;
use crate::layers::cpu::{Channels, KeptPool, Placement, Planes, Pool, apply_chain};
use crate::layers::{ConvBn, CpuConv, chain_channels, chain_size, cpu_chain, forward_chain};
use crate::loader::Loader;

/// An inverted-residual block with a `k x k` depth-wise convolution (`InvertedResidualK`).
#[derive(Module, Debug)]
pub struct InvertedResidualK {
    /// First block of a stage: depth-wise conv, BN, 1x1 conv, BN, ReLU on the whole input;
    /// empty otherwise (the first half of the channels passes through).
    pub branch1: Vec<ConvBn>,
    /// 1x1 conv, BN, ReLU, depth-wise conv, BN, 1x1 conv, BN, ReLU.
    pub branch2: Vec<ConvBn>,
}

impl InvertedResidualK {
    /// The block with torchvision's `channel_shuffle(cat(a, b), 2)` done as one interleaving
    /// copy: `stack([a, b], 2)` viewed as `2c` channels puts `a[i]` at `2i` and `b[i]` at
    /// `2i + 1`, which is the shuffle.
    ///
    /// # Shapes
    /// - `x`: `[batch, channels_in, height, width]`
    /// - output: `[batch, channels_out, height / stride, width / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let (a, b) = if self.branch1.is_empty() {
            let channels = x.dims()[1];
            let half = channels / 2;
            let x2 = x.clone().narrow(1, half, channels - half);
            (x.narrow(1, 0, half), forward_chain(&self.branch2, x2))
        } else {
            // branch2 first: its 1x1 convolution consumes the copy, and branch1 gets `x` unshared
            let b = forward_chain(&self.branch2, x.clone());
            (forward_chain(&self.branch1, x), b)
        };
        let [n, c, h, w] = a.dims();
        Tensor::stack::<5>(vec![a, b], 2).reshape([n, 2 * c, h, w])
    }

    /// [`InvertedResidualK::forward`] on [`Planes`] where every convolution has a
    /// [`CpuConv`] (else `None`): each branch's last convolution writes its
    /// channels straight to their places after the shuffle, and the pass-through half is copied
    /// to the even planes, so nothing is concatenated or shuffled. Buffers come from `pool`.
    pub fn forward_planes(&self, x: &Planes, pool: &mut Pool) -> Option<Planes> {
        let branch2 = cpu_chain(&self.branch2)?;
        let branch1 = cpu_chain(&self.branch1)?;
        let [n, c, h, w] = x.shape;
        let (oh, ow) = chain_size(&self.branch2, (h, w));
        let half = branch2.last()?.channels_out();
        let mut out = pool.planes([n, 2 * half, oh, ow]);
        let (even, odd) = (Placement { first: 0, stride: 2 }, Placement { first: 1, stride: 2 });
        if branch1.is_empty() {
            let plane = h * w;
            crate::profile::layer(
                || "channel shuffle (pass-through copy)".into(),
                0.0,
                || {
                    out.data.par_chunks_mut(2 * plane).enumerate().for_each(|(index, pair)| {
                        let (image, channel) = (index / half, index % half);
                        pair[..plane].copy_from_slice(&x.data[(image * c + channel) * plane..][..plane]);
                    })
                },
            );
            apply_chain(&branch2, x, Channels { first: c / 2, channels: c - c / 2 }, &mut out, odd, pool);
        } else {
            let all = Channels { first: 0, channels: c };
            apply_chain(&branch1, x, all, &mut out, even, pool);
            apply_chain(&branch2, x, all, &mut out, odd, pool);
        }
        Some(out)
    }

    /// [`InvertedResidualK::forward_planes`] of a stage's first block (with `branch1`) on
    /// planes in `order` (logical channel `i` of each image is its plane `order[i]`): the first
    /// convolution of each branch reads through the order, so that the previous blocks' order
    /// is never gathered. `None` where the block is not of that form or those convolutions do
    /// not run between planes.
    pub fn forward_planes_in_order(&self, x: &Planes, order: &[usize], pool: &mut Pool) -> Option<Planes> {
        let (branch1, branch2) = (cpu_chain(&self.branch1)?, cpu_chain(&self.branch2)?);
        let [n, c, h, w] = x.shape;
        let reads_in_order = |units: &[&CpuConv]| units.first().is_some_and(|unit| unit.applies_between_planes());
        if order.len() != c || !reads_in_order(&branch1) || !reads_in_order(&branch2) {
            return None;
        }
        let (oh, ow) = chain_size(&self.branch2, (h, w));
        let half = branch2.last()?.channels_out();
        let mut out = pool.planes([n, 2 * half, oh, ow]);
        for (units, first) in [(&branch1, 0), (&branch2, 1)] {
            let (head, rest) = units.split_first()?;
            let (uh, uw) = head.output_size((h, w));
            let mut current = pool.planes([n, head.channels_out(), uh, uw]);
            head.apply_planes(x, order, &mut current, &dense(head.channels_out()));
            let all = Channels { first: 0, channels: current.shape[1] };
            apply_chain(rest, &current, all, &mut out, Placement { first, stride: 2 }, pool);
            pool.recycle(current);
        }
        Some(out)
    }

    /// [`InvertedResidualK::forward_planes`] in place for a block without `branch1` (not the
    /// first of its stage), its channels in `order` (logical channel `i` of each image is its
    /// plane `order[i]`; `None`: in order): the first 1x1 convolution reads the second half's
    /// planes, the last writes its result over them, the pass-through half stays where it is,
    /// and the channel shuffle is only the new order, returned: `new[2i] = order[i]`,
    /// `new[2i + 1] = order[c / 2 + i]`. `None`, and `x` untouched, where the block is not of
    /// that form or its first and last convolutions do not run between planes
    /// ([`CpuConv::applies_between_planes`]).
    pub fn forward_in_place(&self, x: &mut Planes, order: Option<&[usize]>, pool: &mut Pool) -> Option<Vec<usize>> {
        let units = cpu_chain(&self.branch2)?;
        let [n, c, h, w] = x.shape;
        let half = c / 2;
        let (first, last) = (units.first()?, units.last()?);
        let in_place = self.branch1.is_empty()
            && c == 2 * half
            && units.len() >= 2
            && first.applies_between_planes()
            && last.applies_between_planes()
            && last.channels_out() == half
            && chain_size(&self.branch2, (h, w)) == (h, w);
        if !in_place {
            return None;
        }
        let order: Vec<usize> = order.map_or_else(|| (0..c).collect(), <[usize]>::to_vec);
        let mut current = pool.planes([n, first.channels_out(), h, w]);
        first.apply_planes(x, &order[half..], &mut current, &dense(first.channels_out()));
        for unit in &units[1..units.len() - 1] {
            let mut next = pool.planes([n, unit.channels_out(), h, w]);
            unit.apply(&current, Channels { first: 0, channels: current.shape[1] }, &mut next, Placement::DENSE);
            pool.recycle(std::mem::replace(&mut current, next));
        }
        last.apply_planes(&current, &dense(current.shape[1]), x, &order[half..]);
        pool.recycle(current);
        Some((0..c).map(|i| if i % 2 == 0 { order[i / 2] } else { order[half + i / 2] }).collect())
    }

    /// The output channels for `channels` in, if the branches fit together (their outputs
    /// have equal channels, and equal sizes for every input size up to 256).
    fn output_channels(&self, channels: usize) -> Option<usize> {
        let (a, b, same_size) = if self.branch1.is_empty() {
            let half = channels / 2;
            let b = chain_channels(&self.branch2, channels - half)?;
            (half, b, (1..=256).all(|d| chain_size(&self.branch2, (d, d)) == (d, d)))
        } else {
            let (a, b) = (chain_channels(&self.branch1, channels)?, chain_channels(&self.branch2, channels)?);
            let same = (1..=256).all(|d| chain_size(&self.branch1, (d, d)) == chain_size(&self.branch2, (d, d)));
            (a, b, same)
        };
        (a == b && same_size).then_some(2 * a)
    }

    fn load(loader: &mut Loader, path: &str) -> Result<Self> {
        let class = loader.class(path)?;
        if class != "InvertedResidualK" {
            return Err(loader.fail(path, format!("expected an InvertedResidualK, found {class}")));
        }
        let branch1 = match loader.exists(&format!("{path}.branch1")) {
            true => ConvBn::load_sequential(loader, &format!("{path}.branch1"))?,
            false => Vec::new(),
        };
        let branch2 = ConvBn::load_sequential(loader, &format!("{path}.branch2"))?;
        if branch2.is_empty() {
            return Err(loader.fail(path, "branch2 is empty"));
        }
        Ok(Self { branch1, branch2 })
    }
}

/// The planes `0..count`, in order: a channel order that is no order.
fn dense(count: usize) -> Vec<usize> {
    (0..count).collect()
}

/// Each image's planes of `x` in `order` (its plane `i` becomes its plane `order[i]`), `x`'s
/// buffer handed back to `pool`.
fn gathered(x: Planes, order: &[usize], pool: &mut Pool) -> Planes {
    let [n, c, h, w] = x.shape;
    let plane = h * w;
    let mut out = pool.planes([n, c, h, w]);
    crate::profile::layer(
        || "channel order (gathering copy)".into(),
        0.0,
        || {
            out.data.par_chunks_mut(plane.max(1)).enumerate().for_each(|(index, to)| {
                let (image, channel) = (index / c, index % c);
                to.copy_from_slice(&x.data[(image * c + order[channel]) * plane..][..plane]);
            })
        },
    );
    pool.recycle(x);
    out
}

/// The ShuffleNetV2K base network.
#[derive(Module, Debug)]
pub struct ShuffleNetV2K {
    /// 3x3 stride-2 conv, BN, ReLU (and the optional `input_conv2`).
    pub input_block: Vec<ConvBn>,
    /// Stage 2 (stride 4 -> 8 with the input block's 2).
    pub stage2: Vec<InvertedResidualK>,
    /// Stage 3.
    pub stage3: Vec<InvertedResidualK>,
    /// Stage 4.
    pub stage4: Vec<InvertedResidualK>,
    /// The final 1x1 conv, BN, ReLU (empty with `conv5_as_stage`).
    pub conv5: Vec<ConvBn>,
    /// `conv5_as_stage`: two inverted-residual blocks in place of `conv5`.
    pub conv5_stage: Vec<InvertedResidualK>,
    /// The buffers of the blocks on [`Planes`], kept for the next forward pass.
    #[module(skip)]
    pub buffers: KeptPool,
}

impl ShuffleNetV2K {
    /// # Shapes
    /// - `x`: `[batch, 3, height, width]`
    /// - output: `[batch, features, ceil(height / 16), ceil(width / 16)]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = forward_chain(&self.input_block, x);
        if self.runs_on_planes() {
            let device = x.device();
            return self.buffers.with(|pool| self.forward_blocks(Planes::from_tensor(x), pool)).into_tensor(&device);
        }
        let x = [&self.stage2, &self.stage3, &self.stage4].into_iter().flatten().fold(x, |x, block| block.forward(x));
        let x = forward_chain(&self.conv5, x);
        self.conv5_stage.iter().fold(x, |x, block| block.forward(x))
    }

    /// The blocks and `conv5` on [`Planes`] (see [`ShuffleNetV2K::runs_on_planes`]), their
    /// buffers from `pool`. The blocks after the first of a stage run in place, the channel
    /// shuffle kept as an order of planes ([`InvertedResidualK::forward_in_place`]); the first
    /// block of the next stage and `conv5` read through that order
    /// ([`InvertedResidualK::forward_planes_in_order`]), which is gathered only where they
    /// cannot. For ShuffleNetV2K16 the channel shuffle copies nothing, where the pass-through
    /// halves were thirteen copies a pass (7–9 ms at 481x641).
    ///
    /// The output leaves the pool (in a tensor) and `x` enters it: the output gets a buffer of
    /// its own size and `x`'s is not kept, so that the pool holds the same buffers from pass
    /// to pass and a stream of one image size zeroes none of them (a pool buffer leaving with
    /// the output had one buffer grown and zeroed again each pass, 5 million values at
    /// 481x641).
    fn forward_blocks(&self, x: Planes, pool: &mut Pool) -> Planes {
        let mut planes = x;
        // whether `planes` is a pool buffer (not `x`'s)
        let mut pooled = false;
        let mut order: Option<Vec<usize>> = None;
        for block in self.blocks() {
            if let Some(next) = block.forward_in_place(&mut planes, order.as_deref(), pool) {
                order = Some(next);
                continue;
            }
            // a stage's first block reads through the order, or gets its input gathered
            let out = match order.take().map(|order| (block.forward_planes_in_order(&planes, &order, pool), order)) {
                Some((Some(out), _)) => out,
                gather => {
                    if let Some((None, order)) = gather {
                        planes = gathered(planes, &order, pool);
                    }
                    block.forward_planes(&planes, pool).expect("runs_on_planes: every block has CPU kernels")
                }
            };
            let done = std::mem::replace(&mut planes, out);
            if std::mem::replace(&mut pooled, true) {
                pool.recycle(done);
            }
        }
        // `conv5` reads through the last stage's order
        if let (Some(order), Some([conv5])) = (&order, cpu_chain(&self.conv5).as_deref())
            && conv5.applies_between_planes()
        {
            let [n, _, h, w] = planes.shape;
            let mut out = Planes::for_output([n, conv5.channels_out(), h, w]);
            conv5.apply_planes(&planes, order, &mut out, &dense(conv5.channels_out()));
            if pooled {
                pool.recycle(planes);
            }
            return out;
        }
        if let Some(order) = order.take() {
            planes = gathered(planes, &order, pool);
        }
        match cpu_chain(&self.conv5) {
            Some(conv5) if !conv5.is_empty() => {
                let [n, c, h, w] = planes.shape;
                let out_channels = conv5.last().map_or(c, |unit| unit.channels_out());
                let mut out = Planes::for_output([n, out_channels, h, w]);
                apply_chain(&conv5, &planes, Channels { first: 0, channels: c }, &mut out, Placement::DENSE, pool);
                if pooled {
                    pool.recycle(planes);
                }
                out
            }
            _ => planes,
        }
    }

    /// The inverted-residual blocks in order; `conv5` comes between stage 4 and `conv5_stage`,
    /// one of which is empty.
    fn blocks(&self) -> impl Iterator<Item = &InvertedResidualK> {
        [&self.stage2, &self.stage3, &self.stage4, &self.conv5_stage].into_iter().flatten()
    }

    /// Whether every convolution after the input block has a CPU kernel (folded for
    /// inference on the CPU), so that the blocks run on [`Planes`].
    fn runs_on_planes(&self) -> bool {
        self.blocks().all(|block| cpu_chain(&block.branch1).is_some() && cpu_chain(&block.branch2).is_some())
            && cpu_chain(&self.conv5).is_some()
    }

    /// Checks that the channels of consecutive modules fit, from the 3 image channels on.
    pub(crate) fn check_channels(&self) -> Option<usize> {
        let c = chain_channels(&self.input_block, 3)?;
        let c = [&self.stage2, &self.stage3, &self.stage4]
            .into_iter()
            .flatten()
            .try_fold(c, |c, block| block.output_channels(c))?;
        let c = chain_channels(&self.conv5, c)?;
        self.conv5_stage.iter().try_fold(c, |c, block| block.output_channels(c))
    }

    pub(crate) fn load(loader: &mut Loader, path: &str) -> Result<Self> {
        let input_block = ConvBn::load_sequential(loader, &format!("{path}.input_block"))?;
        let stage = |loader: &mut Loader, name: &str| -> Result<Vec<InvertedResidualK>> {
            let stage_path = format!("{path}.{name}");
            let blocks = loader.children(&stage_path)?;
            if blocks.is_empty() {
                return Err(loader.fail(&stage_path, "empty stage"));
            }
            blocks.iter().map(|block| InvertedResidualK::load(loader, block)).collect()
        };
        let stage2 = stage(loader, "stage2")?;
        let stage3 = stage(loader, "stage3")?;
        let stage4 = stage(loader, "stage4")?;
        let conv5_path = format!("{path}.conv5");
        let first = loader.children(&conv5_path)?.into_iter().next();
        let as_stage = match &first {
            Some(first) => loader.class(first)? == "InvertedResidualK",
            None => return Err(loader.fail(&conv5_path, "empty")),
        };
        let (conv5, conv5_stage) = match as_stage {
            true => (Vec::new(), stage(loader, "conv5")?),
            false => (ConvBn::load_sequential(loader, &conv5_path)?, Vec::new()),
        };
        let net = Self { input_block, stage2, stage3, stage4, conv5, conv5_stage, buffers: KeptPool::default() };
        if net.check_channels().is_none() {
            return Err(loader.fail(path, "the channels or sizes of its modules do not fit together"));
        }
        Ok(net)
    }
}
