//! Running a network on preprocessed images and binding its heads to the decoder.

use burn::tensor::{Device, Tensor, TensorData};
use ndarray::Array4;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::headmeta::{CafMeta, CifMeta, HeadMeta};
use pifpaf::preprocess::Prepared;
use pifpaf::tracking::{PoseSimilarity, PoseSimilarityConfig, TrackingConfig, TrackingPose};

use crate::predictor::PoseDecoder;
use crate::tracking::FeatureCache;
use crate::{Error, HeadKind, Network, Result};

/// The head outputs of a batch as the network leaves them: on its device. A GPU computes them
/// asynchronously, so holding them here lets the next batch start before they are read;
/// [`DeviceFields::to_host`] waits for them and copies them to the host in one transfer.
pub struct DeviceFields {
    /// Every head's output, `[batch, fields, components, h, w]`.
    outputs: Vec<Tensor<5>>,
}

impl DeviceFields {
    /// Every head's fields for each image, in openpifpaf's eval layout
    /// `(fields, components, h, w)`: `result[image][head]`. Off the CPU the heads are first
    /// joined on the device, so that one copy brings them all.
    pub fn to_host(self) -> Result<Vec<Vec<Array4<f32>>>> {
        crate::profile::layer(|| "fields to the host".into(), 0.0, || self.copy_to_host())
    }

    fn copy_to_host(self) -> Result<Vec<Vec<Array4<f32>>>> {
        let Some(first) = self.outputs.first() else { return Ok(Vec::new()) };
        let n = first.dims()[0];
        let shapes: Vec<[usize; 5]> = self.outputs.iter().map(|o| o.dims()).collect();
        let device = first.device();
        let sizes: Vec<usize> = shapes.iter().map(|[_, f, c, h, w]| f * c * h * w).collect();
        // per head, the values of all images in a row
        let per_head: Vec<Vec<f32>> = if device == Device::flex() {
            self.outputs.into_iter().map(values).collect::<Result<_>>()?
        } else {
            let flat = self.outputs.into_iter().zip(&sizes).map(|(o, &size)| o.reshape([n, size])).collect();
            let joined = values(Tensor::cat(flat, 1))?;
            let total: usize = sizes.iter().sum();
            let mut per_head: Vec<Vec<f32>> = sizes.iter().map(|&size| Vec::with_capacity(n * size)).collect();
            for image in joined.chunks_exact(total) {
                let mut at = 0;
                for (head, &size) in per_head.iter_mut().zip(&sizes) {
                    head.extend_from_slice(&image[at..at + size]);
                    at += size;
                }
            }
            per_head
        };
        let mut per_image: Vec<Vec<Array4<f32>>> = (0..n).map(|_| Vec::with_capacity(shapes.len())).collect();
        for ((data, &[_, fields, components, fh, fw]), &size) in per_head.iter().zip(&shapes).zip(&sizes) {
            for (image, chunk) in per_image.iter_mut().zip(data.chunks_exact(size)) {
                let array = Array4::from_shape_vec((fields, components, fh, fw), chunk.to_vec())
                    .map_err(|e| Error::Input { what: "head output".into(), reason: e.to_string() })?;
                image.push(array);
            }
        }
        Ok(per_image)
    }
}

/// A tensor's values on the host.
fn values<const D: usize>(tensor: Tensor<D>) -> Result<Vec<f32>> {
    tensor
        .into_data()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Input { what: "head output".into(), reason: format!("{e:?}") })
}

impl Network {
    /// Every head's fields for each image of a batch, in openpifpaf's eval layout
    /// `(fields, components, h, w)`: `result[image][head]`. The images must have one size.
    pub fn fields(&self, images: &[&Prepared]) -> Result<Vec<Vec<Array4<f32>>>> {
        self.fields_on_device(images)?.to_host()
    }

    /// [`Network::fields`], left on the device.
    pub fn fields_on_device(&self, images: &[&Prepared]) -> Result<DeviceFields> {
        let Some(first) = images.first() else { return Ok(DeviceFields { outputs: Vec::new() }) };
        let (h, w) = (first.height, first.width);
        if let Some(other) = images.iter().find(|p| (p.height, p.width) != (h, w)) {
            return Err(Error::Input {
                what: "batch".into(),
                reason: format!("images of {}x{} and {}x{} cannot be stacked", w, h, other.width, other.height),
            });
        }
        let values: Vec<f32> = images.iter().flat_map(|p| p.values.iter().copied()).collect();
        self.fields_of_on_device(values, [images.len(), 3, h, w])
    }

    /// [`Network::fields`] for a raw input tensor `(batch, 3, h, w)`, e.g. an `input.npy`.
    pub fn fields_of(&self, values: Vec<f32>, shape: [usize; 4]) -> Result<Vec<Vec<Array4<f32>>>> {
        self.fields_of_on_device(values, shape)?.to_host()
    }

    /// [`Network::fields_of`], left on the device.
    pub fn fields_of_on_device(&self, values: Vec<f32>, shape: [usize; 4]) -> Result<DeviceFields> {
        check_input(&values, shape)?;
        let x = Tensor::<4>::from_data(TensorData::new(values, shape), &self.device());
        Ok(DeviceFields { outputs: self.shell.forward(x) })
    }

