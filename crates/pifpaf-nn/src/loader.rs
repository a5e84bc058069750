//! Reads a network's modules from an openpifpaf checkpoint by their PyTorch paths: tensors with
//! their shapes checked, and the hyper-parameters (stride, padding, groups, epsilon, ...) from
//! the pickled module attributes, so that every variant of a base network is built as saved.

use std::collections::{BTreeSet, HashMap};
use std::path::PathBuf;

use burn::module::{Param, ParamId, RunningState};
use burn::tensor::{Device, Tensor, TensorData};
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf::checkpoint::tree::{ModuleNode, ModuleTree};
use serde_json::Value as Json;
use sha2::{Digest, Sha256};

use crate::{Error, Result};

/// A saved network being turned into modules.
pub(crate) struct Loader<'a> {
    saved: &'a mut SavedModel,
    path: PathBuf,
    device: Device,
    /// Fold each BatchNorm into the convolution before it (inference).
    pub fold_batchnorm: bool,
    unread: BTreeSet<String>,
    names: ParamNames,
}

/// The PyTorch names of every parameter and running statistic of a loaded (unfolded) network:
/// several for a module openpifpaf shares between heads, which `state_dict` lists under each.
pub(crate) type ParamNames = HashMap<ParamId, Vec<String>>;

impl<'a> Loader<'a> {
    pub fn new(saved: &'a mut SavedModel, device: &Device, fold_batchnorm: bool) -> Self {
        let unread = saved.tensors().iter().map(|(name, _)| (*name).to_owned()).collect();
        let path = saved.path().to_owned();
        Self { saved, path, device: device.clone(), fold_batchnorm, unread, names: HashMap::new() }
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// An architecture error at `module`.
    pub fn fail(&self, module: &str, reason: impl Into<String>) -> Error {
        Error::Architecture { path: self.path.clone(), module: module.to_owned(), reason: reason.into() }
    }

    fn module(&self, path: &str) -> Result<&ModuleNode> {
        self.saved.tree().get(path).ok_or_else(|| self.fail(path, "no such module"))
    }

    /// Whether the module `path` exists and is not `None`.
    pub fn exists(&self, path: &str) -> bool {
        self.saved.tree().get(path).is_some()
    }

    /// The class name of the module at `path`, e.g. `Conv2d`.
    pub fn class(&self, path: &str) -> Result<String> {
        Ok(self.module(path)?.class.clone())
    }

    /// The submodules of `path` that are not `None`, as full paths, in registration order.
    pub fn children(&self, path: &str) -> Result<Vec<String>> {
        Ok(self.module(path)?.children.iter().map(|name| ModuleTree::child_path(path, name)).collect())
    }

    fn attribute(&self, path: &str, name: &str) -> Result<&Json> {
        self.module(path)?.attributes.get(name).ok_or_else(|| self.fail(path, format!("no attribute {name}")))
    }

    /// An integer attribute, or each integer of a tuple attribute such as `stride`.
    pub fn ints(&self, path: &str, name: &str) -> Result<Vec<usize>> {
        let value = self.attribute(path, name)?;
        let items = match value {
            Json::Array(items) => items.as_slice(),
            _ => std::slice::from_ref(value),
        };
        items
            .iter()
            .map(|v| match v {
                Json::Number(n) if n.is_i64() || n.is_u64() => n
                    .as_u64()
                    .and_then(|i| usize::try_from(i).ok())
                    .ok_or_else(|| self.fail(path, format!("{name} is negative"))),
                _ => Err(self.fail(path, format!("{name} is {value}, not integers"))),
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
        self.attribute(path, name)?
            .as_f64()
            .filter(|f| f.is_finite())
            .ok_or_else(|| self.fail(path, format!("{name} is not a finite number")))
    }

    /// A string attribute.
    pub fn string(&self, path: &str, name: &str) -> Result<String> {
        self.attribute(path, name)?
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| self.fail(path, format!("{name} is not a string")))
    }

    /// A boolean attribute.
    pub fn boolean(&self, path: &str, name: &str) -> Result<bool> {
        self.attribute(path, name)?.as_bool().ok_or_else(|| self.fail(path, format!("{name} is not a boolean")))
    }

    /// Whether the saved network holds the float tensor `name`.
    pub fn has_tensor(&self, name: &str) -> bool {
        self.saved.shape(name).is_some()
    }

    /// The values of tensor `name`, which must have `shape`.
    pub fn values(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let found = self.saved.shape(name).map(<[usize]>::to_vec);
        match found {
            None => return Err(self.fail(name, "missing tensor")),
            Some(found) if found != shape => {
                return Err(self.fail(name, format!("tensor has shape {found:?}, the network needs {shape:?}")));
            }
            Some(_) => {}
        }
        let values = self.saved.read_f32(name)?;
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

    /// A parameter with the values read for `name`, which it is saved under again (unless the
    /// network is folded, when parameters no longer equal saved tensors).
    ///
    /// Its id is derived from the name, so that every load of a network gives its parameters
    /// the same ids: an optimizer's saved state (keyed by id) fits the network saved with it.
    pub fn param<const D: usize>(&mut self, name: &str, values: Vec<f32>, shape: [usize; D]) -> Param<Tensor<D>> {
        let mut param = Param::from_tensor(self.tensor(values, shape));
        if !self.fold_batchnorm {
            param.id = self.name(name);
        }
        param
    }

    /// A running statistic (a BatchNorm buffer), named and identified as
    /// [`param`](Self::param) does.
    pub fn running<const D: usize>(
        &mut self,
        name: &str,
        values: Vec<f32>,
        shape: [usize; D],
    ) -> RunningState<Tensor<D>> {
        let id = self.name(name);
        RunningState::with_id(id, self.tensor(values, shape))
    }

    /// Records `name` under its id.
    fn name(&mut self, name: &str) -> ParamId {
        let id = id_of(name);
        self.names.insert(id, vec![name.to_owned()]);
        id
    }

    /// Reads the tensors of module `path`, the same module as `first` (already built) shared
    /// by two parents: a pickled PyTorch model holds a shared module once, and lists its tensors
    /// under each path it is registered at, as `state_dict` does. Each tensor must equal
    /// `first`'s, and is saved again under both names.
    pub fn shared(&mut self, first: &str, path: &str) -> Result<()> {
        let tensors_under = |prefix: &str| -> Vec<String> {
            let prefix = format!("{prefix}.");
            let tensors = self.saved.tensors();
            tensors.iter().filter_map(|(name, _)| name.strip_prefix(&prefix)).map(str::to_owned).collect()
        };
        let (own, theirs) = (tensors_under(path), tensors_under(first));
        if own != theirs {
            return Err(self.fail(path, format!("is not the module {first} it shares: other tensors")));
        }
        for suffix in own {
            let (original, name) = (format!("{first}.{suffix}"), format!("{path}.{suffix}"));
            let shape = self.saved.shape(&original).map(<[usize]>::to_vec).unwrap_or_default();
            if self.values(&original, &shape)? != self.values(&name, &shape)? {
                return Err(self.fail(&name, format!("differs from {original}, which it shares")));
            }
            if let Some(names) = self.names.get_mut(&id_of(&original)) {
                names.push(name);
            }
        }
        Ok(())
    }

    /// The names of the parameters built; fails if the saved network has float tensors no module
    /// read.
    pub fn finish(self) -> Result<ParamNames> {
        if self.unread.is_empty() {
            return Ok(self.names);
        }
        let names: Vec<&str> = self.unread.iter().take(5).map(String::as_str).collect();
        let more = self.unread.len().saturating_sub(names.len());
        let more = if more > 0 { format!(" and {more} more") } else { String::new() };
        Err(self.fail("model", format!("tensors the network does not use: {}{more}", names.join(", "))))
    }
}

/// The id of the parameter saved as `name`: the first 8 bytes of its SHA-256.
fn id_of(name: &str) -> ParamId {
    let digest = Sha256::digest(name.as_bytes());
    ParamId::from(u64::from_le_bytes(digest[..8].try_into().unwrap_or_default()))
}
