//! Stable stand-in for `cargo fuzz` (which needs nightly): the committed seed corpus of
//! `fuzz/corpus/decode_request` and a bounded, seeded mutation loop go through the same decoder
//! entry point as the libFuzzer target. Nothing may panic; valid seeds must decode.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

use starvla_serve::protocol::{Request, decode_request, decode_value, decode_value_rmpv, encode_value, error_reply};

fn corpus() -> Vec<(String, Vec<u8>)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode_request");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap())
        })
        .collect();
    v.sort();
    assert!(v.len() >= 10, "corpus has {} files", v.len());
    v
}

/// The fast msgpack reader and rmpv's agree on `data` (both fail, or build the same value;
/// compared by re-encoding, so that NaNs and invalid UTF-8 compare too).
fn same_as_rmpv(data: &[u8]) {
    match (decode_value(data), decode_value_rmpv(data)) {
        (Ok(a), Ok(b)) => assert_eq!(encode_value(&a), encode_value(&b), "readers disagree on {data:02x?}"),
        (Err(_), Err(_)) => {}
        (a, b) => panic!("readers disagree on {data:02x?}: {a:?} vs {b:?}"),
    }
}

/// The fuzz target's body.
fn target(data: &[u8]) -> bool {
    same_as_rmpv(data);
    match decode_request(data) {
        Ok(_) => true,
        Err(e) => {
            assert!(!e.to_string().is_empty());
            encode_value(&error_reply(None, &e));
            false
        }
    }
}

#[test]
fn corpus_decodes_as_expected() {
    for (name, bytes) in corpus() {
        let r = decode_request(&bytes);
        match name.as_str() {
            "envelope" | "flat_starvla" | "openpi_obs" | "npgeneric" | "stacked_images" | "big_endian" => {
                let req = r.unwrap_or_else(|e| panic!("{name}: {e}"));
                if let Request::Infer(inf) = req {
                    assert!(!inf.examples.is_empty());
                    if name == "stacked_images" {
                        assert_eq!(inf.examples[0].images.len(), 2);
                    }
                    if name == "big_endian" {
                        let s = inf.examples[0].state.as_ref().unwrap();
                        assert_eq!(s.as_slice(), &[0.1f32, -0.2, 0.3]);
                    }
                    if name == "npgeneric" {
                        assert_eq!(inf.examples[0].state.as_ref().unwrap().as_slice(), &[1.5f32]);
                    }
                } else {
                    panic!("{name}: not an inference request");
                }
            }
            "ping" => assert!(matches!(r, Ok(Request::Ping { .. }))),
            "float_image" => assert!(r.unwrap_err().to_string().contains("uint8")),
            "unknown_key" => assert!(r.unwrap_err().to_string().contains("unknown key `colour`")),
            "truncated" => assert!(r.unwrap_err().to_string().contains("truncated")),
            other => assert!(catch_unwind(|| target(&bytes)).is_ok(), "{other}"),
        }
    }
}

#[test]
fn seeded_mutations_never_panic() {
    let seeds = corpus();
    let mut rng = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let start = Instant::now();
    let (mut runs, mut ok) = (0u64, 0u64);
    while start.elapsed() < Duration::from_secs(3) && runs < 200_000 {
        let (_, seed) = &seeds[(next() % seeds.len() as u64) as usize];
        let mut data = seed.clone();
        for _ in 0..=(next() % 4) {
            if data.is_empty() {
                data.push(next() as u8);
            }
            let i = (next() % data.len() as u64) as usize;
            match next() % 6 {
                0 => data[i] ^= 1 << (next() % 8),
                1 => data[i] = next() as u8,
                2 => data.truncate(i),
                3 => data.insert(i, next() as u8),
                // Length fields and markers: the interesting bytes of msgpack.
                4 => data[i] = [0xc4, 0xc5, 0xc6, 0xdc, 0xdd, 0xde, 0xdf, 0xc1, 0xff, 0x00][(next() % 10) as usize],
                _ => {
                    let j = (next() % data.len() as u64) as usize;
                    let chunk = data[i.min(j)..i.max(j)].to_vec();
                    data.splice(i..i, chunk);
                }
            }
        }
        let r = catch_unwind(AssertUnwindSafe(|| target(&data)));
        assert!(r.is_ok(), "decoder panicked on input {data:02x?}");
        ok += r.unwrap() as u64;
        runs += 1;
    }
    eprintln!("{runs} mutated inputs in {:.1} s, {ok} still valid requests", start.elapsed().as_secs_f64());
    assert!(runs > 1000, "only {runs} inputs ran");
}

