//! The wire protocol (described in `starvla-serve/README.md`): one msgpack document per binary websocket frame.
//!
//! Requests are either StarVLA's envelope `{"type", "request_id", "payload": {"examples": [..],
//! "unnorm_key"}}` (or the same keys flat, as StarVLA's own server accepts them), or an
//! openpi-style observation dict sent by `openpi_client`'s `infer(obs)`:
//! `{"observation/image": uint8 HxWx3, "observation/wrist_image": .., "observation/state": [D],
//! "prompt": str}`. Replies are maps; arrays use msgpack-numpy ([`crate::numpy`]).
//!
//! [`decode_request`] is the single entry point from bytes to a typed request (also the fuzz
//! target): it first scans the document without allocating ([`scan`]) so that a hostile frame
//! cannot make the decoder build millions of values or recurse deeply.

use rmpv::Value;
use starvla_core::example::{Example, Matrix, RgbImage};

use crate::error::{Error, Result};
use crate::numpy::{DType, NdArray, key_str, map_get, scalar_f64};

/// Deepest nesting a request may have (a request is about 5 levels deep).
pub const MAX_DEPTH: usize = 32;
/// Most msgpack values one request may hold (images travel as single `bin` values).
pub const MAX_VALUES: usize = 1 << 18;

/// What a client asked for.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// `{"type": "ping"}`.
    Ping { request_id: Value },
    /// An inference request.
    Infer(InferRequest),
}

/// Which reply shape the client expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// StarVLA: `{"status", "ok", "type": "inference_result", "request_id", "data": {"actions": [B, T, D]}}`.
    StarVla,
    /// openpi: `{"actions": [T, D], "server_timing": {..}}` for one observation.
    Openpi,
}

/// Examples to run, with the embodiment whose statistics un-normalise the actions.
#[derive(Debug, Clone, PartialEq)]
pub struct InferRequest {
    pub request_id: Value,
    pub style: Style,
    pub examples: Vec<Example>,
    /// `None`: the checkpoint's default.
    pub unnorm_key: Option<String>,
}

/// Payload keys StarVLA's clients pass through to `framework.predict_action` as sampling
/// options; none of our frameworks samples stochastically, so they are accepted and have no effect.
const STARVLA_NO_EFFECT_KEYS: [&str; 5] = ["do_sample", "use_ddim", "num_ddim_steps", "cfg_scale", "temperature"];

