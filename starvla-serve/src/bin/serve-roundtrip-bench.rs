//! Round-trip overhead of the policy server (not a test): client encode -> server decode ->
//! model stand-in -> encode -> client decode, for one example of two 224x224x3 uint8 images and
//! an 8x7 action reply, with the Rust client against (a) this crate's server and (b) a Python
//! websocket + msgpack-numpy server of openpi's design (`benches/python_server.py`), one after
//! the other in the same run, on the same machine.
//!
//! Also measured: the transport floor (the same client against a server that answers a canned
//! reply without decoding) and the in-process cost of each stage, so that the share of the
//! round trip that any server can influence is visible.
//!
//! `serve-roundtrip-bench [--python PATH] [--requests N] [--out FILE] [--rounds R] [--server-threads N] [--rust-only]`
//! (the N requests per server go in R alternating rounds, default 5).

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use starvla_core::example::{Example, Matrix, RgbImage};
use starvla_serve::batching::BatchConfig;
use starvla_serve::client::PolicyClient;
use starvla_serve::predictor::{Predictor, StandIn};
use starvla_serve::protocol::{InferRequest, Request, Style, Timing, decode_request, decode_value, encode_infer, encode_value, ok_reply};
use starvla_serve::server::{RunningServer, ServerConfig, metadata};

fn image(seed: u8) -> RgbImage {
    RgbImage::new(224, 224, (0..224 * 224 * 3).map(|i: usize| (i as u8).wrapping_mul(31).wrapping_add(seed)).collect()).unwrap()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// One warmed-up connection to a server under test.
struct Session {
    client: PolicyClient,
    ex: Example,
}

impl Session {
    fn open(url: &str, warm_up: usize) -> Self {
        let mut client = PolicyClient::connect(url, None).expect("connect");
        let ex = Example::new(vec![image(1), image(2)], "put the red block in the bowl");
        for _ in 0..warm_up {
            client.predict(std::slice::from_ref(&ex), None).expect("warm-up");
        }
        Self { client, ex }
    }

    /// `n` timed round trips, milliseconds in order.
    fn timed(&mut self, n: usize) -> Vec<f64> {
        let mut ms = Vec::with_capacity(n);
        for _ in 0..n {
            let t = Instant::now();
            let p = self.client.predict(std::slice::from_ref(&self.ex), None).expect("request");
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            assert_eq!(p.actions[0].shape(), [8, 7]);
            assert_eq!(p.actions[0].get(1, 2), StandIn::expected(&self.ex, 1, 2, 7));
        }
        ms
    }
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// (thread id, name, CPU nanoseconds so far, CPU last run on) of this process's threads.
fn thread_times() -> Vec<(String, String, u64, String)> {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return vec![] };
    dir.filter_map(|e| {
        let p = e.ok()?.path();
        let name = std::fs::read_to_string(p.join("comm")).ok()?.trim().to_string();
        let ns = std::fs::read_to_string(p.join("schedstat")).ok()?.split_whitespace().next()?.parse().ok()?;
        let stat = std::fs::read_to_string(p.join("stat")).ok()?;
        // Field 39 (processor), counted after the parenthesised name.
        let cpu = stat.rsplit(')').next()?.split_whitespace().nth(36)?.to_string();
        Some((p.file_name()?.to_string_lossy().into_owned(), name, ns, cpu))
    })
    .collect()
}

/// The 1-minute load average, for the record beside every figure.
fn load_avg() -> f64 {
    std::fs::read_to_string("/proc/loadavg").ok().and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok())).unwrap_or(f64::NAN)
}

