//! The server end to end with the Rust client and raw websocket frames: a real (tiny, random)
//! checkpoint, un-normalisation per `unnorm_key`, every malformed input answered while other
//! clients carry on, API keys, `/healthz`, 32 clients x 200 requests, micro-batching.

use crate::common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use common::*;
use rmpv::Value;
use starvla_core::Framework;
use starvla_core::example::Matrix;
use starvla_core::normalize::{KeyNormalizer, NormMode};
use starvla_models::policy::Policy;
use starvla_serve::batching::BatchConfig;
use starvla_serve::client::PolicyClient;
use starvla_serve::numpy::{NdArray, map_get};
use starvla_serve::predictor::StandIn;
use starvla_serve::protocol::{encode_infer, encode_value};
use starvla_serve::server::{RunningServer, ServerConfig};
use tokio_tungstenite::tungstenite::{self, Message};

fn local() -> std::net::SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn error_message(reply: &Value) -> String {
    let Value::Map(m) = reply else { panic!("reply is not a map: {reply}") };
    assert_eq!(map_get(m, "ok"), Some(&Value::Boolean(false)), "expected an error reply, got {reply}");
    assert_eq!(map_get(m, "status").and_then(|v| v.as_str()), Some("error"));
    match map_get(m, "error") {
        Some(Value::Map(e)) => map_get(e, "message").and_then(|v| v.as_str()).unwrap().to_string(),
        _ => panic!("no error map in {reply}"),
    }
}

#[test]
fn checkpoint_served_unnormalised_per_embodiment() {
    let dir = tempfile::tempdir().unwrap();
    let (_cfg, model) = write_checkpoint(dir.path());
    let policy = Policy::<B>::load(dir.path(), None, &Default::default()).unwrap();
    assert_eq!(policy.info().checkpoint.as_ref().map(|c| c.1), Some(5), "the latest step");
    let server = RunningServer::spawn(policy, ServerConfig::default(), local(), 2).unwrap();
    let mut client = PolicyClient::connect(&server.url(), None).unwrap();

    let Value::Map(meta) = client.metadata().clone() else { panic!() };
    assert_eq!(client.action_chunk_size(), Some(HORIZON));
    let keys: Vec<&str> = match map_get(&meta, "available_unnorm_keys") {
        Some(Value::Array(a)) => a.iter().map(|v| v.as_str().unwrap()).collect(),
        other => panic!("available_unnorm_keys: {other:?}"),
    };
    assert_eq!(keys, ["franka", "widowx"]);
    assert_eq!(map_get(&meta, "default_unnorm_key"), Some(&Value::Nil), "two embodiments: no default");
    assert_eq!(map_get(&meta, "framework").and_then(|v| v.as_str()), Some("VitOFT"));
    assert_eq!(map_get(&meta, "training_data_mix").and_then(|v| v.as_str()), Some("builtin_reach"));
    for k in ["env", "ckpt_path", "eval_image_contract", "training_obs_image_size", "action_keys", "state_keys"] {
        assert!(map_get(&meta, k).is_some(), "metadata lacks `{k}`");
    }

    let examples = vec![example(1), example(2), example(3)];
    let normalized = model.predict_action(&examples).unwrap();
    let flat = normalized.into_data().convert::<f32>().to_vec::<f32>().unwrap();
    let stats = statistics();
    for key in ["franka", "widowx"] {
        let pred = client.predict(&examples, Some(key)).unwrap();
        assert_eq!(pred.actions.len(), 3);
        assert!(pred.timing.infer_ms > 0.0);
        let norm = KeyNormalizer::new(NormMode::MinMax, &stats.tags[key].action).unwrap();
        for (i, got) in pred.actions.iter().enumerate() {
            let per = HORIZON * ACTION_DIM;
            let mut want = Matrix::new(HORIZON, ACTION_DIM, flat[i * per..(i + 1) * per].to_vec()).unwrap();
            norm.unnormalize(&mut want).unwrap();
            assert_close(got, &want, 1e-5, &format!("{key} example {i}"));
            // The masked gripper dimension passes through un-normalised.
            assert_eq!(got.get(0, ACTION_DIM - 1), flat[i * per + ACTION_DIM - 1]);
        }
    }
    // Embodiments differ, so the actions must too.
    let a = client.predict(&examples[..1], Some("franka")).unwrap().actions;
    let b = client.predict(&examples[..1], Some("widowx")).unwrap().actions;
    assert!((a[0].get(0, 0) - b[0].get(0, 0)).abs() > 1e-3);

    // Errors name the problem and the connection stays usable.
    let err = client.predict(&examples, Some("ur5")).unwrap_err().to_string();
    assert!(err.contains("unknown unnorm_key `ur5`") && err.contains("franka, widowx"), "{err}");
    let err = client.predict(&examples, None).unwrap_err().to_string();
    assert!(err.contains("no `unnorm_key`"), "{err}");
    let one_camera = vec![starvla_core::Example::new(vec![image(1)], "x")];
    let err = client.predict(&one_camera, Some("franka")).unwrap_err().to_string();
    assert!(err.contains("model error"), "{err}");
    client.ping().unwrap();
    assert_eq!(client.predict(&examples[..1], Some("franka")).unwrap().actions, a);
}

