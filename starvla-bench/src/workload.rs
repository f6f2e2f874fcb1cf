//! What every benchmark runs on: a Qwen3-VL architecture as an HF snapshot directory with random
//! weights (the 4B and 2B sizes of StarVLA's backbones, or the tiny test model), the shipped
//! framework configs with only the snapshot, batch size and precision changed, and a batch of raw
//! examples as a robot sends them (two camera views, an instruction, the state, the chunk).

use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use starvla_core::config::{TrainConfig, parse_override_args};
use starvla_core::{Error, Example, Matrix, Result, RgbImage};

/// The shipped configs the bench trains, by framework name (read as users get them).
pub const FRAMEWORK_CONFIGS: [(&str, &str); 4] = [
    ("QwenGR00T", include_str!("../../configs/qwen_gr00t.yaml")),
    ("QwenOFT", include_str!("../../configs/qwen_oft.yaml")),
    ("QwenPI", include_str!("../../configs/qwen_pi.yaml")),
    ("QwenFast", include_str!("../../configs/qwen_fast.yaml")),
];

const TINY_CONFIG: &str = include_str!("../../fixtures/qwen3_vl/model_a/config.json");
const TOKENIZER: &str = include_str!("../../fixtures/qwen3_vl/tokenizer/tokenizer.json");
const CHAT_TEMPLATE: &str = include_str!("../../fixtures/qwen3_vl/tokenizer/chat_template.jinja");
const PROCESSOR: &str = include_str!("../../fixtures/qwen3_vl/model_a/processor_config.json");

/// Qwen2 tokenizer ids of `<|endoftext|>` .. `<|video_pad|>` (the fixture tokenizer holds the same
/// 14 special tokens in the same order from id 420).
const QWEN_SPECIAL_BASE: u64 = 151_643;
const FIXTURE_SPECIAL_BASE: u64 = 420;

/// A backbone size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// Qwen3-VL-4B (StarVLA's default backbone).
    B4,
    /// Qwen3-VL-2B.
    B2,
    /// Qwen2.5-VL-3B (StarVLA's Qwen2.5-VL backbone: its OXE and MetaWorld runs).
    Qwen25B3,
    /// The tiny random test model (CPU, CI).
    Tiny,
}

impl Size {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "4b" | "4B" => Ok(Self::B4),
            "2b" | "2B" => Ok(Self::B2),
            "tiny" => Ok(Self::Tiny),
            "2.5-3b" | "qwen2.5-3b" => Ok(Self::Qwen25B3),
            other => Err(Error::config("command line", "--size", format!("`{other}`: expected 4b, 2b, 2.5-3b or tiny"))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::B4 => "Qwen3-VL-4B",
            Self::B2 => "Qwen3-VL-2B",
            Self::Qwen25B3 => "Qwen2.5-VL-3B",
            Self::Tiny => "tiny",
        }
    }

    /// The snapshot's `config.json`.
    pub fn config_json(self) -> Value {
        let mut c: Value = match self {
            Self::Tiny => serde_json::from_str(TINY_CONFIG).expect("fixture config"),
            Self::Qwen25B3 => {
                // The released hub file in the nested layout (text_config, vision_config) that the
                // GEMM table and the PyTorch reference read; it loads the same.
                let hub = serde_json::from_str(starvla_models::qwen2_5_vl::config::QWEN2_5_VL_3B_CONFIG).expect("3B preset");
                let mut c = starvla_models::qwen2_5_vl::config::normalize(hub, "Qwen2.5-VL-3B").expect("3B preset normalises");
                let t = &mut c["text_config"];
                let hd = t["hidden_size"].as_u64().unwrap_or(0) / t["num_attention_heads"].as_u64().unwrap_or(1);
                t["head_dim"] = json!(hd);
                c
            }
            _ => serde_json::from_str(starvla_models::qwen3_vl::config::QWEN3_VL_4B_CONFIG).expect("4B preset"),
        };
        if self == Self::B2 {
            // Qwen3-VL-2B: the same vision tower, a 2048-wide 28-layer LLM.
            let t = &mut c["text_config"];
            t["hidden_size"] = json!(2048);
            t["intermediate_size"] = json!(6144);
            t["num_hidden_layers"] = json!(28);
            t["num_attention_heads"] = json!(16);
            t["num_key_value_heads"] = json!(8);
            c["vision_config"]["out_hidden_size"] = json!(2048);
        }
        c
    }
}