/// Checks that `bytes` is exactly one msgpack document within [`MAX_DEPTH`] and [`MAX_VALUES`],
/// without allocating. Truncated documents, trailing bytes and reserved markers are errors.
pub fn scan(bytes: &[u8]) -> Result<()> {
    let mut pos = 0usize;
    // Values still to read at each open level (a map entry counts as two).
    let mut stack: Vec<u64> = vec![1];
    let mut values = 0usize;
    let need = |pos: usize, n: usize| -> Result<()> {
        if bytes.len() - pos < n {
            Err(Error::Decode(format!("truncated msgpack: needs {n} more bytes at offset {pos}, the frame has {}", bytes.len())))
        } else {
            Ok(())
        }
    };
    let be = |pos: usize, n: usize| -> u64 { bytes[pos..pos + n].iter().fold(0u64, |a, &b| (a << 8) | b as u64) };
    while let Some(top) = stack.last_mut() {
        if *top == 0 {
            stack.pop();
            continue;
        }
        *top -= 1;
        values += 1;
        if values > MAX_VALUES {
            return Err(Error::Decode(format!("more than {MAX_VALUES} msgpack values in one message")));
        }
        need(pos, 1)?;
        let m = bytes[pos];
        pos += 1;
        // (payload bytes to skip, child values to open)
        let (skip, children): (u64, u64) = match m {
            0x00..=0x7f | 0xe0..=0xff | 0xc0 | 0xc2 | 0xc3 => (0, 0),
            0x80..=0x8f => (0, 2 * (m & 0x0f) as u64),
            0x90..=0x9f => (0, (m & 0x0f) as u64),
            0xa0..=0xbf => ((m & 0x1f) as u64, 0),
            0xc1 => return Err(Error::Decode(format!("reserved msgpack marker 0xc1 at offset {}", pos - 1))),
            0xc4 | 0xd9 => {
                need(pos, 1)?;
                pos += 1;
                (be(pos - 1, 1), 0)
            }
            0xc5 | 0xda => {
                need(pos, 2)?;
                pos += 2;
                (be(pos - 2, 2), 0)
            }
            0xc6 | 0xdb => {
                need(pos, 4)?;
                pos += 4;
                (be(pos - 4, 4), 0)
            }
            0xc7 => {
                need(pos, 2)?;
                pos += 2;
                (be(pos - 2, 1), 0)
            }
            0xc8 => {
                need(pos, 3)?;
                pos += 3;
                (be(pos - 3, 2), 0)
            }
            0xc9 => {
                need(pos, 5)?;
                pos += 5;
                (be(pos - 5, 4), 0)
            }
            0xca | 0xce | 0xd2 => (4, 0),
            0xcb | 0xcf | 0xd3 => (8, 0),
            0xcc | 0xd0 => (1, 0),
            0xcd | 0xd1 => (2, 0),
            0xd4 => (2, 0),
            0xd5 => (3, 0),
            0xd6 => (5, 0),
            0xd7 => (9, 0),
            0xd8 => (17, 0),
            0xdc => {
                need(pos, 2)?;
                pos += 2;
                (0, be(pos - 2, 2))
            }
            0xdd => {
                need(pos, 4)?;
                pos += 4;
                (0, be(pos - 4, 4))
            }
            0xde => {
                need(pos, 2)?;
                pos += 2;
                (0, 2 * be(pos - 2, 2))
            }
            0xdf => {
                need(pos, 4)?;
                pos += 4;
                (0, 2 * be(pos - 4, 4))
            }
        };
        if skip > 0 {
            let skip = usize::try_from(skip).map_err(|_| Error::Decode("length overflows".into()))?;
            need(pos, skip)?;
            pos += skip;
        }
        if children > 0 {
            if children > (MAX_VALUES - values) as u64 + 1 {
                return Err(Error::Decode(format!("a msgpack container declares {children} values; at most {MAX_VALUES} per message")));
            }
            if stack.len() >= MAX_DEPTH {
                return Err(Error::Decode(format!("msgpack nested deeper than {MAX_DEPTH} levels")));
            }
            stack.push(children);
        }
    }
    if pos != bytes.len() {
        return Err(Error::Decode(format!("{} trailing bytes after the msgpack document (offset {pos})", bytes.len() - pos)));
    }
    Ok(())
}

/// Bytes -> one msgpack value, after [`scan`]. Equal to rmpv's `read_value` (see
/// [`decode_value_rmpv`]), but each `bin`/`str` is copied once into a buffer of its exact size
/// (rmpv grows it from 64 KiB, copying the 150 KB images several times).
pub fn decode_value(bytes: &[u8]) -> Result<Value> {
    scan(bytes)?;
    let mut pos = 0;
    let v = build(bytes, &mut pos);
    debug_assert_eq!(pos, bytes.len());
    Ok(v)
}

/// [`decode_value`] through rmpv's reader (the reference the fast path is checked against).
/// [`scan`] bounds the nesting; rmpv's own depth count also counts the `str`/`bin` leaves, so
/// it gets twice the room, lest it refuse documents `scan` accepted (found by the fuzzer).
pub fn decode_value_rmpv(bytes: &[u8]) -> Result<Value> {
    scan(bytes)?;
    let mut rd = bytes;
    rmpv::decode::read_value_with_max_depth(&mut rd, 2 * MAX_DEPTH + 4).map_err(|e| Error::Decode(e.to_string()))
}

