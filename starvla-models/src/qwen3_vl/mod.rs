//! Qwen3-VL (HF `Qwen3VLForConditionalGeneration`), token for token as transformers computes it,
//! behind starvla-core's [`Backbone`]; the same backbone type runs Qwen2.5-VL
//! ([`crate::qwen2_5_vl`]) and Qwen3.5 ([`crate::qwen3_5`]), picked by the snapshot's
//! `model_type` ([`config::Family`]).
//!
//! - [`config`]: `config.json` in both the 4.57 and 5.x layouts;
//! - [`weights`]: snapshot directories (single file or shards), f32/bf16;
//! - [`vision`]: the vision tower with its patch and deepstack mergers;
//! - [`text`]: the Qwen3 decoder with interleaved multimodal RoPE and a KV cache;
//! - [`positions`]: HF's `get_rope_index` for image + text sequences with padding;
//! - [`processor`]: `smart_resize`, PIL-exact bicubic resize, normalisation, patchify;
//! - [`chat`]: the chat template and tokenisation;
//! - [`generate`]: greedy decoding with the KV cache.
//!
//! Parameter paths are HF's (`model.visual.blocks.0.attn.qkv.weight`,
//! `model.language_model.layers.0.self_attn.q_proj.weight`, `lm_head.weight`), so a snapshot
//! loads without renaming.
//!
//! Hidden states follow HF's `output_hidden_states`: entry 0 is the embedding output (image
//! features already in place), entry `k` (`1 <= k < L`) the output of decoder layer `k` *before*
//! the deepstack features of level `k - 1` are added to the residual stream (they are added right
//! after layers `1..=len(deepstack_visual_indexes)`, at the image tokens), and entry `L` the last
//! layer's output after the final RMSNorm (what StarVLA's heads read as `hidden_states[-1]`).

pub mod backbone;
pub mod chat;
pub mod config;
pub mod generate;
pub mod lm_loss;
pub mod positions;
pub mod processor;
pub mod recompute;
pub mod text;
pub mod tower;
pub mod vision;
pub mod weights;

use std::collections::BTreeMap;
use std::path::Path;

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Bool, Distribution, Int, Tensor, TensorData, backend::Backend};
use starvla_core::tensor_io::{LoadOptions, LoadReport, TensorSource, load_module};
use starvla_core::{Error, Result, RgbImage};

pub use backbone::QwenBackbone;
use chat::QwenTokenizer;
use config::Qwen3VlConfig;
use processor::{ImageProcessor, ImageProcessorConfig, ProcessedImage};
use text::{Deepstack, KvCache, TextModel, TextModelConfig};
use tower::VisionTower;
pub use weights::Precision;

/// HF `Qwen3VLModel` (or `Qwen2_5_VLModel`): parameters under `model.`.
#[derive(Module, Debug)]
pub struct Qwen3VlModel<B: Backend> {
    pub visual: VisionTower<B>,
    pub language_model: TextModel<B>,
}

/// HF `Qwen3VLForConditionalGeneration`.
#[derive(Module, Debug)]
pub struct Qwen3VlForConditionalGeneration<B: Backend> {
    pub model: Qwen3VlModel<B>,
    /// `None` when the embeddings are tied (logits use `embed_tokens.weight`).
    pub lm_head: Option<Linear<B>>,
}

/// A tokenised, padded batch with its images.
#[derive(Debug, Clone)]
pub struct MultimodalBatch {
    /// `[B][L]`, left-padded.
    pub input_ids: Vec<Vec<u32>>,
    /// `[B][L]`, `true` at real tokens.
    pub attention_mask: Vec<Vec<bool>>,
    /// Every image of the batch, in order.
    pub images: Vec<ProcessedImage>,
}

impl MultimodalBatch {
    pub fn batch_size(&self) -> usize {
        self.input_ids.len()
    }

    pub fn seq_len(&self) -> usize {
        self.input_ids.first().map_or(0, |r| r.len())
    }

    /// `(pixel rows [N * row_len], row_len, grids)`.
    pub fn pixel_values(&self) -> (Vec<f32>, usize, Vec<[usize; 3]>) {
        let row_len = self.images.first().map_or(0, |i| i.row_len());
        let data = self.images.iter().flat_map(|i| i.patches.iter().copied()).collect();
        (data, row_len, self.images.iter().map(|i| i.grid_thw).collect())
    }
}

