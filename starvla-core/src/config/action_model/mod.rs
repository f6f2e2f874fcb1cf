//! `framework.action_model:` — StarVLA writes one flat mapping whatever the head; here it is read
//! as the keys every head shares ([`ActionModelConfig`]'s own fields) plus the section of the one
//! head the framework uses ([`HeadConfig`]), chosen by `framework.name` ([`HeadFamily`]). A key of
//! another head built here is typed as that head's (a misspelt key under it is still an error) and
//! set aside as having no effect, reported with the head that reads it; any other key is an error.

pub mod fast;
pub mod flow;
pub mod oft;
pub mod rtc;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

pub use fast::FastConfig;
pub use flow::{AttentionMode, DiffusionModelConfig, FlowConfig};
pub use oft::OftConfig;
pub use rtc::{PrefixSchedule, RtcMode, RtcOptions};

use super::typed;
use crate::error::{Error, Result};

/// Which section of `framework.action_model` a head reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadFamily {
    /// [`OftConfig`]: QwenOFT, VitOFT.
    Oft,
    /// [`FlowConfig`]: the GR00T and PI frameworks (one flow-matching head, two presets).
    Flow,
    /// [`FastConfig`]: QwenFast.
    Fast,
}

impl HeadFamily {
    pub const ALL: [HeadFamily; 3] = [HeadFamily::Oft, HeadFamily::Flow, HeadFamily::Fast];

    /// The keys of the head's section.
    pub fn keys(self) -> &'static [&'static str] {
        match self {
            HeadFamily::Oft => OftConfig::KEYS,
            HeadFamily::Flow => FlowConfig::KEYS,
            HeadFamily::Fast => FastConfig::KEYS,
        }
    }

    /// The head, in words (error messages and the report of keys without effect).
    pub fn describe(self) -> &'static str {
        match self {
            HeadFamily::Oft => "the OFT head",
            HeadFamily::Flow => "the flow-matching head of GR00T and PI",
            HeadFamily::Fast => "the FAST head",
        }
    }

    /// Types `tree` as this head's section; `file` names the source in errors.
    fn section(self, tree: Value, file: &str) -> Result<HeadConfig> {
        Ok(match self {
            HeadFamily::Oft => HeadConfig::Oft(typed(tree, ActionModelConfig::PATH, file)?),
            HeadFamily::Flow => HeadConfig::Flow(typed(tree, ActionModelConfig::PATH, file)?),
            HeadFamily::Fast => HeadConfig::Fast(typed(tree, ActionModelConfig::PATH, file)?),
        })
    }
}

/// The keys of `framework.action_model` only the framework's head reads.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
#[allow(clippy::large_enum_variant)] // one per config: not worth a box
pub enum HeadConfig {
    Oft(OftConfig),
    Flow(FlowConfig),
    Fast(FastConfig),
}

impl HeadConfig {
    /// The section of `family` with every key absent (the head's defaults).
    pub fn empty(family: HeadFamily) -> Self {
        match family {
            HeadFamily::Oft => HeadConfig::Oft(OftConfig::default()),
            HeadFamily::Flow => HeadConfig::Flow(FlowConfig::default()),
            HeadFamily::Fast => HeadConfig::Fast(FastConfig::default()),
        }
    }

    pub fn family(&self) -> HeadFamily {
        match self {
            HeadConfig::Oft(_) => HeadFamily::Oft,
            HeadConfig::Flow(_) => HeadFamily::Flow,
            HeadConfig::Fast(_) => HeadFamily::Fast,
        }
    }
}

/// `framework.action_model:` — the keys every head reads, and the framework's head's own section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionModelConfig {
    /// `MLP` (OFT), `DiT-B`/`DiT-L` (GR00T), `LayerwiseFM` (PI), `FAST`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_model_type: Option<String>,
    #[serde(default = "default_action_dim")]
    pub action_dim: usize,
    /// State dimension; absent, null or 0 means the model takes no state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_dim: Option<usize>,
    /// Actions per chunk `T`. StarVLA's legacy `future_action_window_size` is `T - 1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_horizon: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub future_action_window_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub past_action_window_size: Option<usize>,
    /// Pad every embodiment's actions to this width (cross-embodiment); defaults to `action_dim`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_action_dim: Option<usize>,
    /// The head's parameters, and so its products, in bf16 (the optimizer keeps f32 master
    /// weights; noise, flow times, actions and the loss stay f32). Absent: as the backbone
    /// (`framework.qwenvl.use_bf16`), as StarVLA's bf16 training step runs its head. Not a
    /// StarVLA key; a backend without bf16 (the CPU's) runs the head in f32 and says so. FAST has
    /// no parameters of its own (the backbone's language model answers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub use_bf16: Option<bool>,
    /// The head's own keys, written back into the same flat mapping. Typed by
    /// [`ActionModelConfig::from_tree`] once `framework.name` has said which head reads them.
    #[serde(flatten, skip_deserializing, default = "unchosen_head")]
    pub head: HeadConfig,
}

fn default_action_dim() -> usize {
    7
}

/// What `head` holds between serde's pass over the shared keys and the head's own pass.
fn unchosen_head() -> HeadConfig {
    HeadConfig::empty(HeadFamily::Oft)
}

impl ActionModelConfig {
    /// Where the section sits in the YAML.
    pub const PATH: &str = "framework.action_model";

    /// The keys every head reads.
    pub const KEYS: &[&str] = &[
        "action_model_type",
        "action_dim",
        "state_dim",
        "action_horizon",
        "future_action_window_size",
        "past_action_window_size",
        "max_action_dim",
        "use_bf16",
    ];

