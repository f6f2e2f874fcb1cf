//! The policy server: WebSocket + msgpack on one TCP port, `GET /healthz` on the same port.
//!
//! Per connection: optional `Authorization: Api-Key <key>` check at the handshake, the metadata
//! message, then one reply per binary frame, in order. Every failure a client can cause (bad
//! bytes, wrong keys, dtypes, shapes, an unknown `unnorm_key`, a text frame) is answered with an
//! error reply and the connection stays open; an oversize message is answered, then the
//! connection is closed with code 1009 (the protocol cannot resynchronise inside a frame it
//! refused to read). Other connections never notice.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use rmpv::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;
use tokio_tungstenite::tungstenite::error::CapacityError;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request as HttpRequest, Response as HttpResponse};
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tokio_tungstenite::tungstenite::{Error as WsError, Message};

use crate::batching::{BatchConfig, ModelQueue};
use crate::error::{Error, Result};
use crate::policy::{Policy, PolicyInfo};
use crate::protocol::{self, Request, Timing, encode_value, error_reply, json_to_value};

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
pub fn metadata(info: &PolicyInfo) -> Value {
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
    info: PolicyInfo,
    metadata: Vec<u8>,
    cfg: ServerConfig,
    connections: Arc<Semaphore>,
}

/// Serves `policy` on `listener` until the future is dropped. Must run inside a tokio runtime.
pub async fn serve<P: Policy>(listener: TcpListener, policy: P, cfg: ServerConfig) -> Result<()> {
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

/// The HTTP head of a request, peeked without consuming it, so that the websocket handshake
/// still reads it whole.
async fn peek_head(stream: &TcpStream) -> Result<Option<(String, bool)>> {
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
            Ok(httparse::Status::Complete(_)) => {
                let path = req.path.unwrap_or("").to_string();
                let upgrade = req.headers.iter().any(|h| h.name.eq_ignore_ascii_case("upgrade"));
                return Ok(Some((path, upgrade)));
            }
            Ok(httparse::Status::Partial) if n < buf.len() => tokio::time::sleep(Duration::from_millis(1)).await,
            Ok(httparse::Status::Partial) => return Err(Error::Limit("HTTP request head over 16 KiB".into())),
            Err(e) => return Err(Error::Transport(format!("not an HTTP request: {e}"))),
        }
    }
}

async fn http_reply(mut stream: TcpStream, status: &str, body: &str) -> Result<()> {
    let text = format!("HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
    stream.write_all(text.as_bytes()).await.map_err(|e| Error::Transport(e.to_string()))?;
    let _ = stream.shutdown().await;
    Ok(())
}

async fn connection(stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) -> Result<()> {
    let Some((path, upgrade)) = peek_head(&stream).await? else { return Ok(()) };
    if path == "/healthz" || path.starts_with("/healthz?") {
        return http_reply(stream, "200 OK", "OK\n").await;
    }
    if !upgrade {
        return http_reply(stream, "400 Bad Request", "this is a websocket policy server; GET /healthz for health\n").await;
    }
    let Ok(_permit) = shared.connections.clone().try_acquire_owned() else {
        let body = format!("the server already has {} connections (--max-connections)\n", shared.cfg.max_connections);
        return http_reply(stream, "503 Service Unavailable", &body).await;
    };
    let api_key = shared.cfg.api_key.clone();
    let check = move |req: &HttpRequest, resp: HttpResponse| -> std::result::Result<HttpResponse, ErrorResponse> {
        let Some(key) = &api_key else { return Ok(resp) };
        let sent = req.headers().get("authorization").and_then(|v| v.to_str().ok());
        if sent == Some(format!("Api-Key {key}").as_str()) {
            return Ok(resp);
        }
        let mut err = ErrorResponse::new(Some("missing or wrong `Authorization: Api-Key <key>` header\n".into()));
        *err.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::UNAUTHORIZED;
        Err(err)
    };
    let mut ws_cfg = WebSocketConfig::default();
    ws_cfg.max_message_size = Some(shared.cfg.max_message_bytes);
    ws_cfg.max_frame_size = Some(shared.cfg.max_message_bytes);
    let mut ws = match tokio_tungstenite::accept_hdr_async_with_config(stream, check, Some(ws_cfg)).await {
        Ok(ws) => ws,
        Err(e) => return Err(Error::Transport(format!("handshake with {peer}: {e}"))),
    };
    ws.send(Message::Binary(shared.metadata.clone().into())).await?;
    loop {
        let msg = match ws.next().await {
            None => return Ok(()),
            Some(Ok(m)) => m,
            Some(Err(WsError::Capacity(c))) => {
                let what = match c {
                    CapacityError::MessageTooLong { size, max_size } => format!("message of {size} bytes exceeds the limit of {max_size} bytes (--max-message-mb)"),
                    other => other.to_string(),
                };
                let reply = error_reply(None, &Error::Limit(what.clone()));
                let _ = ws.send(Message::Binary(encode_value(&reply).into())).await;
                let reason = "message too big".into();
                let _ = ws.send(Message::Close(Some(CloseFrame { code: CloseCode::Size, reason }))).await;
                // Read and drop what the client is still sending, so that it sees the reply
                // instead of a reset (bounded in time and bytes).
                drain(ws.get_mut(), shared.cfg.max_message_bytes.saturating_mul(4).max(256 << 20)).await;
                return Ok(());
            }
            Some(Err(WsError::Protocol(p))) => {
                let reply = error_reply(None, &Error::Decode(format!("websocket protocol violation: {p}")));
                let _ = ws.send(Message::Binary(encode_value(&reply).into())).await;
                let _ = ws.send(Message::Close(Some(CloseFrame { code: CloseCode::Protocol, reason: "protocol error".into() }))).await;
                return Ok(());
            }
            Some(Err(WsError::ConnectionClosed | WsError::AlreadyClosed)) => return Ok(()),
            Some(Err(e)) => return Err(e.into()),
        };
        let reply = match msg {
            Message::Binary(bytes) => answer(&bytes, &shared).await,
            Message::Text(_) => error_reply(None, &Error::Request("text frames are not part of the protocol: send msgpack in binary frames".into())),
            Message::Close(_) => return Ok(()),
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => continue,
        };
        ws.send(Message::Binary(encode_value(&reply).into())).await?;
    }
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
pub fn resolve_key(asked: Option<&str>, info: &PolicyInfo) -> Result<String> {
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
    pub fn spawn<P: Policy>(policy: P, cfg: ServerConfig, addr: SocketAddr, worker_threads: usize) -> Result<Self> {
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
