//! Reads a network's modules from an openpifpaf checkpoint by their PyTorch paths: tensors with
//! their shapes checked, and the hyper-parameters (stride, padding, groups, epsilon, ...) from
//! the pickled module attributes, so that every variant of a base network is built as saved.

use std::collections::BTreeSet;
use std::path::PathBuf;

use burn::tensor::{Device, Tensor, TensorData};
use pifpaf::checkpoint::pickle::Value;
use pifpaf::checkpoint::{Checkpoint, DType};

use crate::{Error, Result};

/// A checkpoint being turned into modules.
pub(crate) struct Loader<'a> {
    checkpoint: &'a mut Checkpoint,
    path: PathBuf,
    device: Device,
    /// Fold each BatchNorm into the convolution before it (inference).
    pub fold_batchnorm: bool,
    unread: BTreeSet<String>,
}

impl<'a> Loader<'a> {
    pub fn new(checkpoint: &'a mut Checkpoint, path: PathBuf, device: &Device, fold_batchnorm: bool) -> Self {
        let unread = checkpoint
            .tensors()
            .iter()
            .filter(|(_, info)| info.dtype == DType::F32)
            .map(|(name, _)| name.clone())
            .collect();
        Self { checkpoint, path, device: device.clone(), fold_batchnorm, unread }
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// An architecture error at `module`.
    pub fn fail(&self, module: &str, reason: impl Into<String>) -> Error {
        Error::Architecture { path: self.path.clone(), module: module.to_owned(), reason: reason.into() }
    }

    fn module(&self, path: &str) -> Result<Value> {
        self.checkpoint.module(path).ok_or_else(|| self.fail(path, "no such module"))
    }

    /// Whether the module `path` exists and is not `None`.
    pub fn exists(&self, path: &str) -> bool {
        self.checkpoint.module(path).is_some_and(|m| m != Value::None)
    }

    /// The class name of the module at `path`, e.g. `Conv2d`.
    pub fn class(&self, path: &str) -> Result<String> {
        let module = self.module(path)?;
        let (_, name) = self.checkpoint.class_of(module).ok_or_else(|| self.fail(path, "not a module object"))?;
        Ok(name.to_owned())
    }

    /// The submodules of `path` that are not `None`, as full paths, in registration order.
    pub fn children(&self, path: &str) -> Result<Vec<String>> {
        let module = self.module(path)?;
        let pickle = self.checkpoint.pickle();
        let entries = self
            .checkpoint
            .attribute(module, "_modules")
            .and_then(|m| pickle.entries(m))
            .ok_or_else(|| self.fail(path, "has no submodules"))?;
        entries
            .iter()
            .filter(|(_, child)| *child != Value::None)
            .map(|(key, _)| {
                let name = pickle.str(*key).ok_or_else(|| self.fail(path, "a submodule name is not a string"))?;
                Ok(if path.is_empty() { name.to_owned() } else { format!("{path}.{name}") })
            })
            .collect()
    }

    fn attribute(&self, path: &str, name: &str) -> Result<Value> {
        let module = self.module(path)?;
        self.checkpoint.attribute(module, name).ok_or_else(|| self.fail(path, format!("no attribute {name}")))
    }

    /// An integer attribute, or each integer of a tuple attribute such as `stride`.
    pub fn ints(&self, path: &str, name: &str) -> Result<Vec<usize>> {
        let value = self.attribute(path, name)?;
        let pickle = self.checkpoint.pickle();
        let items: Vec<Value> = match value {
            Value::Int(_) => vec![value],
            _ => pickle
                .items(value)
                .map(<[Value]>::to_vec)
                .ok_or_else(|| self.fail(path, format!("{name} is {}, not integers", pickle.to_json(value))))?,
        };
        items
            .iter()
            .map(|v| match v {
                Value::Int(i) => usize::try_from(*i).map_err(|_| self.fail(path, format!("{name} is negative"))),
                _ => Err(self.fail(path, format!("{name} is not an integer"))),
            })
            .collect()
    }

    /// A pair attribute (`kernel_size`, `stride`, ...), an integer standing for both.
    pub fn pair(&self, path: &str, name: &str) -> Result<[usize; 2]> {
        match self.ints(path, name)?.as_slice() {
            [a] => Ok([*a, *a]),
            [a, b] => Ok([*a, *b]),
            other => Err(self.fail(path, format!("{name} {other:?} is not a pair"))),
        }
    }

    /// An integer attribute.
    pub fn int(&self, path: &str, name: &str) -> Result<usize> {
        match self.ints(path, name)?.as_slice() {
            [a] => Ok(*a),
            other => Err(self.fail(path, format!("{name} {other:?} is not one integer"))),
        }
    }

    /// A float attribute.
    pub fn float(&self, path: &str, name: &str) -> Result<f64> {
        match self.attribute(path, name)? {
            Value::Float(f) if f.is_finite() => Ok(f),
            Value::Int(i) => Ok(i as f64),
            _ => Err(self.fail(path, format!("{name} is not a finite number"))),
        }
    }

    /// A string attribute.
    pub fn string(&self, path: &str, name: &str) -> Result<String> {
        let value = self.attribute(path, name)?;
        self.checkpoint
            .pickle()
            .str(value)
            .map(str::to_owned)
            .ok_or_else(|| self.fail(path, format!("{name} is not a string")))
    }

    /// Whether the checkpoint holds the float tensor `name`.
    pub fn has_tensor(&self, name: &str) -> bool {
        self.checkpoint.tensors().iter().any(|(n, info)| n == name && info.dtype == DType::F32)
    }

    /// The values of tensor `name`, which must have `shape`.
    pub fn values(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let found = self.checkpoint.tensors().iter().find(|(n, _)| n == name).map(|(_, info)| info.shape.clone());
        match found {
            None => return Err(self.fail(name, "missing tensor")),
            Some(found) if found != shape => {
                return Err(self.fail(name, format!("tensor has shape {found:?}, the network needs {shape:?}")));
            }
            Some(_) => {}
        }
        let values = self.checkpoint.read_f32(name)?;
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(self.fail(name, format!("non-finite value {} at flat index {i}", values[i])));
        }
        self.unread.remove(name);
        Ok(values)
    }

    /// A tensor on the loader's device.
    pub fn tensor<const D: usize>(&self, values: Vec<f32>, shape: [usize; D]) -> Tensor<D> {
        Tensor::from_data(TensorData::new(values, shape), &self.device)
    }

    /// Fails if the checkpoint has float tensors no module read.
    pub fn finish(self) -> Result<()> {
        if self.unread.is_empty() {
            return Ok(());
        }
        let names: Vec<&str> = self.unread.iter().take(5).map(String::as_str).collect();
        let more = self.unread.len().saturating_sub(names.len());
        let more = if more > 0 { format!(" and {more} more") } else { String::new() };
        Err(self.fail("model", format!("tensors the network does not use: {}{more}", names.join(", "))))
    }
}

impl Loader<'_> {
    /// A boolean attribute.
    pub fn boolean(&self, path: &str, name: &str) -> Result<bool> {
        match self.attribute(path, name)? {
            Value::Bool(b) => Ok(b),
            _ => Err(self.fail(path, format!("{name} is not a boolean"))),
        }
    }
}
