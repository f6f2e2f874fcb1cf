//! A blocking Rust client for the policy server (the simulator's side of the protocol): connect,
//! read the metadata, send examples in StarVLA's envelope, get un-normalised action chunks back
//! with each reply checked against its `request_id`.

use std::net::TcpStream;

use rmpv::Value;
use starvla_core::example::{Example, Matrix};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::stream::MaybeTlsStream;
use tokio_tungstenite::tungstenite::{Message, WebSocket};

use crate::error::{Error, Result};
use crate::numpy::{DType, NdArray, map_get, scalar_f64};
use crate::protocol::{Timing, decode_value, encode_infer_into, encode_value};

/// One answered request.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// One `[T, D]` chunk per example, un-normalised.
    pub actions: Vec<Matrix>,
    pub timing: Timing,
}

/// A connection to a policy server.
pub struct PolicyClient {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    metadata: Value,
    next_id: u64,
    /// The request frame, reused: websocket header room, then the msgpack document.
    frame: Vec<u8>,
}

/// Bytes kept in front of the document for the largest client frame header (2 + 8 length + 4 mask).
const HEAD_ROOM: usize = 14;

impl PolicyClient {
    /// Connects to `url` (`ws://host:port`), sending `Authorization: Api-Key <key>` when given,
    /// and reads the metadata message.
    pub fn connect(url: &str, api_key: Option<&str>) -> Result<Self> {
        let mut req = url.into_client_request().map_err(|e| Error::Transport(format!("{url}: {e}")))?;
        if let Some(k) = api_key {
            let v = format!("Api-Key {k}").parse().map_err(|_| Error::Transport("the api key is not a valid header value".into()))?;
            req.headers_mut().insert("authorization", v);
        }
        let mut cfg = WebSocketConfig::default();
        cfg.max_message_size = None;
        cfg.max_frame_size = None;
        let (mut ws, _) = tokio_tungstenite::tungstenite::client::connect_with_config(req, Some(cfg), 3)
            .map_err(|e| Error::Transport(format!("connecting to {url}: {e}")))?;
        if let MaybeTlsStream::Plain(s) = ws.get_mut() {
            let _ = s.set_nodelay(true);
        }
        let metadata = read_binary(&mut ws)?;
        Ok(Self { ws, metadata, next_id: 0, frame: Vec::new() })
    }

    /// The metadata the server sent on connect.
    pub fn metadata(&self) -> &Value {
        &self.metadata
    }

    /// `action_chunk_size` from the metadata.
    pub fn action_chunk_size(&self) -> Option<usize> {
        match &self.metadata {
            Value::Map(m) => map_get(m, "action_chunk_size").and_then(|v| v.as_u64()).map(|v| v as usize),
            _ => None,
        }
    }

    /// Sends raw bytes as one binary frame and returns the decoded reply (tests, benchmarks).
    pub fn send_raw(&mut self, bytes: Vec<u8>) -> Result<Value> {
        self.ws.send(Message::Binary(bytes.into()))?;
        read_binary(&mut self.ws)
    }

    /// Sends a ping request; fails unless the server answers ok.
    pub fn ping(&mut self) -> Result<()> {
        let id = self.fresh_id();
        let msg = Value::Map(vec![(Value::from("type"), Value::from("ping")), (Value::from("request_id"), id.clone())]);
        let reply = self.send_raw(encode_value(&msg))?;
        check_ok(&reply, &id).map(|_| ())
    }

    fn fresh_id(&mut self) -> Value {
        self.next_id += 1;
        Value::from(self.next_id)
    }

    /// Runs `examples` on the server; `unnorm_key` picks the embodiment (the server's default when `None`).
    pub fn predict(&mut self, examples: &[Example], unnorm_key: Option<&str>) -> Result<Prediction> {
        let id = self.fresh_id();
        self.frame.clear();
        self.frame.resize(HEAD_ROOM, 0);
        encode_infer_into(&mut self.frame, &id, examples, unnorm_key);
        self.send_frame()?;
        let reply = read_binary(&mut self.ws)?;
        let map = check_ok(&reply, &id)?;
        let data = match map_get(map, "data") {
            Some(Value::Map(d)) => d,
            _ => return Err(Error::Server("reply has no `data` map".into())),
        };
        let arr = map_get(data, "actions")
            .map(|v| NdArray::from_value(v, "data.actions"))
            .transpose()?
            .flatten()
            .ok_or_else(|| Error::Server("reply has no `data.actions` array".into()))?;
        let [b, t, d] = arr.shape[..] else {
            return Err(Error::Server(format!("`data.actions` has shape {:?}, expected [B, T, D]", arr.shape)));
        };
        if b != examples.len() || arr.dtype != DType::F32 {
            return Err(Error::Server(format!("`data.actions` is {:?} {}, expected [{}, T, D] float32", arr.shape, arr.dtype.as_str(), examples.len())));
        }
        let flat = arr.to_f32();
        let actions = flat.chunks_exact(t * d).map(|c| Matrix::new(t, d, c.to_vec()).expect("sizes match")).collect();
        let timing = match map_get(map, "server_timing") {
            Some(Value::Map(tm)) => Timing {
                infer_ms: map_get(tm, "infer_ms").and_then(scalar_f64).unwrap_or(f64::NAN),
                queue_ms: map_get(tm, "queue_ms").and_then(scalar_f64).unwrap_or(f64::NAN),
                batch_size: map_get(tm, "batch_size").and_then(|v| v.as_u64()).unwrap_or(0) as usize,
            },
            _ => return Err(Error::Server("reply has no `server_timing`".into())),
        };
        Ok(Prediction { actions, timing })
    }

