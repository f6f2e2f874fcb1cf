//! Qwen2.5-VL (HF `Qwen2_5_VLForConditionalGeneration`), token for token as transformers
//! computes it, as a second family of the one Qwen-VL backbone ([`crate::qwen3_vl`]).
//!
//! What is its own lives here: [`config`] (both `config.json` layouts, normalised into the
//! shared config) and [`vision`] (the window-attention tower). The rest is shared with Qwen3-VL:
//! the processor (patch 14 and CLIP's mean/std come from the snapshot's processor config), the
//! chat template and tokenizer, the multimodal positions (HF's `get_rope_index` is the same for
//! images), and the decoder ([`crate::qwen3_vl::text`], configured for Qwen2's q/k/v biases,
//! no q/k norms and chunked RoPE sections). A YAML picks it by pointing
//! `framework.qwenvl.base_vlm` at a Qwen2.5-VL snapshot; every Qwen framework runs on it.
//!
//! Parameter paths are HF's module names (`model.visual.blocks.0.attn.qkv.weight`,
//! `model.language_model.layers.0.self_attn.q_proj.weight`, `lm_head.weight`); checkpoints in
//! the released layout (`visual.*`, `model.layers.*`) are renamed on load as transformers
//! renames them ([`module_path`]).

pub mod config;
pub mod vision;

/// A Qwen2.5-VL checkpoint's tensor name as a module path: transformers'
/// `_checkpoint_conversion_mapping` (`^visual` -> `model.visual`, `^model(?!.(language_model|visual))`
/// -> `model.language_model`).
pub fn module_path(name: &str) -> String {
    if let Some(rest) = name.strip_prefix("visual.") {
        return format!("model.visual.{rest}");
    }
    if let Some(rest) = name.strip_prefix("model.")
        && !rest.starts_with("language_model.")
        && !rest.starts_with("visual.")
    {
        return format!("model.language_model.{rest}");
    }
    name.to_string()
}

#[cfg(test)]
mod tests {
    #[test]
    fn released_names_map_to_module_paths() {
        for (from, to) in [
            ("visual.blocks.0.attn.qkv.weight", "model.visual.blocks.0.attn.qkv.weight"),
            ("model.visual.merger.mlp.0.bias", "model.visual.merger.mlp.0.bias"),
            ("model.layers.3.mlp.up_proj.weight", "model.language_model.layers.3.mlp.up_proj.weight"),
            ("model.embed_tokens.weight", "model.language_model.embed_tokens.weight"),
            ("model.language_model.norm.weight", "model.language_model.norm.weight"),
            ("lm_head.weight", "lm_head.weight"),
        ] {
            assert_eq!(super::module_path(from), to);
        }
    }
}
