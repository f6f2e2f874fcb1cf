//! `config.json` of a Qwen-VL snapshot, as transformers writes it: Qwen3-VL, and Qwen2.5-VL
//! normalised into the same structure by [`crate::qwen2_5_vl::config`] ([`Family`] tells them
//! apart).
//!
//! Two Qwen3-VL layouts exist on users' disks and both load:
//! - transformers 4.57 (the released hub checkpoints, Cosmos-Reason2): `rope_theta` and
//!   `rope_scaling` (`mrope_section`, `mrope_interleaved`) inside `text_config`;
//! - transformers 5.x `save_pretrained`: `rope_parameters` (with `rope_theta` inside).
//!
//! Mixture-of-experts (`qwen3_vl_moe`) and non-default RoPE types are rejected with an error
//! naming the field. Qwen2.5-VL and Qwen3.5 configs are normalised into the same structure by
//! their own modules first.

use std::path::Path;

use serde::Deserialize;
use starvla_core::{Error, Result};

/// `rope_scaling` / `rope_parameters`.
#[derive(Debug, Clone, Deserialize, Default)]
pub struct RopeParameters {
    #[serde(default, alias = "type")]
    pub rope_type: Option<String>,
    #[serde(default)]
    pub rope_theta: Option<f64>,
    #[serde(default)]
    pub mrope_section: Option<Vec<usize>>,
    #[serde(default)]
    pub mrope_interleaved: Option<bool>,
    /// Qwen3.5: the share of each head that rotates.
    #[serde(default)]
    pub partial_rotary_factor: Option<f64>,
}

/// `text_config` (HF `Qwen3VLTextConfig`).
#[derive(Debug, Clone, Deserialize)]
pub struct TextConfig {
    #[serde(default)]
    pub model_type: Option<String>,
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    #[serde(default)]
    pub num_key_value_heads: Option<usize>,
    #[serde(default)]
    pub head_dim: Option<usize>,
    #[serde(default = "default_silu")]
    pub hidden_act: String,
    #[serde(default = "default_eps")]
    pub rms_norm_eps: f64,
    #[serde(default)]
    pub attention_bias: bool,
    /// 4.57 layout.
    #[serde(default)]
    pub rope_theta: Option<f64>,
    /// 4.57 layout.
    #[serde(default)]
    pub rope_scaling: Option<RopeParameters>,
    /// 5.x layout.
    #[serde(default)]
    pub rope_parameters: Option<RopeParameters>,
    #[serde(default)]
    pub tie_word_embeddings: Option<bool>,
    /// Present only in MoE configs (rejected).
    #[serde(default)]
    pub num_experts: Option<usize>,
    #[serde(default)]
    pub moe_intermediate_size: Option<usize>,
    /// Qwen3.5: `linear_attention` or `full_attention` per layer (filled in by the family's
    /// normalisation when absent).
    #[serde(default)]
    pub layer_types: Option<Vec<String>>,
    /// Qwen3.5's Gated DeltaNet sizes.
    #[serde(default)]
    pub linear_conv_kernel_dim: Option<usize>,
    #[serde(default)]
    pub linear_key_head_dim: Option<usize>,
    #[serde(default)]
    pub linear_value_head_dim: Option<usize>,
    #[serde(default)]
    pub linear_num_key_heads: Option<usize>,
    #[serde(default)]
    pub linear_num_value_heads: Option<usize>,
}

/// `vision_config` (HF `Qwen3VLVisionConfig`).
#[derive(Debug, Clone, Deserialize)]
pub struct VisionConfig {
    #[serde(default = "d_depth")]
    pub depth: usize,
    #[serde(default = "d_vhidden")]
    pub hidden_size: usize,
    #[serde(default = "default_gelu_tanh")]
    pub hidden_act: String,
    #[serde(default = "d_vinter")]
    pub intermediate_size: usize,
    #[serde(default = "d_vheads")]
    pub num_heads: usize,
    #[serde(default = "d_three")]
    pub in_channels: usize,
    #[serde(default = "d_sixteen")]
    pub patch_size: usize,
    #[serde(default = "d_two")]
    pub spatial_merge_size: usize,
    #[serde(default = "d_two")]
    pub temporal_patch_size: usize,
    #[serde(default = "d_vout")]
    pub out_hidden_size: usize,
    #[serde(default = "d_npos")]
    pub num_position_embeddings: usize,
    #[serde(default = "d_deepstack")]
    pub deepstack_visual_indexes: Vec<usize>,
    /// Qwen2.5-VL: the attention window in pixels (`window_size / spatial_merge_size /
    /// patch_size` merged tokens a side); blocks outside `fullatt_block_indexes` attend within it.
    #[serde(default)]
    pub window_size: Option<usize>,
    /// Qwen2.5-VL: the blocks that attend the whole image.
    #[serde(default)]
    pub fullatt_block_indexes: Vec<usize>,
}

