//! Qwen3-VL as a StarVLA backbone (`qwen_vl_interface`): raw examples -> StarVLA's prompt -> the
//! processor -> the model with every hidden state.
//!
//! The prompt is StarVLA's: one user turn, the example's images first, then the
//! text `CoT_prompt` with `{instruction}` filled (the bare instruction without a template) and the
//! head's prompt suffix appended, chat-templated with `add_generation_prompt=True`, left-padded.
//! The module's parameters sit under `model.` (HF's `Qwen3VLForConditionalGeneration`), so a
//! framework's paths are StarVLA's `qwen_vl_interface.model.model.language_model...`.

use std::path::Path;

use burn::module::Module;
use burn::tensor::backend::Backend;
use starvla_core::conversation::{Conversation, Segment};
use starvla_core::{AllowedTokens, Backbone, BackboneOutput, BackboneRequest, Error, Result, RgbImage};

use super::chat::{ChatTemplate, QwenTokenizer};
use super::config::Qwen3VlConfig;
use super::generate::{GenerateOptions, greedy_constrained};
use super::processor::{ImageProcessor, ImageProcessorConfig};
use super::{MultimodalBatch, Precision, Qwen3Vl, Qwen3VlForConditionalGeneration, named_positions, prepare_rendered};

/// Qwen3-VL with its processor, tokenizer, chat template and StarVLA prompt template.
#[derive(Module, Debug)]
pub struct QwenBackbone<B: Backend> {
    /// HF `Qwen3VLForConditionalGeneration`.
    pub model: Qwen3VlForConditionalGeneration<B>,
    pub config: Qwen3VlConfig,
    pub processor: ImageProcessor,
    pub tokenizer: QwenTokenizer,
    pub chat_template: ChatTemplate,
    /// StarVLA's `datasets.vla_data.CoT_prompt` (with `{instruction}`); `None` = the instruction.
    pub cot_prompt: Option<String>,
    /// `framework.qwenvl.enable_gradient_checkpointing`: training recomputes the activations
    /// layer by layer ([`super::recompute`]) instead of keeping them.
    pub gradient_checkpointing: bool,
}

impl<B: Backend> From<Qwen3Vl<B>> for QwenBackbone<B> {
    fn from(v: Qwen3Vl<B>) -> Self {
        Self {
            model: v.model,
            config: v.config,
            processor: v.processor,
            tokenizer: v.tokenizer,
            chat_template: v.chat_template,
            cot_prompt: None,
            gradient_checkpointing: false,
        }
    }
}

impl<B: Backend> QwenBackbone<B> {
    /// Loads an HF snapshot (`config.json`, weights, `tokenizer.json`, chat template, processor).
    pub fn from_dir(dir: &Path, precision: Precision, device: &B::Device) -> Result<Self> {
        check_snapshot_dir(dir)?;
        Ok(Qwen3Vl::<B>::from_dir(dir, precision, device)?.into())
    }

    /// The snapshot's config, tokenizer, template and processor with randomly initialised weights
    /// (burn's default initialisers, drawn from the backend's seeded RNG).
    pub fn random_from_dir(dir: &Path, precision: Precision, device: &B::Device) -> Result<Self> {
        check_snapshot_dir(dir)?;
        let config = Qwen3VlConfig::from_dir(dir)?;
        let model = Qwen3VlForConditionalGeneration::<B>::init(&config, device);
        let model = match precision {
            Precision::F32 => model,
            other => super::weights::cast_module(model, other.dtype()),
        };
        let tokenizer = QwenTokenizer::from_dir(dir)?;
        tokenizer.check_vision_ids(&config, dir)?;
        Ok(Self {
            processor: ImageProcessor::new(ImageProcessorConfig::from_dir_for(dir, config.family)?),
            tokenizer,
            chat_template: ChatTemplate::from_dir(dir)?,
            config,
            model,
            cot_prompt: None,
            gradient_checkpointing: false,
        })
    }

    pub fn with_cot_prompt(mut self, cot_prompt: Option<String>) -> Self {
        self.cot_prompt = cot_prompt;
        self
    }

    pub fn with_gradient_checkpointing(mut self, on: bool) -> Self {
        self.gradient_checkpointing = on;
        self
    }

    /// The user text of one example: `CoT_prompt` filled with the instruction, then `suffix`.
    pub fn user_text(&self, instruction: &str, suffix: &str) -> String {
        let body = match &self.cot_prompt {
            Some(t) => t.replace("{instruction}", instruction),
            None => instruction.to_string(),
        };
        format!("{body}{suffix}")
    }