/// Every msgpack marker family, through both readers.
#[test]
fn fast_reader_matches_rmpv_on_every_marker() {
    use rmpv::Value;
    let v = Value::Map(vec![
        (
            Value::from("ints"),
            Value::Array([0i64, 1, 127, 128, 255, 256, 65535, 65536, 1 << 32, -1, -32, -33, -128, -129, -32768, -32769, i64::MIN].map(Value::from).to_vec()),
        ),
        (Value::from("u64"), Value::from(u64::MAX)),
        (Value::from("floats"), Value::Array(vec![Value::F32(1.5), Value::F32(f32::NAN), Value::F64(-2.25), Value::F64(f64::INFINITY)])),
        (Value::from("misc"), Value::Array(vec![Value::Nil, Value::Boolean(true), Value::Boolean(false)])),
        (
            Value::from("str"),
            Value::Array(vec![
                Value::from(""),
                Value::from("x".repeat(31)),
                Value::from("y".repeat(32)),
                Value::from("z".repeat(300)),
                Value::from("w".repeat(70_000)),
            ]),
        ),
        (Value::Binary(b"bin".to_vec()), Value::Array(vec![Value::Binary(vec![]), Value::Binary(vec![7; 300]), Value::Binary(vec![9; 70_000])])),
        (Value::from("ext"), Value::Array([1usize, 2, 4, 8, 16, 3, 300, 70_000].iter().map(|&n| Value::Ext(-5, vec![1; n])).collect())),
        (
            Value::from("nest"),
            Value::Array(vec![Value::Array((0..20).map(Value::from).collect()), Value::Map((0..20).map(|i| (Value::from(i), Value::Nil)).collect())]),
        ),
    ]);
    let bytes = encode_value(&v);
    same_as_rmpv(&bytes);
    assert_eq!(encode_value(&decode_value(&bytes).unwrap()), bytes);
    // A str that is not UTF-8 keeps its bytes in both readers.
    let bad = [0x91, 0xa2, 0xff, 0xfe];
    same_as_rmpv(&bad);
    match decode_value(&bad).unwrap() {
        Value::Array(a) => match &a[0] {
            Value::String(s) => assert!(s.as_str().is_none() && s.as_bytes() == [0xff, 0xfe], "{s:?}"),
            other => panic!("expected a str, got {other:?}"),
        },
        other => panic!("expected a list, got {other:?}"),
    }
}

#[test]
fn client_encoding_decodes_to_the_same_examples() {
    use starvla_core::example::{Example, Matrix, RgbImage};
    let img = |s: u8| RgbImage::new(5, 3, (0..45u8).map(|i| i.wrapping_mul(s)).collect()).unwrap();
    let exs = vec![
        Example::new(vec![img(3), img(7)], "pick up the block").with_state(Matrix::new(1, 3, vec![0.5, -1.0, 2.0]).unwrap()),
        Example::new(vec![img(11), img(13)], "touch the left side"),
    ];
    let bytes = starvla_serve::protocol::encode_infer(&rmpv::Value::from(42), &exs, Some("franka"));
    let Request::Infer(r) = decode_request(&bytes).unwrap() else { panic!("not an inference request") };
    assert_eq!(r.request_id, rmpv::Value::from(42));
    assert_eq!(r.unnorm_key.as_deref(), Some("franka"));
    assert_eq!(r.examples, exs);
}
