//! `starvla-bench table`: our rows and PyTorch's paired into one markdown table.

use std::path::Path;
use std::process::Command;

fn table(ours: &Path, torch: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_starvla-bench"))
        .args(["table", "--ours"])
        .arg(ours)
        .arg("--torch")
        .arg(torch)
        .output()
        .expect("run starvla-bench table");
    assert!(out.status.success(), "starvla-bench table failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// A finished run of ours gets its ratio; one that died after its plan row still shows
/// PyTorch's figure, marked as failed on our side.
#[test]
fn failed_runs_keep_their_pytorch_row() {
    let dir = tempfile::tempdir().unwrap();
    let (ours, torch) = (dir.path().join("ours.jsonl"), dir.path().join("torch.jsonl"));
    let plan = |fw: &str| format!(r#"{{"bench":"vla_plan","framework":"{fw}","variant":null,"batch":8,"backend":"x"}}"#);
    let done = r#"{"bench":"vla_train","framework":"QwenOFT","variant":null,"batch":8,"samples_per_s":20.0,"backend":"x"}"#;
    std::fs::write(&ours, [plan("QwenOFT"), done.to_string(), plan("QwenGR00T")].join("\n")).unwrap();
    let t = |fw: &str| format!(r#"{{"bench":"vla_train","framework":"{fw}","variant":null,"batch":8,"samples_per_s":10.0}}"#);
    std::fs::write(&torch, [t("QwenOFT"), t("QwenGR00T")].join("\n")).unwrap();
    let table = table(&ours, &torch);
    let row = |fw: &str| table.lines().find(|l| l.starts_with(&format!("| {fw}"))).unwrap().to_string();
    assert!(row("QwenOFT").contains("| 20.00 | 10.00 | 2.00 |"), "{table}");
    assert!(row("QwenGR00T").contains("ours failed") && row("QwenGR00T").contains("| - | 10.00 | - |"), "{table}");
    assert!(!table.contains("Of a training step"), "no split measured, no split table: {table}");
}

/// The step split pairs our phases with PyTorch's, a dash where one side has none.
#[test]
fn step_split_pairs_both_sides() {
    let dir = tempfile::tempdir().unwrap();
    let (ours, torch) = (dir.path().join("ours.jsonl"), dir.path().join("torch.jsonl"));
    let o = r#"{"bench":"vla_train","framework":"QwenOFT","variant":"recompute","batch":8,"samples_per_s":8.0,"backend":"x","forward_s_median":0.25,"forward_queued_s_median":0.2,"forward_backward_s_median":0.79,"optimizer_s_median":0.2,"grad_norm_s_median":0.1}"#;
    let t = r#"{"bench":"vla_train","framework":"QwenOFT","variant":"recompute","batch":8,"samples_per_s":14.0,"forward_s_median":0.125,"forward_backward_s_median":0.574,"optimizer_s_median":0.054}"#;
    std::fs::write(&ours, o).unwrap();
    std::fs::write(&torch, t).unwrap();
    let table = table(&ours, &torch);
    let line = table.lines().filter(|l| l.starts_with("| QwenOFT (recompute)")).nth(1).unwrap_or_default().to_string();
    assert_eq!(line, "| QwenOFT (recompute) | 0.250 / 0.125 | 0.200 / - | 0.790 / 0.574 | 0.200 / 0.054 | 0.100 / - |", "{table}");
}

/// A run during which anything panicked (cubecl's device thread on a failed allocation) is
/// marked as untrustworthy; one without panics is not.
#[test]
fn runs_with_panics_are_marked() {
    let dir = tempfile::tempdir().unwrap();
    let (ours, torch) = (dir.path().join("ours.jsonl"), dir.path().join("torch.jsonl"));
    let row = |fw: &str, panics: usize| {
        format!(r#"{{"bench":"vla_train","framework":"{fw}","variant":null,"batch":8,"samples_per_s":20.0,"backend":"x","panics":{panics}}}"#)
    };
    std::fs::write(&ours, [row("QwenFast", 2619), row("QwenOFT", 0)].join("\n")).unwrap();
    std::fs::write(&torch, "").unwrap();
    let table = table(&ours, &torch);
    let line = |fw: &str| table.lines().find(|l| l.starts_with(&format!("| {fw}"))).unwrap().to_string();
    assert!(line("QwenFast").contains("2619 panics during the run: not trustworthy"), "{table}");
    assert!(!line("QwenOFT").contains("panics"), "{table}");
}
