//! openpifpaf's `CompositeField4` head: dropout, one 1x1 convolution, sub-pixel convolution
//! (pixel shuffle) by the head's upsample stride with the reference's border crop, and in eval
//! mode the activations that turn raw outputs into the decoder's fields.

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::{Dropout, DropoutConfig, PixelShuffle};
use burn::tensor::activation::{sigmoid, softplus};
use burn::tensor::{Tensor, TensorData};
use pifpaf::headmeta::{FieldLayout, HeadMeta};

use crate::Result;
use crate::layers::{ConvBn, convolve};
use crate::loader::Loader;

/// A composite-field head.
#[derive(Module, Debug)]
pub struct CompositeField4 {
    /// Dropout on the head's input with openpifpaf's `--cf4-dropout` probability (identity in
    /// inference). burn's is element-wise where openpifpaf's `Dropout2d` drops whole channels:
    /// training must mind the difference.
    pub dropout: Dropout,
    /// The 1x1 convolution to `fields x components x upsample²` channels.
    pub conv: Conv2d,
    /// The sub-pixel upsampling, when the upsample stride is above 1.
    pub upsample: Option<PixelShuffle>,
    /// Fields per head.
    pub n_fields: usize,
    /// Confidence components per field.
    pub n_confidences: usize,
    /// Vector components per field.
    pub n_vectors: usize,
    /// Scale components per field.
    pub n_scales: usize,
}

impl CompositeField4 {
    /// The head's field layout.
    pub fn layout(&self) -> FieldLayout {
        FieldLayout {
            n_fields: self.n_fields,
            n_confidences: self.n_confidences,
            n_vectors: self.n_vectors,
            n_scales: self.n_scales,
        }
    }

    /// The raw head output, as in training: convolution, pixel shuffle and crop, viewed as
    /// fields x components.
    ///
    /// # Shapes
    /// - `x`: `[batch, features, height, width]`
    /// - output: `[batch, fields, components, height', width']` with
    ///   `height' = height * upsample - (upsample - 1)`
    pub fn forward_raw(&self, x: Tensor<4>) -> Tensor<5> {
        let [n, _, h, w] = x.dims();
        let [out, features, kh, kw] = self.conv.weight.dims();
        let flops = 2.0 * (n * out * h * w * features * kh * kw) as f64;
        let kind = || format!("head {}", crate::profile::conv_kind("burn ", [kh, kw], self.conv.stride));
        let mut x = crate::profile::layer(kind, flops, || convolve(&self.conv, self.dropout.forward(x)));
        if let Some(upsample) = &self.upsample {
            x = crate::profile::layer(|| "head pixel shuffle".into(), 0.0, || upsample.forward(x));
            let factor = upsample.upscale_factor;
            let (low, high) = ((factor - 1) / 2, factor / 2);
            let [_, _, h, w] = x.dims();
            x = x.narrow(2, low, h - low - high).narrow(3, low, w - low - high);
        }
        let [n, _, h, w] = x.dims();
        x.reshape([n, self.n_fields, self.layout().n_components(), h, w])
    }

    /// The fields in openpifpaf's eval layout: sigmoid on the confidences, the cell index
    /// added to every vector, softplus on the scales; the spread `b` left raw.
    ///
    /// # Shapes
    /// - `x`: `[batch, features, height, width]`
    /// - output: `[batch, fields, components, height', width']`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<5> {
        let x = self.forward_raw(x);
        crate::profile::layer(|| "head fields (sigmoid, offsets, softplus)".into(), 0.0, || self.eval_layout(x))
    }

    /// The raw output in openpifpaf's eval layout ([`CompositeField4::forward`]).
    fn eval_layout(&self, x: Tensor<5>) -> Tensor<5> {
        let layout = self.layout();
        let [_, _, _, h, w] = x.dims();
        let index = index_field(h, w, &x.device());
        let mut parts = vec![x.clone().narrow(2, layout.spread(), 1)];
        parts.push(sigmoid(x.clone().narrow(2, layout.confidence(0), layout.n_confidences)));
        for v in 0..layout.n_vectors {
            parts.push(x.clone().narrow(2, layout.vector_x(v), 2) + index.clone());
        }
        if layout.n_scales > 0 {
            parts.push(softplus(x.narrow(2, layout.scale(0), layout.n_scales), 1.0));
        }
        Tensor::cat(parts, 2)
    }

    pub(crate) fn load(loader: &mut Loader, path: &str, meta: &HeadMeta) -> Result<Self> {
        let class = loader.class(path)?;
        if class != "CompositeField4" {
            return Err(loader.fail(path, format!("head class {class} is not supported")));
        }
        let layout = meta.layout();
        let upsample = meta.strides().upsample();
        let conv_path = format!("{path}.conv");
        // burn's convolution: the head's output is reshaped, not run by the CPU kernels
        let unit = ConvBn::load(loader, &conv_path, None, false, false)?;
        let expected = layout.n_fields * layout.n_components() * upsample * upsample;
        let (out, kernel) = (unit.geometry.out_channels, unit.geometry.kernel);
        let Some(conv) = unit.conv.filter(|_| out == expected && kernel == [1, 1] && unit.geometry.stride == [1, 1])
        else {
            return Err(loader.fail(
                &conv_path,
                format!("a {}x{} conv to {out} channels does not make {} fields of {} components upsampled {upsample}x ({expected} channels)",
                    kernel[0], kernel[1], layout.n_fields, layout.n_components()),
            ));
        };
        let p = match loader.exists(&format!("{path}.dropout")) {
            true => loader.float(&format!("{path}.dropout"), "p")?,
            false => 0.0,
        };
        if !(0.0..1.0).contains(&p) {
            return Err(loader.fail(path, format!("dropout probability {p} is outside [0, 1)")));
        }
        Ok(Self {
            dropout: DropoutConfig::new(p).init(),
            conv,
            upsample: (upsample > 1).then_some(PixelShuffle { upscale_factor: upsample }),
            n_fields: layout.n_fields,
            n_confidences: layout.n_confidences,
            n_vectors: layout.n_vectors,
            n_scales: layout.n_scales,
        })
    }
}

/// The cell index `(x, y)` of every field cell (openpifpaf `index_field_torch`).
///
/// # Shapes
/// - output: `[1, 1, 2, height, width]`
fn index_field(height: usize, width: usize, device: &burn::tensor::Device) -> Tensor<5> {
    let xs = (0..height).flat_map(|_| (0..width).map(|x| x as f32));
    let ys = (0..height).flat_map(|y| std::iter::repeat_n(y as f32, width));
    let values: Vec<f32> = xs.chain(ys).collect();
    Tensor::from_data(TensorData::new(values, [1, 1, 2, height, width]), device)
}
