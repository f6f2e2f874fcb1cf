//! Every backbone built here, as one module type the frameworks compose with any head
//! ([`crate::frameworks`]). Adding a backbone: its module folder, one variant here (and its arm
//! in each `match`), one line in the framework table.

use burn::module::Module;
use burn::tensor::{Tensor, backend::Backend};
use starvla_core::{AllowedTokens, Backbone, BackboneOutput, BackboneRequest, Conversation, Result};

use crate::qwen3_vl::QwenBackbone;
use crate::vit::VitBackbone;

/// Which backbone a framework is built on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackboneKind {
    /// Qwen-VL (Qwen3-VL or Qwen2.5-VL, by the snapshot): any number of images per example,
    /// placed in the prompt; a language-model head.
    QwenVl,
    /// The small ViT: a fixed number of camera views (`framework.vit.num_cameras`).
    Vit,
}

/// A backbone under StarVLA's attribute name `qwen_vl_interface` (an enum variant adds nothing to
/// the parameter paths).
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum AnyBackbone<B: Backend> {
    Vit(VitBackbone<B>),
    Qwen(QwenBackbone<B>),
}

impl<B: Backend> AnyBackbone<B> {
    pub fn kind(&self) -> BackboneKind {
        match self {
            AnyBackbone::Vit(_) => BackboneKind::Vit,
            AnyBackbone::Qwen(_) => BackboneKind::QwenVl,
        }
    }

    /// The Qwen-VL backbone, if this is one.
    pub fn qwen(&self) -> Option<&QwenBackbone<B>> {
        match self {
            AnyBackbone::Qwen(q) => Some(q),
            _ => None,
        }
    }

    pub fn qwen_mut(&mut self) -> Option<&mut QwenBackbone<B>> {
        match self {
            AnyBackbone::Qwen(q) => Some(q),
            _ => None,
        }
    }
}

macro_rules! each {
    ($self:ident, $b:ident => $body:expr) => {
        match $self {
            AnyBackbone::Vit($b) => $body,
            AnyBackbone::Qwen($b) => $body,
        }
    };
}

impl<B: Backend> Backbone<B> for AnyBackbone<B> {
    fn hidden_size(&self) -> usize {
        each!(self, b => b.hidden_size())
    }

    fn num_layers(&self) -> usize {
        each!(self, b => b.num_layers())
    }

    fn encode(&self, request: &BackboneRequest<'_>) -> Result<BackboneOutput<B>> {
        each!(self, b => b.encode(request))
    }

    fn lm_loss(&self, conversations: &[Conversation]) -> Result<Tensor<B, 1>> {
        each!(self, b => Backbone::lm_loss(b, conversations))
    }

    fn answer_loss(&self, request: &BackboneRequest<'_>, answers: &[String]) -> Result<Tensor<B, 1>> {
        each!(self, b => b.answer_loss(request, answers))
    }

    fn generate_answers(&self, request: &BackboneRequest<'_>, max_new_tokens: usize, end: u32, allowed: AllowedTokens<'_>) -> Result<Vec<Vec<u32>>> {
        each!(self, b => b.generate_answers(request, max_new_tokens, end, allowed))
    }
}
