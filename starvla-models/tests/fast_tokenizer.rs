//! The FAST action tokenizer against scipy and the Python FAST processor
//! (fixtures/qwen_frameworks/make_fixtures.py): DCT parity, token-for-token agreement with a
//! directory the Python code wrote, the same BPE when fitted here, the quantisation bound, and
//! named errors for malformed sequences.

use std::path::{Path, PathBuf};

use starvla_core::Matrix;
use starvla_models::heads::fast::FastTokenizer;
use starvla_models::heads::fast::dct::{dct_ortho, idct_ortho};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/qwen_frameworks")
}

fn meta() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join("meta.json")).unwrap()).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn chunks(v: &serde_json::Value, t: usize, d: usize) -> Vec<Matrix> {
    floats(v).chunks(t * d).map(|c| Matrix::new(t, d, c.iter().map(|&x| x as f32).collect()).unwrap()).collect()
}

fn python_tokens(m: &serde_json::Value) -> Vec<Vec<u32>> {
    m["fast"]["test_tokens"].as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect()).collect()
}

#[test]
fn dct_and_inverse_match_scipy_ortho() {
    let m = meta();
    let mut worst = 0f64;
    for case in m["dct"].as_array().unwrap() {
        let t = case["shape"][0].as_u64().unwrap() as usize;
        let d = case["shape"][1].as_u64().unwrap() as usize;
        let x = floats(&case["x"]);
        for (ours, reference) in [(dct_ortho(&x, t, d), floats(&case["dct"])), (idct_ortho(&x, t, d), floats(&case["idct"]))] {
            for (a, b) in ours.iter().zip(&reference) {
                worst = worst.max((a - b).abs());
            }
        }
    }
    println!("DCT/IDCT vs scipy.fft (norm=ortho): max abs difference {worst:.2e}");
    assert!(worst < 1e-6, "max difference {worst}");
}

#[test]
fn python_written_directory_gives_the_same_tokens_and_actions() {
    let m = meta();
    let (t, d) = (8, 3);
    let tok = FastTokenizer::from_dir(&fixtures().join("fast_tokenizer"), t, d).unwrap();
    assert_eq!(tok.min_token, m["fast"]["min_token"].as_i64().unwrap());
    assert_eq!(tok.scale, 10.0);
    let expected = python_tokens(&m);
    let test = chunks(&m["fast"]["test"], t, d);
    let decoded_ref = floats(&m["fast"]["test_decoded"]);
    for (i, (chunk, want)) in test.iter().zip(&expected).enumerate() {
        assert_eq!(&tok.encode(chunk).unwrap(), want, "tokens of test chunk {i}");
        let back = tok.decode(want).unwrap();
        for (j, v) in back.as_slice().iter().enumerate() {
            let r = decoded_ref[i * t * d + j];
            assert!((*v as f64 - r).abs() < 1e-6, "chunk {i} value {j}: {v} vs {r}");
        }
    }
}

#[test]
fn fitting_here_reproduces_the_python_bpe() {
    let m = meta();
    let (t, d) = (8, 3);
    let train = chunks(&m["fast"]["train"], t, d);
    let tok = FastTokenizer::fit(&train, 10.0, 256).unwrap();
    assert_eq!(tok.min_token, m["fast"]["min_token"].as_i64().unwrap());
    assert_eq!(tok.bpe_vocab_size() as u64, m["fast"]["bpe_vocab_size"].as_u64().unwrap());
    let test = chunks(&m["fast"]["test"], t, d);
    for (i, (chunk, want)) in test.iter().zip(&python_tokens(&m)).enumerate() {
        assert_eq!(&tok.encode(chunk).unwrap(), want, "tokens of test chunk {i}");
    }
    // Saved and loaded back, it still agrees.
    let dir = tempfile::tempdir().unwrap();
    tok.save(dir.path()).unwrap();
    let again = FastTokenizer::from_dir(dir.path(), t, d).unwrap();
    for chunk in &test {
        assert_eq!(again.encode(chunk).unwrap(), tok.encode(chunk).unwrap());
    }
}

