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
use crate::protocol::{Timing, decode_value, encode_infer, encode_value};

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
}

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
        Ok(Self { ws, metadata, next_id: 0 })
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
        let reply = self.send_raw(encode_infer(&id, examples, unnorm_key))?;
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

    /// Closes the connection politely.
    pub fn close(mut self) {
        let _ = self.ws.close(None);
        let _ = self.ws.flush();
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
