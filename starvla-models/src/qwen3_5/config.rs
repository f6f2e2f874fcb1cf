//! `config.json` of a Qwen3.5 snapshot (`model_type: qwen3_5`, transformers 5.x), normalised
//! into the shared Qwen-VL config ([`Qwen3VlConfig`] with [`Family::Qwen3_5`]).
//!
//! Keys a file leaves out take transformers' Qwen3.5 defaults (`Qwen3_5TextConfig`,
//! `Qwen3_5VisionConfig`): `layer_types` from `full_attention_interval` (default 4: every fourth
//! layer attends), `partial_rotary_factor` 0.25, `mrope_section` `[11, 11, 10]` (always
//! interleaved), no deepstack.

use serde_json::{Value, json};
use starvla_core::{Error, Result};

use crate::qwen3_vl::config::{Family, Qwen3VlConfig};
use crate::qwen3_vl::config::{fill_defaults, json_object};

/// `Qwen3_5TextConfig`'s defaults that differ from the shared structure's.
fn text_defaults() -> Value {
    json!({"vocab_size": 248320, "hidden_size": 4096, "intermediate_size": 12288, "num_hidden_layers": 32,
           "num_attention_heads": 16, "num_key_value_heads": 4, "head_dim": 256, "rms_norm_eps": 1e-6,
           "linear_conv_kernel_dim": 4, "linear_key_head_dim": 128, "linear_value_head_dim": 128,
           "linear_num_key_heads": 16, "linear_num_value_heads": 32})
}

/// `Qwen3_5VisionConfig`'s defaults (Qwen3-VL's tower without deepstack).
fn vision_defaults() -> Value {
    json!({"depth": 27, "hidden_size": 1152, "hidden_act": "gelu_pytorch_tanh", "intermediate_size": 4304,
           "num_heads": 16, "in_channels": 3, "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2,
           "out_hidden_size": 3584, "num_position_embeddings": 2304})
}

/// A Qwen3.5 `config.json` as the shared structure reads it.
pub fn normalize(mut value: Value, origin: &str) -> Result<Value> {
    let root = json_object(&mut value, origin, "(root)")?;
    let text = root.entry("text_config").or_insert_with(|| json!({}));
    let text = json_object(text, origin, "text_config")?;
    if let Some(mt) = text.get("model_type").and_then(|m| m.as_str())
        && mt != "qwen3_5_text"
    {
        return Err(Error::config(origin, "text_config.model_type", format!("`{mt}` is not supported (expected `qwen3_5_text`)")));
    }
    text.insert("model_type".into(), json!("qwen3_5_text"));
    fill_defaults(text, text_defaults());
    let layers = text.get("num_hidden_layers").and_then(|n| n.as_u64()).unwrap_or(0) as usize;
    if text.get("layer_types").is_none_or(|t| t.is_null()) {
        let interval = match text.get("full_attention_interval") {
            None | Some(Value::Null) => 4,
            Some(v) => {
                v.as_u64().filter(|&i| i > 0).ok_or_else(|| Error::config(origin, "text_config.full_attention_interval", "must be a positive integer"))?
                    as usize
            }
        };
        let types: Vec<&str> = (0..layers).map(|i| if (i + 1) % interval == 0 { "full_attention" } else { "linear_attention" }).collect();
        text.insert("layer_types".into(), json!(types));
    }
    // HF moves a top-level `partial_rotary_factor` into `rope_parameters` (default 0.25).
    let top_factor = text.get("partial_rotary_factor").cloned().unwrap_or(json!(0.25));
    let rope = text.entry("rope_parameters").or_insert_with(|| json!({}));
    let rope = json_object(rope, origin, "text_config.rope_parameters")?;
    rope.entry("partial_rotary_factor").or_insert(top_factor);
    rope.entry("rope_theta").or_insert(json!(10000.0));
    rope.entry("mrope_section").or_insert(json!([11, 11, 10]));
    let vision = root.entry("vision_config").or_insert_with(|| json!({}));
    let vision = json_object(vision, origin, "vision_config")?;
    fill_defaults(vision, vision_defaults());
    if vision.get("deepstack_visual_indexes").and_then(|d| d.as_array()).is_some_and(|d| !d.is_empty()) {
        return Err(Error::config(origin, "vision_config.deepstack_visual_indexes", "Qwen3.5's vision tower has no deepstack levels"));
    }
    vision.insert("deepstack_visual_indexes".into(), json!([]));
    for (key, id) in [("image_token_id", 248056), ("video_token_id", 248057), ("vision_start_token_id", 248053), ("vision_end_token_id", 248054)] {
        root.entry(key).or_insert(json!(id));
    }
    root.entry("tie_word_embeddings").or_insert(json!(false));
    Ok(value)
}