    /// The shared keys at their defaults, with `head`'s section.
    pub fn new(head: HeadConfig) -> Self {
        Self {
            action_model_type: None,
            action_dim: default_action_dim(),
            state_dim: None,
            action_horizon: None,
            future_action_window_size: None,
            past_action_window_size: None,
            max_action_dim: None,
            use_bf16: None,
            head,
        }
    }

    /// Types StarVLA's flat `framework.action_model` mapping for `framework`, whose head reads the
    /// section of `family`; keys of other heads are typed as theirs and pushed onto `ignored`
    /// (dotted path, reason). `file` names the source in errors.
    pub fn from_tree(tree: Value, framework: &str, family: HeadFamily, file: &str, ignored: &mut Vec<(String, String)>) -> Result<Self> {
        let map = match tree {
            Value::Null => Map::new(),
            Value::Object(m) => m,
            other => return Err(Error::config(file, Self::PATH, format!("must be a map, got {other}"))),
        };
        let (mut shared, mut own) = (Map::new(), Map::new());
        for (key, value) in map {
            if Self::KEYS.contains(&key.as_str()) {
                shared.insert(key, value);
            } else if family.keys().contains(&key.as_str()) {
                own.insert(key, value);
            } else if let Some(other) = HeadFamily::ALL.into_iter().find(|f| f.keys().contains(&key.as_str())) {
                other.section(Value::Object(Map::from_iter([(key.clone(), value)])), file)?;
                ignored.push((format!("{}.{key}", Self::PATH), format!("read by {}; {framework} uses {}", other.describe(), family.describe())));
            } else {
                let reads = Self::KEYS.iter().chain(family.keys()).map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ");
                return Err(Error::config(
                    file,
                    format!("{}.{key}", Self::PATH),
                    format!("unknown key: no head built here reads it ({framework} uses {}, which reads {reads})", family.describe()),
                ));
            }
        }
        let mut am: ActionModelConfig = typed(Value::Object(shared), Self::PATH, file)?;
        am.head = family.section(Value::Object(own), file)?;
        Ok(am)
    }

    /// The OFT head's section, when the framework's head is OFT.
    pub fn oft(&self) -> Option<&OftConfig> {
        match &self.head {
            HeadConfig::Oft(c) => Some(c),
            _ => None,
        }
    }

    /// The flow head's section, when the framework's head is GR00T's or PI's.
    pub fn flow(&self) -> Option<&FlowConfig> {
        match &self.head {
            HeadConfig::Flow(c) => Some(c),
            _ => None,
        }
    }

    /// The FAST head's section, when the framework's head is FAST.
    pub fn fast(&self) -> Option<&FastConfig> {
        match &self.head {
            HeadConfig::Fast(c) => Some(c),
            _ => None,
        }
    }

    /// The chunk length: `action_horizon`, else `future_action_window_size + 1`, else `default`.
    /// When both are given and disagree, `action_horizon` wins (as in StarVLA's compat layer).
    pub fn horizon_or(&self, default: usize) -> usize {
        self.action_horizon.or(self.future_action_window_size.map(|f| f + 1)).unwrap_or(default)
    }

    /// The state dimension, `None` when the model takes no state.
    pub fn state_dim(&self) -> Option<usize> {
        self.state_dim.filter(|&d| d > 0)
    }

    /// The padded action width.
    pub fn padded_action_dim(&self) -> usize {
        self.max_action_dim.unwrap_or(self.action_dim).max(self.action_dim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each section's `KEYS` are exactly the keys it serialises when every one is set.
    #[test]
    fn every_section_lists_its_keys() {
        let all = |v: Value| -> Vec<String> {
            let mut keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            keys.sort();
            keys
        };
        let sorted = |k: &[&str]| -> Vec<String> {
            let mut keys: Vec<String> = k.iter().map(|s| s.to_string()).collect();
            keys.sort();
            keys
        };
        let oft = OftConfig { action_hidden_dim: Some(1) };
        assert_eq!(all(serde_json::to_value(oft).unwrap()), sorted(OftConfig::KEYS));
        let fast = FastConfig { fast_tokenizer: Some("d".into()) };
        assert_eq!(all(serde_json::to_value(fast).unwrap()), sorted(FastConfig::KEYS));
        let flow = FlowConfig {
            hidden_size: Some(1),
            add_pos_embed: Some(true),
            max_seq_len: Some(1),
            repeated_diffusion_steps: Some(1),
            noise_beta_alpha: Some(1.0),
            noise_beta_beta: Some(1.0),
            noise_s: Some(1.0),
            num_timestep_buckets: Some(1),
            num_inference_timesteps: Some(1),
            num_target_vision_tokens: Some(1),
            diffusion_model_cfg: Some(DiffusionModelConfig::default()),
            rtc: Some(RtcOptions::new(1, RtcMode::Guided)),
        };
        assert_eq!(all(serde_json::to_value(flow).unwrap()), sorted(FlowConfig::KEYS));
        let mut shared = ActionModelConfig::new(HeadConfig::empty(HeadFamily::Fast));
        (shared.action_model_type, shared.state_dim, shared.action_horizon) = (Some("FAST".into()), Some(1), Some(1));
        (shared.future_action_window_size, shared.past_action_window_size, shared.max_action_dim) = (Some(0), Some(0), Some(7));
        shared.use_bf16 = Some(true);
        assert_eq!(all(serde_json::to_value(shared).unwrap()), sorted(ActionModelConfig::KEYS));
        // No key belongs to two sections: which head reads a key is never ambiguous.
        for (i, a) in HeadFamily::ALL.iter().enumerate() {
            assert!(a.keys().iter().all(|k| !ActionModelConfig::KEYS.contains(k)), "{a:?} and the shared keys");
            for b in &HeadFamily::ALL[i + 1..] {
                assert!(a.keys().iter().all(|k| !b.keys().contains(k)), "{a:?} / {b:?}");
            }
        }
    }
}