/// One value at `*pos` of a document [`scan`] accepted: every length is in bounds and nesting is
/// at most [`MAX_DEPTH`] deep, so indexing cannot fail and recursion is bounded.
fn build(b: &[u8], pos: &mut usize) -> Value {
    let take = |pos: &mut usize, n: usize| -> &[u8] {
        let s = &b[*pos..*pos + n];
        *pos += n;
        s
    };
    let be = |pos: &mut usize, n: usize| -> usize { take(pos, n).iter().fold(0usize, |a, &x| (a << 8) | x as usize) };
    let start = *pos;
    let m = take(pos, 1)[0];
    let str_at = |pos: &mut usize, len: usize| -> Value {
        let raw = take(pos, len);
        match std::str::from_utf8(raw) {
            Ok(t) => Value::from(t),
            // Invalid UTF-8 keeps its bytes, as rmpv keeps them; let rmpv build that value.
            Err(_) => rmpv::decode::read_value(&mut &b[start..*pos]).expect("scanned"),
        }
    };
    let array = |pos: &mut usize, n: usize| Value::Array((0..n).map(|_| build(b, pos)).collect());
    let map = |pos: &mut usize, n: usize| {
        Value::Map(
            (0..n)
                .map(|_| {
                    let k = build(b, pos);
                    (k, build(b, pos))
                })
                .collect(),
        )
    };
    let ext = |pos: &mut usize, len: usize| {
        let ty = take(pos, 1)[0] as i8;
        Value::Ext(ty, take(pos, len).to_vec())
    };
    match m {
        0x00..=0x7f => Value::from(m as u64),
        0xe0..=0xff => Value::from(m as i8 as i64),
        0x80..=0x8f => map(pos, (m & 0x0f) as usize),
        0x90..=0x9f => array(pos, (m & 0x0f) as usize),
        0xa0..=0xbf => str_at(pos, (m & 0x1f) as usize),
        0xc0 => Value::Nil,
        0xc2 => Value::Boolean(false),
        0xc3 => Value::Boolean(true),
        0xc4..=0xc6 => {
            let n = be(pos, 1 << (m - 0xc4));
            Value::Binary(take(pos, n).to_vec())
        }
        0xc7..=0xc9 => {
            let n = be(pos, 1 << (m - 0xc7));
            ext(pos, n)
        }
        0xca => Value::F32(f32::from_bits(be(pos, 4) as u32)),
        0xcb => Value::F64(f64::from_bits(u64::from_be_bytes(take(pos, 8).try_into().unwrap()))),
        0xcc => Value::from(be(pos, 1) as u64),
        0xcd => Value::from(be(pos, 2) as u64),
        0xce => Value::from(be(pos, 4) as u64),
        0xcf => Value::from(u64::from_be_bytes(take(pos, 8).try_into().unwrap())),
        0xd0 => Value::from(take(pos, 1)[0] as i8 as i64),
        0xd1 => Value::from(i16::from_be_bytes(take(pos, 2).try_into().unwrap()) as i64),
        0xd2 => Value::from(i32::from_be_bytes(take(pos, 4).try_into().unwrap()) as i64),
        0xd3 => Value::from(i64::from_be_bytes(take(pos, 8).try_into().unwrap())),
        0xd4 => ext(pos, 1),
        0xd5 => ext(pos, 2),
        0xd6 => ext(pos, 4),
        0xd7 => ext(pos, 8),
        0xd8 => ext(pos, 16),
        0xd9..=0xdb => {
            let n = be(pos, 1 << (m - 0xd9));
            str_at(pos, n)
        }
        0xdc | 0xdd => {
            let n = be(pos, 2 << (m - 0xdc));
            array(pos, n)
        }
        0xde | 0xdf => {
            let n = be(pos, 2 << (m - 0xde));
            map(pos, n)
        }
        0xc1 => unreachable!("scan rejects 0xc1"),
    }
}

/// Value -> msgpack bytes.
pub fn encode_value(v: &Value) -> Vec<u8> {
    let mut out = Vec::with_capacity(256);
    encode_value_into(&mut out, v);
    out
}

/// [`encode_value`], appended to `out` (the server writes replies behind room for the frame header).
pub fn encode_value_into(out: &mut Vec<u8>, v: &Value) {
    rmpv::encode::write_value(out, v).expect("writing msgpack to a Vec cannot fail");
}

/// Bytes -> a typed request: the decoder entry point the server and the fuzz target use.
pub fn decode_request(bytes: &[u8]) -> Result<Request> {
    let mut v = decode_value(bytes)?;
    parse_request(&mut v)
}

fn text(v: &Value) -> Option<&str> {
    match v {
        Value::String(s) => s.as_str(),
        _ => None,
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Nil => "nil",
        Value::Boolean(_) => "bool",
        Value::Integer(_) => "integer",
        Value::F32(_) | Value::F64(_) => "float",
        Value::String(_) => "string",
        Value::Binary(_) => "bytes",
        Value::Array(_) => "list",
        Value::Map(_) => "map",
        Value::Ext(..) => "ext",
    }
}

