//! The **FAST** head (Pertsch et al. 2025, the tokenisation behind pi0-FAST; StarVLA's
//! `QwenFast`): a token-emitting head over any backbone with a language-model head. The action
//! chunk is DCT-compressed and BPE-tokenised; BPE id `k` is the LLM token `<robot_action_k>` (2048
//! special tokens appended to the backbone's vocabulary when the framework is built). Training: the
//! answer after StarVLA's prompt is the action tokens followed by `<|im_end|>\n`, the loss the
//! backbone's causal-LM cross-entropy on it ([`Backbone::answer_loss`]). Inference: greedy
//! generation constrained, step by step, to the action tokens that keep the answer decodable to
//! exactly one `[T, D]` chunk and to the end token once it does ([`super::length_constraint`];
//! StarVLA decodes unconstrained and returns zeros for a malformed answer), then BPE decode,
//! un-offset, un-scale and inverse DCT. An answer that does not decode to a whole chunk is an error
//! naming why, never zeros.
//!
//! Cross-embodiment: chunks are padded to the model's action dimension with zeros, and dimensions
//! an example's `action_mask` marks as padding are zeroed before tokenising, so padding carries
//! no information the model could learn from; predicted padding dimensions are returned as zero.

use std::marker::PhantomData;
use std::path::Path;

use burn::module::Module;
use burn::tensor::{Tensor, TensorData, backend::Backend};
use starvla_core::config::{ActionModelConfig, FastConfig};
use starvla_core::example::validate_batch;
use starvla_core::head::ActionBatch;
use starvla_core::{ActionHead, Backbone, BackboneOutput, BackboneRequest, Error, Example, Losses, Matrix, Result};

use super::tokenizer::FastTokenizer;
use super::{ACTION_TOKEN_COUNT, action_token};

/// The FAST head; see the module docs. It has no parameters of its own: the backbone's
/// language-model head (with the action tokens' rows) predicts the answer.
#[derive(Module, Debug)]
pub struct FastHead<B: Backend> {
    /// `None` until fitted on training actions or loaded from a directory.
    pub action_tokenizer: Option<FastTokenizer>,
    /// LLM id of `<robot_action_0>`.
    pub action_token_base: u32,
    /// The token that ends the answer (`<|im_end|>`), and the text after it in a training answer.
    pub end_token: u32,
    pub end_text: String,
    pub action_horizon: usize,
    pub action_dim: usize,
    pub phantom: PhantomData<B>,
}

/// The 2048 action tokens the backbone's vocabulary is extended with, in id order.
pub fn action_token_names() -> Vec<String> {
    (0..ACTION_TOKEN_COUNT).map(action_token).collect()
}

/// StarVLA's QwenFast chunk length when `framework.action_model` gives none.
pub const FAST_DEFAULT_HORIZON: usize = 16;

impl<B: Backend> FastHead<B> {
    /// The head from the shared keys of `framework.action_model` (`am`) and the FAST section
    /// (`fast`: the tokenizer directory to load, if any), answering with action tokens from id
    /// `action_token_base` on and ending with `end_token` (text `end_text`).
    pub fn from_section(am: &ActionModelConfig, fast: &FastConfig, action_token_base: u32, end_token: u32, end_text: String) -> Result<Self> {
        let (horizon, action_dim) = (am.horizon_or(FAST_DEFAULT_HORIZON), am.padded_action_dim());
        let head = Self::new(action_token_base, end_token, end_text, horizon, action_dim);
        match &fast.fast_tokenizer {
            Some(dir) => head.with_action_tokenizer(FastTokenizer::from_dir(Path::new(dir), horizon, action_dim)?),
            None => Ok(head),
        }
    }

    /// A head answering with action tokens from id `action_token_base` on, ending with
    /// `end_token` (whose text is `end_text`).
    pub fn new(action_token_base: u32, end_token: u32, end_text: String, action_horizon: usize, action_dim: usize) -> Self {
        Self { action_tokenizer: None, action_token_base, end_token, end_text, action_horizon, action_dim, phantom: PhantomData }
    }

