//! msgpack-numpy: numpy arrays and scalars as msgpack maps, exactly as openpi's
//! `msgpack_numpy.py` (and StarVLA's copy of it) packs them:
//! `{b"__ndarray__": True, b"data": <C-order bytes>, b"dtype": "<f4", b"shape": [..]}` and
//! `{b"__npgeneric__": True, b"data": <python scalar>, b"dtype": "<f4"}`. Keys are msgpack `bin`
//! (Python `bytes`); we also accept them as `str`. Object, void and complex dtypes are rejected,
//! as openpi does.

use rmpv::Value;

use crate::error::{Error, Result};

/// Element types we read and write (numpy `dtype.str` spelling).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    Bool,
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F16,
    F32,
    F64,
}

impl DType {
    /// Parses numpy's `dtype.str` (`"<f4"`, `"|u1"`, `"=i8"`); the second value is `true` for
    /// big-endian data.
    pub fn parse(s: &str) -> Result<(DType, bool)> {
        let bad = || Error::Request(format!("unsupported array dtype `{s}`; supported: bool, (u)int8-64, float16/32/64"));
        let (order, code) = match s.chars().next() {
            Some(c @ ('<' | '>' | '|' | '=')) => (c, &s[1..]),
            _ => ('=', s),
        };
        let dt = match code {
            "b1" | "?" => DType::Bool,
            "u1" | "B" => DType::U8,
            "i1" | "b" => DType::I8,
            "u2" => DType::U16,
            "i2" => DType::I16,
            "u4" => DType::U32,
            "i4" => DType::I32,
            "u8" => DType::U64,
            "i8" => DType::I64,
            "f2" | "e" => DType::F16,
            "f4" | "f" => DType::F32,
            "f8" | "d" => DType::F64,
            c if c.starts_with('O') || c.starts_with('V') || c.starts_with('c') => {
                return Err(Error::Request(format!("array dtype `{s}` (object, void or complex) is not accepted")));
            }
            _ => return Err(bad()),
        };
        Ok((dt, order == '>'))
    }

    pub fn size(self) -> usize {
        match self {
            DType::Bool | DType::U8 | DType::I8 => 1,
            DType::U16 | DType::I16 | DType::F16 => 2,
            DType::U32 | DType::I32 | DType::F32 => 4,
            DType::U64 | DType::I64 | DType::F64 => 8,
        }
    }

    /// numpy's little-endian `dtype.str`.
    pub fn as_str(self) -> &'static str {
        match self {
            DType::Bool => "|b1",
            DType::U8 => "|u1",
            DType::I8 => "|i1",
            DType::U16 => "<u2",
            DType::I16 => "<i2",
            DType::U32 => "<u4",
            DType::I32 => "<i4",
            DType::U64 => "<u8",
            DType::I64 => "<i8",
            DType::F16 => "<f2",
            DType::F32 => "<f4",
            DType::F64 => "<f8",
        }
    }

    pub fn is_float(self) -> bool {
        matches!(self, DType::F16 | DType::F32 | DType::F64)
    }
}

/// A decoded array: little-endian C-order bytes, element type and shape.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

/// Looks up `key` in a msgpack map whose keys are `str` or `bin`.
pub fn map_get<'a>(map: &'a [(Value, Value)], key: &str) -> Option<&'a Value> {
    map.iter().find(|(k, _)| key_str(k) == Some(key)).map(|(_, v)| v)
}

/// A map key as text (`str` or UTF-8 `bin`).
pub fn key_str(k: &Value) -> Option<&str> {
    match k {
        Value::String(s) => s.as_str(),
        Value::Binary(b) => std::str::from_utf8(b).ok(),
        _ => None,
    }
}

fn is_marked(map: &[(Value, Value)], marker: &str) -> bool {
    map_get(map, marker).is_some_and(|v| !matches!(v, Value::Nil | Value::Boolean(false)))
}

