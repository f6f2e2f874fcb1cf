//! A blocking Rust client for the policy server (the simulator's side of the protocol): connect,
//! read the metadata, send examples in StarVLA's envelope, get un-normalised action chunks back
//! with each reply checked against its `request_id`.
//!
//! Plain `ws://` only. The handshake and the frames are its own (the server's [`crate::ws`]
//! reader, client role): requests are masked in place and written in one call, replies are read
//! into one reused buffer (tungstenite zero-filled 128 KiB before every read, for replies of a
//! few hundred bytes, a cost both servers' round trips carried alike).

use std::io::{Read, Write};
use std::net::TcpStream;

use rmpv::Value;
use starvla_core::example::{Example, Matrix};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::handshake::client::generate_key;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;

use crate::error::{Error, Result};
use crate::numpy::{DType, NdArray, map_get, scalar_f64};
use crate::protocol::{Timing, decode_value, encode_infer_into, encode_value};
use crate::ws::{self, FrameReader, Kind, Role, apply_mask};

/// Largest reply the client accepts (a reply is a few hundred bytes per example).
const MAX_REPLY: usize = 1 << 30;

/// One answered request.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// One `[T, D]` chunk per example, un-normalised.
    pub actions: Vec<Matrix>,
    pub timing: Timing,
}

/// A connection to a policy server.
pub struct PolicyClient {
    stream: TcpStream,
    reader: FrameReader,
    metadata: Value,
    next_id: u64,
    /// The request frame, reused: websocket header room, then the msgpack document.
    frame: Vec<u8>,
}

/// Bytes kept in front of the document for the largest client frame header (2 + 8 length + 4 mask).
const HEAD_ROOM: usize = 14;