/// A client that speaks raw frames.
struct Raw {
    ws: tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
}

impl Raw {
    fn connect(url: &str) -> Raw {
        let (mut ws, _) = tungstenite::connect(url).unwrap();
        let meta = ws.read().unwrap();
        assert!(meta.is_binary());
        Raw { ws }
    }
    fn send(&mut self, m: Message) -> Value {
        self.ws.send(m).unwrap();
        self.recv()
    }
    fn recv(&mut self) -> Value {
        match self.ws.read().unwrap() {
            Message::Binary(b) => starvla_serve::protocol::decode_value(&b).unwrap(),
            other => panic!("expected a binary reply, got {other:?}"),
        }
    }
}

fn standin_server(cfg: ServerConfig) -> RunningServer {
    RunningServer::spawn(StandIn::new(HORIZON, ACTION_DIM, &["franka"]), cfg, local(), 2).unwrap()
}

fn good_request(id: u64) -> Vec<u8> {
    encode_infer(&Value::from(id), &[example(id)], None)
}

fn image_value(dtype: &str, shape: &[usize], data: Vec<u8>) -> Value {
    let mut v = NdArray::from_u8(shape.to_vec(), data).to_value();
    if let Value::Map(m) = &mut v {
        m[2].1 = Value::from(dtype);
    }
    v
}

fn request_with_image(img: Value) -> Vec<u8> {
    let ex = Value::Map(vec![(Value::from("image"), Value::Array(vec![img])), (Value::from("lang"), Value::from("go"))]);
    encode_value(&Value::Map(vec![
        (Value::from("type"), Value::from("infer")),
        (Value::from("request_id"), Value::from("r1")),
        (Value::from("payload"), Value::Map(vec![(Value::from("examples"), Value::Array(vec![ex]))])),
    ]))
}

