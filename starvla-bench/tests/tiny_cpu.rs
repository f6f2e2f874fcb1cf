//! The benchmark binary on the CPU with the tiny Qwen3-VL (what CI runs): every framework trains,
//! answers, and reports finite figures and the workload the PyTorch reference replays.

use std::process::Command;

fn bench(args: &[&str]) -> Vec<serde_json::Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_starvla-bench")).args(args).output().expect("run starvla-bench");
    assert!(out.status.success(), "starvla-bench {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"))).collect()
}

#[test]
fn every_framework_trains_and_answers_on_the_tiny_model() {
    let rows =
        bench(&["vla", "--backend", "cpu", "--size", "tiny", "--batch", "2", "--steps", "2", "--warmup", "1", "--infer-runs", "1", "--infer-batches", "1,2"]);
    let env = &rows[0];
    assert_eq!(env["bench"], "env");
    assert_eq!(env["qwen_config"]["text_config"]["hidden_size"], 64);
    let frameworks: Vec<&str> = rows.iter().filter(|r| r["bench"] == "vla_train").map(|r| r["framework"].as_str().unwrap()).collect();
    assert_eq!(frameworks, ["QwenGR00T", "QwenOFT", "QwenPI", "QwenFast"]);
    // Each run announces itself before it trains (the PyTorch reference replays the plan).
    let plans: Vec<&str> = rows.iter().filter(|r| r["bench"] == "vla_plan").map(|r| r["framework"].as_str().unwrap()).collect();
    assert_eq!(plans, frameworks);
    for r in rows.iter().filter(|r| r["bench"] == "vla_train") {
        let name = r["framework"].as_str().unwrap();
        let rate = r["samples_per_s"].as_f64().unwrap();
        assert!(rate.is_finite() && rate > 0.0, "{name}: samples/s {rate}");
        for l in r["loss_first_last"].as_array().unwrap() {
            assert!(l.as_f64().unwrap().is_finite(), "{name}: loss {l}");
        }
        assert!(r["trainable_params"].as_u64().unwrap() > 0);
        // The step split: its forward pass, its forward + backward passes,
        let (fwd, fwd_bwd) = (r["forward_s_median"].as_f64().unwrap(), r["forward_backward_s_median"].as_f64().unwrap());
        assert!(fwd > 0.0 && fwd_bwd > 0.0 && fwd.is_finite() && fwd_bwd.is_finite(), "{name}: forward {fwd} s, forward + backward {fwd_bwd} s");
        // Of the forward, the host's time to queue it (all of it on the CPU backend, at most).
        let queued = r["forward_queued_s_median"].as_f64().unwrap();
        assert!(queued > 0.0 && queued <= fwd, "{name}: forward queued in {queued} s of {fwd} s");
        // And the optimizer step timed alone, the gradient norm within it.
        let (opt, norm) = (r["optimizer_s_median"].as_f64().unwrap(), r["grad_norm_s_median"].as_f64().unwrap());
        assert!(opt > 0.0 && norm > 0.0 && opt.is_finite() && norm.is_finite(), "{name}: optimizer {opt} s, gradient norm {norm} s");
        if name == "QwenFast" {
            continue;
        }
        for b in [1, 2] {
            let ms = r[format!("predict_ms_bs{b}")].as_f64().unwrap();
            assert!(ms.is_finite() && ms > 0.0, "{name}: predict {ms} ms");
        }
        // What the PyTorch reference needs to replay the same batch.
        let w = &r["workload"];
        let ids = w["input_ids"].as_array().unwrap();
        assert_eq!(ids.len(), 2);
        assert_eq!(ids[0].as_array().unwrap().len() as u64, r["seq_len"].as_u64().unwrap());
        assert_eq!(w["image_grid_thw"].as_array().unwrap().len(), 4, "two views per example");
        if name == "QwenOFT" {
            let pos = w["named_positions"].as_object().unwrap().values().next().unwrap();
            assert_eq!(pos[0].as_array().unwrap().len(), 8, "one placeholder per action step");
        }
    }
}

#[test]
fn gemm_table_covers_every_projection_and_product() {
    let rows = bench(&["gemm", "--backend", "cpu", "--size", "tiny", "--batch", "2", "--gemm-reps", "1"]);
    let gemms: Vec<_> = rows.iter().filter(|r| r["bench"] == "gemm").collect();
    assert_eq!(gemms.len(), 8 * 2 * 3, "8 projections x 2 token counts x 3 products");
    assert!(gemms.iter().all(|g| g["tflops"].as_f64().unwrap() > 0.0));
}
