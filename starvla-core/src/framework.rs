//! The outer contract: `forward(raw examples) -> losses` and `predict_action(raw examples) ->
//! normalised actions [B, T, D]`. A benchmark client, a robot, the trainer and the server all talk
//! to a model through this trait and nothing else.

use std::collections::BTreeMap;

use burn::tensor::{Tensor, backend::Backend};

use crate::error::{Error, Result};
use crate::example::Example;

/// Named scalar losses (`action_loss`, optionally `vlm_loss`, ...), each a `[1]` tensor that
/// still carries its autodiff graph.
#[derive(Debug, Clone)]
pub struct Losses<B: Backend> {
    entries: BTreeMap<String, Tensor<B, 1>>,
}

impl<B: Backend> Default for Losses<B> {
    fn default() -> Self {
        Self { entries: BTreeMap::new() }
    }
}

impl<B: Backend> Losses<B> {
    /// The name StarVLA gives the action loss.
    pub const ACTION: &'static str = "action_loss";
    /// The name StarVLA gives the co-training VLM loss.
    pub const VLM: &'static str = "vlm_loss";

    /// Losses holding only `action_loss`.
    pub fn action(loss: Tensor<B, 1>) -> Self {
        let mut l = Self::default();
        l.insert(Self::ACTION, loss);
        l
    }

    pub fn insert(&mut self, name: impl Into<String>, loss: Tensor<B, 1>) {
        self.entries.insert(name.into(), loss);
    }

    pub fn get(&self, name: &str) -> Option<&Tensor<B, 1>> {
        self.entries.get(name)
    }

    /// The action loss, or an error when the framework did not produce one.
    pub fn action_loss(&self) -> Result<&Tensor<B, 1>> {
        self.get(Self::ACTION).ok_or_else(|| Error::Input("framework returned no `action_loss`".into()))
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.entries.keys().map(String::as_str)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&str, &Tensor<B, 1>)> {
        self.entries.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// Moves every loss of `other` into `self` (e.g. a VLM loss beside the action loss).
    pub fn extend(&mut self, other: Losses<B>) {
        self.entries.extend(other.entries);
    }

    /// `sum_k scale(k) * loss_k`: the trainer's objective (StarVLA's `loss_scale`).
    pub fn weighted_total(&self, scale: impl Fn(&str) -> f64) -> Result<Tensor<B, 1>> {
        let mut total: Option<Tensor<B, 1>> = None;
        for (name, loss) in &self.entries {
            let term = loss.clone().mul_scalar(scale(name));
            total = Some(match total {
                Some(t) => t + term,
                None => term,
            });
        }
        total.ok_or_else(|| Error::Input("no losses to sum".into()))
    }

    /// Host values for logging.
    pub fn to_scalars(&self) -> BTreeMap<String, f64> {
        self.entries.iter().map(|(k, v)| (k.clone(), v.clone().into_scalar_f64())).collect()
    }
}

/// Reads a one-element tensor back to the host as f64.
pub trait IntoScalarF64 {
    fn into_scalar_f64(self) -> f64;
}

impl<B: Backend> IntoScalarF64 for Tensor<B, 1> {
    fn into_scalar_f64(self) -> f64 {
        let data = self.into_data().convert::<f64>();
        data.as_slice::<f64>().map(|s| s[0]).unwrap_or(f64::NAN)
    }
}

/// A VLA framework: a vision-language backbone plus an action head, behind the one I/O contract.
pub trait Framework<B: Backend> {
    /// The registry name (e.g. `QwenOFT`).
    fn name(&self) -> &str;

    /// Actions per chunk (`T`).
    fn action_horizon(&self) -> usize;

    /// Action dimensions (`D`, the padded maximum for cross-embodiment models).
    fn action_dim(&self) -> usize;

    /// Training: raw examples with normalised `action` chunks -> named losses.
    fn forward(&self, examples: &[Example]) -> Result<Losses<B>>;

    /// Inference: raw examples -> normalised actions `[B, T, D]`.
    fn predict_action(&self, examples: &[Example]) -> Result<Tensor<B, 3>>;

    /// The causal-LM loss of a batch of chat samples, for co-training on VLM data
    /// (`datasets.vlm_data`, weighted by `trainer.loss_scale.vlm`). Frameworks whose backbone
    /// has no language-model head return an error saying so.
    fn vlm_loss(&self, _conversations: &[crate::conversation::Conversation]) -> Result<Tensor<B, 1>> {
        Err(Error::Unsupported(format!(
            "framework `{}` has no language-model head: VLM co-training (datasets.vlm_data) needs a Qwen-VL framework",
            self.name()
        )))
    }
}

/// A borrowed framework is one too: a [`crate::Framework`] user that takes its model by value
/// (a policy, an evaluator) can run the model a trainer still holds.
impl<B: Backend, F: Framework<B> + ?Sized> Framework<B> for &F {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn action_horizon(&self) -> usize {
        (**self).action_horizon()
    }
    fn action_dim(&self) -> usize {
        (**self).action_dim()
    }
    fn forward(&self, examples: &[Example]) -> Result<Losses<B>> {
        (**self).forward(examples)
    }
    fn predict_action(&self, examples: &[Example]) -> Result<Tensor<B, 3>> {
        (**self).predict_action(examples)
    }
    fn vlm_loss(&self, conversations: &[crate::conversation::Conversation]) -> Result<Tensor<B, 1>> {
        (**self).vlm_loss(conversations)
    }
}