#[test]
fn malformed_inputs_get_error_replies_and_others_keep_working() {
    let server = standin_server(ServerConfig { max_message_bytes: 8 << 20, ..ServerConfig::default() });
    let mut bystander = PolicyClient::connect(&server.url(), None).unwrap();
    let mut bad = Raw::connect(&server.url());
    let mut rng = 0x1234_5678_u64;
    let mut random = |n: usize| -> Vec<u8> {
        (0..n)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng as u8
            })
            .collect()
    };
    let good = good_request(1);
    let cases: Vec<(&str, Message, &str)> = vec![
        ("random bytes", Message::Binary(random(4096).into()), "malformed message"),
        ("truncated msgpack", Message::Binary(good[..good.len() / 2].to_vec().into()), "truncated msgpack"),
        ("trailing bytes", Message::Binary([good.clone(), vec![0xc0]].concat().into()), "trailing bytes"),
        ("not a map", Message::Binary(encode_value(&Value::from(3)).into()), "must be a map"),
        ("text frame", Message::Text("{\"examples\": []}".into()), "text frames"),
        ("float image", Message::Binary(request_with_image(image_value("<f4", &[4, 4, 3], vec![0; 4 * 4 * 3 * 4])).into()), "images must be uint8"),
        ("object dtype", Message::Binary(request_with_image(image_value("|O", &[4, 4, 3], vec![0; 48])).into()), "object, void or complex"),
        ("wrong shape", Message::Binary(request_with_image(image_value("|u1", &[4, 4], vec![0; 16])).into()), "expected [H, W, 3]"),
        ("short data", Message::Binary(request_with_image(image_value("|u1", &[4, 4, 3], vec![0; 40])).into()), "needs 48 bytes"),
        (
            "missing lang",
            Message::Binary(encode_value(&Value::Map(vec![(Value::from("examples"), Value::Array(vec![Value::Map(vec![])]))])).into()),
            "examples[0].image: missing",
        ),
        (
            "unknown type",
            Message::Binary(encode_value(&Value::Map(vec![(Value::from("type"), Value::from("reset"))])).into()),
            "unsupported message type `reset`",
        ),
        ("unknown unnorm_key", Message::Binary(encode_infer(&Value::from(9), &[example(9)], Some("ur5")).into()), "unknown unnorm_key `ur5`"),
        ("deep nesting", Message::Binary([vec![0x91; 100], vec![0xc0]].concat().into()), "nested deeper"),
        ("huge declared array", Message::Binary(vec![0xdd, 0xff, 0xff, 0xff, 0xff].into()), "declares"),
    ];
    for (name, msg, want) in cases {
        let reply = bad.send(msg);
        let m = error_message(&reply);
        assert!(m.contains(want), "{name}: `{m}` does not mention `{want}`");
        // The bystander is unaffected, and so is the offender's connection.
        let p = bystander.predict(&[example(3)], None).unwrap();
        assert_eq!(p.actions[0].get(0, 0), StandIn::expected(&example(3), 0, 0, ACTION_DIM), "{name}");
        let Value::Map(ok) = bad.send(Message::Binary(good.clone().into())) else { panic!() };
        assert_eq!(map_get(&ok, "ok"), Some(&Value::Boolean(true)), "{name}: connection unusable afterwards");
    }
    // The request id of a request that decoded but failed validation is echoed.
    let Value::Map(m) = bad.send(Message::Binary(request_with_image(image_value("<f4", &[1, 1, 3], vec![0; 12])).into())) else { panic!() };
    assert_eq!(map_get(&m, "request_id").and_then(|v| v.as_str()), Some("r1"));

    // An oversize message (100 MB against an 8 MB limit) is answered, then the connection closes
    // with 1009; everyone else carries on.
    let mut big = Raw::connect(&server.url());
    big.ws.send(Message::Binary(vec![0u8; 100 << 20].into())).unwrap();
    let m = error_message(&big.recv());
    assert!(m.contains("exceeds the limit of 8388608 bytes"), "{m}");
    match big.ws.read() {
        Ok(Message::Close(Some(f))) => assert_eq!(u16::from(f.code), 1009),
        other => panic!("expected a close frame, got {other:?}"),
    }
    bystander.ping().unwrap();
    assert!(bystander.predict(&[example(4)], None).is_ok());
}

fn http_get(addr: std::net::SocketAddr, path: &str) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