#[test]
fn encode_then_decode_stays_within_the_quantisation_bound() {
    let m = meta();
    let (t, d) = (8, 3);
    let tok = FastTokenizer::fit(&chunks(&m["fast"]["train"], t, d), 10.0, 256).unwrap();
    let bound = tok.quantisation_bound();
    let mut worst = 0f64;
    for chunk in chunks(&m["fast"]["test"], t, d).iter().chain(&chunks(&m["fast"]["train"], t, d)[..50]) {
        let back = tok.decode(&tok.encode(chunk).unwrap()).unwrap();
        for (a, b) in back.as_slice().iter().zip(chunk.as_slice()) {
            worst = worst.max((a - b).abs() as f64);
        }
    }
    println!("FAST round trip: max abs error {worst:.4} (bound 0.5/scale*sqrt(T) = {bound:.4})");
    assert!(worst <= bound + 1e-6, "error {worst} above the bound {bound}");
}

#[test]
fn malformed_sequences_are_named_errors() {
    let m = meta();
    let tok = FastTokenizer::from_dir(&fixtures().join("fast_tokenizer"), 8, 3).unwrap();
    let good = python_tokens(&m)[0].clone();
    let short = tok.decode(&good[..good.len() - 1]).unwrap_err().to_string();
    assert!(short.contains("FAST decode") && short.contains("a [8, 3] chunk needs 24"), "{short}");
    let empty = tok.decode(&[]).unwrap_err().to_string();
    assert!(empty.contains("0 DCT coefficients"), "{empty}");
    let mut long = good.clone();
    long.extend_from_slice(&good);
    assert!(tok.decode(&long).unwrap_err().to_string().contains("48 DCT coefficients"));
    let oov = tok.decode(&[5000]).unwrap_err().to_string();
    assert!(oov.contains("outside the BPE vocabulary"), "{oov}");
    // Wrong chunk shapes and model/tokenizer mismatches are named too.
    let err = tok.encode(&Matrix::zeros(4, 3)).unwrap_err().to_string();
    assert!(err.contains("the tokenizer takes [8, 3]"), "{err}");
    let err = FastTokenizer::from_dir(&fixtures().join("fast_tokenizer"), 16, 3).unwrap_err().to_string();
    assert!(err.contains("time_horizon") && err.contains("processor_config.json"), "{err}");
    let err = FastTokenizer::from_dir(Path::new("/nonexistent/fast"), 8, 3).unwrap_err().to_string();
    assert!(err.contains("no processor_config.json"), "{err}");
}

#[test]
fn fit_rejects_a_range_wider_than_the_vocabulary() {
    let wide = vec![Matrix::new(2, 1, vec![-30.0, 30.0]).unwrap()];
    let err = FastTokenizer::fit(&wide, 10.0, 64).unwrap_err().to_string();
    assert!(err.contains("too small for the range"), "{err}");
}

/// The generation constraint: every answer it allows decodes to one chunk, the Python
/// processor's own answers are allowed token by token, and a broken prefix is named.
#[test]
fn length_constraint_allows_exactly_the_answers_that_decode_to_a_chunk() {
    let m = meta();
    let tok = FastTokenizer::from_dir(&fixtures().join("fast_tokenizer"), 8, 3).unwrap();
    let c = tok.length_constraint().unwrap();
    for answer in python_tokens(&m) {
        for k in 0..answer.len() {
            let (ids, can_end) = c.allowed(&answer[..k]).unwrap();
            assert!(ids.contains(&answer[k]) && !can_end, "prefix {k} of {answer:?}");
        }
        assert_eq!(c.allowed(&answer).unwrap(), (vec![], true));
    }
    // Random walks through the allowed tokens (an untrained model's answers) always decode.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut lengths = Vec::new();
    for _ in 0..200 {
        let mut answer = Vec::new();
        loop {
            let (ids, can_end) = c.allowed(&answer).unwrap();
            if can_end {
                break;
            }
            assert!(!ids.is_empty(), "dead end after {answer:?}");
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            answer.push(ids[(state >> 33) as usize % ids.len()]);
            assert!(answer.len() <= c.max_tokens(), "{answer:?}");
        }
        let chunk = tok.decode(&answer).unwrap_or_else(|e| panic!("{answer:?}: {e}"));
        assert_eq!(chunk.shape(), [8, 3]);
        lengths.push(answer.len());
    }
    println!("200 constrained random answers decode; token counts {}..{}", lengths.iter().min().unwrap(), lengths.iter().max().unwrap());
    // A prefix that already breaks the chunk is an error, not an empty choice.
    let mut long = python_tokens(&m)[0].clone();
    long.extend(python_tokens(&m)[0].clone());
    let err = c.allowed(&long).unwrap_err().to_string();
    assert!(err.contains("does not continue the answer"), "{err}");
}
