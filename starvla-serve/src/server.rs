//! The policy server: WebSocket + msgpack on one TCP port, `GET /healthz` on the same port.
//!
//! Per connection: optional `Authorization: Api-Key <key>` check at the handshake, the metadata
//! message, then one reply per binary frame, in order. Every failure a client can cause (bad
//! bytes, wrong keys, dtypes, shapes, an unknown `unnorm_key`, a text frame) is answered with an
//! error reply and the connection stays open; an oversize message is answered, then the
//! connection is closed with code 1009 (the protocol cannot resynchronise inside a frame it
//! refused to read). Other connections never notice.
//!
//! The handshake is answered here and the frames are read by [`crate::ws`]: each request is
//! parsed out of one reused per-connection buffer and decoded from there, and each reply is
//! encoded behind room for its frame header and written in one call.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use rmpv::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;

use crate::batching::{BatchConfig, ModelQueue};
use crate::error::{Error, Result};
use crate::predictor::{Predictor, PredictorInfo};
use crate::protocol::{self, Request, Timing, encode_value, encode_value_into, error_reply, json_to_value};
use crate::ws::{self, FrameReader, Kind, Role, WsError};

/// Server settings (the binary's flags).
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Connections must send `Authorization: Api-Key <key>` when set.
    pub api_key: Option<String>,
    /// Largest message (and frame) accepted, in bytes.
    pub max_message_bytes: usize,
    /// Most open connections; further ones get HTTP 503.
    pub max_connections: usize,
    pub batch: BatchConfig,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self { api_key: None, max_message_bytes: 64 << 20, max_connections: 256, batch: BatchConfig::default() }
    }
}

/// The metadata message sent on connect (StarVLA's keys).
pub fn metadata(info: &PredictorInfo) -> Value {
    let mut m = serde_json::Map::new();
    m.insert("env".into(), "starvla_policy_server".into());
    m.insert("server".into(), format!("starvla-serve {}", env!("CARGO_PKG_VERSION")).into());
    m.insert("ckpt_path".into(), serde_json::Value::Null);
    m.insert("action_chunk_size".into(), info.action_chunk_size.into());
    m.insert("model_action_dim".into(), info.action_dim.into());
    m.insert("model_state_dim".into(), info.state_dim.unwrap_or(0).into());
    m.insert("available_unnorm_keys".into(), info.unnorm_keys.clone().into());
    m.insert("default_unnorm_key".into(), info.default_unnorm_key.clone().into());
    m.insert("training_data_mix".into(), serde_json::Value::Null);
    m.insert("training_obs_image_size".into(), serde_json::Value::Null);
    m.insert("eval_image_contract".into(), serde_json::Value::Null);
    // Named per-key slices are not recorded in our checkpoints; clients index dimensions.
    m.insert("action_keys".into(), serde_json::Value::Null);
    m.insert("state_keys".into(), serde_json::Value::Null);
    for (k, v) in &info.extra {
        m.insert(k.clone(), v.clone());
    }
    json_to_value(&serde_json::Value::Object(m))
}

struct Shared {
    queue: ModelQueue,
    info: PredictorInfo,
    metadata: Vec<u8>,
    cfg: ServerConfig,
    connections: Arc<Semaphore>,
}

