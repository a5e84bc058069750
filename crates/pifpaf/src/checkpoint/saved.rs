//! A saved network, from either file format: an openpifpaf checkpoint (`.pkl`) or pifpaf's own
//! conversion of one, a [safetensors](https://huggingface.co/docs/safetensors) file whose
//! header metadata holds the module tree and the head metas as JSON.
//!
//! The own format loads without the zip and pickle machinery and keeps every float tensor of
//! the checkpoint under its PyTorch name, unfolded, so a converted file builds the same network
//! (for inference or training) as the checkpoint it came from.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde_json::Value as Json;

use super::tree::ModuleTree;
use super::{Checkpoint, DType, MAX_TENSOR_BYTES};
use crate::headmeta::HeadMeta;
use crate::limits::MAX_NETWORK_BYTES as MAX_FILE_BYTES;
use crate::{Error, Result};

/// The `format` metadata value of pifpaf's safetensors files.
pub const FORMAT: &str = "pifpaf-network/1";

/// Where the tensors are.
enum Weights {
    Pickle(Box<Checkpoint>),
    SafeTensors {
        bytes: Vec<u8>,
        /// Name, shape and byte range of every tensor, in file order.
        tensors: Vec<(String, Vec<usize>, std::ops::Range<usize>)>,
    },
    /// Name, shape and values of every tensor, e.g. of a network being trained.
    Memory(Vec<(String, Vec<usize>, Vec<f32>)>),
}

/// A network as saved: module tree, head metas and float tensors.
pub struct SavedModel {
    path: PathBuf,
    /// The openpifpaf checkpoint's file name.
    source: String,
    tree: ModuleTree,
    head_metas: Vec<Json>,
    weights: Weights,
}

impl SavedModel {
    /// Opens an openpifpaf checkpoint or a pifpaf safetensors file, told apart by their first
    /// bytes (a zip archive starts with `PK`).
    pub fn open(path: &Path) -> Result<Self> {
        let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut magic = [0u8; 2];
        let n = file.read(&mut magic).map_err(|e| Error::io(path, e))?;
        if n == 2 && &magic == b"PK" {
            let checkpoint = Checkpoint::open(path)?;
            return Ok(Self {
                path: path.to_owned(),
                source: file_name(path),
                tree: checkpoint.module_tree()?,
                head_metas: checkpoint.head_metas()?,
                weights: Weights::Pickle(Box::new(checkpoint)),
            });
        }
        Self::open_safetensors(path)
    }

    /// A network held in memory, e.g. one being trained: `path` names it in messages (and is
    /// where it will be saved), `source` is what it was made from.
    pub fn from_parts(
        path: &Path,
        source: String,
        tree: ModuleTree,
        head_metas: Vec<Json>,
        tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    ) -> Result<Self> {
        let fail = |reason: String| Error::Checkpoint { path: path.to_owned(), reason };
        tree.validate().map_err(fail)?;
        if let Some((name, shape, values)) =
            tensors.iter().find(|(_, shape, v)| shape.iter().product::<usize>() != v.len())
        {
            return Err(fail(format!("{name}: {} values for shape {shape:?}", values.len())));
        }
        Ok(Self { path: path.to_owned(), source, tree, head_metas, weights: Weights::Memory(tensors) })
    }

