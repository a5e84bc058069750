//! Depth-wise convolution with stride 2 for inference on the CPU: ShuffleNetV2K's 5x5
//! down-sampling convolutions. burn-flex runs stride-2 convolutions with a strided scalar inner
//! loop; splitting each input row into its even and odd columns first makes every kernel tap a
//! contiguous, vectorizable run. Per output value the taps are summed in the same order as
//! burn's (kernel row, then column), the bias added last.

use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

/// The folded weights of one depth-wise convolution with stride 2 (dilation 1).
#[derive(Debug, Clone)]
pub struct DepthwiseStride2 {
    /// `(channels, kh, kw)` row-major.
    weight: Vec<f32>,
    bias: Vec<f32>,
    kernel: [usize; 2],
    padding: [usize; 2],
    relu: bool,
}

impl DepthwiseStride2 {
    /// # Shapes
    /// - `weight`: `[channels, 1, kh, kw]` flattened; `bias`: `[channels]`
    pub fn new(weight: Vec<f32>, bias: Vec<f32>, kernel: [usize; 2], padding: [usize; 2], relu: bool) -> Self {
        Self { weight, bias, kernel, padding, relu }
    }

    /// # Shapes
    /// - `x`: `[batch, channels, height, width]`
    /// - output: `[batch, channels, (height + 2 ph - kh) / 2 + 1, (width + 2 pw - kw) / 2 + 1]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let device = x.device();
        let [n, c, h, w] = x.dims();
        let [kh, kw] = self.kernel;
        let [ph, pw] = self.padding;
        let (oh, ow) = ((h + 2 * ph - kh) / 2 + 1, (w + 2 * pw - kw) / 2 + 1);
        // zero-copy where the tensor is not shared
        let input: Vec<f32> = x.into_data().try_into_vec::<f32>().expect("the network's tensors are f32");
        let mut output = vec![0.0f32; n * c * oh * ow];
        output.par_chunks_mut(oh * ow).zip(input.par_chunks(h * w)).enumerate().for_each(|(plane, (out, inp))| {
            let channel = plane % c;
            let weights = &self.weight[channel * kh * kw..(channel + 1) * kh * kw];
            self.plane(inp, (h, w), out, ow, weights, self.bias[channel]);
        });
        Tensor::from_data(TensorData::new(output, [n, c, oh, ow]), &device)
    }

    /// One `(h, w)` input plane into its output plane of width `ow`.
    fn plane(&self, input: &[f32], (h, w): (usize, usize), out: &mut [f32], ow: usize, weights: &[f32], bias: f32) {
        let [kh, kw] = self.kernel;
        let [ph, pw] = self.padding;
        // even and odd columns of every row
        let (we, wo) = (w.div_ceil(2), w / 2);
        let mut even = vec![0.0f32; h * we];
        let mut odd = vec![0.0f32; h * wo];
        for (y, row) in input.chunks_exact(w).enumerate() {
            for (x, &v) in row.iter().enumerate() {
                if x % 2 == 0 {
                    even[y * we + x / 2] = v;
                } else {
                    odd[y * wo + x / 2] = v;
                }
            }
        }
        // per kernel column: which half, the column shift, and the output columns it reaches
        let taps: Vec<(bool, isize, usize, usize)> = (0..kw)
            .map(|k| {
                let t = k as isize - pw as isize;
                let (is_even, shift, width) =
                    (t.rem_euclid(2) == 0, t.div_euclid(2), if t.rem_euclid(2) == 0 { we } else { wo });
                let lo = (-shift).max(0) as usize;
                let hi = ((width as isize - shift).max(0) as usize).min(ow);
                (is_even, shift, lo, hi.max(lo))
            })
            .collect();
        for (y, out_row) in out.chunks_exact_mut(ow).enumerate() {
            for ky in 0..kh {
                let Some(iy) = (2 * y + ky).checked_sub(ph).filter(|&iy| iy < h) else { continue };
                for (kx, &(is_even, shift, lo, hi)) in taps.iter().enumerate() {
                    let (source, width) = if is_even { (&even, we) } else { (&odd, wo) };
                    let weight = weights[ky * kw + kx];
                    let start = (iy * width) as isize + lo as isize + shift;
                    let run = &source[start as usize..start as usize + (hi - lo)];
                    for (o, &v) in out_row[lo..hi].iter_mut().zip(run) {
                        *o += weight * v;
                    }
                }
            }
            for o in out_row.iter_mut() {
                *o += bias;
                if self.relu {
                    *o = o.max(0.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::Conv2d;
    use burn::tensor::Device;
    use burn::tensor::activation::relu;

    use super::*;

    /// burn's own convolution and this one on the same random input and weights.
    fn compare(c: usize, h: usize, w: usize, k: usize, p: usize) {
        let device = Device::default();
        let value = |i: usize| ((i * 7919 % 1000) as f32 / 500.0) - 1.0;
        let x: Vec<f32> = (0..2 * c * h * w).map(value).collect();
        let weight: Vec<f32> = (0..c * k * k).map(|i| value(i * 31 + 5)).collect();
        let bias: Vec<f32> = (0..c).map(|i| value(i * 13 + 1)).collect();
        let conv = Conv2d {
            weight: Param::from_tensor(Tensor::from_data(TensorData::new(weight.clone(), [c, 1, k, k]), &device)),
            bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(bias.clone(), [c]), &device))),
            stride: [2, 2],
            kernel_size: [k, k],
            dilation: [1, 1],
            groups: c,
            padding: PaddingConfig2d::Explicit(p, p, p, p),
        };
        let input = || Tensor::<4>::from_data(TensorData::new(x.clone(), [2, c, h, w]), &device);
        let expected = relu(conv.forward(input()));
        let ours = DepthwiseStride2::new(weight, bias, [k, k], [p, p], true).forward(input());
        assert_eq!(ours.dims(), expected.dims(), "{c}x{h}x{w} k{k} p{p}");
        let (a, b) = (ours.into_data().try_to_vec::<f32>().unwrap(), expected.into_data().try_to_vec::<f32>().unwrap());
        let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
        assert!(diff < 1e-5, "{c}x{h}x{w} k{k} p{p}: max |diff| {diff}");
    }

    #[test]
    fn equals_burns_convolution() {
        for (c, h, w, k, p) in [(3, 9, 11, 5, 2), (4, 10, 12, 5, 2), (2, 7, 8, 3, 1), (1, 5, 5, 5, 2), (3, 6, 13, 3, 0)]
        {
            compare(c, h, w, k, p);
        }
    }
}