/// Serves `policy` on `listener` until the future is dropped. Must run inside a tokio runtime.
pub async fn serve<P: Predictor>(listener: TcpListener, policy: P, cfg: ServerConfig) -> Result<()> {
    crate::alloc::keep_freed_memory();
    let info = policy.info();
    let shared = Arc::new(Shared {
        queue: ModelQueue::start(policy, cfg.batch),
        metadata: encode_value(&metadata(&info)),
        info,
        connections: Arc::new(Semaphore::new(cfg.max_connections.max(1))),
        cfg,
    });
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(x) => x,
            Err(e) => {
                // Out of file descriptors and the like: back off instead of spinning.
                eprintln!("accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let shared = shared.clone();
        tokio::spawn(async move {
            if let Err(e) = connection(stream, peer, shared).await {
                eprintln!("connection {peer}: {e}");
            }
        });
    }
}

/// What the server needs of a request's HTTP head.
struct Head {
    /// Bytes of the head (through the blank line).
    len: usize,
    method: String,
    path: String,
    upgrade: Option<String>,
    connection: Option<String>,
    key: Option<String>,
    version: Option<String>,
    authorization: Option<String>,
}

/// The HTTP head of a request, peeked without consuming it (a health check is answered without
/// reading; a handshake then reads exactly the head, leaving any frames behind it in the socket).
async fn peek_head(stream: &TcpStream) -> Result<Option<Head>> {
    let mut buf = vec![0u8; 16 * 1024];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let n = tokio::time::timeout_at(deadline, stream.peek(&mut buf))
            .await
            .map_err(|_| Error::Transport("no complete HTTP request head within 10 s".into()))?
            .map_err(|e| Error::Transport(e.to_string()))?;
        if n == 0 {
            return Ok(None);
        }
        let mut headers = [httparse::EMPTY_HEADER; 64];
        let mut req = httparse::Request::new(&mut headers);
        match req.parse(&buf[..n]) {
            Ok(httparse::Status::Complete(len)) => {
                let get = |name: &str| {
                    // Repeated headers are joined, as HTTP allows for comma lists.
                    let vals: Vec<String> =
                        req.headers.iter().filter(|h| h.name.eq_ignore_ascii_case(name)).map(|h| String::from_utf8_lossy(h.value).trim().to_string()).collect();
                    (!vals.is_empty()).then(|| vals.join(", "))
                };
                return Ok(Some(Head {
                    len,
                    method: req.method.unwrap_or("").to_string(),
                    path: req.path.unwrap_or("").to_string(),
                    upgrade: get("upgrade"),
                    connection: get("connection"),
                    key: get("sec-websocket-key"),
                    version: get("sec-websocket-version"),
                    authorization: get("authorization"),
                }));
            }
            Ok(httparse::Status::Partial) if n < buf.len() => tokio::time::sleep(Duration::from_millis(1)).await,
            Ok(httparse::Status::Partial) => return Err(Error::Limit("HTTP request head over 16 KiB".into())),
            Err(e) => return Err(Error::Transport(format!("not an HTTP request: {e}"))),
        }
    }
}

async fn http_reply(stream: TcpStream, status: &str, body: &str) -> Result<()> {
    http_reply_with(stream, status, "", body).await
}

