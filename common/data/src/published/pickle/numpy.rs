//! numpy arrays read from their pickled form.

use super::{Node, Pickle, Value};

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
    let (kind, size) = element_type(code)?;
    let count = element_count(&shape, size, data.len()).map_err(|expected| {
        format!(
            "numpy array of shape {shape:?} and dtype {code} holds {} bytes, expected {expected}",
            data.len()
        )
    })?;
    let decode = |chunk: &[u8]| -> f64 {
        let mut bytes = [0u8; 8];
        bytes[..size].copy_from_slice(chunk);
        if big_endian {
            bytes[..size].reverse();
        }
        let sign_extend = |bits: u32| {
            let shift = 64 - bits;
            ((u64::from_le_bytes(bytes) << shift) as i64) >> shift
        };
        match (kind, size) {
            ('f', 4) => {
                let [a, b, c, d, ..] = bytes;
                f64::from(f32::from_le_bytes([a, b, c, d]))
            }
            ('f', _) => f64::from_le_bytes(bytes),
            ('i', _) => sign_extend(8 * size as u32) as f64,
            _ => u64::from_le_bytes(bytes) as f64,
        }
    };
    let mut values: Vec<f64> = data.chunks_exact(size).map(decode).collect();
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

/// The kind and byte size of a numpy type code (`f4`, `i8`, `u1`...), refused unless this reader
/// decodes it: floats of 4 or 8 bytes, integers and booleans of 1, 2, 4 or 8.
fn element_type(code: &str) -> Result<(char, usize), String> {
    let mut chars = code.chars();
    let kind = chars.next().ok_or("a numpy dtype with an empty type code")?;
    let size = chars.as_str().parse::<usize>().ok();
    match (kind, size) {
        ('f', Some(size @ (4 | 8))) | ('i' | 'u' | 'b', Some(size @ (1 | 2 | 4 | 8))) => Ok((kind, size)),
        _ => Err(format!(
            "numpy dtype `{code}` (this reader takes floats f4/f8 and integers of 1, 2, 4 or 8 bytes)"
        )),
    }
}

/// The elements of `shape`, if `data_bytes` holds exactly that many of `size` bytes; otherwise
/// the bytes expected (saturated: a forged shape may not fit a usize).
fn element_count(shape: &[usize], size: usize, data_bytes: usize) -> Result<usize, u128> {
    let count = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
    match count.and_then(|c| c.checked_mul(size)) {
        Some(bytes) if bytes == data_bytes => count.ok_or(0),
        _ => Err(shape
            .iter()
            .fold(size as u128, |n, &d| n.saturating_mul(d as u128))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_type_codes_it_decodes_are_accepted() {
        assert_eq!(element_type("f4"), Ok(('f', 4)));
        assert_eq!(element_type("i8"), Ok(('i', 8)));
        assert_eq!(element_type("b1"), Ok(('b', 1)));
        // Wider than 8 bytes, size 0, empty, not a number, or a code that starts with a
        // multi-byte character: each once panicked.
        for code in ["f16", "c16", "i0", "f0", "", "f", "fx", "é4", "U8"] {
            let err = element_type(code).unwrap_err();
            assert!(err.contains("numpy dtype"), "{code}: {err}");
        }
    }

    #[test]
    fn a_shape_must_match_the_bytes_without_overflowing() {
        assert_eq!(element_count(&[2, 3], 4, 24), Ok(6));
        assert_eq!(element_count(&[], 8, 8), Ok(1));
        assert_eq!(element_count(&[2, 3], 4, 20), Err(24));
        // 2^40 x 2^40 elements: the product overflows a usize, and 0 bytes wrapped to match.
        let huge = 1usize << 40;
        assert_eq!(element_count(&[huge, huge], 8, 0), Err(8u128 << 80));
        assert!(element_count(&[usize::MAX, 2], 4, 0).is_err());
    }
}