/// A decoded msgpack value -> a typed request (the envelope, flat and openpi forms).
pub fn parse_request(v: &mut Value) -> Result<Request> {
    let what = type_name(v);
    let Value::Map(map) = v else {
        return Err(Error::Request(format!("a request must be a map, got a {what}")));
    };
    for (k, _) in map.iter() {
        if key_str(k).is_none() {
            return Err(Error::Request(format!("map keys must be strings, got a {} key", type_name(k))));
        }
    }
    let request_id = map_get(map, "request_id").cloned().unwrap_or_else(|| Value::from("default"));
    let mtype = match map_get(map, "type") {
        None => "infer".to_string(),
        Some(t) => text(t).ok_or_else(|| Error::Request(format!("`type` must be a string, got a {}", type_name(t))))?.to_string(),
    };
    match mtype.as_str() {
        "ping" => return Ok(Request::Ping { request_id }),
        "infer" | "predict_action" => {}
        other => return Err(Error::Request(format!("unsupported message type `{other}`; supported: infer, predict_action, ping"))),
    }
    // The payload: `payload` when present, else the top-level map minus the envelope keys.
    if let Some(other) = map_get(map, "payload").filter(|p| !matches!(p, Value::Map(_))) {
        return Err(Error::Request(format!("`payload` must be a map, got a {}", type_name(other))));
    }
    let envelope_flat = map_get(map, "payload").is_none();
    let payload: &mut Vec<(Value, Value)> = if envelope_flat {
        map
    } else {
        match map.iter_mut().find(|(k, _)| key_str(k) == Some("payload")) {
            Some((_, Value::Map(p))) => p,
            _ => unreachable!("checked above"),
        }
    };
    let skip = |k: &str| envelope_flat && matches!(k, "type" | "request_id");
    let unnorm_key = match map_get(payload, "unnorm_key") {
        None | Some(Value::Nil) => None,
        Some(Value::String(s)) if s.as_str().is_some() => Some(s.as_str().unwrap().to_string()),
        Some(other) => return Err(Error::Request(format!("`unnorm_key` must be a string or nil, got a {}", type_name(other)))),
    };
    if map_get(payload, "examples").is_some() {
        for (k, _) in payload.iter() {
            let k = key_str(k).unwrap_or("");
            if !(skip(k) || matches!(k, "examples" | "unnorm_key") || STARVLA_NO_EFFECT_KEYS.contains(&k)) {
                return Err(Error::Request(format!(
                    "unknown payload key `{k}`; accepted: examples, unnorm_key ({} are accepted with no effect)",
                    STARVLA_NO_EFFECT_KEYS.join(", ")
                )));
            }
        }
        let exs = payload.iter_mut().find(|(k, _)| key_str(k) == Some("examples")).map(|(_, v)| v).expect("present");
        let Value::Array(list) = exs else {
            return Err(Error::Request(format!("`examples` must be a list of maps, got a {}", type_name(exs))));
        };
        if list.is_empty() {
            return Err(Error::Request("`examples` is empty".into()));
        }
        let examples = list.iter_mut().enumerate().map(|(i, e)| parse_example(e, i)).collect::<Result<Vec<_>>>()?;
        return Ok(Request::Infer(InferRequest { request_id, style: Style::StarVla, examples, unnorm_key }));
    }
    let example = parse_observation(payload, &skip)?;
    Ok(Request::Infer(InferRequest { request_id, style: Style::Openpi, examples: vec![example], unnorm_key }))
}

/// One StarVLA example map: `image` (list of uint8 HxWx3), `lang`, optional `state`, `robot_tag`.
fn parse_example(v: &mut Value, i: usize) -> Result<Example> {
    let what = type_name(v);
    let Value::Map(map) = v else {
        return Err(Error::Request(format!("examples[{i}] must be a map, got a {what}")));
    };
    let at = |k: &str| format!("examples[{i}].{k}");
    let mut images = None;
    let mut lang = None;
    let mut state = None;
    for (k, val) in map {
        let k = key_str(k).unwrap_or("");
        match k {
            "image" => images = Some(parse_images(val, &at("image"))?),
            "lang" => lang = Some(text(val).ok_or_else(|| Error::Request(format!("{}: must be a string, got a {}", at("lang"), type_name(val))))?.to_string()),
            "state" => state = parse_state(val, &at("state"))?,
            // StarVLA's example dicts may carry these; the server decides the embodiment from unnorm_key.
            "robot_tag" | "dataset_name" => {}
            other => return Err(Error::Request(format!("examples[{i}]: unknown key `{other}`; accepted: image, lang, state, robot_tag"))),
        }
    }
    let images = images.ok_or_else(|| Error::Request(format!("{}: missing (a list of uint8 HxWx3 arrays)", at("image"))))?;
    let lang = lang.ok_or_else(|| Error::Request(format!("{}: missing (the instruction string)", at("lang"))))?;
    let mut ex = Example::new(images, lang);
    ex.state = state;
    Ok(ex)
}

