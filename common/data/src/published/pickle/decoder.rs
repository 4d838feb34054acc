//! The decoder: a stack machine over the opcodes of [`super::opcode`], data only (a class is
//! recorded by name, never imported or called).

use std::collections::HashMap;

use super::opcode::*;
use super::{Node, Pickle, Value};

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
        let taken = self.take(N)?;
        taken
            .first_chunk()
            .copied()
            .ok_or_else(|| format!("expected {N} bytes, took {}", taken.len()))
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
        if !items.len().is_multiple_of(2) {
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

    #[expect(clippy::expect_used, reason = "the dictionary was pushed on the line above")]
    fn run(mut self) -> Result<Pickle, String> {
        loop {
            let offset = self.at;
            let op = self.u8()? as u8;
            match op {
                PROTO => {
                    let protocol = self.u8()?;
                    if protocol > 5 {
                        return Err(format!("pickle protocol {protocol} (this reader knows 0-5)"));
                    }
                }
                FRAME => {
                    self.take(8)?; // a length hint
                }
                STOP => {
                    let root = self.pop()?;
                    return Ok(Pickle {
                        root,
                        nodes: self.nodes,
                    });
                }
                MARK => self.marks.push(self.stack.len()),
                EMPTY_DICT => self.push_node(Node::Dict(Vec::new())),
                EMPTY_LIST => self.push_node(Node::List(Vec::new())),
                EMPTY_TUPLE => self.push_node(Node::Tuple(Vec::new())),
                NONE => self.stack.push(Value::None),
                NEWTRUE => self.stack.push(Value::Bool(true)),
                NEWFALSE => self.stack.push(Value::Bool(false)),
                BININT => {
                    let v = i32::from_le_bytes(self.array()?);
                    self.stack.push(Value::Int(i64::from(v)));
                }
                BININT1 => {
                    let v = self.u8()?;
                    self.stack.push(Value::Int(v as i64));
                }
                BININT2 => {
                    let v = u16::from_le_bytes(self.array()?);
                    self.stack.push(Value::Int(i64::from(v)));
                }
                LONG1 | LONG4 => {
                    let n = if op == LONG1 { self.u8()? } else { self.u32()? };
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
                BINFLOAT => {
                    let v = f64::from_be_bytes(self.array()?);
                    self.stack.push(Value::Float(v));
                }
                SHORT_BINUNICODE | BINUNICODE | BINUNICODE8 => {
                    let n = match op {
                        SHORT_BINUNICODE => self.u8()?,
                        BINUNICODE => self.u32()?,
                        _ => self.u64()?,
                    };
                    let text = std::str::from_utf8(self.take(n)?)
                        .map_err(|e| format!("a string that is not UTF-8 at offset {offset}: {e}"))?
                        .to_owned();
                    self.push_node(Node::Str(text));
                }
                SHORT_BINBYTES | BINBYTES | BINBYTES8 | SHORT_BINSTRING | BINSTRING | BYTEARRAY8 => {
                    // Bytes; also Python 2 byte strings (numpy's data in old pickles) and
                    // protocol 5's in-band bytearray.
                    let n = match op {
                        SHORT_BINBYTES | SHORT_BINSTRING => self.u8()?,
                        BINBYTES | BINSTRING => self.u32()?,
                        _ => self.u64()?,
                    };
                    let data = self.take(n)?.to_vec();
                    self.push_node(Node::Bytes(data));
                }
                TUPLE1 | TUPLE2 | TUPLE3 => {
                    let n = match op {
                        TUPLE1 => 1,
                        TUPLE2 => 2,
                        _ => 3,
                    };
                    if self.stack.len() < n {
                        return Err(format!("stack underflow at offset {offset}"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.push_node(Node::Tuple(items));
                }
                TUPLE => {
                    let items = self.pop_mark()?;
                    self.push_node(Node::Tuple(items));
                }
                LIST => {
                    let items = self.pop_mark()?;
                    self.push_node(Node::List(items));
                }
                DICT => {
                    let items = self.pop_mark()?;
                    self.push_node(Node::Dict(Vec::new()));
                    let dict = *self.stack.last().expect("just pushed");
                    self.set_items(dict, items)?;
                }
                APPEND => {
                    let item = self.pop()?;
                    let list = *self.stack.last().ok_or("APPEND on an empty stack")?;
                    self.extend(list, vec![item])?;
                }
                APPENDS => {
                    let items = self.pop_mark()?;
                    let list = *self.stack.last().ok_or("APPENDS on an empty stack")?;
                    self.extend(list, items)?;
                }
                SETITEM => {
                    let value = self.pop()?;
                    let key = self.pop()?;
                    let dict = *self.stack.last().ok_or("SETITEM on an empty stack")?;
                    self.set_items(dict, vec![key, value])?;
                }
                SETITEMS => {
                    let items = self.pop_mark()?;
                    let dict = *self.stack.last().ok_or("SETITEMS on an empty stack")?;
                    self.set_items(dict, items)?;
                }
                GLOBAL => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.push_node(Node::Global { module, name });
                }
                STACK_GLOBAL => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (Some(Node::Str(module)), Some(Node::Str(name))) =
                        (self.node_at(module).cloned(), self.node_at(name).cloned())
                    else {
                        return Err(format!("STACK_GLOBAL without two strings at offset {offset}"));
                    };
                    self.push_node(Node::Global { module, name });
                }
                REDUCE | NEWOBJ => {
                    let args = self.pop()?;
                    let class = self.pop()?;
                    self.push_node(Node::Object {
                        class,
                        args,
                        state: None,
                    });
                }
                BUILD => {
                    let new_state = self.pop()?;
                    let target = *self.stack.last().ok_or("BUILD on an empty stack")?;
                    match self.node_mut(target)? {
                        Node::Object { state, .. } => *state = Some(new_state),
                        _ => return Err(format!("BUILD on something not an object, at offset {offset}")),
                    }
                }
                MEMOIZE => {
                    let key = self.memo.len() as u32;
                    self.memo_put(key)?;
                }
                BINPUT => {
                    let key = self.u8()? as u32;
                    self.memo_put(key)?;
                }
                LONG_BINPUT => {
                    let key = self.u32()? as u32;
                    self.memo_put(key)?;
                }
                BINGET => {
                    let key = self.u8()? as u32;
                    let value = self.memo_get(key)?;
                    self.stack.push(value);
                }
                LONG_BINGET => {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `body` between a protocol 4 header and STOP.
    fn decoded(body: &[u8]) -> Result<Pickle, String> {
        decode(&[&[PROTO, 4][..], body, &[STOP]].concat())
    }

    /// The items of the tuple `body` leaves between a MARK and TUPLE.
    fn tuple(body: &[u8]) -> (Pickle, Vec<Value>) {
        let pickle = decoded(&[&[MARK][..], body, &[TUPLE]].concat()).unwrap();
        let items = pickle.items(pickle.root).unwrap().to_vec();
        (pickle, items)
    }

    #[test]
    fn numbers_and_constants() {
        let mut body = vec![NONE, NEWTRUE, NEWFALSE, BININT];
        body.extend((-2i32).to_le_bytes());
        body.extend([BININT1, 255, BININT2, 0xff, 0xff]);
        body.extend([LONG1, 1, 0xff]); // -1 in one byte
        body.extend([LONG1, 0]); // 0 in no bytes
        body.extend([LONG4, 2, 0, 0, 0, 0x00, 0x01]); // 256
        body.push(BINFLOAT);
        body.extend(1.5f64.to_be_bytes());
        let (_, items) = tuple(&body);
        assert_eq!(
            items,
            [
                Value::None,
                Value::Bool(true),
                Value::Bool(false),
                Value::Int(-2),
                Value::Int(255),
                Value::Int(65535),
                Value::Int(-1),
                Value::Int(0),
                Value::Int(256),
                Value::Float(1.5),
            ]
        );
        // An integer wider than 64 bits is refused, not truncated.
        let err = decoded(&[LONG1, 9, 0, 0, 0, 0, 0, 0, 0, 0, 1]).unwrap_err();
        assert!(err.contains("an integer of 9 bytes"), "{err}");
    }

    #[test]
    fn text_and_bytes_of_every_length_field() {
        let mut body = vec![SHORT_BINUNICODE, 2, b'a', b'b', BINUNICODE];
        body.extend(1u32.to_le_bytes());
        body.push(b'c');
        body.push(BINUNICODE8);
        body.extend(2u64.to_le_bytes());
        body.extend("é".as_bytes());
        body.extend([SHORT_BINBYTES, 1, 7, BINBYTES]);
        body.extend(1u32.to_le_bytes());
        body.push(8);
        body.push(BINBYTES8);
        body.extend(1u64.to_le_bytes());
        body.push(9);
        body.extend([SHORT_BINSTRING, 1, 10, BINSTRING]);
        body.extend(1u32.to_le_bytes());
        body.push(11);
        body.push(BYTEARRAY8);
        body.extend(1u64.to_le_bytes());
        body.push(12);
        let (pickle, items) = tuple(&body);
        let text: Vec<&str> = items[..3].iter().map(|&v| pickle.str(v).unwrap()).collect();
        assert_eq!(text, ["ab", "c", "é"]);
        let bytes: Vec<u8> = items[3..].iter().map(|&v| pickle.bytes(v).unwrap()[0]).collect();
        assert_eq!(bytes, [7, 8, 9, 10, 11, 12]);
        let err = decoded(&[SHORT_BINUNICODE, 1, 0xff]).unwrap_err();
        assert!(err.contains("not UTF-8 at offset 2"), "{err}");
    }

    #[test]
    fn tuples_lists_and_dicts_from_marks_and_from_their_items() {
        let int = |n: u8| [BININT1, n];
        // (1,), (1, 2), (1, 2, 3), ()
        let mut body = Vec::new();
        body.extend(int(1));
        body.push(TUPLE1);
        body.extend([int(1), int(2)].concat());
        body.push(TUPLE2);
        body.extend([int(1), int(2), int(3)].concat());
        body.push(TUPLE3);
        body.push(EMPTY_TUPLE);
        // [4, 5, 6]: EMPTY_LIST, APPEND, MARK .. APPENDS; [7]: MARK .. LIST
        body.extend([
            EMPTY_LIST, BININT1, 4, APPEND, MARK, BININT1, 5, BININT1, 6, APPENDS,
        ]);
        body.extend([MARK, BININT1, 7, LIST]);
        // {"k": 1, "l": 2}: EMPTY_DICT, SETITEM, MARK .. SETITEMS; {"m": 3}: MARK .. DICT
        let key = |c: u8| [SHORT_BINUNICODE, 1, c];
        body.push(EMPTY_DICT);
        body.extend([&key(b'k')[..], &int(1), &[SETITEM]].concat());
        body.extend([&[MARK][..], &key(b'l'), &int(2), &[SETITEMS]].concat());
        body.extend([&[MARK][..], &key(b'm'), &int(3), &[DICT]].concat());
        let (pickle, items) = tuple(&body);
        let lengths: Vec<usize> = items[..6]
            .iter()
            .map(|&v| pickle.items(v).unwrap().len())
            .collect();
        assert_eq!(lengths, [1, 2, 3, 0, 3, 1]);
        assert_eq!(pickle.items(items[4]).unwrap()[2], Value::Int(6));
        assert_eq!(pickle.get(items[6], "l"), Some(Value::Int(2)));
        assert_eq!(pickle.keys(items[6]), ["k", "l"]);
        assert_eq!(pickle.get(items[7], "m"), Some(Value::Int(3)));
        // An odd number of dict items, and APPEND to a dict, are refused.
        let err = decoded(&[EMPTY_DICT, MARK, BININT1, 1, SETITEMS]).unwrap_err();
        assert!(err.contains("odd number of dict items"), "{err}");
        let err = decoded(&[EMPTY_DICT, NONE, APPEND]).unwrap_err();
        assert!(err.contains("APPEND to something not a list"), "{err}");
    }

    #[test]
    fn the_memo_shares_one_container_between_its_references() {
        // l = []; memo 0 (MEMOIZE), 1 (BINPUT), 2 (LONG_BINPUT); (l, l, l) read back after an
        // append, through BINGET and LONG_BINGET.
        let mut body = vec![EMPTY_LIST, MEMOIZE, BINPUT, 1, LONG_BINPUT];
        body.extend(2u32.to_le_bytes());
        body.extend([BININT1, 9, APPEND, MARK, BINGET, 1, LONG_BINGET]);
        body.extend(2u32.to_le_bytes());
        body.extend([BINGET, 0, TUPLE]);
        let pickle = decoded(&body).unwrap();
        let items = pickle.items(pickle.root).unwrap();
        assert_eq!(items.len(), 3);
        assert!(
            items
                .iter()
                .all(|&l| pickle.items(l) == Some(&[Value::Int(9)][..]))
        );
        let err = decoded(&[BINGET, 3]).unwrap_err();
        assert!(err.contains("memo entry 3 read before it was written"), "{err}");
        let err = decoded(&[MEMOIZE]).unwrap_err();
        assert!(err.contains("memoising an empty stack"), "{err}");
    }

    #[test]
    fn objects_are_recorded_by_class_arguments_and_state_never_built() {
        // numpy.dtype('f8') with state (3, '<'), through GLOBAL, REDUCE and BUILD.
        let mut body = b"cnumpy\ndtype\n".to_vec();
        body.extend([SHORT_BINUNICODE, 2, b'f', b'8', TUPLE1, REDUCE]);
        body.extend([BININT1, 3, SHORT_BINUNICODE, 1, b'<', TUPLE2, BUILD]);
        let pickle = decoded(&body).unwrap();
        assert_eq!(pickle.class_name(pickle.root).as_deref(), Some("numpy.dtype"));
        let Some(Node::Object { args, state, .. }) = pickle.node(pickle.root) else {
            panic!("{:?}", pickle.root)
        };
        assert_eq!(pickle.str(pickle.items(*args).unwrap()[0]), Some("f8"));
        assert_eq!(pickle.items(state.unwrap()).unwrap()[0], Value::Int(3));
        // The same class by STACK_GLOBAL and NEWOBJ.
        let mut body = vec![SHORT_BINUNICODE, 5];
        body.extend(b"numpy");
        body.extend([SHORT_BINUNICODE, 5]);
        body.extend(b"dtype");
        body.extend([STACK_GLOBAL, EMPTY_TUPLE, NEWOBJ]);
        let pickle = decoded(&body).unwrap();
        assert_eq!(pickle.class_name(pickle.root).as_deref(), Some("numpy.dtype"));
        let err = decoded(&[EMPTY_LIST, NONE, BUILD]).unwrap_err();
        assert!(err.contains("BUILD on something not an object"), "{err}");
        let err = decoded(&[BININT1, 1, BININT1, 2, STACK_GLOBAL]).unwrap_err();
        assert!(err.contains("STACK_GLOBAL without two strings"), "{err}");
    }

    #[test]
    fn frames_are_skipped_and_bad_streams_are_refused_with_their_offset() {
        let mut framed = vec![PROTO, 4, FRAME];
        framed.extend(3u64.to_le_bytes());
        framed.extend([BININT1, 5, STOP]);
        assert_eq!(decode(&framed).unwrap().root, Value::Int(5));
        for (bytes, expected) in [
            (&[PROTO, 6, NONE, STOP][..], "pickle protocol 6"),
            (&[PROTO, 4, b'i'], "unsupported pickle opcode 0x69 at offset 2"),
            (&[PROTO, 4, BININT], "truncated: 4 bytes wanted at offset 3 of 3"),
            (
                &[
                    PROTO,
                    4,
                    BINUNICODE8,
                    0xff,
                    0xff,
                    0xff,
                    0xff,
                    0xff,
                    0xff,
                    0xff,
                    0x7f,
                ],
                "truncated",
            ),
            (&[PROTO, 4, GLOBAL, b'x'], "no end of line"),
            (&[PROTO, 4, TUPLE2], "stack underflow at offset 2"),
            (&[PROTO, 4, NONE, TUPLE], "no MARK"),
            (&[PROTO, 4, STOP], "stack underflow"),
            (&[PROTO, 4, NONE], "truncated: 1 bytes wanted at offset 3"),
        ] {
            let err = decode(bytes).unwrap_err();
            assert!(err.contains(expected), "{bytes:?}: {err}");
        }
    }
}