    fn open_safetensors(path: &Path) -> Result<Self> {
        let fail = |reason: String| Error::Checkpoint { path: path.to_owned(), reason };
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut bytes = Vec::new();
        file.take(MAX_FILE_BYTES + 1).read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
        if bytes.len() as u64 > MAX_FILE_BYTES {
            return Err(fail(format!("larger than {MAX_FILE_BYTES} bytes")));
        }
        let (_, metadata) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| fail(format!("neither a PyTorch zip checkpoint nor a safetensors file: {e}")))?;
        let info = metadata.metadata().clone().unwrap_or_default();
        let field = |key: &str| info.get(key).ok_or_else(|| fail(format!("the safetensors metadata has no {key:?}")));
        if field("format")? != FORMAT {
            return Err(fail(format!("format {:?} is not {FORMAT:?}", info["format"])));
        }
        let tree: ModuleTree =
            serde_json::from_str(field("modules")?).map_err(|e| fail(format!("malformed module tree: {e}")))?;
        tree.validate().map_err(fail)?;
        let head_metas: Vec<Json> =
            serde_json::from_str(field("heads")?).map_err(|e| fail(format!("malformed head metas: {e}")))?;
        let safetensors = SafeTensors::deserialize(&bytes).map_err(|e| fail(e.to_string()))?;
        let base = bytes.as_ptr() as usize;
        let mut tensors = Vec::new();
        for (name, view) in safetensors.iter() {
            if view.dtype() != Dtype::F32 {
                return Err(fail(format!("{name} is {:?}, not F32", view.dtype())));
            }
            let start = view.data().as_ptr() as usize - base;
            tensors.push((name.to_owned(), view.shape().to_vec(), start..start + view.data().len()));
        }
        tensors.sort_by_key(|(_, _, range)| range.start);
        let source = info.get("source").cloned().unwrap_or_else(|| file_name(path));
        Ok(Self { path: path.to_owned(), source, tree, head_metas, weights: Weights::SafeTensors { bytes, tensors } })
    }

    /// The file name of the openpifpaf checkpoint it comes from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The file it was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The module tree.
    pub fn tree(&self) -> &ModuleTree {
        &self.tree
    }

    /// The head metas as JSON objects of their dataclass fields plus `"class"`.
    pub fn head_metas(&self) -> &[Json] {
        &self.head_metas
    }

    /// The typed head metas: 0-based skeletons, openpifpaf's load-time defaults applied.
    pub fn heads(&self) -> Result<Vec<HeadMeta>> {
        let net_stride = self.tree.get("base_net").and_then(|net| net.attributes.get("stride")).and_then(Json::as_u64);
        super::heads::typed(&self.head_metas, net_stride, &self.path)
    }

    /// Name and shape of every float tensor.
    pub fn tensors(&self) -> Vec<(&str, &[usize])> {
        match &self.weights {
            Weights::Pickle(checkpoint) => checkpoint
                .tensors()
                .iter()
                .filter(|(_, info)| info.dtype == DType::F32)
                .map(|(name, info)| (name.as_str(), info.shape.as_slice()))
                .collect(),
            Weights::SafeTensors { tensors, .. } => {
                tensors.iter().map(|(name, shape, _)| (name.as_str(), shape.as_slice())).collect()
            }
            Weights::Memory(tensors) => {
                tensors.iter().map(|(name, shape, _)| (name.as_str(), shape.as_slice())).collect()
            }
        }
    }

    /// The shape of float tensor `name`, if there is one.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        match &self.weights {
            Weights::Pickle(checkpoint) => checkpoint
                .tensors()
                .iter()
                .find(|(n, info)| n == name && info.dtype == DType::F32)
                .map(|(_, info)| info.shape.as_slice()),
            Weights::SafeTensors { tensors, .. } => {
                tensors.iter().find(|(n, _, _)| n == name).map(|(_, shape, _)| shape.as_slice())
            }
            Weights::Memory(tensors) => {
                tensors.iter().find(|(n, _, _)| n == name).map(|(_, shape, _)| shape.as_slice())
            }
        }
    }

    /// The values of float tensor `name`, row-major.
    pub fn read_f32(&mut self, name: &str) -> Result<Vec<f32>> {
        match &mut self.weights {
            Weights::Pickle(checkpoint) => checkpoint.read_f32(name),
            Weights::SafeTensors { bytes, tensors } => {
                let (_, _, range) = tensors.iter().find(|(n, _, _)| n == name).ok_or_else(|| Error::Checkpoint {
                    path: self.path.clone(),
                    reason: format!("no tensor {name}"),
                })?;
                Ok(bytes[range.clone()].chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
            }
            Weights::Memory(tensors) => match tensors.iter().find(|(n, _, _)| n == name) {
                Some((_, _, values)) => Ok(values.clone()),
                None => Err(Error::Checkpoint { path: self.path.clone(), reason: format!("no tensor {name}") }),
            },
        }
    }

    /// Writes the network in pifpaf's safetensors format to `out`, through a temporary file
    /// beside it, so that a failed write leaves nothing behind.
    pub fn save_safetensors(&mut self, out: &Path) -> Result<()> {
        let fail = |reason: String| Error::Checkpoint { path: out.to_owned(), reason };
        let names: Vec<(String, Vec<usize>)> =
            self.tensors().into_iter().map(|(name, shape)| (name.to_owned(), shape.to_vec())).collect();
        let mut data = Vec::with_capacity(names.len());
        for (name, shape) in names {
            let bytes: Vec<u8> = self.read_f32(&name)?.iter().flat_map(|v| v.to_le_bytes()).collect();
            if bytes.len() as u64 > MAX_TENSOR_BYTES {
                return Err(fail(format!("{name} is larger than {MAX_TENSOR_BYTES} bytes")));
            }
            data.push((name, shape, bytes));
        }
        let views = data
            .iter()
            .map(|(name, shape, bytes)| {
                TensorView::new(Dtype::F32, shape.clone(), bytes).map(|view| (name.as_str(), view))
            })
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| fail(e.to_string()))?;
        let modules = serde_json::to_string(&self.tree).map_err(|e| fail(e.to_string()))?;
        let heads = serde_json::to_string(&self.head_metas).map_err(|e| fail(e.to_string()))?;
        let metadata = HashMap::from([
            ("format".to_owned(), FORMAT.to_owned()),
            ("modules".to_owned(), modules),
            ("heads".to_owned(), heads),
            ("source".to_owned(), self.source.clone()),
        ]);
        let bytes = safetensors::serialize(views, Some(metadata)).map_err(|e| fail(e.to_string()))?;
        crate::atomic::write(out, &bytes)
    }
}

fn file_name(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}
