//! openpifpaf's published checkpoints (`.pkl`: a PyTorch zip archive holding a pickle of
//! `{'model': Shell, 'epoch', 'meta'}`), read without executing any pickle code: the tensors by
//! their module path, module attributes, and the head metas as data.

pub mod heads;
pub mod pickle;
pub mod saved;
pub mod tree;

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use pickle::{Node, Pickle, Value};

use crate::limits::{MAX_PICKLE_BYTES, MAX_PICKLE_DEPTH as MAX_DEPTH, MAX_TENSOR_BYTES};
use crate::{Error, Result};

/// The element type of a tensor storage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// `torch.FloatStorage`.
    F32,
    /// `torch.DoubleStorage`.
    F64,
    /// `torch.LongStorage`.
    I64,
    /// `torch.IntStorage`.
    I32,
    /// `torch.ByteStorage`.
    U8,
    /// `torch.BoolStorage`.
    Bool,
}

impl DType {
    fn from_storage(name: &str) -> Option<Self> {
        Some(match name {
            "FloatStorage" => Self::F32,
            "DoubleStorage" => Self::F64,
            "LongStorage" => Self::I64,
            "IntStorage" => Self::I32,
            "ByteStorage" => Self::U8,
            "BoolStorage" => Self::Bool,
            _ => return None,
        })
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Self::F64 | Self::I64 => 8,
            Self::F32 | Self::I32 => 4,
            Self::U8 | Self::Bool => 1,
        }
    }
}

/// Where a tensor's values are: a contiguous run of a storage entry of the archive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    /// Element type.
    pub dtype: DType,
    /// Shape.
    pub shape: Vec<usize>,
    /// The storage's key: the archive entry `data/<key>`.
    pub storage: String,
    /// Offset of the first element in the storage, in elements.
    pub offset: usize,
    /// Elements in the storage.
    pub storage_len: usize,
}

/// An opened checkpoint.
pub struct Checkpoint {
    path: PathBuf,
    archive: zip::ZipArchive<File>,
    prefix: String,
    pickle: Pickle,
    model: Value,
    tensors: Vec<(String, TensorInfo)>,
}

impl Checkpoint {
    /// Opens `path` and reads its pickle and tensor directory; no tensor data is read yet.
    pub fn open(path: &Path) -> Result<Self> {
        let fail = |reason: String| Error::Checkpoint { path: path.to_owned(), reason };
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let mut archive = zip::ZipArchive::new(file).map_err(|e| fail(format!("not a PyTorch zip checkpoint: {e}")))?;
        let name = archive
            .file_names()
            .filter_map(|n| n.ok())
            .find(|n| n == "data.pkl" || n.ends_with("/data.pkl"))
            .map(|n| n.to_string())
            .ok_or_else(|| fail("no data.pkl in the archive".into()))?;
        let prefix = name.trim_end_matches("data.pkl").to_owned();
        let mut bytes = Vec::new();
        archive
            .by_name(&name)
            .map_err(|e| fail(format!("{name}: {e}")))?
            .take(MAX_PICKLE_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| fail(format!("{name}: {e}")))?;
        if bytes.len() as u64 > MAX_PICKLE_BYTES {
            return Err(fail(format!("{name} is larger than {MAX_PICKLE_BYTES} bytes")));
        }
        let pickle = Pickle::parse(&bytes).map_err(|e| fail(format!("{name}: {e}")))?;
        let model = pickle.get(pickle.root(), "model").ok_or_else(|| fail("the pickle holds no 'model'".into()))?;
        let mut checkpoint = Self { path: path.to_owned(), archive, prefix, pickle, model, tensors: Vec::new() };
        let mut tensors = Vec::new();
        checkpoint.collect_tensors(model, String::new(), 0, &mut tensors).map_err(fail)?;
        checkpoint.tensors = tensors;
        Ok(checkpoint)
    }

    /// The tensors, by module path, in `state_dict` order.
    pub fn tensors(&self) -> &[(String, TensorInfo)] {
        &self.tensors
    }