/// An openpi observation: image keys (primary first, keys containing `wrist` last), an
/// instruction under `prompt` | `lang` | `instruction`, an optional `state` | `observation/state`.
fn parse_observation(map: &mut [(Value, Value)], skip: &dyn Fn(&str) -> bool) -> Result<Example> {
    let mut primary = Vec::new();
    let mut wrist = Vec::new();
    let mut lang = None;
    let mut state = None;
    for (k, val) in map {
        let k = key_str(k).unwrap_or("");
        if skip(k) || k == "unnorm_key" {
            continue;
        }
        match k {
            "prompt" | "lang" | "instruction" => {
                lang = Some(text(val).ok_or_else(|| Error::Request(format!("`{k}`: must be a string, got a {}", type_name(val))))?.to_string())
            }
            "state" | "observation/state" => state = parse_state(val, &format!("`{k}`"))?,
            k if k.contains("image") => {
                let imgs = parse_images(val, &format!("`{k}`"))?;
                if k.contains("wrist") { wrist.extend(imgs) } else { primary.extend(imgs) }
            }
            other => {
                return Err(Error::Request(format!(
                    "unknown observation key `{other}`; an observation has image keys (containing `image`), `prompt` (or `lang`), `state` (or `observation/state`), `unnorm_key`; StarVLA clients send `examples`"
                )));
            }
        }
    }
    primary.extend(wrist);
    if primary.is_empty() {
        return Err(Error::Request("the observation has no image (keys containing `image`, uint8 HxWx3) and no `examples` list".into()));
    }
    let lang = lang.ok_or_else(|| Error::Request("the observation has no instruction (`prompt` or `lang`)".into()))?;
    let mut ex = Example::new(primary, lang);
    ex.state = state;
    Ok(ex)
}

/// A list of images, one image, or a stacked `[N, H, W, 3]` array, all uint8.
fn parse_images(v: &mut Value, what: &str) -> Result<Vec<RgbImage>> {
    if let Value::Array(list) = v {
        if list.is_empty() {
            return Err(Error::Request(format!("{what}: the image list is empty")));
        }
        return list
            .iter_mut()
            .enumerate()
            .map(|(j, x)| parse_image(x, &format!("{what}[{j}]")))
            .flat_map(|r| match r {
                Ok(v) => v.into_iter().map(Ok).collect::<Vec<_>>(),
                Err(e) => vec![Err(e)],
            })
            .collect();
    }
    parse_image(v, what)
}

fn parse_image(v: &mut Value, what: &str) -> Result<Vec<RgbImage>> {
    let kind = type_name(v);
    let arr = NdArray::take_from_value(v, what)?
        .ok_or_else(|| Error::Request(format!("{what}: expected a uint8 HxWx3 numpy array (msgpack-numpy), got a {kind}")))?;
    if arr.dtype != DType::U8 {
        return Err(Error::Request(format!("{what}: images must be uint8 (`|u1`), got dtype `{}`", arr.dtype.as_str())));
    }
    let bad_shape = || Error::Request(format!("{what}: image shape {:?}; expected [H, W, 3] (RGB, channels last)", arr.shape));
    match *arr.shape.as_slice() {
        [h, w, 3] => Ok(vec![RgbImage::new(w, h, arr.data).map_err(|e| Error::Request(format!("{what}: {e}")))?]),
        [n, h, w, 3] => {
            let per = h * w * 3;
            (0..n).map(|j| RgbImage::new(w, h, arr.data[j * per..(j + 1) * per].to_vec()).map_err(|e| Error::Request(format!("{what}[{j}]: {e}")))).collect()
        }
        _ => Err(bad_shape()),
    }
}

