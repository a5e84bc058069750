//! A pickle reader that executes nothing: it runs the opcodes of Python's pickle protocols 2-5
//! that PyTorch checkpoints use and builds an inert graph of values, in which a class
//! instantiation or a function call is recorded as an [`Node::Object`] and never performed.
//!
//! Every mutable or sizeable value is a node referenced by index, as Python shares objects: the
//! memo hands out references, `APPENDS`/`SETITEMS`/`BUILD` update the shared node, and reading
//! an object twice copies nothing. Work and memory are bounded by the input's length.

use crate::limits::{
    MAX_PICKLE_DEPTH as MAX_DEPTH, MAX_PICKLE_JSON_VALUES as MAX_JSON_VALUES, MAX_PICKLE_MARKS as MAX_MARKS,
};
use std::collections::HashMap;

/// A value on the stack or in a container: a scalar, or a reference to a [`Node`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// A boolean.
    Bool(bool),
    /// An integer that fits 64 bits.
    Int(i64),
    /// A float.
    Float(f64),
    /// A node of the graph.
    Ref(usize),
}

/// A shared object.
#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    /// A text string.
    Str(String),
    /// A byte string.
    Bytes(Vec<u8>),
    /// A tuple.
    Tuple(Vec<Value>),
    /// A list (and sets, in insertion order).
    List(Vec<Value>),
    /// A dict (and `collections.OrderedDict`), in insertion order.
    Dict(Vec<(Value, Value)>),
    /// A global name, `module.name`, as `GLOBAL` names it: never imported.
    Global {
        /// The module.
        module: String,
        /// The name in the module.
        name: String,
    },
    /// A recorded call or instantiation (`REDUCE`, `NEWOBJ`) and its `BUILD` state.
    Object {
        /// What would have been called (usually a [`Node::Global`]).
        callable: Value,
        /// The arguments (a tuple).
        args: Value,
        /// The state `BUILD` gave it.
        state: Option<Value>,
    },
    /// A persistent id (`BINPERSID`): PyTorch's reference to a tensor storage.
    Persistent(Value),
}

/// The graph a pickle describes, and its root value.
#[derive(Debug, Clone)]
pub struct Pickle {
    nodes: Vec<Node>,
    root: Value,
}

/// Container items a pickle may create beyond one per input byte (copies by `BUILD` and `set`
/// count too, so that a small input cannot multiply into a large graph).
const EXTRA_ITEMS: usize = 1 << 20;

/// A pickle that could not be read, with the byte offset of the opcode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("pickle byte {offset}: {reason}")]
pub struct PickleError {
    /// Offset of the opcode in the pickle.
    pub offset: usize,
    /// What is wrong.
    pub reason: String,
}

impl Pickle {
    /// Reads a pickle. Fails on truncated input, unknown or unsupported opcodes (the text
    /// protocol's and those that would look up extension registries), and inconsistent stacks.
    pub fn parse(bytes: &[u8]) -> Result<Self, PickleError> {
        Machine {
            input: bytes,
            pos: 0,
            nodes: Vec::new(),
            stack: Vec::new(),
            marks: Vec::new(),
            memo: HashMap::new(),
            items_left: bytes.len().saturating_add(EXTRA_ITEMS),
        }
        .run()
    }

    /// The root value (what `pickle.load` would return).
    pub fn root(&self) -> Value {
        self.root
    }

    /// The node `value` refers to, if it refers to one.
    pub fn node(&self, value: Value) -> Option<&Node> {
        match value {
            Value::Ref(i) => self.nodes.get(i),
            _ => None,
        }
    }