    /// The values of the `float32` tensor `name`, row-major.
    pub fn read_f32(&mut self, name: &str) -> Result<Vec<f32>> {
        let fail = |reason: String| Error::Checkpoint { path: self.path.clone(), reason };
        let info = self
            .tensors
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, i)| i.clone())
            .ok_or_else(|| fail(format!("no tensor {name}")))?;
        if info.dtype != DType::F32 {
            return Err(fail(format!("{name} is {:?}, not float32", info.dtype)));
        }
        let entry = format!("{}data/{}", self.prefix, info.storage);
        let expected = (info.storage_len as u64)
            .checked_mul(4)
            .filter(|&bytes| bytes <= MAX_TENSOR_BYTES)
            .ok_or_else(|| fail(format!("{name}: a storage of {} values is beyond the limit", info.storage_len)))?;
        let mut bytes = Vec::new();
        let file = self.archive.by_name(&entry).map_err(|e| fail(format!("{entry}: {e}")))?;
        file.take(expected + 1).read_to_end(&mut bytes).map_err(|e| fail(format!("{entry}: {e}")))?;
        if bytes.len() as u64 != expected {
            return Err(Error::Checkpoint {
                path: self.path.clone(),
                reason: format!("{entry} holds {} bytes, its storage needs {expected}", bytes.len()),
            });
        }
        let n: usize = info.shape.iter().product();
        Ok(bytes[info.offset * 4..(info.offset + n) * 4]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }

    /// The pickled graph.
    pub fn pickle(&self) -> &Pickle {
        &self.pickle
    }

    /// The module at `path` (dot-separated, as in tensor names; "" for the model).
    pub fn module(&self, path: &str) -> Option<Value> {
        path.split('.').filter(|p| !p.is_empty()).try_fold(self.model, |module, name| {
            self.pickle.get(self.state(module)?, "_modules").and_then(|m| self.pickle.get(m, name))
        })
    }

    /// The class `module.name` of the object `value` refers to.
    pub fn class_of(&self, value: Value) -> Option<(&str, &str)> {
        match self.pickle.node(value)? {
            Node::Object { callable, .. } => self.pickle.global(*callable),
            _ => None,
        }
    }

    /// The attribute `name` of the module or object `value`, from its pickled `__dict__`.
    pub fn attribute(&self, value: Value, name: &str) -> Option<Value> {
        self.pickle.get(self.state(value)?, name)
    }

    /// The head metas (`model.head_nets[i].meta`) as JSON objects of their dataclass fields
    /// plus `"class"`.
    pub fn head_metas(&self) -> Result<Vec<serde_json::Value>> {
        let fail = |reason: &str| Error::Checkpoint { path: self.path.clone(), reason: reason.to_owned() };
        let heads = self.module("head_nets").ok_or_else(|| fail("the model has no head_nets"))?;
        let heads = self.pickle.get(self.state(heads).ok_or_else(|| fail("head_nets has no state"))?, "_modules");
        let entries = heads.and_then(|h| self.pickle.entries(h)).ok_or_else(|| fail("head_nets has no modules"))?;
        entries
            .iter()
            .map(|&(_, head)| {
                let meta = self.attribute(head, "meta").ok_or_else(|| fail("a head has no meta"))?;
                let mut json = self.pickle.to_json(self.state(meta).unwrap_or(Value::None));
                if let (Some(object), Some((_, class))) = (json.as_object_mut(), self.class_of(meta)) {
                    object.insert("class".into(), class.into());
                }
                Ok(json)
            })
            .collect()
    }

    fn state(&self, value: Value) -> Option<Value> {
        match self.pickle.node(value)? {
            Node::Object { state, .. } => *state,
            _ => None,
        }
    }

    /// Parameters, then buffers, then submodules, as `torch.nn.Module.state_dict`.
    fn collect_tensors(
        &self,
        module: Value,
        path: String,
        depth: usize,
        out: &mut Vec<(String, TensorInfo)>,
    ) -> std::result::Result<(), String> {
        if depth > MAX_DEPTH {
            return Err("modules nested too deep".into());
        }
        let Some(state) = self.state(module) else { return Ok(()) };
        let non_persistent: Vec<&str> = self
            .pickle
            .get(state, "_non_persistent_buffers_set")
            .and_then(|s| self.pickle.items(s))
            .map(|items| items.iter().filter_map(|&i| self.pickle.str(i)).collect())
            .unwrap_or_default();
        for group in ["_parameters", "_buffers"] {
            let Some(entries) = self.pickle.get(state, group).and_then(|d| self.pickle.entries(d)) else { continue };
            for &(key, value) in entries {
                let name = self.pickle.str(key).ok_or("a tensor name is not a string")?;
                if value == Value::None || (group == "_buffers" && non_persistent.contains(&name)) {
                    continue;
                }
                let full = format!("{path}{name}");
                let info = self.tensor_info(value).map_err(|e| format!("{full}: {e}"))?;
                out.push((full, info));
            }
        }
        if let Some(children) = self.pickle.get(state, "_modules").and_then(|d| self.pickle.entries(d)) {
            for &(key, child) in children {
                let name = self.pickle.str(key).ok_or("a module name is not a string")?;
                if child != Value::None {
                    self.collect_tensors(child, format!("{path}{name}."), depth + 1, out)?;
                }
            }
        }
        Ok(())
    }

    /// A tensor from `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)`,
    /// possibly wrapped in `_rebuild_parameter(tensor, requires_grad, hooks)`.
    fn tensor_info(&self, value: Value) -> std::result::Result<TensorInfo, String> {
        let Some(Node::Object { callable, args, .. }) = self.pickle.node(value) else {
            return Err("not a tensor".into());
        };
        let args = self.pickle.items(*args).ok_or("tensor arguments are not a tuple")?;
        match self.pickle.global(*callable) {
            Some(("torch._utils", "_rebuild_parameter")) => self.tensor_info(*args.first().ok_or("no tensor")?),
            Some(("torch._utils", "_rebuild_tensor_v2")) => {
                let [storage, Value::Int(offset), size, stride, ..] = args else {
                    return Err("unexpected _rebuild_tensor_v2 arguments".into());
                };
                let ints = |v: Value| -> std::result::Result<Vec<usize>, String> {
                    self.pickle
                        .items(v)
                        .ok_or("sizes are not a tuple")?
                        .iter()
                        .map(|&i| match i {
                            Value::Int(n) => usize::try_from(n).map_err(|_| format!("negative size {n}")),
                            _ => Err("a size is not an integer".into()),
                        })
                        .collect()
                };
                let (shape, stride) = (ints(*size)?, ints(*stride)?);
                let (dtype, key, storage_len) = self.storage(*storage)?;
                let offset = usize::try_from(*offset).map_err(|_| "negative offset")?;
                let contiguous: Vec<usize> = (0..shape.len()).map(|d| shape[d + 1..].iter().product()).collect();
                let row_major = shape.iter().zip(&stride).zip(&contiguous).all(|((&d, &s), &c)| d <= 1 || s == c);
                if stride.len() != shape.len() || !row_major {
                    return Err(format!("strides {stride:?} of shape {shape:?} are not contiguous"));
                }
                let n = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or("size overflows")?;
                if offset.checked_add(n).is_none_or(|end| end > storage_len) {
                    return Err(format!("{n} elements at offset {offset} exceed the storage's {storage_len}"));
                }
                Ok(TensorInfo { dtype, shape, storage: key, offset, storage_len })
            }
            other => Err(format!("{other:?} is not a tensor constructor")),
        }
    }

    /// `('storage', torch.XStorage, key, location, numel)` behind a persistent id.
    fn storage(&self, value: Value) -> std::result::Result<(DType, String, usize), String> {
        let Some(Node::Persistent(pid)) = self.pickle.node(value) else {
            return Err("the storage is not a persistent id".into());
        };
        let items = self.pickle.items(*pid).ok_or("the persistent id is not a tuple")?;
        let [tag, class, key, _location, Value::Int(numel)] = items else {
            return Err("unexpected persistent id".into());
        };
        if self.pickle.str(*tag) != Some("storage") {
            return Err("the persistent id is not a storage".into());
        }
        let dtype = match self.pickle.global(*class) {
            Some(("torch", name)) => DType::from_storage(name).ok_or(format!("unsupported storage torch.{name}"))?,
            other => return Err(format!("unsupported storage class {other:?}")),
        };
        let key = self.pickle.str(*key).filter(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()));
        let key = key.ok_or("a storage key is not a number")?.to_owned();
        let numel = usize::try_from(*numel).map_err(|_| "negative storage size")?;
        Ok((dtype, key, numel))
    }
}