/// The transport floor: a one-thread blocking websocket server that reads each frame (with the
/// server's frame reader) and answers a pre-encoded reply without decoding anything, driven by
/// the same client code path (encode, send, read, decode the reply). No server can answer much
/// faster than this on the machine.
fn floor(n: usize) -> Vec<f64> {
    use starvla_serve::ws::{self, FrameReader, Kind, Role};
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("ws://{}", listener.local_addr().unwrap());
    let meta = encode_value(&metadata(&StandIn::new(8, 7, &["bench"]).info));
    let th = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        s.set_nodelay(true).unwrap();
        // The handshake: the client sends nothing before it has the 101, so the head is all.
        let mut head = Vec::new();
        let mut b = [0u8; 1];
        while !head.ends_with(b"\r\n\r\n") {
            s.read_exact(&mut b).unwrap();
            head.push(b[0]);
        }
        let text = String::from_utf8_lossy(&head);
        let key = text.lines().find_map(|l| l.strip_prefix("Sec-WebSocket-Key: ")).expect("a websocket key").trim();
        let accept = tokio_tungstenite::tungstenite::handshake::derive_accept_key(key.as_bytes());
        let mut out =
            format!("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n").into_bytes();
        out.extend(ws::frame(ws::opcode::BINARY, &meta));
        s.write_all(&out).unwrap();
        let mut rd = FrameReader::new(Role::Server, 64 << 20);
        let mut id = 0u64;
        loop {
            let Some(r) = rd.parse().unwrap() else {
                match s.read(rd.spare()) {
                    Ok(0) | Err(_) => break,
                    Ok(k) => rd.filled(k),
                }
                continue;
            };
            if r.kind != Kind::Binary {
                break;
            }
            // The reply the client expects (its request ids count up from 1).
            id += 1;
            let req = InferRequest { request_id: id.into(), style: Style::StarVla, examples: vec![], unnorm_key: None };
            let acts = vec![Matrix::zeros(8, 7)];
            let reply = ws::frame(ws::opcode::BINARY, &encode_value(&ok_reply(&req, &acts, Timing::default())));
            if s.write_all(&reply).is_err() {
                break;
            }
        }
    });
    let mut client = PolicyClient::connect(&url, None).expect("connect");
    let ex = Example::new(vec![image(1), image(2)], "put the red block in the bowl");
    let mut ms = Vec::with_capacity(n);
    for i in 0..n + (n / 10).max(20) {
        let t = Instant::now();
        let p = client.predict(std::slice::from_ref(&ex), None).expect("request");
        if i >= (n / 10).max(20) {
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        assert_eq!(p.actions[0].shape(), [8, 7]);
    }
    client.close();
    let _ = th.join();
    ms.sort_by(f64::total_cmp);
    ms
}

/// Median microseconds of `f` over `n` runs.
fn median_us(n: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[n / 2]
}

/// In-process cost of each stage of our round trip, without the network (microseconds, median).
fn stages(n: usize) {
    let ex = Example::new(vec![image(1), image(2)], "put the red block in the bowl");
    let id = rmpv::Value::from(1u64);
    let bytes = encode_infer(&id, std::slice::from_ref(&ex), None);
    let enc = median_us(n, || drop(std::hint::black_box(encode_infer(&id, std::slice::from_ref(&ex), None))));
    let dec = median_us(n, || drop(std::hint::black_box(decode_request(&bytes).unwrap())));
    let Request::Infer(req) = decode_request(&bytes).unwrap() else { unreachable!() };
    let mut pol = StandIn::new(8, 7, &["bench"]);
    let keys = vec!["bench".to_string()];
    let model = median_us(n, || drop(std::hint::black_box(pol.predict(&req.examples, &keys).unwrap())));
    let acts = pol.predict(&req.examples, &keys).unwrap();
    let reply_enc = median_us(n, || drop(std::hint::black_box(encode_value(&ok_reply(&req, &acts, Timing::default())))));
    let reply = encode_value(&ok_reply(&req, &acts, Timing::default()));
    let reply_dec = median_us(n, || drop(std::hint::black_box(decode_value(&reply).unwrap())));
    let mut buf = bytes.clone();
    let mask = median_us(n, || {
        for w in buf.chunks_exact_mut(8) {
            let x = u64::from_ne_bytes((&*w).try_into().unwrap()) ^ 0x5aa5_3cc3_5aa5_3cc3;
            w.copy_from_slice(&x.to_ne_bytes());
        }
        std::hint::black_box(&buf);
    });
    let copy = median_us(n, || drop(std::hint::black_box(bytes.clone())));
    println!("stages in process ({} byte request, median of {n}):", bytes.len());
    println!(
        "  client encode {enc:.1} us | server decode+validate {dec:.1} us | stand-in {model:.1} us | reply encode {reply_enc:.1} us | client reply decode {reply_dec:.1} us"
    );
    println!("  for scale: one copy of the request {copy:.1} us, one masking pass (8 bytes a step) {mask:.1} us");
}