impl PolicyClient {
    /// Connects to `url` (`ws://host:port[/path]`), sending `Authorization: Api-Key <key>` when
    /// given, and reads the metadata message.
    pub fn connect(url: &str, api_key: Option<&str>) -> Result<Self> {
        let bad = |why: String| Error::Transport(format!("connecting to {url}: {why}"));
        let req = url.into_client_request().map_err(|e| bad(e.to_string()))?;
        let uri = req.uri();
        if uri.scheme_str() != Some("ws") {
            return Err(bad("only plain ws:// URLs are supported".into()));
        }
        let host = uri.host().ok_or_else(|| bad("no host".into()))?;
        let port = uri.port_u16().unwrap_or(80);
        let authority = uri.authority().map(|a| a.as_str().to_string()).unwrap_or_else(|| host.to_string());
        let path = uri.path_and_query().map(|p| p.as_str()).filter(|p| !p.is_empty()).unwrap_or("/").to_string();
        let stream = TcpStream::connect((host.trim_start_matches('[').trim_end_matches(']'), port)).map_err(|e| bad(e.to_string()))?;
        let _ = stream.set_nodelay(true);
        let key = generate_key();
        let auth = match api_key {
            Some(k) if k.bytes().any(|b| b < 0x20 || b == 0x7f) => return Err(Error::Transport("the api key is not a valid header value".into())),
            Some(k) => format!("Authorization: Api-Key {k}\r\n"),
            None => String::new(),
        };
        let head = format!(
            "GET {path} HTTP/1.1\r\nHost: {authority}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n{auth}\r\n"
        );
        let mut c = Self { stream, reader: FrameReader::new(Role::Client, MAX_REPLY), metadata: Value::Nil, next_id: 0, frame: Vec::new() };
        c.stream.write_all(head.as_bytes()).map_err(|e| bad(e.to_string()))?;
        // The response head; bytes behind it (the metadata frame) go to the frame reader.
        let mut buf = Vec::with_capacity(4096);
        let mut chunk = [0u8; 4096];
        loop {
            let n = c.stream.read(&mut chunk).map_err(|e| bad(e.to_string()))?;
            if n == 0 {
                return Err(bad("the server closed the connection during the handshake".into()));
            }
            buf.extend_from_slice(&chunk[..n]);
            let mut headers = [httparse::EMPTY_HEADER; 64];
            let mut resp = httparse::Response::new(&mut headers);
            match resp.parse(&buf).map_err(|e| bad(format!("not an HTTP response: {e}")))? {
                httparse::Status::Partial if buf.len() > 64 << 10 => return Err(bad("HTTP response head over 64 KiB".into())),
                httparse::Status::Partial => continue,
                httparse::Status::Complete(len) => {
                    let code = resp.code.unwrap_or(0);
                    if code != 101 {
                        let body = String::from_utf8_lossy(&buf[len..]);
                        return Err(bad(format!("HTTP error: {code} {} {}", resp.reason.unwrap_or(""), body.trim())));
                    }
                    let accept = resp.headers.iter().find(|h| h.name.eq_ignore_ascii_case("sec-websocket-accept")).map(|h| h.value);
                    if accept != Some(derive_accept_key(key.as_bytes()).as_bytes()) {
                        return Err(bad("the server's Sec-WebSocket-Accept does not match the key".into()));
                    }
                    let rest = &buf[len..];
                    let room = c.reader.spare();
                    // A fresh reader's buffer holds at least 256 KiB; more would be a server
                    // sending ahead of the metadata, fed in pieces below.
                    let n = rest.len().min(room.len());
                    room[..n].copy_from_slice(&rest[..n]);
                    c.reader.filled(n);
                    let mut more = &rest[n..];
                    while !more.is_empty() {
                        let room = c.reader.spare();
                        let k = more.len().min(room.len());
                        room[..k].copy_from_slice(&more[..k]);
                        c.reader.filled(k);
                        more = &more[k..];
                    }
                    break;
                }
            }
        }
        c.metadata = c.read_binary()?;
        Ok(c)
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
        self.frame.clear();
        self.frame.resize(HEAD_ROOM, 0);
        self.frame.extend_from_slice(&bytes);
        self.send_frame(ws::opcode::BINARY)?;
        self.read_binary()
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
        self.send_frame(ws::opcode::BINARY)?;
        let reply = self.read_binary()?;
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

    /// Sends `self.frame[HEAD_ROOM..]` as one masked frame, written in place: the header goes
    /// into the room in front, the mask is applied to the buffer itself, and the bytes go to the
    /// socket in one write.
    fn send_frame(&mut self, opcode: u8) -> Result<()> {
        let len = self.frame.len() - HEAD_ROOM;
        let mask: [u8; 4] = rand::random();
        let mut head = [0u8; HEAD_ROOM];
        head[0] = 0x80 | opcode;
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
        self.stream.write_all(&self.frame[start..]).map_err(|e| Error::Transport(format!("sending a request: {e}")))
    }

    /// The next binary message, decoded; pings on the way are answered.
    fn read_binary(&mut self) -> Result<Value> {
        loop {
            let ready = match self.reader.parse() {
                Ok(Some(r)) => r,
                Ok(None) => {
                    let n = match self.stream.read(self.reader.spare()) {
                        Ok(n) => n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(Error::Transport(format!("reading a reply: {e}"))),
                    };
                    if n == 0 {
                        return Err(Error::Transport("the server closed the connection".into()));
                    }
                    self.reader.filled(n);
                    continue;
                }
                Err(e) => return Err(Error::Transport(e.to_string())),
            };
            let payload = self.reader.payload(&ready);
            match ready.kind {
                Kind::Binary => return decode_value(payload),
                Kind::Text => return Err(Error::Server(String::from_utf8_lossy(payload).into_owned())),
                Kind::Close => {
                    let reason = String::from_utf8_lossy(payload.get(2..).unwrap_or(&[])).into_owned();
                    return Err(Error::Transport(format!("the server closed the connection: code {:?} {reason}", ws::close_code(payload))));
                }
                Kind::Ping => {
                    let p = payload.to_vec();
                    self.write_control(ws::opcode::PONG, &p)?;
                }
                Kind::Pong => {}
            }
        }
    }

    /// A masked control frame (pong, close), without touching the request buffer.
    fn write_control(&mut self, opcode: u8, payload: &[u8]) -> Result<()> {
        let mask: [u8; 4] = rand::random();
        let mut f = vec![0x80 | opcode, 0x80 | payload.len().min(125) as u8];
        f.extend_from_slice(&mask);
        let start = f.len();
        f.extend_from_slice(&payload[..payload.len().min(125)]);
        apply_mask(&mut f[start..], mask);
        self.stream.write_all(&f).map_err(|e| Error::Transport(format!("writing a control frame: {e}")))
    }

    /// Closes the connection politely (a close frame with code 1000).
    pub fn close(mut self) {
        let _ = self.write_control(ws::opcode::CLOSE, &1000u16.to_be_bytes());
        let _ = self.stream.shutdown(std::net::Shutdown::Write);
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
