//! The inner contract, first half: a vision-language backbone turns raw examples into the hidden
//! states of every layer. Heads read what they need from [`BackboneOutput`] and never see pixels
//! or token ids, so any head runs on any backbone.

use std::collections::BTreeMap;

use burn::tensor::{Bool, DType, Tensor, backend::Backend};

use crate::error::{Error, Result};
use crate::example::Example;

/// What a framework asks of its backbone for one batch.
#[derive(Debug, Clone)]
pub struct BackboneRequest<'a> {
    /// The raw examples (images and instructions).
    pub examples: &'a [Example],
    /// Per example, text the head appends to the user prompt after the instruction (OFT's action
    /// placeholders, discretised state); empty when the head adds nothing.
    pub prompt_suffixes: Vec<String>,
    /// Tokens whose positions the head needs (e.g. OFT's placeholder token).
    pub named_tokens: Vec<String>,
}

impl<'a> BackboneRequest<'a> {
    /// A request that adds nothing to the prompts.
    pub fn plain(examples: &'a [Example]) -> Self {
        Self { examples, prompt_suffixes: vec![String::new(); examples.len()], named_tokens: Vec::new() }
    }
}

/// What a backbone returns for a batch of `B` sequences of (padded) length `L`.
#[derive(Debug, Clone)]
pub struct BackboneOutput<B: Backend> {
    /// `hidden_states[0]` is the embedding output, `hidden_states[k]` the output of layer `k`;
    /// each `[B, L, H]`, in the backbone's dtype (bf16 for a bf16 Qwen-VL).
    pub hidden_states: Vec<Tensor<B, 3>>,
    /// `[B, L]`, `true` at real tokens, `false` at padding.
    pub attention_mask: Tensor<B, 2, Bool>,
    /// For each requested named token: per example, its positions in the sequence, in order.
    pub named_positions: BTreeMap<String, Vec<Vec<usize>>>,
}

/// `h` in `dtype`: a head reads the states in its own precision (f32, or bf16 beside a bf16
/// backbone; the gradient flows back through the cast in the backbone's dtype), so no product
/// mixes two dtypes. Cast only what a head reads: a 4B Qwen-VL has 37 hidden states and a head
/// one to a few.
fn in_dtype<B: Backend>(h: &Tensor<B, 3>, dtype: DType) -> Tensor<B, 3> {
    if h.dtype() == dtype { h.clone() } else { h.clone().cast(dtype) }
}

impl<B: Backend> BackboneOutput<B> {
    /// The last layer's hidden states `[B, L, H]`, in f32.
    pub fn last_hidden(&self) -> Tensor<B, 3> {
        self.last_hidden_in(DType::F32)
    }

    /// The last layer's hidden states `[B, L, H]`, in `dtype` (the reading head's).
    pub fn last_hidden_in(&self, dtype: DType) -> Tensor<B, 3> {
        in_dtype(self.hidden_states.last().expect("a backbone returns at least one hidden state"), dtype)
    }

    /// The outputs of the last `n` layers (PI's layer-wise cross-attention), in f32.
    pub fn last_layers(&self, n: usize) -> Result<Vec<Tensor<B, 3>>> {
        self.last_layers_in(n, DType::F32)
    }

    /// [`Self::last_layers`] in `dtype` (the reading head's).
    pub fn last_layers_in(&self, n: usize, dtype: DType) -> Result<Vec<Tensor<B, 3>>> {
        let layers = self.hidden_states.len().saturating_sub(1);
        if n > layers {
            return Err(Error::Input(format!("asked for the last {n} layers of a backbone with {layers}")));
        }
        Ok(self.hidden_states[self.hidden_states.len() - n..].iter().map(|h| in_dtype(h, dtype)).collect())
    }

    /// Positions of `token` per example, or an error naming it.
    pub fn positions(&self, token: &str) -> Result<&Vec<Vec<usize>>> {
        self.named_positions.get(token).ok_or_else(|| Error::Input(format!("backbone output has no positions for `{token}`")))
    }
}

/// A vision-language backbone.
pub trait Backbone<B: Backend> {
    /// Width `H` of the hidden states.
    fn hidden_size(&self) -> usize;

    /// Number of layers (the hidden states hold `num_layers + 1` entries).
    fn num_layers(&self) -> usize;

    /// Raw examples -> hidden states of every layer, mask and named token positions.
    fn encode(&self, request: &BackboneRequest<'_>) -> Result<BackboneOutput<B>>;

    /// Causal-LM loss over chat samples (labels on loss-carrying segments only), for VLM
    /// co-training. Backbones without a language-model head say so.
    fn lm_loss(&self, _conversations: &[crate::conversation::Conversation]) -> Result<Tensor<B, 1>> {
        Err(Error::Unsupported("this backbone has no language-model head: VLM co-training (datasets.vlm_data) needs a Qwen-VL backbone".into()))
    }

    /// A token-emitting head's training loss: the causal-LM cross-entropy of `answers[i]` (text,
    /// e.g. FAST's action tokens and the end of the turn) after example `i`'s prompt, with labels
    /// on the answers only.
    fn answer_loss(&self, _request: &BackboneRequest<'_>, _answers: &[String]) -> Result<Tensor<B, 1>> {
        Err(Error::Unsupported("this backbone has no language-model head: token-emitting heads (FAST) need a Qwen-VL backbone".into()))
    }

    /// A token-emitting head's inference: per example, the greedy answer ids after its prompt,
    /// each step restricted to `allowed(example, emitted so far)`, at most `max_new_tokens`,
    /// stopping at `end` (included).
    fn generate_answers(&self, _request: &BackboneRequest<'_>, _max_new_tokens: usize, _end: u32, _allowed: AllowedTokens<'_>) -> Result<Vec<Vec<u32>>> {
        Err(Error::Unsupported("this backbone has no language-model head: token-emitting heads (FAST) need a Qwen-VL backbone".into()))
    }
}

/// Which token ids may come next: `(example, ids emitted so far) -> allowed ids`.
pub type AllowedTokens<'a> = &'a dyn Fn(usize, &[u32]) -> Result<Vec<u32>>;