/// What the Qwen3.5 port implements, named by field (the vision tower is Qwen3-VL's and is
/// checked with it).
pub fn validate(c: &Qwen3VlConfig, origin: &str) -> Result<()> {
    debug_assert_eq!(c.family, Family::Qwen3_5);
    let unsupported = |key: &str, msg: String| Err(Error::config(origin, key, msg));
    if let Some(mt) = &c.model_type
        && mt != "qwen3_5"
    {
        return unsupported("model_type", format!("`{mt}` is not supported (expected `qwen3_5`; mixture-of-experts `qwen3_5_moe` is not built)"));
    }
    let t = &c.text_config;
    let types = t.layer_types();
    if types.len() != t.num_hidden_layers {
        return unsupported("text_config.layer_types", format!("{} entries for {} layers", types.len(), t.num_hidden_layers));
    }
    if let Some(bad) = types.iter().find(|ty| *ty != "linear_attention" && *ty != "full_attention") {
        return unsupported("text_config.layer_types", format!("`{bad}` is not a layer type (expected `linear_attention` or `full_attention`)"));
    }
    let l = t.linear_attention();
    if l.num_key_heads == 0 || !l.num_value_heads.is_multiple_of(l.num_key_heads) {
        return unsupported(
            "text_config.linear_num_value_heads",
            format!("{} is not a multiple of linear_num_key_heads {}", l.num_value_heads, l.num_key_heads),
        );
    }
    if l.conv_kernel == 0 {
        return unsupported("text_config.linear_conv_kernel_dim", "must be at least 1".into());
    }
    let factor = t.partial_rotary_factor();
    let rotary = t.rotary_dim();
    if !(factor > 0.0 && factor <= 1.0 && rotary > 0 && rotary.is_multiple_of(2)) {
        return unsupported(
            "text_config.rope_parameters.partial_rotary_factor",
            format!("{factor} of head_dim {} must give an even rotary width", t.head_dim()),
        );
    }
    let v = &c.vision_config;
    if v.hidden_act != "gelu_pytorch_tanh" {
        return unsupported("vision_config.hidden_act", format!("`{}` is not supported (only `gelu_pytorch_tanh`)", v.hidden_act));
    }
    let side = (v.num_position_embeddings as f64).sqrt() as usize;
    if side * side != v.num_position_embeddings {
        return unsupported("vision_config.num_position_embeddings", format!("{} is not a square", v.num_position_embeddings));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::qwen3_vl::config::{Family, Qwen3VlConfig};

    const BASE: &str = r#"{"model_type":"qwen3_5","text_config":{"vocab_size":10,"hidden_size":32,
        "intermediate_size":8,"num_hidden_layers":6,"num_attention_heads":2,"num_key_value_heads":1,
        "head_dim":32,"linear_num_key_heads":2,"linear_num_value_heads":4,"linear_key_head_dim":8,
        "linear_value_head_dim":8,EXTRA},"vision_config":{"depth":2,"hidden_size":16,"intermediate_size":8,
        "num_heads":2,"out_hidden_size":32,"num_position_embeddings":16}}"#;

    /// HF's defaults: every fourth layer attends, a quarter of each head rotates in
    /// `[11, 11, 10]`-style interleaved sections, no deepstack.
    #[test]
    fn defaults_follow_transformers() {
        let c = Qwen3VlConfig::from_json_str(&BASE.replace("EXTRA", r#""rope_parameters":{"mrope_section":[2,1,1]}"#), "t").unwrap();
        assert_eq!(c.family, Family::Qwen3_5);
        let types = c.text_config.layer_types();
        assert_eq!(types.iter().filter(|t| *t == "full_attention").count(), 1);
        assert_eq!(types[3], "full_attention");
        assert_eq!(c.text_config.rotary_dim(), 8);
        assert_eq!(c.text_config.rope_theta(), 10000.0);
        assert!(c.vision_config.deepstack_visual_indexes.is_empty());
        assert_eq!(c.image_token_id, 248056);
        let c =
            Qwen3VlConfig::from_json_str(&BASE.replace("EXTRA", r#""full_attention_interval":2,"rope_parameters":{"mrope_section":[2,1,1]}"#), "t").unwrap();
        assert_eq!(c.text_config.layer_types().iter().filter(|t| *t == "full_attention").count(), 3);
    }

    #[test]
    fn bad_fields_are_named() {
        for (extra, field) in [
            (r#""linear_num_value_heads":3,"rope_parameters":{"mrope_section":[2,1,1]}"#, "linear_num_value_heads"),
            (r#""layer_types":["linear_attention"],"rope_parameters":{"mrope_section":[2,1,1]}"#, "layer_types"),
            (r#""rope_parameters":{"mrope_section":[4,4,4]}"#, "mrope_section"),
            (
                r#""layer_types":["sliding_attention","full_attention","linear_attention","full_attention","linear_attention","full_attention"],"rope_parameters":{"mrope_section":[2,1,1]}"#,
                "layer_types",
            ),
        ] {
            let e = Qwen3VlConfig::from_json_str(&BASE.replace("EXTRA", extra), "t").unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
    }
}