    /// The string `value` refers to.
    pub fn str(&self, value: Value) -> Option<&str> {
        match self.node(value)? {
            Node::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The items of the tuple or list `value` refers to.
    pub fn items(&self, value: Value) -> Option<&[Value]> {
        match self.node(value)? {
            Node::Tuple(items) | Node::List(items) => Some(items),
            _ => None,
        }
    }

    /// The entry `key` of the dict `value` refers to.
    pub fn get(&self, value: Value, key: &str) -> Option<Value> {
        match self.node(value)? {
            Node::Dict(entries) => entries.iter().find(|(k, _)| self.str(*k) == Some(key)).map(|(_, v)| *v),
            _ => None,
        }
    }

    /// The entries of the dict `value` refers to.
    pub fn entries(&self, value: Value) -> Option<&[(Value, Value)]> {
        match self.node(value)? {
            Node::Dict(entries) => Some(entries),
            _ => None,
        }
    }

    /// `module.name` of the global `value` refers to.
    pub fn global(&self, value: Value) -> Option<(&str, &str)> {
        match self.node(value)? {
            Node::Global { module, name } => Some((module, name)),
            _ => None,
        }
    }
}

impl Pickle {
    /// `value` as JSON: containers as arrays and objects, numpy arrays as nested lists, other
    /// objects as `{"class": "module.name", "state": ...}`.
    pub fn to_json(&self, value: Value) -> serde_json::Value {
        let mut budget = MAX_JSON_VALUES;
        self.json(value, 0, &mut budget)
    }

    fn json(&self, value: Value, depth: usize, budget: &mut usize) -> serde_json::Value {
        use serde_json::Value as J;
        if depth > MAX_DEPTH || *budget == 0 {
            return J::String("<too deep or too large>".into());
        }
        *budget -= 1;
        let p = self;
        match value {
            Value::None => J::Null,
            Value::Bool(b) => J::Bool(b),
            Value::Int(i) => J::from(i),
            Value::Float(f) => serde_json::Number::from_f64(f).map_or(J::Null, J::Number),
            Value::Ref(_) => match p.node(value) {
                Some(Node::Str(s)) => J::String(s.clone()),
                Some(Node::Bytes(b)) => J::Array(b.iter().map(|&x| J::from(x)).collect()),
                Some(Node::Tuple(items) | Node::List(items)) => {
                    J::Array(items.iter().map(|&i| self.json(i, depth + 1, budget)).collect())
                }
                Some(Node::Dict(entries)) => J::Object(
                    entries
                        .iter()
                        .map(|&(k, v)| {
                            let key =
                                p.str(k).map_or_else(|| self.json(k, depth + 1, budget).to_string(), str::to_owned);
                            (key, self.json(v, depth + 1, budget))
                        })
                        .collect(),
                ),
                Some(Node::Global { module, name }) => J::String(format!("{module}.{name}")),
                Some(Node::Persistent(_)) => J::String("<storage>".into()),
                Some(Node::Object { callable, state, .. }) => self.numpy(value).unwrap_or_else(|| {
                    let class = p.global(*callable).map_or_else(|| "?".to_owned(), |(m, n)| format!("{m}.{n}"));
                    let state = state.map_or(J::Null, |s| self.json(s, depth + 1, budget));
                    serde_json::json!({ "class": class, "state": state })
                }),
                None => J::Null,
            },
        }
    }

    /// A numpy array (`numpy.core.multiarray._reconstruct` + `BUILD`) of little-endian f8, f4,
    /// i8 or i4 values as nested lists.
    fn numpy(&self, value: Value) -> Option<serde_json::Value> {
        let p = self;
        let Node::Object { callable, state: Some(state), .. } = p.node(value)? else { return None };
        if p.global(*callable)? != ("numpy.core.multiarray", "_reconstruct") {
            return None;
        }
        let [_, shape, dtype, Value::Bool(false), data] = p.items(*state)? else { return None };
        let shape: Vec<usize> = p
            .items(*shape)?
            .iter()
            .map(|&d| if let Value::Int(n) = d { usize::try_from(n).ok() } else { None })
            .collect::<Option<_>>()?;
        let Node::Object { args, .. } = p.node(*dtype)? else { return None };
        let code = p.str(*p.items(*args)?.first()?)?;
        let bytes: Vec<u8> = match p.node(*data)? {
            Node::Bytes(b) => b.clone(),
            Node::Object { callable, args, .. } if p.global(*callable)? == ("_codecs", "encode") => {
                let text = p.str(*p.items(*args)?.first()?)?;
                text.chars().map(|c| u8::try_from(u32::from(c)).ok()).collect::<Option<_>>()?
            }
            _ => return None,
        };
        let decode = |size: usize, read: fn(&[u8]) -> serde_json::Value| -> Vec<serde_json::Value> {
            bytes.chunks_exact(size).map(read).collect()
        };
        let values = match code {
            "f8" => {
                decode(8, |b| serde_json::json!(f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])))
            }
            "f4" => decode(4, |b| serde_json::json!(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))),
            "i8" => {
                decode(8, |b| serde_json::json!(i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])))
            }
            "i4" => decode(4, |b| serde_json::json!(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))),
            _ => return None,
        };
        if values.len() != shape.iter().product::<usize>() {
            return None;
        }
        Some(nest(&values, &shape))
    }
}