/// Prefill outputs.
#[derive(Debug, Clone)]
pub struct ForwardOutput<B: Backend> {
    /// HF's `hidden_states` (see the module docs), each `[B, L, H]`; only the last when not asked
    /// for all.
    pub hidden_states: Vec<Tensor<B, 3>>,
    /// `[B, L]`.
    pub attention_mask: Tensor<B, 2, Bool>,
    /// Multimodal positions and deltas (decoding continues from them).
    pub rope: positions::RopeIndex,
}

/// `table` `[V, H]` -> `[max(V, first + count), H]` with rows `first..first + count` drawn from
/// N(0, 0.02) (zero rows fill any gap between `V` and `first`).
fn splice_rows<B: Backend>(table: Tensor<B, 2>, first: usize, count: usize) -> Tensor<B, 2> {
    let [v, h] = table.dims();
    let (device, dtype) = (table.device(), table.dtype());
    let mut parts = vec![table.clone().narrow(0, 0, first.min(v))];
    if first > v {
        parts.push(Tensor::<B, 2>::zeros([first - v, h], &device).cast(dtype));
    }
    parts.push(Tensor::<B, 2>::random([count, h], Distribution::Normal(0.0, 0.02), &device).cast(dtype));
    if first + count < v {
        parts.push(table.narrow(0, first + count, v - first - count));
    }
    Tensor::cat(parts, 0)
}

fn bool_tensor<B: Backend>(mask: &[Vec<bool>], device: &B::Device) -> Tensor<B, 2, Bool> {
    let (b, l) = (mask.len(), mask.first().map_or(0, |r| r.len()));
    let data: Vec<bool> = mask.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(data, [b, l]), device)
}

fn int_tensor<B: Backend, const D: usize>(data: Vec<i64>, shape: [usize; D], device: &B::Device) -> Tensor<B, D, Int> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

impl<B: Backend> Qwen3VlForConditionalGeneration<B> {
    /// Randomly initialised model of `config`.
    pub fn init(config: &Qwen3VlConfig, device: &B::Device) -> Self {
        let t = &config.text_config;
        Self {
            model: Qwen3VlModel { visual: VisionTower::init(config, device), language_model: TextModelConfig::from_hf(t).init(device) },
            lm_head: (!config.tied_embeddings()).then(|| LinearConfig::new(t.hidden_size, t.vocab_size).with_bias(false).init(device)),
        }
    }

    /// Loads HF tensors by name. Missing or unexpected tensors are an error naming each of them
    /// (a tied checkpoint's redundant `lm_head.weight` is ignored, as HF does).
    pub fn load(self, source: &TensorSource, tied: bool) -> Result<(Self, LoadReport)> {
        let (model, mut report) = load_module(self, source, &LoadOptions::default())?;
        if tied {
            report.unexpected.retain(|n| n != "lm_head.weight");
        }
        report.strict(&source.origin)?;
        Ok((model, report))
    }

    pub fn hidden_size(&self) -> usize {
        self.model.language_model.embed_tokens.weight.dims()[1]
    }

    pub fn num_layers(&self) -> usize {
        self.model.language_model.layers.len()
    }

    /// Rows of the token embedding (the model's vocabulary size).
    pub fn vocab_rows(&self) -> usize {
        self.model.language_model.embed_tokens.weight.dims()[0]
    }

    /// Makes room for `count` new tokens at ids `first..first + count` (HF's
    /// `resize_token_embeddings` when the tokenizer grows): the embedding and, when untied, the
    /// `lm_head` grow to at least `first + count` rows, and the rows of the new ids are drawn from
    /// N(0, 0.02) (StarVLA's initialisation of added tokens); every other row keeps its value.
    pub fn init_new_tokens(mut self, first: usize, count: usize) -> Self {
        // The grown tables are detached into new leaves (under autodiff, `cat` of parameters is a
        // tracked intermediate, which cannot become a parameter).
        let embed = self.model.language_model.embed_tokens.weight.val(); // [V, H]
        let embed = splice_rows(embed, first, count).detach();
        self.model.language_model.embed_tokens.weight = burn::module::Param::from_tensor(embed);
        if let Some(head) = self.lm_head.as_mut() {
            let w = head.weight.val().transpose(); // burn stores [H, V]
            head.weight = burn::module::Param::from_tensor(splice_rows(w, first, count).transpose().detach());
        }
        self
    }