#[test]
fn healthz_and_api_key() {
    let server = standin_server(ServerConfig { api_key: Some("s3cret".into()), ..ServerConfig::default() });
    let health = http_get(server.addr, "/healthz");
    assert!(health.starts_with("HTTP/1.1 200 OK") && health.ends_with("OK\n"), "{health}");
    assert!(http_get(server.addr, "/").starts_with("HTTP/1.1 400"));
    let err = PolicyClient::connect(&server.url(), None).err().unwrap().to_string();
    assert!(err.contains("401"), "{err}");
    let err = PolicyClient::connect(&server.url(), Some("wrong")).err().unwrap().to_string();
    assert!(err.contains("401"), "{err}");
    let mut c = PolicyClient::connect(&server.url(), Some("s3cret")).unwrap();
    assert_eq!(c.predict(&[example(1)], None).unwrap().actions.len(), 1);
}

#[test]
fn many_clients_every_reply_matched() {
    // 32 clients x 200 requests, each request with its own image, so a reply given to the wrong
    // request would show in its values; micro-batching on.
    let batched = many_clients(BatchConfig { max_batch: 16, max_wait: Duration::from_millis(1), queue_capacity: 64 });
    // With 32 clients on one queue some requests must have shared a batch.
    assert!(batched > 0, "micro-batching never combined requests");
}

/// The default settings (no waiting: batches form only from requests queued while the model was
/// busy) and a queue smaller than the number of clients (backpressure): no request is lost
/// between leaders. (With a model this fast, batches rarely form, so none are required.)
#[test]
fn many_clients_default_batching_and_a_short_queue() {
    many_clients(BatchConfig { queue_capacity: 4, ..BatchConfig::default() });
}

/// 32 clients x 200 requests, every reply checked; returns how many replies came from batches
/// of more than one example.
fn many_clients(batch: BatchConfig) -> usize {
    let cfg = ServerConfig { batch, ..ServerConfig::default() };
    let server = standin_server(cfg);
    let url = server.url();
    let small = |seed: u64| {
        let px = [(seed % 251) as u8, (seed / 251 % 251) as u8, 7];
        starvla_core::Example::new(vec![starvla_core::RgbImage::filled(8, 8, px)], "go")
    };
    let threads: Vec<_> = (0..32u64)
        .map(|c| {
            let url = url.clone();
            std::thread::spawn(move || {
                let mut client = PolicyClient::connect(&url, None).unwrap();
                let mut batched = 0;
                for r in 0..200u64 {
                    let ex = small(c * 1000 + r);
                    let p = client.predict(std::slice::from_ref(&ex), None).unwrap();
                    let want = StandIn::expected(&ex, 3, 2, ACTION_DIM);
                    assert_eq!(p.actions[0].get(3, 2), want, "client {c} request {r}");
                    batched += (p.timing.batch_size > 1) as usize;
                }
                batched
            })
        })
        .collect();
    threads.into_iter().map(|t| t.join().unwrap()).sum()
}

#[test]
fn model_panic_is_an_error_reply() {
    struct Panics;
    impl starvla_serve::predictor::Predictor for Panics {
        fn info(&self) -> starvla_serve::predictor::PredictorInfo {
            StandIn::new(2, 2, &["x"]).info
        }
        fn predict(&mut self, ex: &[starvla_core::Example], _: &[String]) -> starvla_serve::Result<Vec<Matrix>> {
            if ex[0].instruction == "boom" {
                panic!("kaboom");
            }
            Ok(vec![Matrix::zeros(2, 2); ex.len()])
        }
    }
    let server = RunningServer::spawn(Panics, ServerConfig::default(), local(), 2).unwrap();
    let mut c = PolicyClient::connect(&server.url(), None).unwrap();
    let boom = starvla_core::Example::new(vec![image(1)], "boom");
    let err = c.predict(&[boom], None).unwrap_err().to_string();
    assert!(err.contains("panicked: kaboom"), "{err}");
    assert!(c.predict(&[example(1)], None).is_ok());
}