    /// Uses an already fitted tokenizer (its chunk shape must be the model's).
    pub fn with_action_tokenizer(mut self, tok: FastTokenizer) -> Result<Self> {
        if [tok.time_horizon, tok.action_dim] != [self.action_horizon, self.action_dim] {
            return Err(Error::Input(format!(
                "FAST tokenizer is for [{}, {}] chunks, the model predicts [{}, {}]",
                tok.time_horizon, tok.action_dim, self.action_horizon, self.action_dim
            )));
        }
        if tok.bpe_vocab_size() > ACTION_TOKEN_COUNT {
            return Err(Error::Input(format!("FAST tokenizer has {} BPE tokens, the LLM has {ACTION_TOKEN_COUNT} action tokens", tok.bpe_vocab_size())));
        }
        self.action_tokenizer = Some(tok);
        Ok(self)
    }

    /// Fits the BPE (scale 10, vocabulary 2048, as StarVLA's pretrained FAST) on training chunks
    /// of the examples' normalised actions, prepared as training prepares them.
    pub fn fit_action_tokenizer(self, examples: &[Example]) -> Result<Self> {
        let chunks = examples.iter().enumerate().map(|(i, ex)| self.target_chunk(i, ex)).collect::<Result<Vec<_>>>()?;
        let tok = FastTokenizer::fit(&chunks, 10.0, ACTION_TOKEN_COUNT)?;
        self.with_action_tokenizer(tok)
    }

    /// Writes the fitted tokenizer (`processor_config.json` + `tokenizer.json`) to `dir`, the
    /// directory `framework.action_model.fast_tokenizer` loads back.
    pub fn save_action_tokenizer(&self, dir: &Path) -> Result<()> {
        self.tokenizer()?.save(dir)
    }

    fn tokenizer(&self) -> Result<&FastTokenizer> {
        self.action_tokenizer.as_ref().ok_or_else(|| {
            Error::Input(
                "QwenFast has no action tokenizer: set framework.action_model.fast_tokenizer to a FAST \
                 tokenizer directory, or fit one on the training actions (FastHead::fit_action_tokenizer)"
                    .into(),
            )
        })
    }

    /// Example `i`'s chunk padded to the model's dimension, masked dimensions zeroed.
    fn target_chunk(&self, i: usize, ex: &Example) -> Result<Matrix> {
        let a = ex.require_action(i)?;
        if a.rows() != self.action_horizon || a.cols() > self.action_dim {
            return Err(Error::Input(format!(
                "example {i}: action chunk is {:?}, the model predicts [{}, <= {}]",
                a.shape(),
                self.action_horizon,
                self.action_dim
            )));
        }
        let (mut m, _) = a.pad_cols(self.action_dim, 0.0)?;
        if let Some(mask) = &ex.action_mask {
            for r in 0..m.rows() {
                for (c, v) in m.row_mut(r).iter_mut().enumerate() {
                    if !mask.get(c).copied().unwrap_or(false) {
                        *v = 0.0;
                    }
                }
            }
        }
        Ok(m)
    }

    /// The LLM ids of a chunk's action answer.
    pub fn action_ids(&self, chunk: &Matrix) -> Result<Vec<u32>> {
        Ok(self.tokenizer()?.encode(chunk)?.into_iter().map(|k| self.action_token_base + k).collect())
    }

    /// LLM answer ids (action tokens, maybe the end token) -> the chunk, or the reason it is
    /// malformed.
    pub fn decode_answer(&self, ids: &[u32]) -> Result<Matrix> {
        let tok = self.tokenizer()?;
        let end = ids.iter().position(|&t| t == self.end_token).unwrap_or(ids.len());
        let range = self.action_token_base..self.action_token_base + tok.bpe_vocab_size() as u32;
        let bpe = ids[..end]
            .iter()
            .map(|&t| {
                if range.contains(&t) {
                    Ok(t - self.action_token_base)
                } else {
                    Err(Error::Input(format!("FAST decode: token {t} is not an action token (ids {}..{})", range.start, range.end)))
                }
            })
            .collect::<Result<Vec<_>>>()?;
        tok.decode(&bpe)
    }

