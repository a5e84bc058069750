//! A network's module structure as plain data: for every module path, its class, its submodules
//! and its simple attributes (stride, padding, groups, eps, ...), read from the pickled graph.
//! The network crate builds modules from this tree, whichever file it came from.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use super::pickle::{Node, Value};
use super::{Checkpoint, MAX_DEPTH};
use crate::limits::MAX_MODULES;

/// One module: class name, submodule names in registration order, and attributes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModuleNode {
    /// The class, e.g. `Conv2d`.
    pub class: String,
    /// The submodules that are not `None`, by name, in registration order.
    pub children: Vec<String>,
    /// Attributes that are `None`, booleans, numbers, strings or tuples and lists of those.
    pub attributes: BTreeMap<String, Json>,
}

/// Every module of a network by dot-separated path (`""` is the model itself).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ModuleTree {
    modules: BTreeMap<String, ModuleNode>,
}

impl ModuleTree {
    /// The module at `path`.
    pub fn get(&self, path: &str) -> Option<&ModuleNode> {
        self.modules.get(path)
    }

    /// Every module with its path, in path order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &ModuleNode)> {
        self.modules.iter().map(|(path, node)| (path.as_str(), node))
    }

    /// Number of modules.
    pub fn len(&self) -> usize {
        self.modules.len()
    }

    /// Whether the tree holds no module.
    pub fn is_empty(&self) -> bool {
        self.modules.is_empty()
    }

    /// Joins a module path and a child name.
    pub fn child_path(path: &str, name: &str) -> String {
        if path.is_empty() { name.to_owned() } else { format!("{path}.{name}") }
    }

    /// Adds (or replaces) the module at `path`, e.g. when describing a network built from
    /// scratch; [`validate`](Self::validate) checks the whole tree afterwards.
    pub fn insert(&mut self, path: &str, node: ModuleNode) {
        self.modules.insert(path.to_owned(), node);
    }

    /// Checks that every listed child exists, so that a tree read from a file is whole.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !self.modules.contains_key("") {
            return Err("the module tree has no root module".into());
        }
        for (path, node) in &self.modules {
            for child in &node.children {
                let full = Self::child_path(path, child);
                if !self.modules.contains_key(&full) {
                    return Err(format!("module {path:?} lists a child {child:?} that is not in the tree"));
                }
            }
        }
        Ok(())
    }
}

impl Checkpoint {
    /// The module tree of the pickled model.
    pub fn module_tree(&self) -> crate::Result<ModuleTree> {
        let mut tree = ModuleTree::default();
        self.add_module(self.model, String::new(), 0, &mut tree)
            .map_err(|reason| crate::Error::Checkpoint { path: self.path.clone(), reason })?;
        Ok(tree)
    }

    fn add_module(
        &self,
        module: Value,
        path: String,
        depth: usize,
        tree: &mut ModuleTree,
    ) -> std::result::Result<(), String> {
        if depth > MAX_DEPTH {
            return Err("modules nested too deep".into());
        }
        if tree.modules.len() >= MAX_MODULES {
            return Err(format!("more than {MAX_MODULES} modules"));
        }
        let (_, class) = self.class_of(module).ok_or_else(|| format!("module {path:?} is not an object"))?;
        let class = class.to_owned();
        let state = self.state(module).and_then(|s| self.pickle.entries(s)).unwrap_or(&[]);
        let mut attributes = BTreeMap::new();
        let mut children = Vec::new();
        for &(key, value) in state {
            let Some(name) = self.pickle.str(key) else { continue };
            if name == "_modules" {
                for &(child_key, child) in self.pickle.entries(value).unwrap_or(&[]) {
                    let child_name = self.pickle.str(child_key).ok_or("a module name is not a string")?;
                    if child != Value::None {
                        children.push((child_name.to_owned(), child));
                    }
                }
            } else if !name.starts_with('_')
                && let Some(json) = self.simple_json(value, 0)
            {
                attributes.insert(name.to_owned(), json);
            }
        }
        let names = children.iter().map(|(name, _)| name.clone()).collect();
        tree.modules.insert(path.clone(), ModuleNode { class, children: names, attributes });
        for (name, child) in children {
            self.add_module(child, ModuleTree::child_path(&path, &name), depth + 1, tree)?;
        }
        Ok(())
    }

    /// `value` as JSON if it is plain data (no objects, no dicts).
    fn simple_json(&self, value: Value, depth: usize) -> Option<Json> {
        if depth > MAX_DEPTH {
            return None;
        }
        match value {
            Value::None => Some(Json::Null),
            Value::Bool(b) => Some(Json::Bool(b)),
            Value::Int(i) => Some(Json::from(i)),
            Value::Float(f) => Some(serde_json::Number::from_f64(f).map_or(Json::Null, Json::Number)),
            Value::Ref(_) => match self.pickle.node(value)? {
                Node::Str(s) => Some(Json::String(s.clone())),
                Node::Tuple(items) | Node::List(items) => items
                    .iter()
                    .map(|&item| self.simple_json(item, depth + 1))
                    .collect::<Option<Vec<_>>>()
                    .map(Json::Array),
                _ => None,
            },
        }
    }
}
