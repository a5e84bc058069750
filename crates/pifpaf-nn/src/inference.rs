//! Running a network on preprocessed images and binding its heads to the decoder.

use burn::tensor::{Tensor, TensorData};
use ndarray::Array4;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::headmeta::{CafMeta, CifMeta, HeadMeta};
use pifpaf::preprocess::Prepared;
use pifpaf::tracking::{PoseSimilarity, PoseSimilarityConfig, TrackingConfig, TrackingPose};

use crate::tracking::FeatureCache;
use crate::{Error, Network, Result};

impl Network {
    /// Every head's fields for each image of a batch, in openpifpaf's eval layout
    /// `(fields, components, h, w)`: `result[image][head]`. The images must have one size.
    pub fn fields(&self, images: &[&Prepared]) -> Result<Vec<Vec<Array4<f32>>>> {
        let Some(first) = images.first() else { return Ok(Vec::new()) };
        let (h, w) = (first.height, first.width);
        if let Some(other) = images.iter().find(|p| (p.height, p.width) != (h, w)) {
            return Err(Error::Input {
                what: "batch".into(),
                reason: format!("images of {}x{} and {}x{} cannot be stacked", w, h, other.width, other.height),
            });
        }
        let values: Vec<f32> = images.iter().flat_map(|p| p.values.iter().copied()).collect();
        self.fields_of(values, [images.len(), 3, h, w])
    }

    /// [`Network::fields`] for a raw input tensor `(batch, 3, h, w)`, e.g. an `input.npy`.
    pub fn fields_of(&self, values: Vec<f32>, shape: [usize; 4]) -> Result<Vec<Vec<Array4<f32>>>> {
        check_input(&values, shape)?;
        let n = shape[0];
        let device = self.device();
        let x = Tensor::<4>::from_data(TensorData::new(values, shape), &device);
        arrays(self.shell.forward(x), n)
    }

    /// The fields of the next frame of a sequence (batch of one): a tracking network's TCAF
    /// head pairs it with the previous frame held in `cache` ([`Shell::forward_frame`]).
    ///
    /// [`Shell::forward_frame`]: crate::Shell::forward_frame
    pub fn frame_fields(&self, frame: &Prepared, cache: &mut FeatureCache) -> Result<Vec<Array4<f32>>> {
        self.frame_fields_of(frame.values.clone(), [1, 3, frame.height, frame.width], cache)
    }

    /// [`Network::frame_fields`] for a raw input tensor `(1, 3, h, w)`, e.g. an `input.npy`.
    pub fn frame_fields_of(
        &self,
        values: Vec<f32>,
        shape: [usize; 4],
        cache: &mut FeatureCache,
    ) -> Result<Vec<Array4<f32>>> {
        check_input(&values, shape)?;
        if shape[0] != 1 {
            return Err(Error::Input {
                what: "frame".into(),
                reason: format!("shape {shape:?}: a frame of a sequence is a batch of one"),
            });
        }
        let x = Tensor::<4>::from_data(TensorData::new(values, shape), &self.device());
        arrays(self.shell.forward_frame(x, cache), 1)?
            .pop()
            .ok_or_else(|| Error::Input { what: "frame".into(), reason: "the network returned no fields".into() })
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
            .ok_or_else(|| missing_head("no CIF head"))?;
        match self.heads.get(i + 1) {
            Some(HeadMeta::Caf(caf)) => Ok((i, cif, caf)),
            _ => Err(missing_head("no CAF head after the CIF head")),
        }
    }

    /// The skeleton openpifpaf draws: that of the CAF head after the first CIF head.
    pub fn draw_skeleton(&self) -> Result<Vec<pifpaf::metadata::Connection>> {
        Ok(self.cif_caf()?.2.skeleton.clone())
    }

    /// The decoder of the first CIF head and the CAF head after it, with the dense head
    /// `caf25` when `dense` is set. Returns the decoder and the indices of the heads it reads,
    /// CIF first.
    pub fn decoder(&self, config: CifCafConfig, dense: bool) -> Result<(CifCaf, Vec<usize>)> {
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
                .ok_or_else(|| missing_head("--dense-connections needs a caf25 head, and the checkpoint has none"))?;
            cafs.push(meta);
            indices.push(i);
        }
        Ok((CifCaf::new(cif, &cafs, config)?, indices))
    }

    /// The TCAF tracking decoder of a tracking network's CIF, CAF and TCAF heads (openpifpaf's
    /// `TrackingPose.factory`: three heads in a row), with their indices.
    pub fn tracker(&self, config: TrackingConfig) -> Result<(TrackingPose, [usize; 3])> {
        let (i, cif, caf) = self.cif_caf()?;
        let Some(HeadMeta::Tcaf(tcaf)) = self.heads.get(i + 2) else {
            return Err(missing_head("no TCAF head after the CAF head: this is not a tracking network"));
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

fn missing_head(reason: &str) -> Error {
    Error::Input { what: "checkpoint heads".into(), reason: reason.into() }
}

/// Head outputs `[batch, fields, components, h, w]` as arrays per image: `result[image][head]`.
fn arrays(outputs: Vec<Tensor<5>>, n: usize) -> Result<Vec<Vec<Array4<f32>>>> {
    let mut per_image: Vec<Vec<Array4<f32>>> = (0..n).map(|_| Vec::with_capacity(outputs.len())).collect();
    for output in outputs {
        let [_, fields, components, fh, fw] = output.dims();
        let data = output
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| Error::Input { what: "head output".into(), reason: format!("{e:?}") })?;
        let size = fields * components * fh * fw;
        for (image, chunk) in per_image.iter_mut().zip(data.chunks_exact(size)) {
            let array = Array4::from_shape_vec((fields, components, fh, fw), chunk.to_vec())
                .map_err(|e| Error::Input { what: "head output".into(), reason: e.to_string() })?;
            image.push(array);
        }
    }
    Ok(per_image)
}
