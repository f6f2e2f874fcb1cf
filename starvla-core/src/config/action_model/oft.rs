//! `framework.action_model` keys of the OFT head (StarVLA's QwenOFT `MLPResNet` action head).

use serde::{Deserialize, Serialize};

/// The OFT head's section of `framework.action_model`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OftConfig {
    /// Width of the MLPResNet's hidden layers (default: twice the backbone's hidden size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_hidden_dim: Option<usize>,
}

impl OftConfig {
    /// The keys of this section, as the YAML spells them.
    pub const KEYS: &[&str] = &["action_hidden_dim"];
}
