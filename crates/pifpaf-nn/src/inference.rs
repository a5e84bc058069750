//! Running a network on preprocessed images and binding its heads to the decoder.

use burn::tensor::{Tensor, TensorData};
use ndarray::Array4;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::headmeta::{CafMeta, HeadMeta};
use pifpaf::preprocess::Prepared;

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
        let [n, c, h, w] = shape;
        if c != 3 || h < 2 || w < 2 || values.len() != n * c * h * w {
            return Err(Error::Input {
                what: "input".into(),
                reason: format!(
                    "{} values of shape {shape:?}; expected (batch, 3, height >= 2, width >= 2)",
                    values.len()
                ),
            });
        }
        let device = self.device();
        let x = Tensor::<4>::from_data(TensorData::new(values, shape), &device);
        let outputs = self.shell.forward(x);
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

    /// The decoder of the first CIF head and the CAF head after it (as openpifpaf's
    /// `CifCaf.factory` pairs them), with the dense head `caf25` when `dense` is set.
    /// Returns the decoder and the indices of the heads it reads, CIF first.
    pub fn decoder(&self, config: CifCafConfig, dense: bool) -> Result<(CifCaf, Vec<usize>)> {
        let missing = |reason: &str| Error::Input { what: "checkpoint heads".into(), reason: reason.into() };
        let (cif_index, cif) = self
            .heads
            .iter()
            .enumerate()
            .find_map(|(i, h)| match h {
                HeadMeta::Cif(m) => Some((i, m)),
                _ => None,
            })
            .ok_or_else(|| missing("no CIF head"))?;
        let caf = |i: usize| match self.heads.get(i) {
            Some(HeadMeta::Caf(m)) => Some(m),
            _ => None,
        };
        let caf_meta = caf(cif_index + 1).ok_or_else(|| missing("no CAF head after the CIF head"))?;
        let mut cafs: Vec<&CafMeta> = vec![caf_meta];
        let mut indices = vec![cif_index, cif_index + 1];
        if dense {
            let (i, meta) = (0..self.heads.len())
                .filter_map(|i| caf(i).map(|m| (i, m)))
                .find(|(_, m)| m.name == "caf25")
                .ok_or_else(|| missing("--dense-connections needs a caf25 head, and the checkpoint has none"))?;
            cafs.push(meta);
            indices.push(i);
        }
        Ok((CifCaf::new(cif, &cafs, config)?, indices))
    }
}