/// `values` (row-major) as nested arrays of `shape`.
fn nest(values: &[serde_json::Value], shape: &[usize]) -> serde_json::Value {
    match shape {
        [] => values.first().cloned().unwrap_or(serde_json::Value::Null),
        [_] => serde_json::Value::Array(values.to_vec()),
        [n, rest @ ..] => {
            let step = rest.iter().product::<usize>().max(1);
            serde_json::Value::Array((0..*n).map(|i| nest(&values[i * step..(i + 1) * step], rest)).collect())
        }
    }
}

struct Machine<'a> {
    input: &'a [u8],
    pos: usize,
    nodes: Vec<Node>,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
    /// Container items that may still be created.
    items_left: usize,
}

impl Machine<'_> {
    fn spend(&mut self, items: usize) -> Result<(), String> {
        self.items_left = self.items_left.checked_sub(items).ok_or("the pickle builds too many items")?;
        Ok(())
    }

    fn run(mut self) -> Result<Pickle, PickleError> {
        loop {
            let offset = self.pos;
            let op = self.take(1).map_err(|reason| PickleError { offset, reason })?[0];
            match self.step(op) {
                Ok(true) => {
                    let root = self.pop().map_err(|reason| PickleError { offset, reason })?;
                    return Ok(Pickle { nodes: self.nodes, root });
                }
                Ok(false) => {}
                Err(reason) => return Err(PickleError { offset, reason }),
            }
        }
    }

    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self.pos.checked_add(n).filter(|&end| end <= self.input.len()).ok_or("truncated")?;
        let bytes = &self.input[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    fn line(&mut self) -> Result<String, String> {
        let rest = &self.input[self.pos..];
        let end = rest.iter().position(|&b| b == b'\n').ok_or("truncated line")?;
        let text = std::str::from_utf8(&rest[..end]).map_err(|_| "line is not UTF-8")?.to_owned();
        self.pos += end + 1;
        Ok(text)
    }

    fn add(&mut self, node: Node) -> Value {
        self.nodes.push(node);
        Value::Ref(self.nodes.len() - 1)
    }

    fn push_node(&mut self, node: Node) {
        let value = self.add(node);
        self.stack.push(value);
    }

    fn pop(&mut self) -> Result<Value, String> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err("stack underflow".into());
        }
        self.stack.pop().ok_or_else(|| "stack underflow".into())
    }

    fn top(&self) -> Result<Value, String> {
        self.stack.last().copied().ok_or_else(|| "empty stack".into())
    }

    /// The values above the last mark, which is removed.
    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let mark = self.marks.pop().ok_or("no mark")?;
        Ok(self.stack.split_off(mark))
    }

    fn string(&mut self, len: usize) -> Result<(), String> {
        let text = std::str::from_utf8(self.take(len)?).map_err(|_| "string is not UTF-8")?.to_owned();
        self.push_node(Node::Str(text));
        Ok(())
    }

    fn bytes(&mut self, len: usize) -> Result<(), String> {
        let bytes = self.take(len)?.to_vec();
        self.push_node(Node::Bytes(bytes));
        Ok(())
    }

    fn node_mut(&mut self, value: Value) -> Result<&mut Node, String> {
        match value {
            Value::Ref(i) => self.nodes.get_mut(i).ok_or_else(|| "dangling reference".into()),
            other => Err(format!("{other:?} is not an object")),
        }
    }

    fn extend_list(&mut self, list: Value, items: Vec<Value>) -> Result<(), String> {
        self.spend(items.len())?;
        match self.node_mut(list)? {
            Node::List(values) => {
                values.extend(items);
                Ok(())
            }
            _ => Err("APPEND to a non-list".into()),
        }
    }

    fn set_items(&mut self, dict: Value, items: Vec<Value>) -> Result<(), String> {
        if !items.len().is_multiple_of(2) {
            return Err("odd number of dict items".into());
        }
        self.spend(items.len() / 2)?;
        let pairs: Vec<(Value, Value)> = items.chunks_exact(2).map(|kv| (kv[0], kv[1])).collect();
        match self.node_mut(dict)? {
            Node::Dict(entries) => {
                entries.extend(pairs);
                Ok(())
            }
            _ => Err("SETITEM on a non-dict".into()),
        }
    }

    /// A call as data; dict and set constructors become the container they build, because
    /// later opcodes fill it.
    fn reduce(&mut self, callable: Value, args: Value) -> Result<Value, String> {
        let global = match callable {
            Value::Ref(i) => match self.nodes.get(i) {
                Some(Node::Global { module, name }) => Some((module.as_str(), name.as_str())),
                _ => None,
            },
            _ => None,
        };
        let no_args = matches!(self.nodes.get(ref_index(args)?), Some(Node::Tuple(a)) if a.is_empty());
        Ok(match global {
            Some(("collections", "OrderedDict")) if no_args => self.add(Node::Dict(Vec::new())),
            Some(("__builtin__" | "builtins", "set")) => {
                let items = match self.nodes.get(ref_index(args)?) {
                    Some(Node::Tuple(a)) => match a.first() {
                        Some(&first) => match self.nodes.get(ref_index(first)?) {
                            Some(Node::List(items)) => items.clone(),
                            _ => Vec::new(),
                        },
                        None => Vec::new(),
                    },
                    _ => Vec::new(),
                };
                self.spend(items.len())?;
                self.add(Node::List(items))
            }
            _ => self.add(Node::Object { callable, args, state: None }),
        })
    }

    fn build(&mut self, target: Value, state: Value) -> Result<(), String> {
        // BUILD with a dict state on a dict merges it (as `__setstate__`-less objects do)
        let merged = match (self.nodes.get(ref_index(target)?), state) {
            (Some(Node::Dict(_)), Value::Ref(s)) => match self.nodes.get(s) {
                Some(Node::Dict(entries)) => Some(entries.clone()),
                _ => None,
            },
            _ => None,
        };
        self.spend(merged.as_ref().map_or(0, Vec::len))?;
        match self.node_mut(target)? {
            Node::Dict(entries) => entries.extend(merged.ok_or("BUILD of a dict with a non-dict state")?),
            Node::Object { state: slot, .. } => *slot = Some(state),
            _ => return Err("BUILD on a value that is not an object".into()),
        }
        Ok(())
    }

    /// Runs one opcode; `true` at `STOP`.
    fn step(&mut self, op: u8) -> Result<bool, String> {
        match op {
            0x80 => {
                let protocol = self.take(1)?[0];
                if !(2..=5).contains(&protocol) {
                    return Err(format!("unsupported protocol {protocol}"));
                }
            }
            0x95 => {
                self.take(8)?; // FRAME: a size hint
            }
            b'.' => return Ok(true),
            b'(' => {
                if self.marks.len() >= MAX_MARKS {
                    return Err("marks nested too deep".into());
                }
                self.marks.push(self.stack.len());
            }
            b'N' => self.stack.push(Value::None),
            0x88 => self.stack.push(Value::Bool(true)),
            0x89 => self.stack.push(Value::Bool(false)),
            b'J' => {
                let v = i32::from_le_bytes(self.array()?);
                self.stack.push(Value::Int(i64::from(v)));
            }
            b'K' => {
                let v = self.take(1)?[0];
                self.stack.push(Value::Int(i64::from(v)));
            }
            b'M' => {
                let v = u16::from_le_bytes(self.array()?);
                self.stack.push(Value::Int(i64::from(v)));
            }
            0x8a => {
                let n = usize::from(self.take(1)?[0]);
                if n > 8 {
                    return Err(format!("integer of {n} bytes"));
                }
                let bytes = self.take(n)?;
                let mut buf = if bytes.last().is_some_and(|&b| b & 0x80 != 0) { [0xff; 8] } else { [0; 8] };
                buf[..n].copy_from_slice(bytes);
                self.stack.push(Value::Int(i64::from_le_bytes(buf)));
            }
            b'G' => {
                let v = f64::from_be_bytes(self.array()?);
                self.stack.push(Value::Float(v));
            }
            b'X' => {
                let len = u32::from_le_bytes(self.array()?) as usize;
                self.string(len)?;
            }
            0x8c => {
                let len = usize::from(self.take(1)?[0]);
                self.string(len)?;
            }
            b'B' => {
                let len = u32::from_le_bytes(self.array()?) as usize;
                self.bytes(len)?;
            }
            b'C' => {
                let len = usize::from(self.take(1)?[0]);
                self.bytes(len)?;
            }
            b')' => self.push_node(Node::Tuple(Vec::new())),
            b't' => {
                let items = self.pop_mark()?;
                self.push_node(Node::Tuple(items));
            }
            0x85..=0x87 => {
                let n = usize::from(op - 0x84);
                let floor = self.marks.last().copied().unwrap_or(0);
                if self.stack.len() < floor + n {
                    return Err("stack underflow".into());
                }
                let items = self.stack.split_off(self.stack.len() - n);
                self.push_node(Node::Tuple(items));
            }
            b']' => self.push_node(Node::List(Vec::new())),
            b'l' => {
                let items = self.pop_mark()?;
                self.push_node(Node::List(items));
            }
            0x8f => self.push_node(Node::List(Vec::new())),
            b'a' => {
                let item = self.pop()?;
                let list = self.top()?;
                self.extend_list(list, vec![item])?;
            }
            b'e' | 0x90 => {
                let items = self.pop_mark()?;
                let list = self.top()?;
                self.extend_list(list, items)?;
            }
            b'}' => self.push_node(Node::Dict(Vec::new())),
            b'd' => {
                let items = self.pop_mark()?;
                let dict = self.add(Node::Dict(Vec::new()));
                self.set_items(dict, items)?;
                self.stack.push(dict);
            }
            b's' => {
                let value = self.pop()?;
                let key = self.pop()?;
                let dict = self.top()?;
                self.set_items(dict, vec![key, value])?;
            }
            b'u' => {
                let items = self.pop_mark()?;
                let dict = self.top()?;
                self.set_items(dict, items)?;
            }
            b'c' => {
                let module = self.line()?;
                let name = self.line()?;
                self.push_node(Node::Global { module, name });
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                let text = |m: &Self, v: Value| match m.nodes.get(ref_index(v).ok()?) {
                    Some(Node::Str(s)) => Some(s.clone()),
                    _ => None,
                };
                let (Some(module), Some(name)) = (text(self, module), text(self, name)) else {
                    return Err("STACK_GLOBAL of non-strings".into());
                };
                self.push_node(Node::Global { module, name });
            }
            b'R' => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let value = self.reduce(callable, args)?;
                self.stack.push(value);
            }
            0x81 => {
                let args = self.pop()?;
                let class = self.pop()?;
                self.push_node(Node::Object { callable: class, args, state: None });
            }
            b'b' => {
                let state = self.pop()?;
                let target = self.top()?;
                self.build(target, state)?;
            }
            b'Q' => {
                let pid = self.pop()?;
                self.push_node(Node::Persistent(pid));
            }
            b'q' => {
                let key = u32::from(self.take(1)?[0]);
                self.memo.insert(key, self.top()?);
            }
            b'r' => {
                let key = u32::from_le_bytes(self.array()?);
                self.memo.insert(key, self.top()?);
            }
            0x94 => {
                let key = u32::try_from(self.memo.len()).map_err(|_| "memo full")?;
                self.memo.insert(key, self.top()?);
            }
            b'h' => {
                let key = u32::from(self.take(1)?[0]);
                self.stack.push(*self.memo.get(&key).ok_or(format!("memo {key} is empty"))?);
            }
            b'j' => {
                let key = u32::from_le_bytes(self.array()?);
                self.stack.push(*self.memo.get(&key).ok_or(format!("memo {key} is empty"))?);
            }
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let top = self.top()?;
                self.stack.push(top);
            }
            other => return Err(format!("unsupported opcode 0x{other:02x}")),
        }
        Ok(false)
    }
}

