//! openpifpaf's `CompositeField4` head: dropout, one 1x1 convolution, sub-pixel convolution
//! (pixel shuffle) by the head's upsample stride with the reference's border crop, and in eval
//! mode the activations that turn raw outputs into the decoder's fields.
//!
//! Folded for inference on the CPU, the convolution is the backbone's packed matrix product
//! ([`CpuConv`]), and pixel shuffle, crop and activations are one pass from its output planes
//! to the fields, where burn would copy the output for each of them.

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, PixelShuffle};
use burn::tensor::activation::{sigmoid, softplus};
use burn::tensor::{Tensor, TensorData};
use multiversion::multiversion;
use pifpaf::headmeta::{FieldLayout, HeadMeta};
use rayon::prelude::*;

use crate::Result;
use crate::layers::cpu::{Channels, Placement, Planes};
use crate::layers::{ConvBn, CpuConv};
use crate::loader::Loader;

/// A composite-field head.
#[derive(Module, Debug)]
pub struct CompositeField4 {
    /// Dropout on the head's input with openpifpaf's `--cf4-dropout` probability (identity in
    /// inference). burn's is element-wise where openpifpaf's `Dropout2d` drops whole channels:
    /// training must mind the difference.
    pub dropout: Dropout,
    /// The 1x1 convolution to `fields x components x upsample²` channels (burn's, or folded
    /// for inference on the CPU, a [`CpuConv`]).
    pub conv: ConvBn,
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
        self.shuffle(self.conv.forward(self.dropout.forward(x)))
    }

    /// The convolution's output pixel-shuffled, cropped and viewed as fields x components.
    ///
    /// # Shapes
    /// - `x`: `[batch, fields x components x upsample², height, width]`
    /// - output: `[batch, fields, components, height', width']` ([`CompositeField4::forward_raw`])
    fn shuffle(&self, mut x: Tensor<4>) -> Tensor<5> {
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
        if let Some(conv) = &self.conv.cpu {
            let device = x.device();
            return self.fields_of_planes(conv, &Planes::from_tensor(x), &device);
        }
        let x = self.forward_raw(x);
        crate::profile::layer(|| "head fields (sigmoid, offsets, softplus)".into(), 0.0, || self.eval_layout(x))
    }

    /// Whether the convolution is folded for the CPU, so that [`CompositeField4::forward_planes`]
    /// runs.
    pub fn runs_on_planes(&self) -> bool {
        self.conv.cpu.is_some()
    }

    /// [`CompositeField4::forward`] of features held in [`Planes`] (several heads read them
    /// without a copy), to a tensor on `device`; `None` unless the head
    /// [runs on planes](CompositeField4::runs_on_planes).
    pub fn forward_planes(&self, x: &Planes, device: &burn::tensor::Device) -> Option<Tensor<5>> {
        Some(self.fields_of_planes(self.conv.cpu.as_ref()?, x, device))
    }

    /// The convolution's output planes, then the fields in one pass ([`eval_fields`]).
    fn fields_of_planes(&self, conv: &CpuConv, x: &Planes, device: &burn::tensor::Device) -> Tensor<5> {
        let [n, c, h, w] = x.shape;
        let mut raw = Planes::for_output([n, conv.channels_out(), h, w]);
        conv.apply(x, Channels { first: 0, channels: c }, &mut raw, Placement::DENSE);
        let upsample = self.upsample.as_ref().map_or(1, |u| u.upscale_factor);
        let (fields, shape) = crate::profile::layer(
            || "head fields (pixel shuffle, crop, sigmoid, offsets, softplus)".into(),
            0.0,
            || eval_fields(&raw, self.layout(), upsample),
        );
        Tensor::from_data(TensorData::new(fields, shape), device)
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

    /// The head at `path` for `meta`, reading `in_channels` channels (its base network's
    /// features, or a TCAF head's).
    pub(crate) fn load(loader: &mut Loader, path: &str, meta: &HeadMeta, in_channels: usize) -> Result<Self> {
        let class = loader.class(path)?;
        if class != "CompositeField4" {
            return Err(loader.fail(path, format!("head class {class} is not supported")));
        }
        let layout = meta.layout();
        let upsample = meta.strides().upsample();
        let conv_path = format!("{path}.conv");
        let conv = ConvBn::load(loader, &conv_path, None, false, true)?;
        let (input, groups) = (conv.geometry.in_channels, conv.geometry.groups);
        if input != in_channels || groups != 1 {
            return Err(loader.fail(
                &conv_path,
                format!("reads {input} channels in {groups} group(s) where the head's input has {in_channels}"),
            ));
        }
        let expected = layout.n_fields * layout.n_components() * upsample * upsample;
        let (out, kernel) = (conv.geometry.out_channels, conv.geometry.kernel);
        if out != expected || kernel != [1, 1] || conv.geometry.stride != [1, 1] || conv.geometry.padding != [0, 0] {
            return Err(loader.fail(
                &conv_path,
                format!("a {}x{} conv to {out} channels does not make {} fields of {} components upsampled {upsample}x ({expected} channels)",
                    kernel[0], kernel[1], layout.n_fields, layout.n_components()),
            ));
        }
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

/// The fields in openpifpaf's eval layout from the raw convolution output `raw` (`[batch,
/// fields x components x upsample², h, w]`) in one pass: each value of output plane (field,
/// component) read where the pixel shuffle by `upsample` and the crop of `(upsample - 1) / 2`
/// leading and `upsample / 2` trailing rows and columns put it, then the activation of its
/// component, as [`CompositeField4::forward`] applies them. The values and their shape
/// `[batch, fields, components, height', width']`.
fn eval_fields(raw: &Planes, layout: FieldLayout, upsample: usize) -> (Vec<f32>, [usize; 5]) {
    let [n, channels, h, w] = raw.shape;
    let components = layout.n_components();
    assert_eq!(channels, layout.n_fields * components * upsample * upsample, "{channels} raw head channels");
    let (low, high) = ((upsample - 1) / 2, upsample / 2);
    let (oh, ow) = ((h * upsample).saturating_sub(low + high), (w * upsample).saturating_sub(low + high));
    let shape = [n, layout.n_fields, components, oh, ow];
    let mut fields = vec![0.0f32; shape.iter().product()];
    if oh == 0 || ow == 0 {
        return (fields, shape);
    }
    let plane = h * w;
    fields.par_chunks_exact_mut(oh * ow).enumerate().for_each(|(index, out)| {
        // output plane `index` is field x component `index % (fields x components)` of image
        // `index / (fields x components)`: the first of its `upsample²` raw planes
        let first = index * upsample * upsample;
        let activation = Activation::of(layout, index % components);
        for (yo, row) in out.chunks_exact_mut(ow).enumerate() {
            let (y, dy) = ((yo + low) / upsample, (yo + low) % upsample);
            let row_start = (first + dy * upsample) * plane + y * w;
            // output column `xo` is column `x` of raw plane `dx` after the row's first
            let (mut x, mut dx) = (low / upsample, low % upsample);
            for value in row.iter_mut() {
                *value = raw.data[row_start + dx * plane + x];
                dx += 1;
                if dx == upsample {
                    (x, dx) = (x + 1, 0);
                }
            }
            activate(activation, row, yo);
        }
    });
    (fields, shape)
}

/// What [`CompositeField4::forward`] does to each component of the raw output.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Activation {
    /// The spread `b`: left raw.
    Raw,
    /// A confidence: sigmoid (burn-flex's, of two branches that never overflow).
    Sigmoid,
    /// A vector's x or y: plus the cell's column or row.
    Offset { y: bool },
    /// A scale: softplus (burn's, `x` itself above 20).
    Softplus,
}

impl Activation {
    fn of(layout: FieldLayout, component: usize) -> Self {
        let vectors = layout.vectors();
        match component {
            c if c == layout.spread() => Self::Raw,
            c if c < vectors.start => Self::Sigmoid,
            c if vectors.contains(&c) => Self::Offset { y: (c - vectors.start) % 2 == 1 },
            _ => Self::Softplus,
        }
    }
}

/// [`Activation`] `activation` applied to `row`, the raw values of field row `y`, in place, in
/// loops the compiler vectorizes for the best SIMD instructions at hand: the exponential and
/// logarithm are [`exp`] and [`ln_1p_unit`], within 1 and 2 ulp of the C library's, whose
/// calls (one for each confidence, two for each scale) do not vectorize. ShuffleNetV2K16's heads
/// at 481x641 on one thread: 11.8 -> 7.3 ms for the fields from the convolutions' output.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn activate(activation: Activation, row: &mut [f32], y: usize) {
    match activation {
        Activation::Raw => {}
        Activation::Offset { y: false } => row.iter_mut().enumerate().for_each(|(x, v)| *v += x as f32),
        Activation::Offset { y: true } => row.iter_mut().for_each(|v| *v += y as f32),
        // 1 / (1 + e^-v) for v >= 0, e^v / (1 + e^v) below: both from e^-|v|, which never
        // overflows (burn-flex's two branches)
        Activation::Sigmoid => row.iter_mut().for_each(|v| {
            let e = exp(-v.abs());
            let s = 1.0 / (1.0 + e);
            *v = if v.is_nan() {
                *v
            } else if *v >= 0.0 {
                s
            } else {
                e * s
            };
        }),
        // ln(1 + e^v) = max(v, 0) + ln(1 + e^-|v|); `v` itself above 20 (burn's threshold)
        Activation::Softplus => row.iter_mut().for_each(|v| {
            let softplus = v.max(0.0) + ln_1p_unit(exp(-v.abs()));
            *v = if *v > 20.0 || v.is_nan() { *v } else { softplus };
        }),
    }
}

