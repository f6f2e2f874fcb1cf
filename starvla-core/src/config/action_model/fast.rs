//! `framework.action_model` keys of the FAST head (StarVLA's QwenFast: actions as BPE tokens the
//! backbone's language model answers).

use serde::{Deserialize, Serialize};

/// The FAST head's section of `framework.action_model`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FastConfig {
    /// A fitted action-tokenizer directory (the FAST processor's `save_pretrained` layout:
    /// `processor_config.json` + `tokenizer.json`). Absent: the BPE is fitted on the training
    /// actions and saved in the run directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fast_tokenizer: Option<String>,
}

impl FastConfig {
    /// The keys of this section, as the YAML spells them.
    pub const KEYS: &[&str] = &["fast_tokenizer"];
}