/// Which model family a config describes (the architectures differ in the vision tower and in
/// the decoder's attention; the prompt, processor and positions are shared).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Family {
    /// HF `Qwen3VLForConditionalGeneration`.
    #[default]
    Qwen3Vl,
    /// HF `Qwen2_5_VLForConditionalGeneration`.
    Qwen2_5Vl,
    /// HF `Qwen3_5ForConditionalGeneration`: Qwen3-VL's tower without deepstack, a hybrid
    /// linear/full-attention decoder.
    Qwen3_5,
}

/// The whole `config.json` (HF `Qwen3VLConfig`).
#[derive(Debug, Clone, Deserialize)]
pub struct Qwen3VlConfig {
    #[serde(default)]
    pub model_type: Option<String>,
    #[serde(default)]
    pub architectures: Option<Vec<String>>,
    pub text_config: TextConfig,
    pub vision_config: VisionConfig,
    #[serde(default = "d_image_token")]
    pub image_token_id: u32,
    #[serde(default = "d_video_token")]
    pub video_token_id: u32,
    #[serde(default = "d_vstart")]
    pub vision_start_token_id: u32,
    #[serde(default = "d_vend")]
    pub vision_end_token_id: u32,
    #[serde(default)]
    pub tie_word_embeddings: Option<bool>,
    /// Set from `model_type` when parsed.
    #[serde(skip)]
    pub family: Family,
}

/// Inserts each key of `defaults` that `target` lacks (the family configs' normalisation into the
/// shared structure).
pub(crate) fn fill_defaults(target: &mut serde_json::Map<String, serde_json::Value>, defaults: serde_json::Value) {
    if let serde_json::Value::Object(d) = defaults {
        for (k, v) in d {
            target.entry(k).or_insert(v);
        }
    }
}

/// `v` as a JSON object, or an error naming `key` of `origin`.
pub(crate) fn json_object<'a>(v: &'a mut serde_json::Value, origin: &str, key: &str) -> Result<&'a mut serde_json::Map<String, serde_json::Value>> {
    v.as_object_mut().ok_or_else(|| Error::config(origin, key, "must be a JSON object"))
}

fn default_silu() -> String {
    "silu".into()
}
fn default_gelu_tanh() -> String {
    "gelu_pytorch_tanh".into()
}
fn default_eps() -> f64 {
    1e-6
}
fn d_depth() -> usize {
    27
}
fn d_vhidden() -> usize {
    1152
}
fn d_vinter() -> usize {
    4304
}
fn d_vheads() -> usize {
    16
}
fn d_three() -> usize {
    3
}
fn d_sixteen() -> usize {
    16
}
fn d_two() -> usize {
    2
}
fn d_vout() -> usize {
    3584
}
fn d_npos() -> usize {
    2304
}
fn d_deepstack() -> Vec<usize> {
    vec![8, 16, 24]
}
fn d_image_token() -> u32 {
    151655
}
fn d_video_token() -> u32 {
    151656
}
fn d_vstart() -> u32 {
    151652
}
fn d_vend() -> u32 {
    151653
}

/// HF's `Qwen3VLTextConfig.default_theta`.
const DEFAULT_THETA: f64 = 500000.0;

impl TextConfig {
    pub fn num_kv_heads(&self) -> usize {
        self.num_key_value_heads.unwrap_or(self.num_attention_heads)
    }

    pub fn head_dim(&self) -> usize {
        self.head_dim.unwrap_or(self.hidden_size / self.num_attention_heads)
    }