    /// The training answer of each example: its action tokens, then the end of the turn.
    fn answers(&self, examples: &[Example]) -> Result<Vec<String>> {
        examples
            .iter()
            .enumerate()
            .map(|(i, ex)| {
                let ids = self.action_ids(&self.target_chunk(i, ex)?)?;
                let tokens: String = ids.iter().map(|&id| action_token((id - self.action_token_base) as usize)).collect();
                Ok(format!("{tokens}{}", self.end_text))
            })
            .collect()
    }

    /// Per example, the greedy answer ids, constrained to decode to one chunk (end token included).
    pub fn generate(&self, backbone: &dyn Backbone<B>, examples: &[Example]) -> Result<Vec<Vec<u32>>> {
        let constraint = self.tokenizer()?.length_constraint()?;
        let (base, end) = (self.action_token_base, self.end_token);
        let allowed = |_: usize, emitted: &[u32]| -> Result<Vec<u32>> {
            // Until the end token every emitted token is an action token (the constraint saw to it).
            let bpe = emitted
                .iter()
                .map(|&t| t.checked_sub(base).ok_or_else(|| Error::Input(format!("FAST decode: token {t} is not an action token"))))
                .collect::<Result<Vec<_>>>()?;
            let (ids, can_end) = constraint.allowed(&bpe)?;
            Ok(ids.into_iter().map(|k| base + k).chain(can_end.then_some(end)).collect())
        };
        backbone.generate_answers(&BackboneRequest::plain(examples), constraint.max_tokens() + 1, end, &allowed)
    }

    fn loss_through(&self, backbone: &dyn Backbone<B>, examples: &[Example]) -> Result<Losses<B>> {
        validate_batch(examples)?;
        let answers = self.answers(examples)?;
        Ok(Losses::action(backbone.answer_loss(&BackboneRequest::plain(examples), &answers)?))
    }

    fn sample_through(&self, backbone: &dyn Backbone<B>, examples: &[Example], device: &B::Device) -> Result<Tensor<B, 3>> {
        validate_batch(examples)?;
        let answers = self.generate(backbone, examples)?;
        let (t, d) = (self.action_horizon, self.action_dim);
        let mut data = Vec::with_capacity(examples.len() * t * d);
        for (i, (ids, ex)) in answers.iter().zip(examples).enumerate() {
            let chunk = self.decode_answer(ids).map_err(|e| Error::Input(format!("example {i}: {e}")))?;
            for r in 0..t {
                for (c, &v) in chunk.row(r).iter().enumerate() {
                    let real = ex.action_mask.as_ref().is_none_or(|m| m.get(c).copied().unwrap_or(false));
                    data.push(if real { v } else { 0.0 });
                }
            }
        }
        Ok(Tensor::from_data(TensorData::new(data, [examples.len(), t, d]), device))
    }
}

impl<B: Backend> ActionHead<B> for FastHead<B> {
    fn loss(&self, _backbone: &BackboneOutput<B>, _batch: &ActionBatch<B>) -> Result<Losses<B>> {
        Err(Error::Unsupported("the FAST head answers in tokens: it trains through the backbone's language model (token_loss), not on its states".into()))
    }

    fn sample(&self, _backbone: &BackboneOutput<B>, _batch: &ActionBatch<B>) -> Result<Tensor<B, 3>> {
        Err(Error::Unsupported("the FAST head answers in tokens: it samples through the backbone's language model (token_sample), not from its states".into()))
    }

    fn token_loss(&self, backbone: &dyn Backbone<B>, examples: &[Example]) -> Option<Result<Losses<B>>> {
        Some(self.loss_through(backbone, examples))
    }

    fn token_sample(&self, backbone: &dyn Backbone<B>, examples: &[Example], device: &B::Device) -> Option<Result<Tensor<B, 3>>> {
        Some(self.sample_through(backbone, examples, device))
    }
}