    /// The rendered user turn (generation prompt included) of each example, with its images.
    pub fn user_turns(&self, request: &BackboneRequest<'_>) -> Result<Vec<(Vec<RgbImage>, String)>> {
        request
            .examples
            .iter()
            .enumerate()
            .map(|(i, ex)| {
                let suffix = request.prompt_suffixes.get(i).map_or("", String::as_str);
                let text = self.user_text(&ex.instruction, suffix);
                Ok((ex.images.clone(), self.chat_template.render_user_turn(ex.images.len(), &text)?))
            })
            .collect()
    }

    /// Tokenised, left-padded batch of rendered chat texts (one `<|image_pad|>` per image).
    pub fn prepare_rendered(&self, prompts: &[(Vec<RgbImage>, String)]) -> Result<MultimodalBatch> {
        prepare_rendered(&self.processor, &self.tokenizer, prompts)
    }

    /// Appends `tokens` to the vocabulary as special tokens, growing the embedding (and an untied
    /// `lm_head`) with N(0, 0.02) rows for them; returns the id of the first. Tokens the tokenizer
    /// already holds (a checkpoint that was extended before) keep their ids and weights.
    pub fn add_tokens(mut self, tokens: &[String]) -> Result<(Self, u32)> {
        let known = tokens.first().and_then(|t| self.tokenizer.tokenizer.token_to_id(t)).is_some();
        let first = self.tokenizer.add_special_tokens(tokens)?;
        let end = first as usize + tokens.len();
        if !known || self.model.vocab_rows() < end {
            self.model = self.model.init_new_tokens(first as usize, tokens.len());
        }
        self.config.text_config.vocab_size = self.model.vocab_rows();
        Ok((self, first))
    }
}

impl<B: Backend> QwenBackbone<B> {
    /// Each example's rendered user turn (no loss on it), followed by its answer (the loss)
    /// when given.
    fn answer_chats(&self, request: &BackboneRequest<'_>, answers: Option<&[String]>) -> Result<Vec<Conversation>> {
        Ok(self
            .user_turns(request)?
            .into_iter()
            .enumerate()
            .map(|(i, (images, prompt))| {
                let mut segments = vec![Segment { text: prompt, loss: false }];
                segments.extend(answers.map(|a| Segment { text: a[i].clone(), loss: true }));
                Conversation { images, segments }
            })
            .collect())
    }
}

fn check_snapshot_dir(dir: &Path) -> Result<()> {
    if !dir.is_dir() {
        return Err(Error::Input(format!(
            "framework.qwenvl.base_vlm: `{}` is not a directory; point it at a local HF snapshot \
             (config.json, tokenizer.json, safetensors): snapshots cannot be downloaded here",
            dir.display()
        )));
    }
    Ok(())
}

impl<B: Backend> Backbone<B> for QwenBackbone<B> {
    fn hidden_size(&self) -> usize {
        self.model.hidden_size()
    }

    fn num_layers(&self) -> usize {
        self.model.num_layers()
    }

    fn lm_loss(&self, conversations: &[starvla_core::Conversation]) -> Result<burn::tensor::Tensor<B, 1>> {
        QwenBackbone::lm_loss(self, conversations)
    }

    fn answer_loss(&self, request: &BackboneRequest<'_>, answers: &[String]) -> Result<burn::tensor::Tensor<B, 1>> {
        if answers.len() != request.examples.len() {
            return Err(Error::Input(format!("{} answers for {} examples", answers.len(), request.examples.len())));
        }
        QwenBackbone::lm_loss(self, &self.answer_chats(request, Some(answers))?)
    }

    fn generate_answers(&self, request: &BackboneRequest<'_>, max_new_tokens: usize, end: u32, allowed: AllowedTokens<'_>) -> Result<Vec<Vec<u32>>> {
        let (batch, _) = self.tokenize_chats(&self.answer_chats(request, None)?)?;
        let options = GenerateOptions { max_new_tokens, eos_token_ids: vec![end], pad_token_id: end };
        greedy_constrained(&self.model, &self.config, &batch, &options, Some(allowed))
    }

    fn encode(&self, request: &BackboneRequest<'_>) -> Result<BackboneOutput<B>> {
        starvla_core::example::validate_batch(request.examples)?;
        let batch = self.prepare_rendered(&self.user_turns(request)?)?;
        let named_positions = named_positions(&self.tokenizer, &batch, &request.named_tokens)?;
        let out = self.model.forward(&self.config, &batch, true, None)?;
        // In the model's dtype: BackboneOutput casts to f32 only the layers a head reads.
        Ok(BackboneOutput { hidden_states: out.hidden_states, attention_mask: out.attention_mask, named_positions })
    }
}
