//! The `starvla-serve` binary on a tiny checkpoint, driven by Python clients: PyPI's
//! `openpi-client` (metadata, `infer`, shapes, dtypes, API key), a StarVLA-envelope client, and
//! the LIBERO example adapter on a fake observation. Their actions must equal what the Rust
//! client gets for the same images.
//!
//! Python: `$STARVLA_PYTHON`, else `<workspace>/.venv/bin/python`, with
//! `starvla-serve/PYTHON_REQUIREMENTS.txt` installed. Missing Python fails the test.

use crate::common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use starvla_core::example::{Example, Matrix, RgbImage};
use starvla_serve::client::PolicyClient;

fn python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let py = std::env::var_os("STARVLA_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"));
    let ok = Command::new(&py)
        .args(["-c", "import openpi_client.websocket_client_policy, msgpack, websockets, numpy, PIL"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(
        ok,
        "no usable Python at {}: create it with `python3 -m venv .venv && .venv/bin/pip install -r starvla-serve/PYTHON_REQUIREMENTS.txt` \
         (or point STARVLA_PYTHON at an interpreter that has those packages)",
        py.display()
    );
    py
}

/// The test image the Python side builds: byte i is (7 i + seed) mod 256.
fn test_image(seed: u64) -> RgbImage {
    let n = 224 * 224 * 3;
    RgbImage::new(224, 224, (0..n as u64).map(|i| ((i * 7 + seed) % 256) as u8).collect()).unwrap()
}

struct Served {
    child: Child,
    port: u16,
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts the binary on port 0 and reads the port it bound from its start-up line.
fn serve(ckpt: &Path, extra: &[&str]) -> Served {
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_starvla-serve")).arg("--ckpt").arg(ckpt).args(["--port", "0"]).args(extra).stderr(Stdio::piped()).spawn().unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let line = lines.next().expect("server printed nothing").unwrap();
    let port =
        line.split("ws://127.0.0.1:").nth(1).and_then(|r| r.split(' ').next()).and_then(|p| p.parse().ok()).unwrap_or_else(|| panic!("no port in `{line}`"));
    // Keep draining stderr so the server never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    Served { child, port }
}

fn run_py(script: &str, args: &[String]) -> serde_json::Value {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py");
    let out = Command::new(python()).arg(dir.join(script)).args(args).current_dir(&dir).output().unwrap();
    assert!(out.status.success(), "{script} failed:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(out.stdout.split(|&b| b == b'\n').rfind(|l| !l.is_empty()).unwrap()).unwrap()
}

fn matrix(v: &serde_json::Value) -> Matrix {
    let rows: Vec<Vec<f32>> = v.as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()).collect();
    Matrix::from_rows(&rows).unwrap()
}

#[test]
fn python_clients_against_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    write_checkpoint(dir.path());
    let server = serve(dir.path(), &["--api-key", "k3y"]);
    let url = format!("ws://127.0.0.1:{}", server.port);
    let mut rust = PolicyClient::connect(&url, Some("k3y")).unwrap();
    let port = server.port.to_string();

    // (a) openpi-client: one observation, primary camera then wrist camera.
    let got = run_py("openpi_client_check.py", &["127.0.0.1".into(), port.clone(), "k3y".into()]);
    let ex = Example::new(vec![test_image(1), test_image(2)], "pick up the block");
    let want = rust.predict(&[ex], Some("franka")).unwrap().actions.remove(0);
    assert_close(&matrix(&got["actions"]), &want, 1e-6, "openpi-client infer");

    // (b) the StarVLA envelope client needs the key too: without it the handshake is refused.
    let err = std::process::Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/envelope_client_check.py"))
        .args(["127.0.0.1", &port])
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py"))
        .output()
        .unwrap();
    assert!(!err.status.success() && String::from_utf8_lossy(&err.stderr).contains("401"), "{}", String::from_utf8_lossy(&err.stderr));
    drop(server);

    let server = serve(dir.path(), &[]);
    let port = server.port.to_string();
    let url = format!("ws://127.0.0.1:{}", server.port);
    let mut rust = PolicyClient::connect(&url, None).unwrap();
    let got = run_py("envelope_client_check.py", &["127.0.0.1".into(), port.clone()]);
    let exs = [Example::new(vec![test_image(1), test_image(2)], "pick up the block"), Example::new(vec![test_image(3), test_image(4)], "touch the left side")];
    let want = rust.predict(&exs, Some("widowx")).unwrap().actions;
    for (i, w) in want.iter().enumerate() {
        assert_close(&matrix(&got["actions"][i]), w, 1e-6, &format!("envelope client example {i}"));
    }

    // (c) the LIBERO adapter of examples/ on a fake observation.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let out = Command::new(python())
        .arg(root.join("examples/libero/starvla_libero_client.py"))
        .args(["--host", "127.0.0.1", "--port", &port, "--fake-env", "--unnorm-key", "franka", "--steps", "20"])
        .output()
        .unwrap();
    assert!(out.status.success(), "libero example failed:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    // 10 settle steps + 20 policy steps at chunk size 8: queries at policy steps 0, 8, 16.
    assert!(text.contains("queries=3"), "{text}");
}

#[test]
fn binary_health_and_startup() {
    let dir = tempfile::tempdir().unwrap();
    write_checkpoint(dir.path());
    let t0 = Instant::now();
    let server = serve(dir.path(), &[]);
    let mut ok = false;
    while t0.elapsed() < Duration::from_secs(30) && !ok {
        if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", server.port)) {
            use std::io::{Read, Write};
            write!(s, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
            let mut body = String::new();
            let _ = s.read_to_string(&mut body);
            ok = body.starts_with("HTTP/1.1 200");
        }
    }
    assert!(ok, "no /healthz answer within 30 s");
    eprintln!("binary answered /healthz {:.0} ms after spawn", t0.elapsed().as_secs_f64() * 1e3);
    // Bad flags and bad checkpoints are errors that say what is wrong.
    let out = Command::new(env!("CARGO_BIN_EXE_starvla-serve")).args(["--ckpt"]).arg(dir.path()).args(["--dtype", "bf16"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("bf16 is not available on the cpu"));
    let out = Command::new(env!("CARGO_BIN_EXE_starvla-serve")).args(["--ckpt", "/nonexistent/run"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("/nonexistent/run"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn example_adapters_and_every_example_on_a_fake_env() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let py = python();
    let out = Command::new(&py).arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/adapters_check.py")).output().unwrap();
    assert!(out.status.success(), "adapters_check.py:\n{}", String::from_utf8_lossy(&out.stderr));
    // The stand-in accepts any camera count, so every benchmark's camera layout runs.
    let server = starvla_serve::server::RunningServer::spawn(
        starvla_serve::predictor::StandIn::new(8, 7, &["any"]),
        Default::default(),
        "127.0.0.1:0".parse().unwrap(),
        2,
    )
    .unwrap();
    let port = server.addr.port().to_string();
    for script in [
        "libero/starvla_libero_client.py",
        "simplerenv/starvla_simpler_client.py",
        "robotwin/starvla_robotwin_client.py",
        "robocasa_gr1/starvla_robocasa_client.py",
        "behavior/starvla_behavior_client.py",
    ] {
        let path = root.join("examples").join(script);
        let out = Command::new(&py).arg(&path).args(["--port", &port, "--fake-env", "--steps", "12"]).output().unwrap();
        assert!(out.status.success(), "{script}:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains("fake episode"), "{script}");
    }
}
