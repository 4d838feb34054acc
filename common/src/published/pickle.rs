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

use std::borrow::Cow;
use std::collections::HashMap;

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

/// Decodes `bytes`; the error names the byte offset and what was wrong there.
pub fn decode(bytes: &[u8]) -> Result<Pickle, String> {
    Decoder {
        bytes,
        at: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        nodes: Vec::new(),
    }
    .run()
}

struct Decoder<'a> {
    bytes: &'a [u8],
    at: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
    nodes: Vec<Node>,
}

impl Decoder<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| {
                format!(
                    "truncated: {n} bytes wanted at offset {} of {}",
                    self.at,
                    self.bytes.len()
                )
            })?;
        let slice = &self.bytes[self.at..end];
        self.at = end;
        Ok(slice)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        Ok(self.take(N)?.try_into().expect("N bytes taken"))
    }

    fn u8(&mut self) -> Result<usize, String> {
        Ok(usize::from(self.array::<1>()?[0]))
    }

    fn u32(&mut self) -> Result<usize, String> {
        Ok(u32::from_le_bytes(self.array()?) as usize)
    }

    fn u64(&mut self) -> Result<usize, String> {
        usize::try_from(u64::from_le_bytes(self.array()?)).map_err(|e| e.to_string())
    }

    fn line(&mut self) -> Result<String, String> {
        let rest = &self.bytes[self.at..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| format!("truncated: no end of line after offset {}", self.at))?;
        let text = String::from_utf8_lossy(&rest[..end]).into_owned();
        self.at += end + 1;
        Ok(text)
    }

    fn push_node(&mut self, node: Node) {
        self.nodes.push(node);
        self.stack.push(Value::Node(self.nodes.len() - 1));
    }

    fn pop(&mut self) -> Result<Value, String> {
        self.stack
            .pop()
            .ok_or_else(|| format!("stack underflow at offset {}", self.at))
    }

    /// The values pushed since the last MARK, which is removed.
    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let mark = self
            .marks
            .pop()
            .ok_or_else(|| format!("no MARK before offset {}", self.at))?;
        if mark > self.stack.len() {
            return Err(format!("MARK above the stack at offset {}", self.at));
        }
        Ok(self.stack.split_off(mark))
    }

    fn node_mut(&mut self, value: Value) -> Result<&mut Node, String> {
        let at = self.at;
        match value {
            Value::Node(i) => self
                .nodes
                .get_mut(i)
                .ok_or_else(|| format!("dangling reference at offset {at}")),
            other => Err(format!(
                "{other:?} where a container was expected, at offset {at}"
            )),
        }
    }

    fn extend(&mut self, target: Value, items: Vec<Value>) -> Result<(), String> {
        let at = self.at;
        match self.node_mut(target)? {
            Node::List(list) => {
                list.extend(items);
                Ok(())
            }
            _ => Err(format!("APPEND to something not a list, at offset {at}")),
        }
    }

    fn set_items(&mut self, target: Value, items: Vec<Value>) -> Result<(), String> {
        let at = self.at;
        if items.len() % 2 != 0 {
            return Err(format!("an odd number of dict items at offset {at}"));
        }
        match self.node_mut(target)? {
            Node::Dict(entries) => {
                entries.extend(items.chunks(2).map(|kv| (kv[0], kv[1])));
                Ok(())
            }
            _ => Err(format!("SETITEM on something not a dict, at offset {at}")),
        }
    }

    fn memo_get(&self, key: u32) -> Result<Value, String> {
        self.memo.get(&key).copied().ok_or_else(|| {
            format!(
                "memo entry {key} read before it was written, at offset {}",
                self.at
            )
        })
    }

    fn memo_put(&mut self, key: u32) -> Result<(), String> {
        let top = *self
            .stack
            .last()
            .ok_or_else(|| format!("memoising an empty stack at offset {}", self.at))?;
        self.memo.insert(key, top);
        Ok(())
    }

    fn run(mut self) -> Result<Pickle, String> {
        loop {
            let offset = self.at;
            let op = self.u8()? as u8;
            match op {
                0x80 => {
                    let protocol = self.u8()?;
                    if protocol > 5 {
                        return Err(format!("pickle protocol {protocol} (this reader knows 0-5)"));
                    }
                }
                0x95 => {
                    self.take(8)?; // FRAME: a length hint
                }
                b'.' => {
                    let root = self.pop()?;
                    return Ok(Pickle {
                        root,
                        nodes: self.nodes,
                    });
                }
                b'(' => self.marks.push(self.stack.len()),
                b'}' => self.push_node(Node::Dict(Vec::new())),
                b']' => self.push_node(Node::List(Vec::new())),
                b')' => self.push_node(Node::Tuple(Vec::new())),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'J' => {
                    let v = i32::from_le_bytes(self.array()?);
                    self.stack.push(Value::Int(i64::from(v)));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.stack.push(Value::Int(v as i64));
                }
                b'M' => {
                    let v = u16::from_le_bytes(self.array()?);
                    self.stack.push(Value::Int(i64::from(v)));
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a { self.u8()? } else { self.u32()? };
                    let digits = self.take(n)?;
                    if n > 8 {
                        return Err(format!(
                            "an integer of {n} bytes at offset {offset} (at most 8 read)"
                        ));
                    }
                    let mut buffer = if digits.last().is_some_and(|&b| b & 0x80 != 0) {
                        [0xff; 8]
                    } else {
                        [0; 8]
                    };
                    buffer[..n].copy_from_slice(digits);
                    self.stack.push(Value::Int(i64::from_le_bytes(buffer)));
                }
                b'G' => {
                    let v = f64::from_be_bytes(self.array()?);
                    self.stack.push(Value::Float(v));
                }
                0x8c | b'X' | 0x8d => {
                    let n = match op {
                        0x8c => self.u8()?,
                        b'X' => self.u32()?,
                        _ => self.u64()?,
                    };
                    let text = std::str::from_utf8(self.take(n)?)
                        .map_err(|e| format!("a string that is not UTF-8 at offset {offset}: {e}"))?
                        .to_owned();
                    self.push_node(Node::Str(text));
                }
                b'C' | b'B' | 0x8e | b'U' | b'T' | 0x96 => {
                    // Bytes; also Python 2 byte strings (numpy's data in old pickles) and
                    // protocol 5's in-band bytearray.
                    let n = match op {
                        b'C' | b'U' => self.u8()?,
                        b'B' | b'T' => self.u32()?,
                        _ => self.u64()?,
                    };
                    let data = self.take(n)?.to_vec();
                    self.push_node(Node::Bytes(data));
                }
                0x85..=0x87 => {
                    let n = usize::from(op - 0x84);
                    if self.stack.len() < n {
                        return Err(format!("stack underflow at offset {offset}"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.push_node(Node::Tuple(items));
                }
                b't' => {
                    let items = self.pop_mark()?;
                    self.push_node(Node::Tuple(items));
                }
                b'l' => {
                    let items = self.pop_mark()?;
                    self.push_node(Node::List(items));
                }
                b'd' => {
                    let items = self.pop_mark()?;
                    self.push_node(Node::Dict(Vec::new()));
                    let dict = *self.stack.last().expect("just pushed");
                    self.set_items(dict, items)?;
                }
                b'a' => {
                    let item = self.pop()?;
                    let list = *self.stack.last().ok_or("APPEND on an empty stack")?;
                    self.extend(list, vec![item])?;
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let list = *self.stack.last().ok_or("APPENDS on an empty stack")?;
                    self.extend(list, items)?;
                }
                b's' => {
                    let value = self.pop()?;
                    let key = self.pop()?;
                    let dict = *self.stack.last().ok_or("SETITEM on an empty stack")?;
                    self.set_items(dict, vec![key, value])?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    let dict = *self.stack.last().ok_or("SETITEMS on an empty stack")?;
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
                    let (Some(Node::Str(module)), Some(Node::Str(name))) =
                        (self.node_at(module).cloned(), self.node_at(name).cloned())
                    else {
                        return Err(format!("STACK_GLOBAL without two strings at offset {offset}"));
                    };
                    self.push_node(Node::Global { module, name });
                }
                b'R' | 0x81 => {
                    let args = self.pop()?;
                    let class = self.pop()?;
                    self.push_node(Node::Object {
                        class,
                        args,
                        state: None,
                    });
                }
                b'b' => {
                    let new_state = self.pop()?;
                    let target = *self.stack.last().ok_or("BUILD on an empty stack")?;
                    match self.node_mut(target)? {
                        Node::Object { state, .. } => *state = Some(new_state),
                        _ => return Err(format!("BUILD on something not an object, at offset {offset}")),
                    }
                }
                0x94 => {
                    let key = self.memo.len() as u32;
                    self.memo_put(key)?;
                }
                b'q' => {
                    let key = self.u8()? as u32;
                    self.memo_put(key)?;
                }
                b'r' => {
                    let key = self.u32()? as u32;
                    self.memo_put(key)?;
                }
                b'h' => {
                    let key = self.u8()? as u32;
                    let value = self.memo_get(key)?;
                    self.stack.push(value);
                }
                b'j' => {
                    let key = self.u32()? as u32;
                    let value = self.memo_get(key)?;
                    self.stack.push(value);
                }
                other => {
                    return Err(format!(
                        "unsupported pickle opcode 0x{other:02x} at offset {offset} (this reader decodes data: \
                         dicts, lists, tuples, numbers, strings, bytes and numpy arrays)"
                    ));
                }
            }
        }
    }

    fn node_at(&self, value: Value) -> Option<&Node> {
        match value {
            Value::Node(i) => self.nodes.get(i),
            _ => None,
        }
    }
}

/// A numpy array decoded from its pickled form, as f64 (every float and integer dtype).
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub shape: Vec<usize>,
    /// Row-major, whatever order the pickle stored.
    pub data: Vec<f64>,
    /// numpy's type code, for example `f4` or `<i8`.
    pub dtype: String,
}

impl NdArray {
    /// Reads a numpy array (`numpy.core.multiarray._reconstruct` with its `BUILD` state, or
    /// protocol 5's `numpy._core.numeric._frombuffer`) or a numpy scalar
    /// (`numpy.core.multiarray.scalar`, as a 0-dimensional array).
    pub fn from_value(pickle: &Pickle, value: Value) -> Result<NdArray, String> {
        let not_an_array = || format!("expected a numpy array, found {}", pickle.describe(value));
        let Some(Node::Object { class, args, state }) = pickle.node(value) else {
            return Err(not_an_array());
        };
        let class = pickle.class_name(*class).unwrap_or_default();
        let function = class.rsplit('.').next().unwrap_or_default();
        let module_is_numpy = class.starts_with("numpy.");
        let args = pickle.items(*args).unwrap_or_default();
        match (module_is_numpy, function) {
            (true, "_reconstruct") => {
                let state = state
                    .and_then(|s| pickle.items(s))
                    .filter(|s| s.len() == 5)
                    .ok_or("a numpy array without its 5-item state (version, shape, dtype, fortran, data)")?;
                let shape = shape_of(pickle, state[1])?;
                let fortran = matches!(state[3], Value::Bool(true) | Value::Int(1));
                let data = pickle.bytes(state[4]).ok_or_else(|| {
                    format!(
                        "numpy array data is {}, expected bytes",
                        pickle.describe(state[4])
                    )
                })?;
                build(pickle, state[2], shape, fortran, &data)
            }
            (true, "_frombuffer") if args.len() == 4 => {
                let data = pickle.bytes(args[0]).ok_or(
                    "numpy _frombuffer without in-band bytes (out-of-band buffers are not in the file)",
                )?;
                let shape = shape_of(pickle, args[2])?;
                let fortran = pickle.str(args[3]) == Some("F");
                build(pickle, args[1], shape, fortran, &data)
            }
            (true, "scalar") if args.len() == 2 => {
                let data = pickle.bytes(args[1]).ok_or("a numpy scalar without its bytes")?;
                build(pickle, args[0], Vec::new(), false, &data)
            }
            _ => Err(not_an_array()),
        }
    }
}

fn shape_of(pickle: &Pickle, value: Value) -> Result<Vec<usize>, String> {
    pickle
        .items(value)
        .ok_or("a numpy shape that is not a tuple")?
        .iter()
        .map(|d| match d {
            Value::Int(n) if *n >= 0 => Ok(*n as usize),
            other => Err(format!("a numpy dimension {other:?}")),
        })
        .collect()
}

fn build(
    pickle: &Pickle,
    dtype: Value,
    shape: Vec<usize>,
    fortran: bool,
    data: &[u8],
) -> Result<NdArray, String> {
    let Some(Node::Object { class, args, state }) = pickle.node(dtype) else {
        return Err(format!("a numpy dtype, found {}", pickle.describe(dtype)));
    };
    if pickle.class_name(*class).as_deref() != Some("numpy.dtype") {
        return Err(format!("a numpy dtype, found {}", pickle.describe(dtype)));
    }
    let code = pickle
        .items(*args)
        .and_then(|a| a.first().copied())
        .and_then(|c| pickle.str(c))
        .ok_or("a numpy dtype without its type code")?;
    // The state's second item is the byte order: '<' little, '>' big, '|' not applicable.
    let big_endian = state
        .and_then(|s| pickle.items(s))
        .and_then(|s| s.get(1).copied())
        .and_then(|o| pickle.str(o))
        == Some(">");
    let code = code.trim_start_matches(['<', '>', '|', '=']);
    let (kind, size) = code.split_at(1);
    let size: usize = size
        .parse()
        .map_err(|_| format!("numpy dtype `{code}` (expected a number type)"))?;
    let count: usize = shape.iter().product();
    if data.len() != count * size {
        return Err(format!(
            "numpy array of shape {shape:?} and dtype {code} holds {} bytes, expected {}",
            data.len(),
            count * size
        ));
    }
    let decode = |chunk: &[u8]| -> Result<f64, String> {
        let mut bytes = [0u8; 8];
        bytes[..size].copy_from_slice(chunk);
        if big_endian {
            bytes[..size].reverse();
        }
        let sign_extend = |bits: u32| {
            let shift = 64 - bits;
            ((u64::from_le_bytes(bytes) << shift) as i64) >> shift
        };
        Ok(match (kind, size) {
            ("f", 4) => f64::from(f32::from_le_bytes(bytes[..4].try_into().expect("4 bytes"))),
            ("f", 8) => f64::from_le_bytes(bytes),
            ("i", 1 | 2 | 4 | 8) => sign_extend(8 * size as u32) as f64,
            ("u" | "b", 1 | 2 | 4 | 8) => u64::from_le_bytes(bytes) as f64,
            _ => {
                return Err(format!(
                    "numpy dtype `{code}` (this reader takes floats f4/f8 and integers)"
                ));
            }
        })
    };
    let mut values: Vec<f64> = data.chunks_exact(size).map(decode).collect::<Result<_, _>>()?;
    if fortran && shape.len() > 1 {
        // Column-major to row-major.
        let column_major = std::mem::take(&mut values);
        let mut strides = vec![1; shape.len()];
        for d in 1..shape.len() {
            strides[d] = strides[d - 1] * shape[d - 1];
        }
        values = (0..count)
            .map(|flat| {
                let (mut rest, mut offset) = (flat, 0);
                for d in (0..shape.len()).rev() {
                    offset += (rest % shape[d]) * strides[d];
                    rest /= shape[d];
                }
                column_major[offset]
            })
            .collect();
    }
    Ok(NdArray {
        shape,
        data: values,
        dtype: code.to_owned(),
    })
}
