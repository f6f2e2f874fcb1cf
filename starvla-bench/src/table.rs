//! One table from our JSON lines and the PyTorch reference's (`benches/torch_vla_bench.py`), with
//! the ratios the performance goals are stated in.

use std::fmt::Write;
use std::path::Path;

use serde_json::Value;
use starvla_core::{Error, Result};

fn lines(path: &Path) -> Result<Vec<Value>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    text.lines()
        .filter(|l| l.trim_start().starts_with('{'))
        .map(|l| serde_json::from_str(l).map_err(|e| Error::Input(format!("{}: {e}", path.display()))))
        .collect()
}

fn f(v: &Value) -> Option<f64> {
    v.as_f64()
}

fn cell(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// The markdown table.
pub fn render(ours: &Path, torch: &Path) -> Result<String> {
    let (ours, torch) = (lines(ours)?, lines(torch)?);
    let env = |rows: &[Value]| rows.iter().find(|r| r["bench"] == "env").cloned().unwrap_or(Value::Null);
    let mut s = String::new();
    let _ = writeln!(s, "ours: {} ({}); torch: {} ({})", env(&ours)["gpu"], env(&ours)["backend"], env(&torch)["gpu"], env(&torch)["torch"]);
    let _ = writeln!(
        s,
        "\n| framework | batch | ours samples/s | torch samples/s | ratio | ours peak MiB | torch peak MiB | ours predict ms (b1/b8) | torch predict ms (b1/b8) | ratio b1 | prefill b1 ms ours/torch |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    // Each attempt of ours: its plan row and, when it finished, its result row (a plan with no
    // result is a run that died, e.g. out of GPU memory: its log says why).
    let same = |a: &Value, b: &Value| a["framework"] == b["framework"] && a["variant"] == b["variant"];
    let mut attempts: Vec<(&Value, Option<&Value>)> = Vec::new();
    for r in &ours {
        if r["bench"] == "vla_plan" {
            attempts.push((r, None));
        } else if r["bench"] == "vla_train" {
            match attempts.last_mut() {
                Some((plan, done @ None)) if same(plan, r) => *done = Some(r),
                _ => attempts.push((r, Some(r))),
            }
        }
    }
    let mut split = String::new();
    for (plan, result) in attempts {
        let failed = Value::Null;
        let o = result.unwrap_or(&failed);
        let t = torch.iter().find(|r| r["bench"] == "vla_train" && same(r, plan));
        let tv = |k: &str| t.and_then(|t| f(&t[k]));
        let mut name = match plan["variant"].as_str() {
            Some(v) => format!("{} ({v})", plan["framework"].as_str().unwrap_or("?")),
            None => plan["framework"].as_str().unwrap_or("?").to_string(),
        };
        // Our run with activation checkpointing, beside PyTorch's without.
        if plan["backend"].as_str().is_some_and(|b| b.contains("BalancedCheckpointing")) {
            name.push_str(" +ckpt");
        }
        if result.is_none() {
            name.push_str(" (ours failed: see its log)");
        }
        if let Some(n) = o["panics"].as_u64().filter(|&n| n > 0) {
            let _ = write!(name, " ({n} panics during the run: not trustworthy)");
        }
        let ratio = |a: Option<f64>, b: Option<f64>| a.zip(b).map(|(a, b)| a / b);
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} | {} | {} | {} | {}/{} | {}/{} | {} | {}/{} |",
            plan["batch"],
            cell(f(&o["samples_per_s"]), 2),
            cell(tv("samples_per_s"), 2),
            cell(ratio(f(&o["samples_per_s"]), tv("samples_per_s")), 2),
            cell(f(&o["peak_gpu_mib"]), 0),
            cell(tv("peak_gpu_mib"), 0),
            cell(f(&o["predict_ms_bs1"]), 1),
            cell(f(&o["predict_ms_bs8"]), 1),
            cell(tv("predict_ms_bs1"), 1),
            cell(tv("predict_ms_bs8"), 1),
            cell(ratio(f(&o["predict_ms_bs1"]), tv("predict_ms_bs1")), 2),
            cell(f(&o["prefill_ms_bs1"]), 1),
            cell(tv("prefill_ms_bs1"), 1),
        );
        // Where a step's time went, when both sides measured it.
        let keys = ["forward_s_median", "forward_queued_s_median", "forward_backward_s_median", "optimizer_s_median", "grad_norm_s_median"];
        if keys.iter().any(|k| f(&o[*k]).is_some()) {
            let cells: Vec<String> = keys.iter().map(|k| format!("{} / {}", cell(f(&o[*k]), 3), cell(tv(k), 3))).collect();
            let _ = writeln!(split, "| {name} | {} |", cells.join(" | "));
        }
    }
    if !split.is_empty() {
        let _ = writeln!(
            s,
            "\nOf a training step, ours / torch (s, medians): the forward pass without a graph (and the host's time to queue it), forward + backward, the optimizer step, and of it the gradient norm\n"
        );
        let _ = writeln!(s, "| framework | forward | forward queued | forward + backward | optimizer | gradient norm |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        s.push_str(&split);
    }
    let gemms: Vec<&Value> = ours.iter().filter(|r| r["bench"] == "gemm").collect();
    if !gemms.is_empty() {
        let _ = writeln!(s, "\n| GEMM | M x K x N | product | ours TFLOP/s | torch TFLOP/s | ratio |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for o in gemms {
            let t = torch.iter().find(|r| {
                r["bench"] == "gemm" && r["name"] == o["name"] && r["m"] == o["m"] && r["k"] == o["k"] && r["n"] == o["n"] && r["product"] == o["product"]
            });
            let tt = t.and_then(|t| f(&t["tflops"]));
            let _ = writeln!(
                s,
                "| {} | {}x{}x{} | {} | {} | {} | {} |",
                o["name"].as_str().unwrap_or("?"),
                o["m"],
                o["k"],
                o["n"],
                o["product"].as_str().unwrap_or("?"),
                cell(f(&o["tflops"]), 0),
                cell(tt, 0),
                cell(f(&o["tflops"]).zip(tt).map(|(a, b)| a / b), 2)
            );
        }
    }
    Ok(s)
}