    pub fn rope(&self) -> Option<&RopeParameters> {
        self.rope_parameters.as_ref().or(self.rope_scaling.as_ref())
    }

    /// `rope_theta` from whichever layout the file uses.
    pub fn rope_theta(&self) -> f64 {
        self.rope().and_then(|r| r.rope_theta).or(self.rope_theta).unwrap_or(DEFAULT_THETA)
    }

    /// `mrope_section` (HF default `[24, 20, 20]`).
    pub fn mrope_section(&self) -> Vec<usize> {
        self.rope().and_then(|r| r.mrope_section.clone()).unwrap_or_else(|| vec![24, 20, 20])
    }

    /// The share of each head that rotates (1 but in Qwen3.5).
    pub fn partial_rotary_factor(&self) -> f64 {
        self.rope().and_then(|r| r.partial_rotary_factor).unwrap_or(1.0)
    }

    /// Channels of each head that rotate (HF: `int(head_dim * partial_rotary_factor)`).
    pub fn rotary_dim(&self) -> usize {
        (self.head_dim() as f64 * self.partial_rotary_factor()) as usize
    }

    /// Qwen3.5's `layer_types`; every layer attends in the other families.
    pub fn layer_types(&self) -> Vec<String> {
        self.layer_types.clone().unwrap_or_else(|| vec!["full_attention".to_string(); self.num_hidden_layers])
    }

    /// Qwen3.5's Gated DeltaNet layers (transformers' defaults for absent sizes).
    pub fn linear_attention(&self) -> crate::qwen3_5::gated_delta_net::GatedDeltaNetConfig {
        crate::qwen3_5::gated_delta_net::GatedDeltaNetConfig::new(
            self.hidden_size,
            self.linear_num_key_heads.unwrap_or(16),
            self.linear_num_value_heads.unwrap_or(32),
            self.linear_key_head_dim.unwrap_or(128),
            self.linear_value_head_dim.unwrap_or(128),
            self.linear_conv_kernel_dim.unwrap_or(4),
            self.rms_norm_eps,
        )
    }
}

/// The released Qwen3-VL-4B-Instruct `config.json` (transformers 4.57 layout): the 4B
/// architecture for benchmarks and a layout test.
pub const QWEN3_VL_4B_CONFIG: &str = r#"{"architectures":["Qwen3VLForConditionalGeneration"],"image_token_id":151655,
  "model_type":"qwen3_vl","text_config":{"attention_bias":false,"attention_dropout":0.0,
  "bos_token_id":151643,"dtype":"bfloat16","eos_token_id":151645,"head_dim":128,"hidden_act":"silu",
  "hidden_size":2560,"initializer_range":0.02,"intermediate_size":9728,"max_position_embeddings":262144,
  "model_type":"qwen3_vl_text","num_attention_heads":32,"num_hidden_layers":36,"num_key_value_heads":8,
  "rms_norm_eps":1e-06,"rope_scaling":{"mrope_interleaved":true,"mrope_section":[24,20,20],
  "rope_type":"default"},"rope_theta":5000000,"tie_word_embeddings":true,"use_cache":true,
  "vocab_size":151936},"tie_word_embeddings":true,"transformers_version":"4.57.0.dev0",
  "video_token_id":151656,"vision_config":{"deepstack_visual_indexes":[5,11,17],"depth":24,
  "hidden_act":"gelu_pytorch_tanh","hidden_size":1024,"in_channels":3,"initializer_range":0.02,
  "intermediate_size":4096,"model_type":"qwen3_vl","num_heads":16,"num_position_embeddings":2304,
  "out_hidden_size":2560,"patch_size":16,"spatial_merge_size":2,"temporal_patch_size":2},
  "vision_end_token_id":151653,"vision_start_token_id":151652}"#;

