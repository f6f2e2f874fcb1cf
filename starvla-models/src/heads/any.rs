//! Every action head built here, as one module type the frameworks compose with any backbone
//! ([`crate::frameworks`]). Adding a head: its module, one variant here (and its arm in each
//! `match`), one line in the framework table.

use burn::module::Module;
use burn::tensor::{Tensor, backend::Backend};
use starvla_core::head::ActionBatch;
use starvla_core::{ActionHead, Backbone, BackboneOutput, Example, Losses, Result};

use super::fast::FastHead;
use super::{FlowMatchingHead, OftHead};

/// A head under StarVLA's attribute name `action_model`.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum AnyHead<B: Backend> {
    /// OFT: parallel L1 regression from placeholder tokens.
    Oft(OftHead<B>),
    /// The flow-matching DiT of GR00T and PI.
    Flow(FlowMatchingHead<B>),
    /// FAST action tokens answered by the backbone's language model.
    Fast(FastHead<B>),
}

impl<B: Backend> AnyHead<B> {
    pub fn flow(&self) -> Option<&FlowMatchingHead<B>> {
        match self {
            AnyHead::Flow(h) => Some(h),
            _ => None,
        }
    }

    pub fn fast(&self) -> Option<&FastHead<B>> {
        match self {
            AnyHead::Fast(h) => Some(h),
            _ => None,
        }
    }

    pub fn oft(&self) -> Option<&OftHead<B>> {
        match self {
            AnyHead::Oft(h) => Some(h),
            _ => None,
        }
    }
}

macro_rules! each {
    ($self:ident, $h:ident => $body:expr) => {
        match $self {
            AnyHead::Oft($h) => $body,
            AnyHead::Flow($h) => $body,
            AnyHead::Fast($h) => $body,
        }
    };
}

impl<B: Backend> ActionHead<B> for AnyHead<B> {
    fn prompt_suffix(&self, example: &Example) -> Result<String> {
        each!(self, h => h.prompt_suffix(example))
    }

    fn named_tokens(&self) -> Vec<String> {
        each!(self, h => h.named_tokens())
    }

    fn loss(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Losses<B>> {
        each!(self, h => h.loss(backbone, batch))
    }

    fn sample(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Tensor<B, 3>> {
        each!(self, h => h.sample(backbone, batch))
    }

    fn token_loss(&self, backbone: &dyn Backbone<B>, examples: &[Example]) -> Option<Result<Losses<B>>> {
        each!(self, h => h.token_loss(backbone, examples))
    }

    fn token_sample(&self, backbone: &dyn Backbone<B>, examples: &[Example], device: &B::Device) -> Option<Result<Tensor<B, 3>>> {
        each!(self, h => h.token_sample(backbone, examples, device))
    }
}