/// A state as `[1, D]`: an array of shape `[D]` or `[1, D]` (any numeric dtype), or a list of
/// numbers. `nil` means no state.
fn parse_state(v: &Value, what: &str) -> Result<Option<Matrix>> {
    if matches!(v, Value::Nil) {
        return Ok(None);
    }
    let values: Vec<f32> = if let Some(arr) = NdArray::from_value(v, what)? {
        if arr.dtype == DType::Bool {
            return Err(Error::Request(format!("{what}: state must be numeric, got dtype `|b1`")));
        }
        match arr.shape.as_slice() {
            [_] | [1, _] => arr.to_f32(),
            s => return Err(Error::Request(format!("{what}: state shape {s:?}; expected [D] or [1, D]"))),
        }
    } else if let Value::Array(list) = v {
        let flat: &[Value] = match list.as_slice() {
            [Value::Array(inner)] => inner,
            l => l,
        };
        flat.iter()
            .map(|x| {
                if let Some(v) = scalar_f64(x) {
                    return Ok(v as f32);
                }
                // numpy scalars (`__npgeneric__`) inside a list.
                match NdArray::from_value(x, what)? {
                    Some(a) if a.shape.is_empty() && a.dtype != DType::Bool => Ok(a.to_f32()[0]),
                    _ => Err(Error::Request(format!("{what}: state list holds a {}, not a number", type_name(x)))),
                }
            })
            .collect::<Result<_>>()?
    } else {
        return Err(Error::Request(format!("{what}: expected a numeric array [1, D], got a {}", type_name(v))));
    };
    if values.is_empty() {
        return Err(Error::Request(format!("{what}: state is empty")));
    }
    if let Some(j) = values.iter().position(|x| !x.is_finite()) {
        return Err(Error::Request(format!("{what}: state value {j} is not finite")));
    }
    let d = values.len();
    Ok(Some(Matrix::new(1, d, values).expect("length matches")))
}

fn s(k: &str) -> Value {
    Value::from(k)
}

/// `server_timing` as openpi sends it (milliseconds), plus our queue time and batch size.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timing {
    pub infer_ms: f64,
    pub queue_ms: f64,
    pub batch_size: usize,
}

impl Timing {
    fn to_value(self) -> Value {
        Value::Map(vec![
            (s("infer_ms"), Value::F64(self.infer_ms)),
            (s("queue_ms"), Value::F64(self.queue_ms)),
            (s("batch_size"), Value::from(self.batch_size as u64)),
        ])
    }
}

/// Actions `[T, D]` per example -> one f32 array `[B, T, D]` (or `[T, D]` for one openpi observation).
fn actions_value(actions: &[Matrix], squeeze: bool) -> Value {
    let (t, d) = actions.first().map_or((0, 0), |m| (m.rows(), m.cols()));
    let flat: Vec<f32> = actions.iter().flat_map(|m| m.as_slice().iter().copied()).collect();
    let shape = if squeeze { vec![t, d] } else { vec![actions.len(), t, d] };
    NdArray::from_f32(shape, &flat).to_value()
}

/// The reply to a served inference request.
pub fn ok_reply(req: &InferRequest, actions: &[Matrix], timing: Timing) -> Value {
    let mut m = vec![(s("status"), s("ok")), (s("ok"), Value::Boolean(true)), (s("type"), s("inference_result")), (s("request_id"), req.request_id.clone())];
    match req.style {
        Style::StarVla => m.push((s("data"), Value::Map(vec![(s("actions"), actions_value(actions, false))]))),
        Style::Openpi => m.push((s("actions"), actions_value(actions, true))),
    }
    m.push((s("server_timing"), timing.to_value()));
    Value::Map(m)
}

/// The reply to a ping.
pub fn ping_reply(request_id: &Value) -> Value {
    Value::Map(vec![
        (s("status"), s("ok")),
        (s("ok"), Value::Boolean(true)),
        (s("type"), s("ping")),
        (s("request_id"), request_id.clone()),
        (s("server_timing"), Timing::default().to_value()),
    ])
}

/// An error reply; `request_id` is nil when the request could not be read far enough to find it.
pub fn error_reply(request_id: Option<&Value>, err: &Error) -> Value {
    Value::Map(vec![
        (s("status"), s("error")),
        (s("ok"), Value::Boolean(false)),
        (s("type"), s("error")),
        (s("request_id"), request_id.cloned().unwrap_or(Value::Nil)),
        (s("error"), Value::Map(vec![(s("message"), Value::from(err.to_string())), (s("kind"), s(err.kind()))])),
        (s("server_timing"), Timing::default().to_value()),
    ])
}