fn ref_index(value: Value) -> Result<usize, String> {
    match value {
        Value::Ref(i) => Ok(i),
        other => Err(format!("{other:?} is not an object")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_scalars_and_containers() {
        // pickle.dumps({'a': [1, -2, 3.5, True, None], 'b': (300, 70000)}, protocol=2)
        let bytes = b"\x80\x02}q\x00(X\x01\x00\x00\x00aq\x01]q\x02(K\x01J\xfe\xff\xff\xffG@\x0c\x00\x00\x00\x00\x00\x00\x88NeX\x01\x00\x00\x00bq\x03M,\x01Jp\x11\x01\x00\x86q\x04u.";
        let pickle = Pickle::parse(bytes).unwrap();
        let json = pickle.to_json(pickle.root());
        assert_eq!(json, serde_json::json!({"a": [1, -2, 3.5, true, null], "b": [300, 70000]}));
    }

    #[test]
    fn shared_and_cyclic_graphs_stay_bounded() {
        // L0 = []; Lk = [Lk-1, Lk-1] for k up to 60: 2^60 leaves if copied
        let mut bytes = b"\x80\x02]r\x00\x00\x00\x00".to_vec();
        for k in 1u32..=60 {
            bytes.push(b'(');
            for _ in 0..2 {
                bytes.push(b'j');
                bytes.extend_from_slice(&(k - 1).to_le_bytes());
            }
            bytes.push(b'l');
            bytes.push(b'r');
            bytes.extend_from_slice(&k.to_le_bytes());
        }
        bytes.push(b'.');
        let pickle = Pickle::parse(&bytes).unwrap();
        assert!(pickle.nodes.len() < 100, "shared, not copied");
        let json = pickle.to_json(pickle.root()).to_string();
        assert!(json.contains("too deep or too large"));
        // a list that holds itself
        let pickle = Pickle::parse(b"\x80\x02]q\x00h\x00a.").unwrap();
        assert!(pickle.to_json(pickle.root()).to_string().contains("too deep"));
    }

    #[test]
    fn copies_are_budgeted() {
        // D = {0: None, ..., 999: None}; then BUILD D into a fresh dict many times
        let mut bytes = b"\x80\x02}r\x00\x00\x00\x00(".to_vec();
        for i in 0..1000u16 {
            bytes.push(b'M');
            bytes.extend_from_slice(&i.to_le_bytes());
            bytes.push(b'N');
        }
        bytes.push(b'u');
        for _ in 0..20_000 {
            bytes.extend_from_slice(b"}j\x00\x00\x00\x00b0");
        }
        bytes.push(b'.');
        let err = Pickle::parse(&bytes).unwrap_err();
        assert!(err.reason.contains("too many items"), "{err}");
    }
}