/// `e^x` for `x <= 0` (the activations' arguments), to within 1 ulp: `x = n ln 2 + r`, `|r| <=
/// ln 2 / 2`, `e^r` by Cephes' `expf` polynomial, `2^n` from the exponent bits; 0 below -87
/// (where `f32` has no normal values). Selects, no branches, so that loops over it vectorize.
#[inline(always)]
fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let clamped = x.max(-87.0);
    let n = (clamped * std::f32::consts::LOG2_E).round();
    let r = clamped - n * LN2_HI - n * LN2_LO;
    let p = 1.987_569_2e-4;
    let p = p * r + 1.398_2e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let e_r = p * r * r + r + 1.0;
    // n in [-126, 0]: a normal power of two
    let e = e_r * f32::from_bits(((n as i32 + 127) as u32) << 23);
    if x < -87.0 { 0.0 } else { e }
}

/// `ln(1 + t)` for `t` in `[0, 1]`, to within 2 ulp relatively, also where `t` is tiny:
/// `ln(u)`, `u = 1 + t` as `2^k m` with `m` in `[sqrt(1/2), sqrt(2))` and Cephes' `logf`
/// polynomial in `m - 1`, times `t / (u - 1)`, which undoes the rounding of `1 + t`
/// (Goldberg, "What every computer scientist should know about floating-point arithmetic",
/// 1991, theorem 4). Selects, no branches.
#[inline(always)]
fn ln_1p_unit(t: f32) -> f32 {
    let u = 1.0 + t;
    // u in [1, 2]: k = 1 where u >= sqrt(2)
    let big = u >= std::f32::consts::SQRT_2;
    let m = if big { u * 0.5 } else { u };
    let k = if big { 1.0 } else { 0.0 };
    let f = m - 1.0;
    let p = 7.037_683_6e-2;
    let p = p * f - 1.151_461_e-1;
    let p = p * f + 1.167_699_9e-1;
    let p = p * f - 1.242_014_1e-1;
    let p = p * f + 1.424_932_3e-1;
    let p = p * f - 1.666_805_8e-1;
    let p = p * f + 2.000_071_5e-1;
    let p = p * f - 2.499_999_4e-1;
    let p = p * f + 3.333_333e-1;
    let ln_m = f + f * f * (p * f - 0.5);
    let ln_u = k * std::f32::consts::LN_2 + ln_m;
    let d = u - 1.0;
    if d == 0.0 { t } else { ln_u * (t / d) }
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

#[cfg(test)]
mod tests {
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Device;

    use super::*;
    use crate::layers::ConvGeometry;

    /// A head of `layout` upsampled by `upsample` with burn's convolution (its weights are not
    /// read: the tests give it the convolution's output).
    fn head(layout: FieldLayout, upsample: usize, features: usize) -> CompositeField4 {
        let out_channels = layout.n_fields * layout.n_components() * upsample * upsample;
        let geometry = ConvGeometry {
            in_channels: features,
            out_channels,
            groups: 1,
            kernel: [1, 1],
            stride: [1, 1],
            padding: [0, 0],
            dilation: [1, 1],
        };
        let conv = Conv2dConfig::new([features, out_channels], [1, 1]).init(&Device::flex());
        CompositeField4 {
            dropout: DropoutConfig::new(0.0).init(),
            conv: ConvBn { conv: Some(conv), bn: None, relu: false, cpu: None, geometry },
            upsample: (upsample > 1).then_some(PixelShuffle { upscale_factor: upsample }),
            n_fields: layout.n_fields,
            n_confidences: layout.n_confidences,
            n_vectors: layout.n_vectors,
            n_scales: layout.n_scales,
        }
    }

    /// The units in the last place between `a` and `b` (of one sign).
    fn ulps(a: f32, b: f32) -> u32 {
        a.to_bits().abs_diff(b.to_bits())
    }

    /// The activations' exponential and logarithm stay within 2 units in the last place of the
    /// C library's over their whole range (every 97th `f32`), and the exponential is 0 where
    /// `f32` has no normal values.
    #[test]
    fn exp_and_ln_1p_are_the_c_librarys_to_2_ulp() {
        let (mut worst_exp, mut worst_ln) = (0, 0);
        for bits in (0..=f32::MAX.to_bits()).step_by(97) {
            let v = f32::from_bits(bits);
            if v <= 87.0 {
                worst_exp = worst_exp.max(ulps(exp(-v), (-v).exp()));
            }
            if v <= 1.0 {
                worst_ln = worst_ln.max(ulps(ln_1p_unit(v), v.ln_1p()));
            }
        }
        assert!(worst_exp <= 2 && worst_ln <= 2, "{worst_exp} and {worst_ln} ulp");
        assert_eq!((exp(-87.5), exp(-1e30), exp(f32::NEG_INFINITY)), (0.0, 0.0, 0.0));
        assert_eq!((exp(0.0), ln_1p_unit(0.0), ln_1p_unit(1e-30)), (1.0, 0.0, 1e-30));
    }

    /// The one pass from the raw planes gives burn's pixel shuffle, crop and activations, for
    /// CIF and CAF layouts, upsampled 1, 2 and 3 times, over values that reach softplus's
    /// threshold and both of sigmoid's branches, and NaN.
    #[test]
    fn eval_fields_equal_burns_shuffle_and_activations() {
        for (layout, upsample, (h, w)) in [
            (FieldLayout::cif(3), 2, (5, 7)),
            (FieldLayout::caf(2), 2, (4, 3)),
            (FieldLayout::cif(2), 1, (3, 6)),
            (FieldLayout::caf(1), 3, (2, 5)),
        ] {
            let head = head(layout, upsample, 4);
            let n = 2;
            let channels = layout.n_fields * layout.n_components() * upsample * upsample;
            let mut values: Vec<f32> =
                (0..n * channels * h * w).map(|i| ((i * 7919 % 1001) as f32 - 500.0) / 20.0).collect();
            // (in the middle raw plane of the first field's spread, which no crop removes)
            values[(upsample * upsample / 2) * h * w + w + 1] = f32::NAN;
            let raw = Planes { data: values.into(), shape: [n, channels, h, w] };
            let (ours, shape) = eval_fields(&raw, layout, upsample);
            let theirs = head.eval_layout(head.shuffle(raw.clone().into_tensor(&Device::flex())));
            assert_eq!(theirs.dims(), shape);
            let theirs = theirs.into_data().try_into_vec::<f32>().unwrap();
            assert_eq!(ours.len(), theirs.len());
            let nan = ours.iter().filter(|v| v.is_nan()).count();
            assert_eq!(nan, 1, "{layout:?} x{upsample}: the NaN raw value is one field value");
            for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
                assert!(
                    a == b || (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-6 * b.abs().max(1.0),
                    "{layout:?} x{upsample} at {i}: {a} vs {b}"
                );
            }
        }
    }
}