    /// `[B, L, H]` -> logits `[B, L, V]`.
    pub fn logits(&self, hidden: Tensor<B, 3>) -> Tensor<B, 3> {
        match &self.lm_head {
            Some(head) => head.forward(hidden),
            None => {
                let [b, l, h] = hidden.dims();
                let w = self.model.language_model.embed_tokens.weight.val(); // [V, H]
                let v = w.dims()[0];
                hidden.reshape([b * l, h]).matmul(w.transpose()).reshape([b, l, v])
            }
        }
    }

    /// The prompt forward pass: embeddings with the images' features at their tokens, then the
    /// decoder with deepstack. Fills `cache` when given.
    pub fn forward(&self, config: &Qwen3VlConfig, batch: &MultimodalBatch, all_hidden: bool, cache: Option<&mut KvCache<B>>) -> Result<ForwardOutput<B>> {
        let mut inputs = ForwardInputs::new(config, batch)?;
        let device = self.model.language_model.embed_tokens.weight.device();
        let vis = inputs.take_pixels::<B>(&device).map(|pv| self.model.visual.forward(pv, &inputs.grids));
        if let Some(v) = &vis {
            inputs.check_features(v.embeds.dims()[0])?;
        }
        let embeds = self.embeddings(&inputs, vis.as_ref().map(|v| v.embeds.clone()));
        let deepstack = vis.map(|v| Deepstack { gather: inputs.deepstack_gather::<B>(&device), features: v.deepstack });
        let mask = inputs.mask::<B>(&device);
        let hidden_states = self.model.language_model.forward(embeds, inputs.positions::<B>(&device), &mask, deepstack.as_ref(), cache, all_hidden);
        Ok(ForwardOutput { hidden_states, attention_mask: mask, rope: inputs.rope })
    }

    /// The token embeddings `[B, L, H]` with the image features `[tokens, H]` (when there are
    /// images) written at the image tokens.
    pub fn embeddings(&self, inputs: &ForwardInputs, image_features: Option<Tensor<B, 2>>) -> Tensor<B, 3> {
        let device = self.model.language_model.embed_tokens.weight.device();
        let (b, l, h) = (inputs.batch, inputs.len, self.hidden_size());
        let embeds = self.model.language_model.embed(int_tensor::<B, 2>(inputs.ids.clone(), [b, l], &device));
        match image_features {
            Some(feat) => {
                let dtype = embeds.dtype();
                let table = Tensor::cat(vec![embeds.reshape([b * l, h]), feat.cast(dtype)], 0);
                table.select(0, int_tensor::<B, 1>(inputs.take.clone(), [b * l], &device)).reshape([b, l, h])
            }
            None => embeds,
        }
    }
}

/// The host-side inputs of one forward pass, checked: token ids, pixels, where each image
/// feature goes, the multimodal positions and the mask. The device tensors are made from it on
/// any backend (the recomputing trainer makes them twice: with and without autodiff).
#[derive(Debug, Clone)]
pub struct ForwardInputs {
    pub batch: usize,
    pub len: usize,
    /// `[B * L]` token ids, row-major.
    pub ids: Vec<i64>,
    /// `[rows, row_len]` processor patches of every image, in order; empty without images.
    pub pixels: Vec<f32>,
    pub row_len: usize,
    pub grids: Vec<[usize; 3]>,
    /// Row of `[embeddings (B * L) | image features]` each token takes (`B * L + k` at the k-th
    /// image token).
    pub take: Vec<i64>,
    /// Row of `[0 | deepstack features]` each token adds (`k + 1` at the k-th image token).
    pub deepstack_take: Vec<i64>,
    pub image_tokens: usize,
    pub rope: positions::RopeIndex,
    pub attention_mask: Vec<Vec<bool>>,
}