/// The processor settings: the fixture's for the tiny model; Qwen3-VL's own pixel bounds
/// (`shortest_edge` 65536, `longest_edge` 16777216) for the real sizes, so a 224x224 view becomes
/// 256x256 (64 visual tokens) as StarVLA's processor makes it.
fn processor_config(size: Size) -> String {
    let mut p: Value = serde_json::from_str(PROCESSOR).expect("fixture processor");
    match size {
        Size::Tiny => {}
        // Qwen2.5-VL's released processor: a 224x224 view stays 224x224 (16x16 patches of 14,
        // 64 visual tokens).
        Size::Qwen25B3 => {
            use starvla_models::qwen3_vl::{config::Family, processor::ImageProcessorConfig};
            let c = ImageProcessorConfig::for_family(Family::Qwen2_5Vl);
            let ip = &mut p["image_processor"];
            ip["patch_size"] = json!(c.patch_size);
            ip["image_mean"] = json!(c.image_mean);
            ip["image_std"] = json!(c.image_std);
            ip["size"] = json!({"shortest_edge": c.min_pixels, "longest_edge": c.max_pixels});
        }
        _ => p["image_processor"]["size"] = json!({"shortest_edge": 65536, "longest_edge": 16777216}),
    }
    serde_json::to_string_pretty(&p).expect("json")
}

/// Writes an HF snapshot directory for `size` (config, tokenizer, chat template, processor; no
/// weights: frameworks build it with `random_init`).
pub fn write_snapshot(size: Size, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut tokenizer: Value = serde_json::from_str(TOKENIZER).expect("fixture tokenizer");
    if size != Size::Tiny {
        // The special tokens at the ids the real Qwen tokenizer gives them, so the config's
        // `image_token_id` etc. (151655, ...) are the tokens the prompt carries. The tokenizers
        // crate numbers added tokens after the model's vocabulary (whatever ids the file names),
        // so the vocabulary is padded up to the first special id with entries no text produces
        // (private-use characters, which the byte-level pre-tokenizer never emits).
        let vocab = tokenizer["model"]["vocab"].as_object_mut().expect("model.vocab");
        for id in FIXTURE_SPECIAL_BASE..QWEN_SPECIAL_BASE {
            vocab.insert(format!("\u{e000}{id}"), json!(id));
        }
        for t in tokenizer["added_tokens"].as_array_mut().expect("added_tokens") {
            let id = t["id"].as_u64().expect("id");
            t["id"] = json!(id - FIXTURE_SPECIAL_BASE + QWEN_SPECIAL_BASE);
        }
    }
    let files = [
        ("config.json", serde_json::to_string_pretty(&size.config_json()).expect("json")),
        ("tokenizer.json", serde_json::to_string(&tokenizer).expect("json")),
        ("chat_template.jinja", CHAT_TEMPLATE.to_string()),
        ("processor_config.json", processor_config(size)),
    ];
    for (name, text) in files {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| Error::io(&p, e))?;
    }
    Ok(())
}

/// The shipped config of `framework` with the bench's changes: the snapshot as `base_vlm`, random
/// weights, the batch size, and bf16 only where the backend has it.
pub fn framework_config(framework: &str, snapshot: &Path, batch: usize, bf16: bool, extra: &[String]) -> Result<TrainConfig> {
    let (_, yaml) = FRAMEWORK_CONFIGS
        .iter()
        .find(|(n, _)| *n == framework)
        .ok_or_else(|| Error::config("command line", "--frameworks", format!("`{framework}` is not one the bench runs")))?;
    let mut args = vec![
        "--framework.qwenvl.base_vlm".to_string(),
        snapshot.display().to_string(),
        "--framework.qwenvl.random_init".into(),
        "true".into(),
        "--framework.qwenvl.use_bf16".into(),
        bf16.to_string(),
        "--datasets.vla_data.per_device_batch_size".into(),
        batch.to_string(),
    ];
    args.extend(extra.iter().cloned());
    let overrides = parse_override_args(&args)?;
    TrainConfig::from_yaml_with_overrides(yaml, &format!("configs/{framework} (embedded)"), &overrides)
}

/// Head sizes for the tiny backbone (CPU runs of the bench itself; GR00T's DiT-B is 131 M
/// parameters whatever the backbone).
pub fn tiny_head_overrides(framework: &str) -> Vec<String> {
    let dit = "--framework.action_model.diffusion_model_cfg";
    let v: Vec<String> = match framework {
        "QwenGR00T" => vec![
            format!("{dit}.num_attention_heads"),
            "2".into(),
            format!("{dit}.attention_head_dim"),
            "16".into(),
            format!("{dit}.num_layers"),
            "2".into(),
            format!("{dit}.output_dim"),
            "32".into(),
            "--framework.action_model.hidden_size".into(),
            "32".into(),
        ],
        "QwenPI" => vec![format!("{dit}.attention_head_dim"), "16".into(), "--framework.action_model.hidden_size".into(), "32".into()],
        "QwenOFT" => vec!["--framework.action_model.action_hidden_dim".into(), "64".into()],
        _ => Vec::new(),
    };
    v
}

