//! A Python pickle decoder for data: dicts, lists, tuples, numbers, strings, bytes and numpy
//! arrays, without running any code.
//!
//! Written here rather than taken from serde-pickle because that crate replaces an object by
//! its `BUILD` state and drops the arguments it was reduced from, and a numpy dtype is exactly
//! such an object: its type code (`'f8'`) is an argument, its byte order the state. Objects are
//! kept whole here (class, arguments, state) and [`NdArray::from_value`] reads numpy's pickled
//! array form from them.
//!
//! Containers live in an arena and the stack and memo hold indices into it, so a memoised
//! object that is later mutated (`APPENDS`, `SETITEMS`, `BUILD`) is seen mutated wherever it
//! is referenced, as in Python.

mod decoder;
mod numpy;
pub mod opcode;

pub use decoder::decode;
pub use numpy::NdArray;

use std::borrow::Cow;

/// A decoded value; containers and objects are [`Node`]s of the [`Pickle`]'s arena.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Node(usize),
}

/// What a [`Value::Node`] refers to.
#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    Dict(Vec<(Value, Value)>),
    /// A class or function, by module and name (never imported or called).
    Global {
        module: String,
        name: String,
    },
    /// `class(*args)` with `state` given to `__setstate__`, as the pickle describes it.
    Object {
        class: Value,
        args: Value,
        state: Option<Value>,
    },
}

/// A decoded pickle: its root value and the arena it points into.
#[derive(Debug, Clone)]
pub struct Pickle {
    pub root: Value,
    nodes: Vec<Node>,
}

impl Pickle {
    pub fn node(&self, value: Value) -> Option<&Node> {
        match value {
            Value::Node(i) => self.nodes.get(i),
            _ => None,
        }
    }

    pub fn str(&self, value: Value) -> Option<&str> {
        match self.node(value) {
            Some(Node::Str(s)) => Some(s),
            _ => None,
        }
    }

    /// The bytes of a bytes value, or of `_codecs.encode(text, 'latin1')`: how Python 3 writes
    /// bytes at protocol 2 and below.
    pub fn bytes(&self, value: Value) -> Option<Cow<'_, [u8]>> {
        match self.node(value)? {
            Node::Bytes(b) => Some(Cow::Borrowed(b)),
            Node::Object { class, args, .. }
                if self.class_name(*class).as_deref() == Some("_codecs.encode") =>
            {
                let [text, encoding] = self.items(*args)? else {
                    return None;
                };
                if self.str(*encoding) != Some("latin1") {
                    return None;
                }
                self.str(*text)?
                    .chars()
                    .map(|c| u8::try_from(u32::from(c)).ok())
                    .collect::<Option<Vec<u8>>>()
                    .map(Cow::Owned)
            }
            _ => None,
        }
    }

    /// The items of a tuple or a list.
    pub fn items(&self, value: Value) -> Option<&[Value]> {
        match self.node(value) {
            Some(Node::Tuple(items) | Node::List(items)) => Some(items),
            _ => None,
        }
    }

    /// The value of `key` in a dict with string keys.
    pub fn get(&self, dict: Value, key: &str) -> Option<Value> {
        match self.node(dict) {
            Some(Node::Dict(entries)) => entries
                .iter()
                .find(|(k, _)| self.str(*k) == Some(key))
                .map(|(_, v)| *v),
            _ => None,
        }
    }

    /// The string keys of a dict, for messages.
    pub fn keys(&self, dict: Value) -> Vec<String> {
        match self.node(dict) {
            Some(Node::Dict(entries)) => entries
                .iter()
                .map(|(k, _)| self.str(*k).map_or_else(|| format!("{k:?}"), str::to_owned))
                .collect(),
            _ => Vec::new(),
        }
    }

    /// `module.name` of a global, or of an object's class.
    pub fn class_name(&self, value: Value) -> Option<String> {
        match self.node(value)? {
            Node::Global { module, name } => Some(format!("{module}.{name}")),
            Node::Object { class, .. } => self.class_name(*class),
            _ => None,
        }
    }

    /// A short description of what `value` is, for messages.
    pub fn describe(&self, value: Value) -> String {
        match value {
            Value::None => "None".into(),
            Value::Bool(b) => format!("bool {b}"),
            Value::Int(i) => format!("int {i}"),
            Value::Float(f) => format!("float {f}"),
            Value::Node(_) => match self.node(value) {
                Some(Node::Str(s)) => format!("str {s:?}"),
                Some(Node::Bytes(b)) => format!("{} bytes", b.len()),
                Some(Node::Tuple(t)) => format!("a tuple of {}", t.len()),
                Some(Node::List(l)) => format!("a list of {}", l.len()),
                Some(Node::Dict(d)) => format!("a dict of {}", d.len()),
                Some(Node::Global { module, name }) => format!("{module}.{name}"),
                Some(Node::Object { class, .. }) => {
                    format!("a {} object", self.class_name(*class).unwrap_or_default())
                }
                None => "a dangling reference".into(),
            },
        }
    }
}
