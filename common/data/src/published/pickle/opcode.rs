//! The pickle opcodes the decoder knows, by the names CPython's `pickletools` gives them (the
//! byte each one is in the stream). Integers and lengths that follow an opcode are little
//! endian, except `BINFLOAT`'s big-endian f64.

/// `PROTO p`: the protocol version (0-5), first in protocol 2 and later.
pub const PROTO: u8 = 0x80;
/// `FRAME n`: a length hint (8 bytes) for the next frame, protocol 4 and later.
pub const FRAME: u8 = 0x95;
/// The end: the top of the stack is the pickle's value.
pub const STOP: u8 = b'.';
/// Marks the stack for a later `TUPLE`, `LIST`, `DICT`, `APPENDS` or `SETITEMS`.
pub const MARK: u8 = b'(';
pub const EMPTY_DICT: u8 = b'}';
pub const EMPTY_LIST: u8 = b']';
pub const EMPTY_TUPLE: u8 = b')';
pub const NONE: u8 = b'N';
pub const NEWTRUE: u8 = 0x88;
pub const NEWFALSE: u8 = 0x89;
/// A signed 4-byte integer.
pub const BININT: u8 = b'J';
/// An unsigned 1-byte integer.
pub const BININT1: u8 = b'K';
/// An unsigned 2-byte integer.
pub const BININT2: u8 = b'M';
/// A two's-complement integer of a 1-byte count of bytes.
pub const LONG1: u8 = 0x8a;
/// A two's-complement integer of a 4-byte count of bytes.
pub const LONG4: u8 = 0x8b;
/// A big-endian f64.
pub const BINFLOAT: u8 = b'G';
/// UTF-8 text of a 1-byte length.
pub const SHORT_BINUNICODE: u8 = 0x8c;
/// UTF-8 text of a 4-byte length.
pub const BINUNICODE: u8 = b'X';
/// UTF-8 text of an 8-byte length.
pub const BINUNICODE8: u8 = 0x8d;
/// Bytes of a 1-byte length.
pub const SHORT_BINBYTES: u8 = b'C';
/// Bytes of a 4-byte length.
pub const BINBYTES: u8 = b'B';
/// Bytes of an 8-byte length.
pub const BINBYTES8: u8 = 0x8e;
/// A Python 2 byte string of a 1-byte length (numpy data in old pickles).
pub const SHORT_BINSTRING: u8 = b'U';
/// A Python 2 byte string of a 4-byte length.
pub const BINSTRING: u8 = b'T';
/// Protocol 5's in-band bytearray, of an 8-byte length.
pub const BYTEARRAY8: u8 = 0x96;
/// A tuple of the top item; `TUPLE2` and `TUPLE3` of the top two and three.
pub const TUPLE1: u8 = 0x85;
pub const TUPLE2: u8 = 0x86;
pub const TUPLE3: u8 = 0x87;
/// A tuple of the items above the last mark.
pub const TUPLE: u8 = b't';
/// A list of the items above the last mark.
pub const LIST: u8 = b'l';
/// A dict of the key, value pairs above the last mark.
pub const DICT: u8 = b'd';
/// Appends the top item to the list below it.
pub const APPEND: u8 = b'a';
/// Appends the items above the last mark to the list below the mark.
pub const APPENDS: u8 = b'e';
/// Sets key (second from top) to value (top) in the dict below them.
pub const SETITEM: u8 = b's';
/// Sets the key, value pairs above the last mark in the dict below the mark.
pub const SETITEMS: u8 = b'u';
/// A class by `module\nname\n`, as text lines.
pub const GLOBAL: u8 = b'c';
/// A class by the two strings on top of the stack (module, name).
pub const STACK_GLOBAL: u8 = 0x93;
/// `class(*args)`: the class and the argument tuple on top of the stack.
pub const REDUCE: u8 = b'R';
/// `class.__new__(class, *args)`: recorded as `REDUCE` is.
pub const NEWOBJ: u8 = 0x81;
/// Gives the object below the top its state (the top), as `__setstate__` would.
pub const BUILD: u8 = b'b';
/// Stores the top of the stack in the memo under the next free index.
pub const MEMOIZE: u8 = 0x94;
/// Stores the top of the stack in the memo under a 1-byte index.
pub const BINPUT: u8 = b'q';
/// Stores the top of the stack in the memo under a 4-byte index.
pub const LONG_BINPUT: u8 = b'r';
/// Pushes the memo entry of a 1-byte index.
pub const BINGET: u8 = b'h';
/// Pushes the memo entry of a 4-byte index.
pub const LONG_BINGET: u8 = b'j';