fn main() {
    let mut python = std::env::var("STARVLA_PYTHON").unwrap_or_else(|_| ".venv/bin/python".into());
    let mut n = 2000usize;
    let mut out = "benches/results/serve_roundtrip.jsonl".to_string();
    let mut rust_only = false;
    let mut rounds = 5usize;
    let mut threads = 1usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--rust-only" {
            // For profiling our server alone (perf record/stat); writes no result line.
            rust_only = true;
            continue;
        }
        let v = args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--python" => python = v,
            "--requests" => n = v.parse().expect("--requests N"),
            "--out" => out = v,
            "--rounds" => rounds = v.parse().expect("--rounds N"),
            // Tokio worker threads of our server (the binary's --threads defaults to 2).
            "--server-threads" => threads = v.parse().expect("--server-threads N"),
            other => panic!(
                "unknown flag {other}; usage: serve-roundtrip-bench [--python PATH] [--requests N] [--out FILE] [--rounds R] [--server-threads N] [--rust-only]"
            ),
        }
    }
    let cfg = ServerConfig { batch: BatchConfig { max_batch: 1, ..BatchConfig::default() }, ..ServerConfig::default() };
    let server = RunningServer::spawn(StandIn::new(8, 7, &["bench"]), cfg, "127.0.0.1:0".parse().unwrap(), threads).unwrap();
    let warm_up = (n / 10).max(20);
    let mut ours = Session::open(&server.url(), warm_up);
    if rust_only {
        let before = thread_times();
        let rust = sorted(ours.timed(n));
        let after = thread_times();
        println!("starvla-serve (Rust): p50 {:.3} ms  p99 {:.3} ms", percentile(&rust, 0.5), percentile(&rust, 0.99));
        // Where the time went, per thread: CPU microseconds per request and the CPU it ran on last.
        let per: Vec<String> = after
            .iter()
            .filter_map(|(tid, name, ns, cpu)| {
                let b = before.iter().find(|x| x.0 == *tid).map_or(0, |x| x.2);
                (ns > &b).then(|| format!("{name}@cpu{cpu} {:.1} us", (ns - b) as f64 / 1e3 / n as f64))
            })
            .collect();
        println!("  CPU per request by thread: {}", per.join(", "));
        // A machine reference taken right after: one copy of a request-sized buffer, no I/O.
        let buf = vec![7u8; 301_254];
        println!("  reference: one 300 KB copy {:.1} us (median of 500)", median_us(500, || drop(std::hint::black_box(buf.clone()))));
        return;
    }

    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/python_server.py");
    let mut child = Command::new(&python).arg(script).arg(port.to_string()).stdout(Stdio::piped()).spawn().unwrap_or_else(|e| panic!("{python}: {e}"));
    let url = format!("ws://127.0.0.1:{port}");
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the Python server did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut theirs = Session::open(&url, warm_up);
    // Both servers stay up and the requests alternate in rounds, so that a change of machine
    // load or state during the run falls on both alike.
    let load_before = load_avg();
    let (mut rust, mut py) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let per = n.div_ceil(rounds.max(1));
    let mut round_p50 = Vec::new();
    while rust.len() < n {
        let k = per.min(n - rust.len());
        let r = ours.timed(k);
        let p = theirs.timed(k);
        round_p50.push((percentile(&sorted(r.clone()), 0.5), percentile(&sorted(p.clone()), 0.5)));
        rust.extend(r);
        py.extend(p);
    }
    let load_after = load_avg();
    drop(ours);
    drop(server);
    drop(theirs);
    let _ = child.kill();
    let _ = child.wait();
    let (rust, py) = (sorted(rust), sorted(py));
    let fl = floor(n);
    let (f50, f99) = (percentile(&fl, 0.5), percentile(&fl, 0.99));

    let (r50, r99, p50, p99) = (percentile(&rust, 0.5), percentile(&rust, 0.99), percentile(&py, 0.5), percentile(&py, 0.99));
    let host = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_default();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    println!("round trip, 2 x 224x224x3 uint8 in, 8x7 f32 out, {n} requests, one connection ({host}, {cores} cores)");
    println!("  starvla-serve (Rust):           p50 {r50:.3} ms  p99 {r99:.3} ms");
    println!("  openpi-design Python server:    p50 {p50:.3} ms  p99 {p99:.3} ms");
    println!("  ratio Rust/Python:              p50 {:.3}  p99 {:.3}", r50 / p50, r99 / p99);
    let rounds_text: Vec<String> = round_p50.iter().map(|(r, p)| format!("{r:.3}/{p:.3}")).collect();
    println!("  p50 per round, Rust/Python ms:  {}", rounds_text.join("  "));
    println!("  load average (1 min):           {load_before:.2} before, {load_after:.2} after");
    println!("  transport floor (no decode):    p50 {f50:.3} ms  p99 {f99:.3} ms  (same client; a server that answers a canned reply)");
    println!("  above the floor, Rust/Python:   p50 {:.3}", (r50 - f50) / (p50 - f50));
    stages(200);
    let line = serde_json::json!({
        "bench": "serve_roundtrip", "requests": n, "images": "2x224x224x3 uint8", "reply": "8x7 f32",
        "cpu": host, "cores": cores,
        "rust_p50_ms": r50, "rust_p99_ms": r99, "python_p50_ms": p50, "python_p99_ms": p99,
        "ratio_p50": r50 / p50, "ratio_p99": r99 / p99,
        "floor_p50_ms": f50, "floor_p99_ms": f99,
        "rounds": round_p50.len(), "load_avg_1m": load_before, "server_threads": threads,
        "unix_time": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
    });
    if let Some(dir) = std::path::Path::new(&out).parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&out).unwrap_or_else(|e| panic!("{out}: {e}"));
    writeln!(f, "{line}").unwrap();
    println!("appended to {out}");
}