impl ForwardInputs {
    pub fn new(config: &Qwen3VlConfig, batch: &MultimodalBatch) -> Result<Self> {
        let (b, l) = (batch.batch_size(), batch.seq_len());
        let image_id = config.image_token_id;
        if batch.input_ids.iter().flatten().any(|&t| t == config.video_token_id) {
            return Err(Error::Unsupported(format!("the prompt holds video tokens (id {}): video inputs are not supported", config.video_token_id)));
        }
        let ids: Vec<i64> = batch.input_ids.iter().flatten().map(|&x| x as i64).collect();
        let (pixels, row_len, grids) = batch.pixel_values();
        let image_slots: Vec<usize> = batch.input_ids.iter().flatten().enumerate().filter(|(_, id)| **id == image_id).map(|(i, _)| i).collect();
        if batch.images.is_empty() && !image_slots.is_empty() {
            return Err(Error::Input(format!("the prompts have {} image tokens but no images were given", image_slots.len())));
        }
        let mut take: Vec<i64> = (0..(b * l) as i64).collect();
        let mut deepstack_take = vec![0i64; b * l];
        for (k, &slot) in image_slots.iter().enumerate() {
            take[slot] = (b * l + k) as i64;
            deepstack_take[slot] = k as i64 + 1;
        }
        let rope = positions::rope_index(&batch.input_ids, &batch.attention_mask, image_id, &grids, config.vision_config.spatial_merge_size)?;
        Ok(Self {
            batch: b,
            len: l,
            ids,
            pixels: if batch.images.is_empty() { Vec::new() } else { pixels },
            row_len,
            grids,
            take,
            deepstack_take,
            image_tokens: image_slots.len(),
            rope,
            attention_mask: batch.attention_mask.clone(),
        })
    }

    /// `[rows, row_len]` pixels, `None` without images.
    pub fn pixels<B: Backend>(&self, device: &B::Device) -> Option<Tensor<B, 2>> {
        self.pixel_tensor(self.pixels.clone(), device)
    }

    /// [`Self::pixels`] for a single use: the patches move into the tensor's data instead of
    /// being copied (megabytes per view, on the host's critical path at inference).
    pub fn take_pixels<B: Backend>(&mut self, device: &B::Device) -> Option<Tensor<B, 2>> {
        let pixels = std::mem::take(&mut self.pixels);
        self.pixel_tensor(pixels, device)
    }

    fn pixel_tensor<B: Backend>(&self, pixels: Vec<f32>, device: &B::Device) -> Option<Tensor<B, 2>> {
        (!pixels.is_empty()).then(|| {
            let rows = pixels.len() / self.row_len;
            Tensor::from_data(TensorData::new(pixels, [rows, self.row_len]), device)
        })
    }

    /// HF's check that the vision tower gave one feature per image token.
    pub fn check_features(&self, features: usize) -> Result<()> {
        if features != self.image_tokens {
            return Err(Error::Input(format!("Image features and image tokens do not match, tokens: {}, features: {features}", self.image_tokens)));
        }
        Ok(())
    }

    pub fn deepstack_gather<B: Backend>(&self, device: &B::Device) -> Tensor<B, 1, Int> {
        int_tensor::<B, 1>(self.deepstack_take.clone(), [self.batch * self.len], device)
    }

    /// `[3, B, L]` multimodal positions.
    pub fn positions<B: Backend>(&self, device: &B::Device) -> Tensor<B, 3, Int> {
        int_tensor::<B, 3>(self.rope.flat(), [3, self.batch, self.len], device)
    }

    pub fn mask<B: Backend>(&self, device: &B::Device) -> Tensor<B, 2, Bool> {
        bool_tensor::<B>(&self.attention_mask, device)
    }
}

/// A loaded Qwen-VL snapshot with its processor and tokenizer (what `starvla-vlm` runs); the
/// StarVLA backbone is [`QwenBackbone`], made from it.
pub struct Qwen3Vl<B: Backend> {
    pub config: Qwen3VlConfig,
    pub model: Qwen3VlForConditionalGeneration<B>,
    pub processor: ImageProcessor,
    pub tokenizer: QwenTokenizer,
    pub chat_template: chat::ChatTemplate,
    pub device: B::Device,
}

impl<B: Backend> std::fmt::Debug for Qwen3Vl<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Qwen3Vl").field("config", &self.config).finish_non_exhaustive()
    }
}