impl NdArray {
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Decodes a msgpack-numpy array or scalar; `Ok(None)` when `v` is not one. `what` names
    /// the field in errors.
    pub fn from_value(v: &Value, what: &str) -> Result<Option<NdArray>> {
        let Value::Map(map) = v else { return Ok(None) };
        match header(map, what)? {
            Header::Array { dtype, big, shape } => {
                let Some(Value::Binary(b)) = map_get(map, "data") else { unreachable!("checked by header") };
                Ok(Some(NdArray::finish(dtype, big, shape, b.clone())))
            }
            Header::Scalar(a) => Ok(Some(a)),
            Header::None => Ok(None),
        }
    }

    /// [`NdArray::from_value`], moving the bytes out of `v` instead of copying them (the
    /// server's path for images: one copy fewer per request).
    pub fn take_from_value(v: &mut Value, what: &str) -> Result<Option<NdArray>> {
        let Value::Map(map) = v else { return Ok(None) };
        match header(map, what)? {
            Header::Array { dtype, big, shape } => {
                let data = map
                    .iter_mut()
                    .find(|(k, _)| key_str(k) == Some("data"))
                    .and_then(|(_, d)| if let Value::Binary(b) = d { Some(std::mem::take(b)) } else { None })
                    .expect("checked by header");
                Ok(Some(NdArray::finish(dtype, big, shape, data)))
            }
            Header::Scalar(a) => Ok(Some(a)),
            Header::None => Ok(None),
        }
    }

    fn finish(dtype: DType, big: bool, shape: Vec<usize>, mut data: Vec<u8>) -> NdArray {
        if big && dtype.size() > 1 {
            data.chunks_exact_mut(dtype.size()).for_each(|c| c.reverse());
        }
        NdArray { dtype, shape, data }
    }

    fn from_f64s(dtype: DType, shape: Vec<usize>, xs: &[f64]) -> NdArray {
        let mut data = Vec::with_capacity(xs.len() * dtype.size());
        for &x in xs {
            match dtype {
                DType::Bool => data.push((x != 0.0) as u8),
                DType::U8 => data.push(x as u8),
                DType::I8 => data.push(x as i8 as u8),
                DType::U16 => data.extend((x as u16).to_le_bytes()),
                DType::I16 => data.extend((x as i16).to_le_bytes()),
                DType::U32 => data.extend((x as u32).to_le_bytes()),
                DType::I32 => data.extend((x as i32).to_le_bytes()),
                DType::U64 => data.extend((x as u64).to_le_bytes()),
                DType::I64 => data.extend((x as i64).to_le_bytes()),
                DType::F16 => data.extend(half::f16::from_f64(x).to_le_bytes()),
                DType::F32 => data.extend((x as f32).to_le_bytes()),
                DType::F64 => data.extend(x.to_le_bytes()),
            }
        }
        NdArray { dtype, shape, data }
    }

    /// Every element as f32 (numeric dtypes; bool as 0/1).
    pub fn to_f32(&self) -> Vec<f32> {
        let d = &self.data;
        let n = self.numel();
        let mut out = Vec::with_capacity(n);
        let s = self.dtype.size();
        for i in 0..n {
            let b = &d[i * s..(i + 1) * s];
            out.push(match self.dtype {
                DType::Bool | DType::U8 => b[0] as f32,
                DType::I8 => b[0] as i8 as f32,
                DType::U16 => u16::from_le_bytes([b[0], b[1]]) as f32,
                DType::I16 => i16::from_le_bytes([b[0], b[1]]) as f32,
                DType::F16 => half::f16::from_le_bytes([b[0], b[1]]).to_f32(),
                DType::U32 => u32::from_le_bytes(b.try_into().unwrap()) as f32,
                DType::I32 => i32::from_le_bytes(b.try_into().unwrap()) as f32,
                DType::F32 => f32::from_le_bytes(b.try_into().unwrap()),
                DType::U64 => u64::from_le_bytes(b.try_into().unwrap()) as f32,
                DType::I64 => i64::from_le_bytes(b.try_into().unwrap()) as f32,
                DType::F64 => f64::from_le_bytes(b.try_into().unwrap()) as f32,
            });
        }
        out
    }

    /// An f32 array (the dtype of every action we send).
    pub fn from_f32(shape: Vec<usize>, xs: &[f32]) -> NdArray {
        let mut data = Vec::with_capacity(xs.len() * 4);
        for x in xs {
            data.extend_from_slice(&x.to_le_bytes());
        }
        NdArray { dtype: DType::F32, shape, data }
    }