    /// The fields of the next frame of a sequence (batch of one): a tracking network's TCAF
    /// head pairs it with the previous frame held in `cache` ([`Shell::forward_frame`]).
    ///
    /// [`Shell::forward_frame`]: crate::Shell::forward_frame
    pub fn frame_fields(&self, frame: &Prepared, cache: &mut FeatureCache) -> Result<Vec<Array4<f32>>> {
        first_image(self.frame_fields_on_device(frame, cache)?.to_host()?)
    }

    /// [`Network::frame_fields`], left on the device.
    pub fn frame_fields_on_device(&self, frame: &Prepared, cache: &mut FeatureCache) -> Result<DeviceFields> {
        self.frame_fields_of_on_device(frame.values.clone(), [1, 3, frame.height, frame.width], cache)
    }

    /// [`Network::frame_fields`] for a raw input tensor `(1, 3, h, w)`, e.g. an `input.npy`.
    pub fn frame_fields_of(
        &self,
        values: Vec<f32>,
        shape: [usize; 4],
        cache: &mut FeatureCache,
    ) -> Result<Vec<Array4<f32>>> {
        first_image(self.frame_fields_of_on_device(values, shape, cache)?.to_host()?)
    }

    fn frame_fields_of_on_device(
        &self,
        values: Vec<f32>,
        shape: [usize; 4],
        cache: &mut FeatureCache,
    ) -> Result<DeviceFields> {
        check_input(&values, shape)?;
        if shape[0] != 1 {
            return Err(Error::Input {
                what: "frame".into(),
                reason: format!("shape {shape:?}: a frame of a sequence is a batch of one"),
            });
        }
        let x = Tensor::<4>::from_data(TensorData::new(values, shape), &self.device());
        Ok(DeviceFields { outputs: self.shell.forward_frame(x, cache) })
    }

    /// The first CIF head and the CAF head after it (as openpifpaf's `CifCaf.factory` pairs
    /// them), with the CIF head's index.
    fn cif_caf(&self) -> Result<(usize, &CifMeta, &CafMeta)> {
        let (i, cif) = self
            .heads
            .iter()
            .enumerate()
            .find_map(|(i, h)| match h {
                HeadMeta::Cif(m) => Some((i, m)),
                _ => None,
            })
            .ok_or(Error::MissingHead { kind: HeadKind::Cif })?;
        match self.heads.get(i + 1) {
            Some(HeadMeta::Caf(caf)) => Ok((i, cif, caf)),
            _ => Err(Error::MissingHead { kind: HeadKind::Caf }),
        }
    }

    /// The skeleton openpifpaf draws: that of the CAF head after the first CIF head.
    pub fn draw_skeleton(&self) -> Result<Vec<pifpaf::metadata::Connection>> {
        Ok(self.cif_caf()?.2.skeleton.clone())
    }

    /// The decoder of the first CIF head and the CAF head after it, with the dense head
    /// `caf25` when `dense` is set, bound to those heads.
    pub fn decoder(&self, config: CifCafConfig, dense: bool) -> Result<PoseDecoder> {
        let (cif_index, cif, caf) = self.cif_caf()?;
        let mut cafs: Vec<&CafMeta> = vec![caf];
        let mut indices = vec![cif_index, cif_index + 1];
        if dense {
            let (i, meta) = self
                .heads
                .iter()
                .enumerate()
                .find_map(|(i, h)| match h {
                    HeadMeta::Caf(m) if m.name == "caf25" => Some((i, m)),
                    _ => None,
                })
                .ok_or(Error::MissingHead { kind: HeadKind::DenseCaf })?;
            cafs.push(meta);
            indices.push(i);
        }
        Ok(PoseDecoder::new(CifCaf::new(cif, &cafs, config)?, indices))
    }

    /// The TCAF tracking decoder of a tracking network's CIF, CAF and TCAF heads (openpifpaf's
    /// `TrackingPose.factory`: three heads in a row), with their indices.
    pub fn tracker(&self, config: TrackingConfig) -> Result<(TrackingPose, [usize; 3])> {
        let (i, cif, caf) = self.cif_caf()?;
        let Some(HeadMeta::Tcaf(tcaf)) = self.heads.get(i + 2) else {
            return Err(Error::MissingHead { kind: HeadKind::Tcaf });
        };
        Ok((TrackingPose::new(cif, caf, tcaf, config)?, [i, i + 1, i + 2]))
    }

    /// The pose-similarity tracker over the first CIF head and the CAF head after it, with
    /// their indices.
    pub fn pose_similarity(&self, config: PoseSimilarityConfig) -> Result<(PoseSimilarity, [usize; 2])> {
        let (i, cif, caf) = self.cif_caf()?;
        Ok((PoseSimilarity::new(cif, caf, config)?, [i, i + 1]))
    }
}

/// Checks that `values` fill an input tensor of `shape` `(batch, 3, height >= 2, width >= 2)`.
fn check_input(values: &[f32], shape: [usize; 4]) -> Result<()> {
    let [n, c, h, w] = shape;
    if c != 3 || h < 2 || w < 2 || values.len() != n * c * h * w {
        return Err(Error::Input {
            what: "input".into(),
            reason: format!("{} values of shape {shape:?}; expected (batch, 3, height >= 2, width >= 2)", values.len()),
        });
    }
    Ok(())
}

/// The fields of the one image of a batch (a frame, a single image).
pub(crate) fn first_image(per_image: Vec<Vec<Array4<f32>>>) -> Result<Vec<Array4<f32>>> {
    per_image
        .into_iter()
        .next()
        .ok_or_else(|| Error::Input { what: "network".into(), reason: "the network returned no fields".into() })
}