/// The client writes its request frames itself (header in front of the document, masked in
/// place): frames with a 16-bit and a 64-bit length, and a ping through tungstenite's own
/// path in between, all read correctly by the server on one connection.
#[test]
fn client_frames_of_every_length_form() {
    use starvla_core::example::{Example, RgbImage};
    let server = standin_server(ServerConfig::default());
    let mut client = PolicyClient::connect(&server.url(), None).unwrap();
    for (i, side) in [1usize, 7, 60, 224, 3, 150].into_iter().enumerate() {
        // Odd byte counts leave a tail after the 8-byte mask steps.
        let img = RgbImage::new(side, side, (0..side * side * 3).map(|k| (k * 13 + i) as u8).collect()).unwrap();
        let ex = Example::new(vec![img.clone(), img], "a");
        let p = client.predict(std::slice::from_ref(&ex), None).unwrap();
        assert_eq!(p.actions[0].get(2, 3), StandIn::expected(&ex, 2, 3, ACTION_DIM), "side {side}");
        client.ping().unwrap();
    }
}

/// A websocket client made of bytes on a TCP socket, for what no library client sends:
/// fragments with control frames between them, pipelined frames, odd close payloads.
struct Wire {
    s: TcpStream,
    reader: starvla_serve::ws::FrameReader,
}

