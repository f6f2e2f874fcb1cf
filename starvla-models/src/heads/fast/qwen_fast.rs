//! **QwenFast**: Qwen3-VL answering with FAST action tokens (Pertsch et al. 2025, the
//! tokenisation behind pi0-FAST; StarVLA's `QwenFast`). The action chunk is DCT-compressed and
//! BPE-tokenised; BPE id `k` is the LLM token `<robot_action_k>` (2048 special tokens appended to
//! the vocabulary, embedding and `lm_head` rows drawn from N(0, 0.02)). Training: the prompt is
//! StarVLA's user turn (images, `CoT_prompt`, generation prompt) and the answer the action tokens
//! followed by `<|im_end|>\n`; labels are -100 before the first action token and on padding, the
//! loss causal-LM cross-entropy. Inference: greedy generation constrained, step by step, to the
//! action tokens that keep the answer decodable to exactly one `[T, D]` chunk and to `<|im_end|>`
//! once it does ([`super::length_constraint`]; StarVLA decodes unconstrained and returns zeros for a
//! malformed answer), then BPE decode, un-offset, un-scale and inverse DCT. An answer from
//! elsewhere that does not decode to a whole chunk is an error naming why, never zeros.
//!
//! Cross-embodiment: chunks are padded to the model's action dimension with zeros, and dimensions
//! an example's `action_mask` marks as padding are zeroed before tokenising, so padding carries
//! no information the model could learn from; predicted padding dimensions are returned as zero.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Tensor, TensorData, backend::Backend};
use starvla_core::conversation::{Conversation, Segment};
use starvla_core::example::validate_batch;
use starvla_core::{BackboneRequest, Error, Example, Framework, Losses, Matrix, Result};

use super::tokenizer::FastTokenizer;
use super::{ACTION_TOKEN_COUNT, action_token};
use crate::qwen3_vl::QwenBackbone;
use crate::qwen3_vl::chat::IM_END;
use crate::qwen3_vl::generate::{GenerateOptions, greedy_constrained};
use crate::qwen3_vl::lm_loss::causal_lm_loss;

/// The FAST composition; see the module docs.
#[derive(Module, Debug)]
pub struct QwenFast<B: Backend> {
    pub qwen_vl_interface: QwenBackbone<B>,
    /// `None` until fitted on training actions or loaded from a directory.
    pub action_tokenizer: Option<FastTokenizer>,
    /// LLM id of `<robot_action_0>`.
    pub action_token_base: u32,
    /// `<|im_end|>`: ends the answer.
    pub end_token: u32,
    pub action_horizon: usize,
    pub action_dim: usize,
    pub name: String,
}

impl<B: Backend> QwenFast<B> {
    /// Extends the backbone's vocabulary with the 2048 action tokens.
    pub fn new(backbone: QwenBackbone<B>, action_horizon: usize, action_dim: usize) -> Result<Self> {
        let names: Vec<String> = (0..ACTION_TOKEN_COUNT).map(action_token).collect();
        let (backbone, base) = backbone.add_tokens(&names)?;
        let end_token = backbone.tokenizer.im_end_id.ok_or_else(|| Error::Input(format!("QwenFast: the tokenizer has no `{IM_END}` to end answers with")))?;
        Ok(Self {
            qwen_vl_interface: backbone,
            action_tokenizer: None,
            action_token_base: base,
            end_token,
            action_horizon,
            action_dim,
            name: "QwenFast".into(),
        })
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
                 tokenizer directory, or fit one on the training actions (QwenFast::fit_action_tokenizer)"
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

    fn chats(&self, examples: &[Example], answers: Option<&[Vec<u32>]>) -> Result<Vec<Conversation>> {
        let bb = &self.qwen_vl_interface;
        let turns = bb.user_turns(&BackboneRequest::plain(examples))?;
        Ok(turns
            .into_iter()
            .enumerate()
            .map(|(i, (images, prompt))| {
                let mut segments = vec![Segment { text: prompt, loss: false }];
                if let Some(answers) = answers {
                    let actions: String = answers[i].iter().map(|&id| action_token((id - self.action_token_base) as usize)).collect();
                    segments.push(Segment { text: format!("{actions}{IM_END}\n"), loss: true });
                }
                Conversation { images, segments }
            })
            .collect())
    }

    /// Per example, the greedy answer ids, constrained to decode to one chunk (end token included).
    pub fn generate(&self, examples: &[Example]) -> Result<Vec<Vec<u32>>> {
        let tok = self.tokenizer()?;
        let constraint = tok.length_constraint()?;
        let bb = &self.qwen_vl_interface;
        let chats = self.chats(examples, None)?;
        let (batch, _) = bb.tokenize_chats(&chats)?;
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
        let options = GenerateOptions { max_new_tokens: constraint.max_tokens() + 1, eos_token_ids: vec![end], pad_token_id: end };
        greedy_constrained(&bb.model, &bb.config, &batch, &options, Some(&allowed))
    }
}

impl<B: Backend> Framework<B> for QwenFast<B> {
    fn name(&self) -> &str {
        &self.name
    }

    fn action_horizon(&self) -> usize {
        self.action_horizon
    }

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn vlm_loss(&self, conversations: &[starvla_core::Conversation]) -> Result<Tensor<B, 1>> {
        starvla_core::Backbone::lm_loss(&self.qwen_vl_interface, conversations)
    }

    fn forward(&self, examples: &[Example]) -> Result<Losses<B>> {
        validate_batch(examples)?;
        let answers = examples.iter().enumerate().map(|(i, ex)| self.action_ids(&self.target_chunk(i, ex)?)).collect::<Result<Vec<_>>>()?;
        let bb = &self.qwen_vl_interface;
        let (batch, labels) = bb.tokenize_chats(&self.chats(examples, Some(&answers))?)?;
        let out = bb.model.forward(&bb.config, &batch, false, None)?;
        let last = out.hidden_states.last().expect("final hidden").clone();
        Ok(Losses::action(causal_lm_loss(bb.model.logits(last), &labels)?))
    }

    fn predict_action(&self, examples: &[Example]) -> Result<Tensor<B, 3>> {
        validate_batch(examples)?;
        let answers = self.generate(examples)?;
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
        let device = self.qwen_vl_interface.model.model.language_model.embed_tokens.weight.device();
        Ok(Tensor::from_data(TensorData::new(data, [examples.len(), t, d]), &device))
    }
}
