//! The `starvla-vlm` binary on the fixture snapshots of every Qwen-VL family: `--json` ids and
//! greedy tokens agree with transformers' and `--dump-hidden` writes every hidden state plus the
//! input ids.

use std::path::Path;
use std::process::Command;

use starvla_core::tensor_io::TensorSource;

#[test]
fn json_and_dump_hidden() {
    check("qwen3_vl");
}

#[test]
fn json_and_dump_hidden_on_qwen2_5_vl() {
    check("qwen2_5_vl");
}

#[test]
fn json_and_dump_hidden_on_qwen3_5() {
    check("qwen3_5");
}

/// Both fixture folders' second prompt is this one: the 128x128 image and the text below.
fn check(family: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    let fx = root.join(family);
    let tmp = tempfile::tempdir().unwrap();
    let dump = tmp.path().join("hidden.safetensors");
    let out = Command::new(env!("CARGO_BIN_EXE_starvla-vlm"))
        .arg("--model")
        .arg(fx.join("model_a"))
        .arg("--image")
        .arg(root.join("qwen3_vl/img_128x128.png"))
        .args(["--prompt", "Put the bowl on the plate.", "--max-new-tokens", "5", "--json"])
        .arg("--dump-hidden")
        .arg(&dump)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ids: Vec<i64> = v["input_ids"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
    assert_eq!(v["generated_ids"].as_array().unwrap().len(), 5);
    assert!(v["text"].is_string());
    // The second fixture prompt is this very prompt; its reference ids end the padded row.
    let r = TensorSource::from_file(&fx.join("ref_a.safetensors")).unwrap();
    let t = r.get("input_ids").unwrap();
    let reference: Vec<i64> = t.data.iter::<i64>().skip(t.shape[1]).collect();
    assert_eq!(&reference[reference.len() - ids.len()..], &ids[..]);
    let gen_ref: Vec<i64> = r.get("generated_ids").unwrap().data.iter::<i64>().skip(16).take(5).collect();
    let generated: Vec<i64> = v["generated_ids"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
    assert_eq!(generated, gen_ref, "unpadded greedy tokens equal the padded batch's");

    let d = TensorSource::from_file(&dump).unwrap();
    for i in 0..=3 {
        let h = d.get(&format!("hidden.{i}")).unwrap_or_else(|| panic!("hidden.{i} missing"));
        assert_eq!(h.shape, vec![1, ids.len(), 64]);
    }
    assert_eq!(d.get("input_ids").unwrap().shape, vec![1, ids.len()]);

    let bad =
        Command::new(env!("CARGO_BIN_EXE_starvla-vlm")).arg("--model").arg(fx.join("model_a")).args(["--prompt", "x", "--backend", "cuda"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not compiled in"));
}