/// A deterministic stream of numbers in [0, 1) for image pixels and actions (never zeros: timing
/// on zeros flatters some kernels).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// The instruction of every example: 30 tokens with the bench tokenizer.
pub const INSTRUCTION: &str = "pick up the red block and put it in the bowl";

/// `batch` examples: `views` RGB images of `side`x`side`, the instruction, a `[1, state_dim]`
/// state and an `[horizon, action_dim]` chunk in [-1, 1].
pub fn examples(batch: usize, views: usize, side: usize, state_dim: usize, horizon: usize, action_dim: usize, seed: u64) -> Result<Vec<Example>> {
    let mut rng = Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 1);
    (0..batch)
        .map(|_| {
            let images = (0..views)
                .map(|_| RgbImage::new(side, side, (0..side * side * 3).map(|_| (rng.next() * 255.0) as u8).collect()))
                .collect::<Result<Vec<_>>>()?;
            let state = Matrix::new(1, state_dim, (0..state_dim).map(|_| rng.next() * 2.0 - 1.0).collect())?;
            let action = Matrix::new(horizon, action_dim, (0..horizon * action_dim).map(|_| rng.next() * 2.0 - 1.0).collect())?;
            Ok(Example::new(images, INSTRUCTION).with_state(state).with_action(action))
        })
        .collect()
}

/// A temporary snapshot directory that lives as long as the value.
pub struct Snapshot {
    _dir: tempfile::TempDir,
    pub path: PathBuf,
}

impl Snapshot {
    pub fn new(size: Size) -> Result<Self> {
        let dir = tempfile::tempdir().map_err(|e| Error::io("temporary directory", e))?;
        let path = dir.path().join(size.name());
        write_snapshot(size, &path)?;
        Ok(Self { _dir: dir, path })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use starvla_models::qwen3_vl::chat::{IMAGE_PAD, QwenTokenizer};

    /// The 4B and 2B snapshots carry the real Qwen special ids (151643..), and the tokenizer
    /// gives `<|image_pad|>` the id their config names, in a prompt too.
    #[test]
    fn snapshot_tokenizers_match_their_configs() {
        for size in [Size::B4, Size::B2, Size::Qwen25B3, Size::Tiny] {
            let snap = Snapshot::new(size).unwrap();
            let tok = QwenTokenizer::from_dir(&snap.path).unwrap();
            let config = starvla_models::qwen3_vl::config::Qwen3VlConfig::from_dir(&snap.path).unwrap();
            tok.check_vision_ids(&config, &snap.path).unwrap();
            let ids = tok.encode(&format!("<|vision_start|>{IMAGE_PAD}{IMAGE_PAD}<|vision_end|>pick")).unwrap();
            let pads = ids.iter().filter(|&&i| i == config.image_token_id).count();
            assert_eq!(pads, 2, "{size:?}: {ids:?}");
            if size != Size::Tiny {
                assert_eq!(config.image_token_id, 151_655);
            }
        }
    }

    /// The Qwen2.5-VL-3B snapshot is that family, with its processor: a 224x224 view gives 16x16
    /// patches of 14 (64 visual tokens).
    #[test]
    fn qwen2_5_vl_snapshot_is_that_family() {
        use starvla_models::qwen3_vl::config::{Family, Qwen3VlConfig};
        use starvla_models::qwen3_vl::processor::{ImageProcessor, ImageProcessorConfig};
        let snap = Snapshot::new(Size::Qwen25B3).unwrap();
        let config = Qwen3VlConfig::from_dir(&snap.path).unwrap();
        assert_eq!(config.family, Family::Qwen2_5Vl);
        assert_eq!((config.text_config.hidden_size, config.text_config.head_dim()), (2048, 128));
        let p = ImageProcessor::new(ImageProcessorConfig::from_dir_for(&snap.path, config.family).unwrap());
        let img = RgbImage::new(224, 224, vec![7; 224 * 224 * 3]).unwrap();
        let out = p.process_all(&[&img]).unwrap();
        assert_eq!(out[0].grid_thw, [1, 16, 16]);
    }
}