impl Qwen3VlConfig {
    /// Parses and validates a `config.json` string; `origin` names it in errors. A Qwen2.5-VL
    /// config (`model_type: qwen2_5_vl`) is normalised first.
    pub fn from_json_str(json: &str, origin: &str) -> Result<Self> {
        let value: serde_json::Value = serde_json::from_str(json).map_err(|e| Error::Parse { file: origin.to_string(), message: e.to_string() })?;
        let family = match value.get("model_type").and_then(|m| m.as_str()) {
            Some(m) if m.starts_with("qwen2_5_vl") => Family::Qwen2_5Vl,
            Some(m) if m.starts_with("qwen3_5") => Family::Qwen3_5,
            _ => Family::Qwen3Vl,
        };
        let value = match family {
            Family::Qwen2_5Vl => crate::qwen2_5_vl::config::normalize(value, origin)?,
            Family::Qwen3_5 => crate::qwen3_5::config::normalize(value, origin)?,
            Family::Qwen3Vl => value,
        };
        let mut cfg: Self = serde_path_to_error::deserialize(value).map_err(|e| Error::config(origin, e.path().to_string(), e.inner().to_string()))?;
        cfg.family = family;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Reads `<dir>/config.json`.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let path = dir.join("config.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        Self::from_json_str(&text, &path.display().to_string())
    }

    /// Whether `lm_head` shares the token embedding matrix.
    pub fn tied_embeddings(&self) -> bool {
        self.tie_word_embeddings.or(self.text_config.tie_word_embeddings).unwrap_or(false)
    }

    /// Rejects what this port does not implement, naming the field.
    pub fn validate(&self, origin: &str) -> Result<()> {
        match self.family {
            Family::Qwen3Vl => self.validate_qwen3(origin)?,
            Family::Qwen2_5Vl => crate::qwen2_5_vl::config::validate(self, origin)?,
            Family::Qwen3_5 => crate::qwen3_5::config::validate(self, origin)?,
        }
        self.validate_shared(origin)
    }

    /// What both families require of the text model.
    fn validate_shared(&self, origin: &str) -> Result<()> {
        let unsupported = |key: &str, msg: String| Err(Error::config(origin, key, msg));
        let t = &self.text_config;
        if t.hidden_act != "silu" {
            return unsupported("text_config.hidden_act", format!("`{}` is not supported (only `silu`)", t.hidden_act));
        }
        if let Some(r) = t.rope()
            && let Some(ty) = &r.rope_type
            && ty != "default"
        {
            return unsupported("text_config.rope_parameters.rope_type", format!("`{ty}` is not supported (only `default`)"));
        }
        let sec = t.mrope_section();
        if sec.len() != 3 || sec.iter().sum::<usize>() * 2 != t.rotary_dim() {
            return unsupported(
                "text_config.rope_parameters.mrope_section",
                format!("{sec:?} must have 3 entries summing to half the rotary width, {}", t.rotary_dim() / 2),
            );
        }
        if t.num_kv_heads() == 0 || !t.num_attention_heads.is_multiple_of(t.num_kv_heads()) {
            return unsupported(
                "text_config.num_key_value_heads",
                format!("{} does not divide num_attention_heads {}", t.num_kv_heads(), t.num_attention_heads),
            );
        }
        let v = &self.vision_config;
        if v.num_heads == 0 || !v.hidden_size.is_multiple_of(v.num_heads) || !(v.hidden_size / v.num_heads).is_multiple_of(4) {
            return unsupported("vision_config.num_heads", format!("vision head_dim {}/{} must be a multiple of 4", v.hidden_size, v.num_heads));
        }
        if v.out_hidden_size != t.hidden_size {
            return unsupported("vision_config.out_hidden_size", format!("{} differs from text_config.hidden_size {}", v.out_hidden_size, t.hidden_size));
        }
        Ok(())
    }

    fn validate_qwen3(&self, origin: &str) -> Result<()> {
        let unsupported = |key: &str, msg: String| Err(Error::config(origin, key, msg));
        if let Some(mt) = &self.model_type {
            if mt.contains("moe") {
                return unsupported("model_type", format!("`{mt}`: Qwen3-VL mixture-of-experts models are not supported"));
            }
            if mt != "qwen3_vl" {
                return unsupported("model_type", format!("`{mt}` is not a Qwen-VL config this port builds (expected `qwen3_vl` or `qwen2_5_vl`)"));
            }
        }
        if let Some(archs) = &self.architectures
            && let Some(a) = archs.iter().find(|a| a.contains("Moe"))
        {
            return unsupported("architectures", format!("`{a}`: mixture-of-experts models are not supported"));
        }
        let t = &self.text_config;
        if t.num_experts.is_some() || t.moe_intermediate_size.is_some() {
            return unsupported("text_config.num_experts", "mixture-of-experts text models are not supported".into());
        }
        if let Some(mt) = &t.model_type
            && mt != "qwen3_vl_text"
        {
            return unsupported("text_config.model_type", format!("`{mt}` is not supported (expected `qwen3_vl_text`)"));
        }
        let v = &self.vision_config;
        if v.hidden_act != "gelu_pytorch_tanh" {
            return unsupported("vision_config.hidden_act", format!("`{}` is not supported (only `gelu_pytorch_tanh`)", v.hidden_act));
        }
        let side = (v.num_position_embeddings as f64).sqrt() as usize;
        if side * side != v.num_position_embeddings {
            return unsupported("vision_config.num_position_embeddings", format!("{} is not a square", v.num_position_embeddings));
        }
        if let Some(&i) = v.deepstack_visual_indexes.iter().find(|&&i| i >= v.depth) {
            return unsupported("vision_config.deepstack_visual_indexes", format!("index {i} is not below depth {}", v.depth));
        }
        if v.deepstack_visual_indexes.len() > t.num_hidden_layers {
            return unsupported(
                "vision_config.deepstack_visual_indexes",
                format!("{} deepstack levels for {} text layers", v.deepstack_visual_indexes.len(), t.num_hidden_layers),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"{"model_type":"qwen3_vl","text_config":{"vocab_size":10,"hidden_size":32,
        "intermediate_size":8,"num_hidden_layers":2,"num_attention_heads":2,"num_key_value_heads":1,
        "head_dim":16,ROPE},"vision_config":{"depth":2,"hidden_size":16,"intermediate_size":8,"num_heads":2,
        "out_hidden_size":32,"num_position_embeddings":16,"deepstack_visual_indexes":[0]}}"#;

    #[test]
    fn both_rope_layouts() {
        let v5 = BASE.replace("ROPE", r#""rope_parameters":{"rope_type":"default","rope_theta":7.0,"mrope_section":[2,3,3]}"#);
        let c = Qwen3VlConfig::from_json_str(&v5, "v5").unwrap();
        assert_eq!(c.text_config.rope_theta(), 7.0);
        assert_eq!(c.text_config.mrope_section(), vec![2, 3, 3]);
        let v4 = BASE.replace("ROPE", r#""rope_theta":9.0,"rope_scaling":{"rope_type":"default","mrope_section":[2,3,3],"mrope_interleaved":true}"#);
        let c = Qwen3VlConfig::from_json_str(&v4, "v4").unwrap();
        assert_eq!(c.text_config.rope_theta(), 9.0);
    }

    /// The layout of the released Qwen3-VL-4B-Instruct `config.json` (transformers 4.57).
    #[test]
    fn hub_4b_layout() {
        let json = QWEN3_VL_4B_CONFIG;
        let c = Qwen3VlConfig::from_json_str(json, "4b").unwrap();
        assert_eq!(c.text_config.rope_theta(), 5e6);
        assert_eq!(c.text_config.mrope_section(), vec![24, 20, 20]);
        assert!(c.tied_embeddings());
        assert_eq!(c.vision_config.deepstack_visual_indexes, vec![5, 11, 17]);
        assert_eq!(c.text_config.num_kv_heads(), 8);
    }

    #[test]
    fn moe_and_bad_rope_are_errors() {
        let moe = BASE.replace("ROPE", r#""num_experts":4"#).replace(r#""model_type":"qwen3_vl""#, r#""model_type":"qwen3_vl_moe""#);
        let e = Qwen3VlConfig::from_json_str(&moe, "moe").unwrap_err().to_string();
        assert!(e.contains("mixture-of-experts"), "{e}");
        let yarn = BASE.replace("ROPE", r#""rope_scaling":{"rope_type":"yarn","mrope_section":[2,3,3]}"#);
        let e = Qwen3VlConfig::from_json_str(&yarn, "yarn").unwrap_err().to_string();
        assert!(e.contains("yarn"), "{e}");
    }
}