/// The `request_id` of a document that failed later checks, when it has one.
pub fn peek_request_id(bytes: &[u8]) -> Option<Value> {
    let v = decode_value(bytes).ok()?;
    match v {
        Value::Map(m) => map_get(&m, "request_id").cloned(),
        _ => None,
    }
}

/// JSON -> msgpack (for the metadata dict).
pub fn json_to_value(j: &serde_json::Value) -> Value {
    match j {
        serde_json::Value::Null => Value::Nil,
        serde_json::Value::Bool(b) => Value::Boolean(*b),
        serde_json::Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                Value::from(u)
            } else if let Some(i) = n.as_i64() {
                Value::from(i)
            } else {
                Value::F64(n.as_f64().unwrap_or(f64::NAN))
            }
        }
        serde_json::Value::String(x) => Value::from(x.as_str()),
        serde_json::Value::Array(a) => Value::Array(a.iter().map(json_to_value).collect()),
        serde_json::Value::Object(o) => Value::Map(o.iter().map(|(k, v)| (Value::from(k.as_str()), json_to_value(v))).collect()),
    }
}

/// An inference request as the Rust client sends it (StarVLA envelope), written straight into
/// one buffer of the right size (the image bytes are copied once).
pub fn encode_infer(request_id: &Value, examples: &[Example], unnorm_key: Option<&str>) -> Vec<u8> {
    let mut out = Vec::new();
    encode_infer_into(&mut out, request_id, examples, unnorm_key);
    out
}

/// [`encode_infer`], appended to `out` (the client reuses one buffer, with room in front for
/// the websocket header).
pub fn encode_infer_into(out: &mut Vec<u8>, request_id: &Value, examples: &[Example], unnorm_key: Option<&str>) {
    use rmp::encode as w;
    let bytes: usize = examples.iter().flat_map(|e| e.images.iter().map(|i| i.as_bytes().len() + 96)).sum();
    out.reserve(bytes + 256 + examples.iter().map(|e| e.instruction.len() + e.state.as_ref().map_or(0, |s| s.cols() * 4 + 64)).sum::<usize>());
    let o = out;
    // Writing into a Vec cannot fail.
    let nd_header = |o: &mut Vec<u8>, dtype: &str, shape: &[usize], len: usize| {
        w::write_map_len(o, 4).unwrap();
        w::write_bin(o, b"__ndarray__").unwrap();
        w::write_bool(o, true).unwrap();
        w::write_bin(o, b"dtype").unwrap();
        w::write_str(o, dtype).unwrap();
        w::write_bin(o, b"shape").unwrap();
        w::write_array_len(o, shape.len() as u32).unwrap();
        for &d in shape {
            w::write_uint(o, d as u64).unwrap();
        }
        w::write_bin(o, b"data").unwrap();
        w::write_bin_len(o, len as u32).unwrap();
    };
    w::write_map_len(o, 3).unwrap();
    w::write_str(o, "type").unwrap();
    w::write_str(o, "infer").unwrap();
    w::write_str(o, "request_id").unwrap();
    rmpv::encode::write_value(o, request_id).unwrap();
    w::write_str(o, "payload").unwrap();
    w::write_map_len(o, 2).unwrap();
    w::write_str(o, "examples").unwrap();
    w::write_array_len(o, examples.len() as u32).unwrap();
    for ex in examples {
        w::write_map_len(o, 2 + ex.state.is_some() as u32).unwrap();
        w::write_str(o, "image").unwrap();
        w::write_array_len(o, ex.images.len() as u32).unwrap();
        for im in &ex.images {
            nd_header(o, "|u1", &[im.height(), im.width(), 3], im.as_bytes().len());
            o.extend_from_slice(im.as_bytes());
        }
        w::write_str(o, "lang").unwrap();
        w::write_str(o, &ex.instruction).unwrap();
        if let Some(st) = &ex.state {
            w::write_str(o, "state").unwrap();
            nd_header(o, "<f4", &[1, st.cols()], st.cols() * 4);
            for x in st.as_slice() {
                o.extend_from_slice(&x.to_le_bytes());
            }
        }
    }
    w::write_str(o, "unnorm_key").unwrap();
    match unnorm_key {
        Some(k) => w::write_str(o, k).unwrap(),
        None => w::write_nil(o).unwrap(),
    }
}
