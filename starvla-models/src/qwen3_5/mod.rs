//! Qwen3.5 (HF `Qwen3_5ForConditionalGeneration`), token for token as transformers computes it,
//! as a third family of the one Qwen-VL backbone ([`crate::qwen3_vl`]).
//!
//! What is its own lives here: [`config`] (normalised into the shared config), the Gated
//! DeltaNet linear-attention layer ([`gated_delta_net`]) and its delta rule in recurrent and
//! chunked form ([`delta_rule`]). The decoder ([`crate::qwen3_vl::text`]) interleaves those
//! layers with gated full-attention layers per `layer_types`; the vision tower is Qwen3-VL's
//! without deepstack; processor, chat template, tokenizer and multimodal positions are shared.
//! Generation caches keys and values for the attention layers and a fixed-size state (the
//! convolution's last inputs, the delta rule's matrix) for the linear ones.
//!
//! Parameter paths are HF's module names (`model.language_model.layers.0.linear_attn.in_proj_qkv.weight`,
//! `...linear_attn.A_log`, `model.visual.blocks.0.attn.qkv.weight`); the multi-token-prediction
//! tensors of released checkpoints (`mtp.*`) are not read, as in transformers. transformers
//! 5.5's `save_pretrained` writes the vision tower as `model.language_model.visual.*` (its
//! `qwen3_5_text` renaming applied in reverse to every `model.` name); [`module_path`] reads
//! both spellings.

pub mod config;
pub mod delta_rule;
pub mod gated_delta_net;

/// Whether a checkpoint tensor belongs to the model (transformers ignores `^mtp.*`).
pub fn is_model_tensor(name: &str) -> bool {
    !name.starts_with("mtp.")
}

/// A Qwen3.5 checkpoint's tensor name as a module path.
pub fn module_path(name: &str) -> String {
    match name.strip_prefix("model.language_model.visual.") {
        Some(rest) => format!("model.visual.{rest}"),
        None => name.to_string(),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn both_vision_spellings_map_to_the_module() {
        for (from, to) in [
            ("model.language_model.visual.blocks.0.attn.qkv.weight", "model.visual.blocks.0.attn.qkv.weight"),
            ("model.visual.merger.norm.weight", "model.visual.merger.norm.weight"),
            ("model.language_model.layers.0.linear_attn.A_log", "model.language_model.layers.0.linear_attn.A_log"),
        ] {
            assert_eq!(super::module_path(from), to);
        }
        assert!(!super::is_model_tensor("mtp.fc.weight"));
    }
}