impl Wire {
    /// Handshake by hand; `pipelined` frames go out in the same write as the request head.
    fn connect(addr: std::net::SocketAddr, pipelined: &[u8]) -> Wire {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let key = "dGhlIHNhbXBsZSBub25jZQ==";
        let head = format!(
            "GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: keep-alive, Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        );
        s.write_all(&[head.as_bytes(), pipelined].concat()).unwrap();
        let mut w = Wire { s, reader: starvla_serve::ws::FrameReader::new(starvla_serve::ws::Role::Client, 1 << 30) };
        // The response head ends at the first blank line; RFC 6455's sample key gives this accept.
        let mut got = Vec::new();
        let mut b = [0u8; 1];
        while !got.ends_with(b"\r\n\r\n") {
            w.s.read_exact(&mut b).unwrap();
            got.push(b[0]);
        }
        let text = String::from_utf8(got).unwrap();
        assert!(text.starts_with("HTTP/1.1 101") && text.contains("s3pPLMBiTxaQ9kYGzzhZRbK+xOo="), "{text}");
        assert_eq!(w.next().0, starvla_serve::ws::Kind::Binary, "metadata first");
        w
    }
    fn next(&mut self) -> (starvla_serve::ws::Kind, Vec<u8>) {
        loop {
            if let Some(r) = self.reader.parse().unwrap() {
                return (r.kind, self.reader.payload(&r).to_vec());
            }
            let n = self.s.read(self.reader.spare()).unwrap();
            assert!(n > 0, "the server closed the connection");
            self.reader.filled(n);
        }
    }
    fn reply(&mut self) -> Value {
        let (kind, p) = self.next();
        assert_eq!(kind, starvla_serve::ws::Kind::Binary);
        starvla_serve::protocol::decode_value(&p).unwrap()
    }
}

/// A masked client frame.
fn wire_frame(fin: bool, op: u8, payload: &[u8]) -> Vec<u8> {
    let key = [0xa1, 0x02, 0xc3, 0x44];
    let mut f = vec![(fin as u8) << 7 | op];
    match payload.len() {
        n if n <= 125 => f.push(0x80 | n as u8),
        n if n <= 0xffff => f.extend([0x80 | 126, (n >> 8) as u8, n as u8]),
        n => {
            f.push(0x80 | 127);
            f.extend((n as u64).to_be_bytes());
        }
    }
    f.extend(key);
    f.extend(payload.iter().enumerate().map(|(i, b)| b ^ key[i % 4]));
    f
}

fn is_ok(v: &Value, id: u64) -> bool {
    let Value::Map(m) = v else { return false };
    map_get(m, "ok") == Some(&Value::Boolean(true)) && map_get(m, "request_id") == Some(&Value::from(id))
}

#[test]
fn fragmented_requests_control_frames_between_and_close() {
    let server = standin_server(ServerConfig::default());
    // A request pipelined behind the handshake, before the client has seen the 101.
    let mut w = Wire::connect(server.addr, &wire_frame(true, 0x2, &good_request(1)));
    assert!(is_ok(&w.reply(), 1));
    // One request in five fragments (one empty) with a ping and a pong between them.
    let req = good_request(2);
    let cut = [0, 7, 70_000, 70_000, 200_000, req.len()];
    let mut bytes = Vec::new();
    for (i, pair) in cut.windows(2).enumerate() {
        let op = if i == 0 { 0x2 } else { 0x0 };
        bytes.extend(wire_frame(i == cut.len() - 2, op, &req[pair[0]..pair[1]]));
        if i == 1 {
            bytes.extend(wire_frame(true, 0x9, b"ping between fragments"));
        }
        if i == 2 {
            bytes.extend(wire_frame(true, 0xa, b"unasked pong"));
        }
    }
    w.s.write_all(&bytes).unwrap();
    assert_eq!(w.next(), (starvla_serve::ws::Kind::Pong, b"ping between fragments".to_vec()), "the pong comes at once");
    assert!(is_ok(&w.reply(), 2));
    // Two requests in one write are both answered, in order.
    w.s.write_all(&[wire_frame(true, 0x2, &good_request(3)), wire_frame(true, 0x2, &good_request(4))].concat()).unwrap();
    assert!(is_ok(&w.reply(), 3) && is_ok(&w.reply(), 4));
    // Close: the code is echoed, then the connection ends.
    w.s.write_all(&wire_frame(true, 0x8, &[0x03, 0xe8, b'b', b'y', b'e'])).unwrap();
    let (kind, p) = w.next();
    assert_eq!((kind, starvla_serve::ws::close_code(&p)), (starvla_serve::ws::Kind::Close, Some(1000)));
    assert_eq!(w.s.read(&mut [0u8; 16]).unwrap(), 0, "closed after the close frame");

    // A protocol violation (an unmasked frame) is answered and closed with 1002; others carry on.
    let mut bad = Wire::connect(server.addr, &[]);
    bad.s.write_all(&[0x82, 0x01, 0x00]).unwrap();
    let m = error_message(&bad.reply());
    assert!(m.contains("unmasked frame"), "{m}");
    let (kind, p) = bad.next();
    assert_eq!((kind, starvla_serve::ws::close_code(&p)), (starvla_serve::ws::Kind::Close, Some(1002)));
    let mut c = PolicyClient::connect(&server.url(), None).unwrap();
    assert!(c.predict(&[example(5)], None).is_ok());
}

#[test]
fn handshakes_the_server_refuses() {
    let server = standin_server(ServerConfig::default());
    let ask = |head: &str| {
        let mut s = TcpStream::connect(server.addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        s.write_all(head.as_bytes()).unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out
    };
    let base = "Host: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";
    let r = ask(&format!("GET / HTTP/1.1\r\n{base}Sec-WebSocket-Version: 8\r\n\r\n"));
    assert!(r.starts_with("HTTP/1.1 426") && r.contains("Sec-WebSocket-Version: 13"), "{r}");
    let r = ask("GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\r\n");
    assert!(r.starts_with("HTTP/1.1 400") && r.contains("Sec-WebSocket-Key"), "{r}");
    let r = ask(&format!("POST / HTTP/1.1\r\n{base}Sec-WebSocket-Version: 13\r\n\r\n"));
    assert!(r.starts_with("HTTP/1.1 400") && r.contains("GET"), "{r}");
    let r = ask("GET / HTTP/1.1\r\nHost: x\r\nUpgrade: h2c\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\r\n");
    assert!(r.starts_with("HTTP/1.1 400") && r.contains("Upgrade: websocket"), "{r}");
}
