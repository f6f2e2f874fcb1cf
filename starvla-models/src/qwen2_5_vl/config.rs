//! `config.json` of a Qwen2.5-VL snapshot, normalised into the shared Qwen-VL config
//! ([`Qwen3VlConfig`] with [`Family::Qwen2_5Vl`]).
//!
//! Two layouts exist and both load:
//! - the released hub checkpoints (transformers 4.49-4.5x): the text model's keys at the top
//!   level, `rope_scaling: {"type": "mrope", "mrope_section": [...]}` and `rope_theta` beside
//!   them, `vision_config.in_chans`;
//! - transformers 5.x `save_pretrained`: `text_config` with `rope_parameters`, `in_channels`.
//!
//! Keys a file leaves out take transformers' Qwen2.5-VL defaults (`Qwen2_5_VLTextConfig`,
//! `Qwen2_5_VLVisionConfig`), not Qwen3-VL's.

use serde_json::{Value, json};
use starvla_core::{Error, Result};

use crate::qwen3_vl::config::Qwen3VlConfig;
use crate::qwen3_vl::config::{fill_defaults, json_object};

/// Top-level keys of `Qwen2_5_VLConfig` itself; every other top-level key of a hub-layout file
/// belongs to the text model.
const TOP_LEVEL: &[&str] = &[
    "architectures",
    "model_type",
    "vision_config",
    "image_token_id",
    "video_token_id",
    "vision_start_token_id",
    "vision_end_token_id",
    "transformers_version",
];

/// `Qwen2_5_VLVisionConfig`'s defaults.
fn vision_defaults() -> Value {
    json!({"depth": 32, "hidden_size": 3584, "hidden_act": "silu", "intermediate_size": 3420, "num_heads": 16,
           "in_channels": 3, "patch_size": 14, "spatial_merge_size": 2, "temporal_patch_size": 2,
           "window_size": 112, "out_hidden_size": 3584, "fullatt_block_indexes": [7, 15, 23, 31]})
}

/// `Qwen2_5_VLTextConfig`'s defaults that differ from the shared structure's.
fn text_defaults() -> Value {
    json!({"vocab_size": 152064, "hidden_size": 8192, "intermediate_size": 29568, "num_hidden_layers": 80,
           "num_attention_heads": 64, "num_key_value_heads": 8, "rms_norm_eps": 1e-5})
}

/// A Qwen2.5-VL `config.json` (either layout) as the shared structure reads it.
pub fn normalize(mut value: Value, origin: &str) -> Result<Value> {
    let root = json_object(&mut value, origin, "(root)")?;
    let mut text = match root.remove("text_config") {
        Some(Value::Object(t)) => t,
        Some(_) => return Err(Error::config(origin, "text_config", "must be a JSON object")),
        // Hub layout: the text model's keys sit at the top level.
        None => root.iter().filter(|(k, _)| !TOP_LEVEL.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect(),
    };
    // The hub layout keeps `rope_theta` and `rope_scaling` at the top level even when a
    // `text_config` exists (transformers 4.5x wrote both).
    for key in ["rope_theta", "rope_scaling"] {
        if !text.contains_key(key)
            && let Some(v) = root.get(key)
        {
            text.insert(key.to_string(), v.clone());
        }
    }
    fill_defaults(&mut text, text_defaults());
    // HF rewrites `rope_scaling.type == "mrope"` to the default RoPE with sections, and takes
    // `rope_theta` (default 1e6) from beside it.
    for key in ["rope_scaling", "rope_parameters"] {
        if let Some(Value::Object(r)) = text.get_mut(key) {
            let ty = r.get("rope_type").or_else(|| r.get("type")).and_then(|t| t.as_str()).map(str::to_string);
            if ty.as_deref() == Some("mrope") {
                r.remove("type");
                r.insert("rope_type".into(), json!("default"));
            }
        }
    }
    let has_theta = text.get("rope_theta").is_some_and(|t| !t.is_null())
        || ["rope_scaling", "rope_parameters"].iter().any(|k| text.get(*k).and_then(|r| r.get("rope_theta")).is_some());
    if !has_theta {
        text.insert("rope_theta".into(), json!(1000000.0));
    }
    let has_sections = ["rope_scaling", "rope_parameters"].iter().any(|k| text.get(*k).and_then(|r| r.get("mrope_section")).is_some());
    if !has_sections {
        return Err(Error::config(origin, "rope_scaling.mrope_section", "is missing: Qwen2.5-VL's multimodal RoPE needs its three sections"));
    }
    if text.get("use_sliding_window").and_then(|v| v.as_bool()) == Some(true) {
        return Err(Error::config(origin, "use_sliding_window", "sliding-window attention in the text model is not supported"));
    }
    // The text model's own type, whatever the file's top-level type.
    text.insert("model_type".into(), json!("qwen2_5_vl_text"));
    let vision = root.entry("vision_config").or_insert_with(|| json!({}));
    let vision = json_object(vision, origin, "vision_config")?;
    if let Some(c) = vision.remove("in_chans") {
        vision.entry("in_channels").or_insert(c);
    }
    fill_defaults(vision, vision_defaults());
    // No deepstack, no learned position table in this family.
    vision.insert("deepstack_visual_indexes".into(), json!([]));
    vision.insert("num_position_embeddings".into(), json!(1));
    if !root.contains_key("tie_word_embeddings") {
        let tie = text.get("tie_word_embeddings").cloned().unwrap_or(json!(false));
        root.insert("tie_word_embeddings".into(), tie);
    }
    root.insert("text_config".into(), Value::Object(text));
    root.insert("model_type".into(), json!("qwen2_5_vl"));
    Ok(value)
}

/// What the Qwen2.5-VL port implements, named by field.
pub fn validate(c: &Qwen3VlConfig, origin: &str) -> Result<()> {
    let unsupported = |key: &str, msg: String| Err(Error::config(origin, key, msg));
    let v = &c.vision_config;
    if v.hidden_act != "silu" {
        return unsupported("vision_config.hidden_act", format!("`{}` is not supported (only `silu`)", v.hidden_act));
    }
    let unit = v.patch_size * v.spatial_merge_size;
    match v.window_size {
        Some(w) if w >= unit && w.is_multiple_of(unit) => {}
        other => {
            return unsupported("vision_config.window_size", format!("{other:?} must be a positive multiple of patch_size x spatial_merge_size = {unit}"));
        }
    }
    if let Some(&i) = v.fullatt_block_indexes.iter().find(|&&i| i >= v.depth) {
        return unsupported("vision_config.fullatt_block_indexes", format!("index {i} is not below depth {}", v.depth));
    }
    Ok(())
}

/// The released Qwen2.5-VL-3B-Instruct `config.json` (hub layout, transformers 4.49): the
/// architecture StarVLA trains most on Qwen2.5-VL, for benchmarks and a layout test.
pub const QWEN2_5_VL_3B_CONFIG: &str = r#"{"architectures":["Qwen2_5_VLForConditionalGeneration"],"attention_dropout":0.0,
  "bos_token_id":151643,"eos_token_id":151645,"vision_start_token_id":151652,"vision_end_token_id":151653,
  "vision_token_id":151654,"image_token_id":151655,"video_token_id":151656,"hidden_act":"silu",
  "hidden_size":2048,"initializer_range":0.02,"intermediate_size":11008,"max_position_embeddings":128000,
  "max_window_layers":70,"model_type":"qwen2_5_vl","num_attention_heads":16,"num_hidden_layers":36,
  "num_key_value_heads":2,"rms_norm_eps":1e-06,"rope_theta":1000000.0,"sliding_window":32768,
  "tie_word_embeddings":true,"torch_dtype":"bfloat16","transformers_version":"4.49.0.dev0",
  "use_cache":true,"use_sliding_window":false,"vision_config":{"depth":32,"hidden_act":"silu",
  "hidden_size":1280,"intermediate_size":3420,"num_heads":16,"in_chans":3,"out_hidden_size":2048,
  "patch_size":14,"spatial_merge_size":2,"spatial_patch_size":14,"window_size":112,
  "fullatt_block_indexes":[7,15,23,31],"tokens_per_second":2,"temporal_patch_size":2},
  "rope_scaling":{"type":"mrope","mrope_section":[16,24,24]},"vocab_size":151936}"#;