impl<B: Backend> Qwen3Vl<B> {
    /// Loads an HF snapshot directory: `config.json`, weights, `tokenizer.json`, the chat
    /// template and the processor settings (`preprocessor_config.json` or
    /// `processor_config.json`).
    pub fn from_dir(dir: &Path, precision: Precision, device: &B::Device) -> Result<Self> {
        let config = Qwen3VlConfig::from_dir(dir)?;
        let source = weights::load_snapshot_tensors(dir)?;
        let source = match config.family {
            config::Family::Qwen3Vl => source,
            config::Family::Qwen2_5Vl => source.rename(crate::qwen2_5_vl::module_path)?,
            config::Family::Qwen3_5 => source.retain(crate::qwen3_5::is_model_tensor).rename(crate::qwen3_5::module_path)?,
        };
        let model = Qwen3VlForConditionalGeneration::<B>::init(&config, device);
        // Parameters stay uninitialised until loaded (no random init of billions of weights).
        let (model, _) = model.load(&source, config.tied_embeddings())?;
        drop(source);
        let model = match precision {
            Precision::F32 => model,
            other => weights::cast_module(model, other.dtype()),
        };
        let tokenizer = QwenTokenizer::from_dir(dir)?;
        tokenizer.check_vision_ids(&config, dir)?;
        Ok(Self {
            processor: ImageProcessor::new(ImageProcessorConfig::from_dir_for(dir, config.family)?),
            tokenizer,
            chat_template: chat::ChatTemplate::from_dir(dir)?,
            config,
            model,
            device: device.clone(),
        })
    }

    /// Chat-templated, tokenised, left-padded batch: one user turn per prompt with its images
    /// first, then its text.
    pub fn prepare(&self, prompts: &[(Vec<RgbImage>, String)]) -> Result<MultimodalBatch> {
        prepare_user_turns(&self.processor, &self.tokenizer, &self.chat_template, prompts)
    }
}

/// Chat-templated, tokenised, left-padded batch: one user turn per prompt with its images first,
/// then its text, then the generation prompt.
pub fn prepare_user_turns(
    processor: &ImageProcessor,
    tokenizer: &QwenTokenizer,
    template: &chat::ChatTemplate,
    prompts: &[(Vec<RgbImage>, String)],
) -> Result<MultimodalBatch> {
    let rendered = prompts.iter().map(|(imgs, text)| Ok((imgs.clone(), template.render_user_turn(imgs.len(), text)?))).collect::<Result<Vec<_>>>()?;
    prepare_rendered(processor, tokenizer, &rendered)
}

/// Tokenised, left-padded batch of already rendered chat texts, each holding one
/// `<|image_pad|>` per image (expanded here to the image's visual tokens).
pub fn prepare_rendered(processor: &ImageProcessor, tokenizer: &QwenTokenizer, prompts: &[(Vec<RgbImage>, String)]) -> Result<MultimodalBatch> {
    let merge = processor.config.merge_size;
    // Every image of the batch at once (they are processed in parallel), then split per prompt.
    let all: Vec<&RgbImage> = prompts.iter().flat_map(|(imgs, _)| imgs.iter()).collect();
    let images = processor.process_all(&all)?;
    let mut rows = Vec::new();
    let mut next = 0;
    for (imgs, text) in prompts {
        let tokens: Vec<usize> = images[next..next + imgs.len()].iter().map(|p| p.num_tokens(merge)).collect();
        next += imgs.len();
        let prompt = chat::expand_image_pads(text, &tokens)?;
        rows.push(tokenizer.encode(&prompt)?);
    }
    Ok(left_pad(rows, tokenizer.pad_id, images))
}

/// Left-pads token rows into a batch.
pub fn left_pad(rows: Vec<Vec<u32>>, pad: u32, images: Vec<ProcessedImage>) -> MultimodalBatch {
    let l = rows.iter().map(Vec::len).max().unwrap_or(0);
    let mut input_ids = Vec::with_capacity(rows.len());
    let mut attention_mask = Vec::with_capacity(rows.len());
    for r in rows {
        let n = l - r.len();
        attention_mask.push((0..l).map(|j| j >= n).collect());
        let mut ids = vec![pad; n];
        ids.extend(r);
        input_ids.push(ids);
    }
    MultimodalBatch { input_ids, attention_mask, images }
}

/// Per example, the positions of each named token's id (see [`QwenTokenizer::placeholder_id`]).
pub fn named_positions(tokenizer: &QwenTokenizer, batch: &MultimodalBatch, names: &[String]) -> Result<BTreeMap<String, Vec<Vec<usize>>>> {
    let mut out = BTreeMap::new();
    for name in names {
        let id = tokenizer.placeholder_id(name)?;
        let per: Vec<Vec<usize>> = batch.input_ids.iter().map(|row| row.iter().enumerate().filter(|(_, t)| **t == id).map(|(j, _)| j).collect()).collect();
        out.insert(name.clone(), per);
    }
    Ok(out)
}