    /// A uint8 array (images).
    pub fn from_u8(shape: Vec<usize>, data: Vec<u8>) -> NdArray {
        NdArray { dtype: DType::U8, shape, data }
    }

    /// The msgpack-numpy map, keys as `bin` like numpy's packer writes them.
    pub fn to_value(&self) -> Value {
        Value::Map(vec![
            (Value::Binary(b"__ndarray__".to_vec()), Value::Boolean(true)),
            (Value::Binary(b"data".to_vec()), Value::Binary(self.data.clone())),
            (Value::Binary(b"dtype".to_vec()), Value::from(self.dtype.as_str())),
            (Value::Binary(b"shape".to_vec()), Value::Array(self.shape.iter().map(|&d| Value::from(d as u64)).collect())),
        ])
    }
}

enum Header {
    Array { dtype: DType, big: bool, shape: Vec<usize> },
    Scalar(NdArray),
    None,
}

/// Validates a msgpack-numpy map (dtype, shape, data length) without touching the bytes.
fn header(map: &[(Value, Value)], what: &str) -> Result<Header> {
    if is_marked(map, "__ndarray__") {
        let dtype_s = match map_get(map, "dtype") {
            Some(Value::String(s)) if s.as_str().is_some() => s.as_str().unwrap().to_string(),
            Some(Value::Binary(b)) => String::from_utf8_lossy(b).into_owned(),
            _ => return Err(Error::Request(format!("{what}: ndarray without a `dtype` string"))),
        };
        let (dtype, big) = DType::parse(&dtype_s).map_err(|e| Error::Request(format!("{what}: {}", strip(&e))))?;
        let shape = match map_get(map, "shape") {
            Some(Value::Array(dims)) => dims
                .iter()
                .map(|d| {
                    d.as_u64()
                        .map(|d| d as usize)
                        .ok_or_else(|| Error::Request(format!("{what}: ndarray shape {dims:?} is not a list of non-negative integers")))
                })
                .collect::<Result<Vec<_>>>()?,
            _ => return Err(Error::Request(format!("{what}: ndarray without a `shape` list"))),
        };
        let data = match map_get(map, "data") {
            Some(Value::Binary(b)) => b,
            _ => return Err(Error::Request(format!("{what}: ndarray without `data` bytes"))),
        };
        let numel = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        let need = numel.and_then(|n| n.checked_mul(dtype.size()));
        if need != Some(data.len()) {
            return Err(Error::Request(format!(
                "{what}: ndarray of shape {shape:?} and dtype {dtype_s} needs {} bytes, `data` has {}",
                need.map_or("too many".to_string(), |n| n.to_string()),
                data.len()
            )));
        }
        return Ok(Header::Array { dtype, big, shape });
    }
    if is_marked(map, "__npgeneric__") {
        let dtype_s = match map_get(map, "dtype") {
            Some(Value::String(s)) if s.as_str().is_some() => s.as_str().unwrap().to_string(),
            _ => return Err(Error::Request(format!("{what}: numpy scalar without a `dtype` string"))),
        };
        let (dtype, _) = DType::parse(&dtype_s).map_err(|e| Error::Request(format!("{what}: {}", strip(&e))))?;
        let x = match map_get(map, "data") {
            Some(v) => scalar_f64(v).ok_or_else(|| Error::Request(format!("{what}: numpy scalar `data` is not a number")))?,
            None => return Err(Error::Request(format!("{what}: numpy scalar without `data`"))),
        };
        return Ok(Header::Scalar(NdArray::from_f64s(dtype, vec![], &[x])));
    }
    Ok(Header::None)
}

/// A msgpack number as f64.
pub fn scalar_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Integer(i) => i.as_f64(),
        Value::F32(x) => Some(*x as f64),
        Value::F64(x) => Some(*x),
        Value::Boolean(b) => Some(*b as u8 as f64),
        _ => None,
    }
}

fn strip(e: &Error) -> String {
    match e {
        Error::Request(m) => m.clone(),
        other => other.to_string(),
    }
}