async fn http_reply_with(mut stream: TcpStream, status: &str, extra_headers: &str, body: &str) -> Result<()> {
    let text = format!("HTTP/1.1 {status}\r\nContent-Type: text/plain\r\n{extra_headers}Content-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
    stream.write_all(text.as_bytes()).await.map_err(|e| Error::Transport(e.to_string()))?;
    let _ = stream.shutdown().await;
    Ok(())
}

fn has_token(header: &Option<String>, token: &str) -> bool {
    header.as_deref().is_some_and(|v| v.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
}

async fn connection(mut stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) -> Result<()> {
    let Some(head) = peek_head(&stream).await? else { return Ok(()) };
    if head.path == "/healthz" || head.path.starts_with("/healthz?") {
        return http_reply(stream, "200 OK", "OK\n").await;
    }
    if head.upgrade.is_none() {
        return http_reply(stream, "400 Bad Request", "this is a websocket policy server; GET /healthz for health\n").await;
    }
    let Ok(_permit) = shared.connections.clone().try_acquire_owned() else {
        let body = format!("the server already has {} connections (--max-connections)\n", shared.cfg.max_connections);
        return http_reply(stream, "503 Service Unavailable", &body).await;
    };
    // The websocket handshake (RFC 6455 4.2), checked in the order a client can fix it.
    let bad = |why: &str| format!("websocket handshake: {why}\n");
    if head.method != "GET" {
        return http_reply(stream, "400 Bad Request", &bad(&format!("the method must be GET, got {}", head.method))).await;
    }
    if !has_token(&head.upgrade, "websocket") || !has_token(&head.connection, "upgrade") {
        return http_reply(stream, "400 Bad Request", &bad("needs `Upgrade: websocket` and `Connection: Upgrade`")).await;
    }
    if head.version.as_deref() != Some("13") {
        return http_reply_with(stream, "426 Upgrade Required", "Sec-WebSocket-Version: 13\r\n", &bad("only Sec-WebSocket-Version 13 is spoken")).await;
    }
    let Some(key) = head.key.as_deref().filter(|k| !k.is_empty()) else {
        return http_reply(stream, "400 Bad Request", &bad("no Sec-WebSocket-Key header")).await;
    };
    if let Some(k) = &shared.cfg.api_key
        && head.authorization.as_deref() != Some(format!("Api-Key {k}").as_str())
    {
        return http_reply(stream, "401 Unauthorized", "missing or wrong `Authorization: Api-Key <key>` header\n").await;
    }
    let accept = tokio_tungstenite::tungstenite::handshake::derive_accept_key(key.as_bytes());
    // Consume exactly the head: frames a client sends behind it stay in the socket.
    let mut consumed = vec![0u8; head.len];
    stream.read_exact(&mut consumed).await.map_err(|e| Error::Transport(format!("handshake with {peer}: {e}")))?;
    // The 101 response and the metadata message in one write.
    let mut out =
        format!("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n").into_bytes();
    out.extend_from_slice(&ws::frame(ws::opcode::BINARY, &shared.metadata));
    stream.write_all(&out).await.map_err(|e| Error::Transport(format!("handshake with {peer}: {e}")))?;

    let mut rd = FrameReader::new(Role::Server, shared.cfg.max_message_bytes);
    loop {
        let ready = loop {
            match rd.parse() {
                Ok(Some(r)) => break r,
                Ok(None) => match stream.read(rd.spare()).await {
                    // The peer went away (with or without a close frame): nothing to answer.
                    Ok(0) => return Ok(()),
                    Ok(n) => rd.filled(n),
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => return Err(Error::Transport(format!("reading from {peer}: {e}"))),
                },
                Err(e @ WsError::TooBig { .. }) => {
                    send_value(&mut stream, &mut out, &error_reply(None, &Error::Limit(e.to_string()))).await?;
                    let _ = stream.write_all(&ws::close_frame(1009, "message too big")).await;
                    // Read and drop what the client is still sending, so that it sees the reply
                    // instead of a reset (bounded in time and bytes).
                    drain(&mut stream, shared.cfg.max_message_bytes.saturating_mul(4).max(256 << 20)).await;
                    return Ok(());
                }
                Err(e @ WsError::Protocol(_)) => {
                    send_value(&mut stream, &mut out, &error_reply(None, &Error::Decode(e.to_string()))).await?;
                    let _ = stream.write_all(&ws::close_frame(1002, "protocol error")).await;
                    return Ok(());
                }
            }
        };
        let reply = match ready.kind {
            Kind::Binary => answer(rd.payload(&ready), &shared).await,
            Kind::Text => error_reply(None, &Error::Request("text frames are not part of the protocol: send msgpack in binary frames".into())),
            Kind::Ping => {
                let pong = ws::frame(ws::opcode::PONG, rd.payload(&ready));
                stream.write_all(&pong).await.map_err(|e| Error::Transport(format!("writing to {peer}: {e}")))?;
                continue;
            }
            Kind::Pong => continue,
            Kind::Close => {
                // Echo the code (RFC 6455 5.5.1), then end the connection.
                let code = ws::close_code(rd.payload(&ready));
                let echo = match code {
                    Some(c) => ws::close_frame(c, ""),
                    None => ws::frame(ws::opcode::CLOSE, &[]),
                };
                let _ = stream.write_all(&echo).await;
                let _ = stream.shutdown().await;
                return Ok(());
            }
        };
        send_value(&mut stream, &mut out, &reply).await?;
    }
}

/// Encodes `v` behind room for the frame header in the reused `out` and writes the frame in
/// one call.
async fn send_value(stream: &mut TcpStream, out: &mut Vec<u8>, v: &Value) -> Result<()> {
    out.clear();
    out.resize(ws::HEAD_ROOM, 0);
    encode_value_into(out, v);
    let frame = ws::finish_frame(out, ws::opcode::BINARY);
    stream.write_all(frame).await.map_err(|e| Error::Transport(format!("sending a reply: {e}")))
}

async fn drain(stream: &mut TcpStream, limit: usize) {
    let mut buf = vec![0u8; 64 * 1024];
    let mut seen = 0usize;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while seen < limit {
        match tokio::time::timeout_at(deadline, stream.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => seen += n,
            _ => break,
        }
    }
}

/// The reply to one binary frame.
async fn answer(bytes: &[u8], shared: &Shared) -> Value {
    let req = match protocol::decode_request(bytes) {
        Ok(r) => r,
        Err(e) => return error_reply(protocol::peek_request_id(bytes).as_ref(), &e),
    };
    let mut req = match req {
        Request::Ping { request_id } => return protocol::ping_reply(&request_id),
        Request::Infer(r) => r,
    };
    let key = match resolve_key(req.unnorm_key.as_deref(), &shared.info) {
        Ok(k) => k,
        Err(e) => return error_reply(Some(&req.request_id), &e),
    };
    let examples = std::mem::take(&mut req.examples);
    let keys = vec![key; examples.len()];
    let ans = shared.queue.submit(examples, keys).await;
    let timing = Timing { infer_ms: ans.infer_ms, queue_ms: ans.queue_ms, batch_size: ans.batch_size };
    match ans.actions {
        Ok(actions) => protocol::ok_reply(&req, &actions, timing),
        Err(e) => error_reply(Some(&req.request_id), &e),
    }
}

/// The embodiment key of a request: the one it names (which must exist) or the default.
pub fn resolve_key(asked: Option<&str>, info: &PredictorInfo) -> Result<String> {
    match asked {
        Some(k) if info.unnorm_keys.iter().any(|x| x == k) => Ok(k.to_string()),
        Some(k) => Err(Error::UnknownUnnormKey { name: k.to_string(), known: info.unnorm_keys.join(", ") }),
        None => info.default_unnorm_key.clone().ok_or_else(|| {
            Error::Request(format!("no `unnorm_key` sent and the checkpoint has several embodiments; send one of: {}", info.unnorm_keys.join(", ")))
        }),
    }
}

/// A server on its own runtime thread, stopped when dropped (tests, benchmark, examples).
pub struct RunningServer {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl RunningServer {
    /// Binds `addr` (port 0 picks a free one) and serves `policy` on `worker_threads` threads.
    pub fn spawn<P: Predictor>(policy: P, cfg: ServerConfig, addr: SocketAddr, worker_threads: usize) -> Result<Self> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(worker_threads.max(1))
            .enable_all()
            .build()
            .map_err(|e| Error::Transport(e.to_string()))?;
        let listener = rt.block_on(TcpListener::bind(addr)).map_err(|e| Error::Transport(format!("binding {addr}: {e}")))?;
        let addr = listener.local_addr().map_err(|e| Error::Transport(e.to_string()))?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            rt.block_on(async move {
                tokio::select! {
                    r = serve(listener, policy, cfg) => if let Err(e) = r { eprintln!("server stopped: {e}") },
                    _ = stopped => {}
                }
            });
            rt.shutdown_timeout(Duration::from_secs(1));
        });
        Ok(Self { addr, stop: Some(stop), thread: Some(thread) })
    }

    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }
}

impl Drop for RunningServer {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