    /// Sends `self.frame[HEAD_ROOM..]` as one masked binary frame, written in place: the header
    /// goes into the room in front, the mask is applied to the buffer itself, and the bytes go
    /// to the socket in one write (tungstenite would copy the 300 KB request into its own
    /// buffer first). Frames are whole units on the wire and tungstenite's output buffer is empty
    /// between calls (every send flushes), so this interleaves correctly with its own frames.
    fn send_frame(&mut self) -> Result<()> {
        use std::io::Write;
        self.ws.flush()?;
        let len = self.frame.len() - HEAD_ROOM;
        let mask: [u8; 4] = rand::random();
        let mut head = [0u8; HEAD_ROOM];
        head[0] = 0x82; // FIN, binary
        let n = match len {
            0..=125 => {
                head[1] = 0x80 | len as u8;
                2
            }
            126..=0xffff => {
                head[1] = 0x80 | 126;
                head[2..4].copy_from_slice(&(len as u16).to_be_bytes());
                4
            }
            _ => {
                head[1] = 0x80 | 127;
                head[2..10].copy_from_slice(&(len as u64).to_be_bytes());
                10
            }
        };
        head[n..n + 4].copy_from_slice(&mask);
        let start = HEAD_ROOM - n - 4;
        self.frame[start..HEAD_ROOM].copy_from_slice(&head[..n + 4]);
        apply_mask(&mut self.frame[HEAD_ROOM..], mask);
        let frame = &self.frame[start..];
        match self.ws.get_mut() {
            MaybeTlsStream::Plain(s) => s.write_all(frame).map_err(|e| Error::Transport(format!("sending a request: {e}"))),
            // TLS streams (not built by default) take the ordinary path.
            #[allow(unreachable_patterns)]
            _ => {
                apply_mask(&mut self.frame[HEAD_ROOM..], mask);
                let doc = self.frame[HEAD_ROOM..].to_vec();
                self.ws.send(Message::Binary(doc.into())).map_err(Error::from)
            }
        }
    }

    /// Closes the connection politely.
    pub fn close(mut self) {
        let _ = self.ws.close(None);
        let _ = self.ws.flush();
    }
}

/// XORs `buf` with the repeating 4-byte `mask` (RFC 6455 5.3), eight bytes at a time.
fn apply_mask(buf: &mut [u8], mask: [u8; 4]) {
    let m8 = u64::from_ne_bytes([mask[0], mask[1], mask[2], mask[3], mask[0], mask[1], mask[2], mask[3]]);
    let mut chunks = buf.chunks_exact_mut(8);
    for c in &mut chunks {
        let w = u64::from_ne_bytes((&*c).try_into().unwrap()) ^ m8;
        c.copy_from_slice(&w.to_ne_bytes());
    }
    // The tail starts at a multiple of 8, so the mask phase is 0 again.
    for (i, b) in chunks.into_remainder().iter_mut().enumerate() {
        *b ^= mask[i & 3];
    }
}

fn read_binary(ws: &mut WebSocket<MaybeTlsStream<TcpStream>>) -> Result<Value> {
    loop {
        match ws.read()? {
            Message::Binary(b) => return decode_value(&b),
            Message::Text(t) => return Err(Error::Server(t.to_string())),
            Message::Close(f) => return Err(Error::Transport(format!("the server closed the connection: {f:?}"))),
            _ => continue,
        }
    }
}

/// The reply map when it is ok and answers `id`; the server's message otherwise.
fn check_ok<'a>(reply: &'a Value, id: &Value) -> Result<&'a [(Value, Value)]> {
    let Value::Map(map) = reply else { return Err(Error::Server("the reply is not a map".into())) };
    if map_get(map, "ok") != Some(&Value::Boolean(true)) {
        let msg = match map_get(map, "error") {
            Some(Value::Map(e)) => map_get(e, "message").and_then(|m| m.as_str()).unwrap_or("(no message)").to_string(),
            _ => format!("{reply}"),
        };
        return Err(Error::Server(msg));
    }
    if map_get(map, "request_id") != Some(id) {
        return Err(Error::Server(format!("reply answers request {:?}, not {id}", map_get(map, "request_id"))));
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    /// The 8-byte mask steps equal RFC 6455's definition, byte `i` XOR `mask[i % 4]`.
    #[test]
    fn mask_matches_the_definition() {
        let mask = [0x6d, 0xb6, 0xb2, 0x80];
        for len in 0..40 {
            let data: Vec<u8> = (0..len).map(|i| (i * 37 + 5) as u8).collect();
            let mut fast = data.clone();
            super::apply_mask(&mut fast, mask);
            let slow: Vec<u8> = data.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]).collect();
            assert_eq!(fast, slow, "length {len}");
        }
    }
}