#[cfg(test)]
mod tests {
    use super::QWEN2_5_VL_3B_CONFIG as HUB_3B;
    use crate::qwen3_vl::config::{Family, Qwen3VlConfig};

    #[test]
    fn hub_3b_layout() {
        let c = Qwen3VlConfig::from_json_str(HUB_3B, "3b").unwrap();
        assert_eq!(c.family, Family::Qwen2_5Vl);
        let t = &c.text_config;
        assert_eq!((t.hidden_size, t.num_hidden_layers, t.num_kv_heads(), t.head_dim()), (2048, 36, 2, 128));
        assert_eq!(t.rope_theta(), 1e6);
        assert_eq!(t.mrope_section(), vec![16, 24, 24]);
        assert_eq!(t.rms_norm_eps, 1e-6);
        assert!(c.tied_embeddings());
        let v = &c.vision_config;
        assert_eq!((v.depth, v.hidden_size, v.in_channels, v.window_size), (32, 1280, 3, Some(112)));
        assert_eq!(v.fullatt_block_indexes, vec![7, 15, 23, 31]);
        assert!(v.deepstack_visual_indexes.is_empty());
    }

    #[test]
    fn refusals_name_the_field() {
        let sliding = HUB_3B.replace(r#""use_sliding_window":false"#, r#""use_sliding_window":true"#);
        let e = Qwen3VlConfig::from_json_str(&sliding, "x").unwrap_err().to_string();
        assert!(e.contains("use_sliding_window"), "{e}");
        let no_sections = HUB_3B.replace(r#""rope_scaling":{"type":"mrope","mrope_section":[16,24,24]},"#, "");
        let e = Qwen3VlConfig::from_json_str(&no_sections, "x").unwrap_err().to_string();
        assert!(e.contains("mrope_section"), "{e}");
        let window = HUB_3B.replace(r#""window_size":112"#, r#""window_size":100"#);
        let e = Qwen3VlConfig::from_json_str(&window, "x").unwrap_err().to_string();
        assert!(e.contains("window_size"), "{e}");
        let gelu = HUB_3B.replace(r#""depth":32,"hidden_act":"silu""#, r#""depth":32,"hidden_act":"quick_gelu""#);
        let e = Qwen3VlConfig::from_json_str(&gelu, "x").unwrap_err().to_string();
        assert!(e.contains("vision_config.hidden_act"), "{e}");
    }
}
