//! The T5 text encoder (transformers' `T5EncoderModel` with `T5TokenizerFast`): what
//! Cosmos-Predict2 (`text_encoder/`, `tokenizer/` of its snapshot) turns an instruction into
//! before its DiT cross-attends it. Frozen wherever it is used, so its outputs can be cached per
//! instruction.
//!
//! [`config`] mirrors `config.json`; [`model`] the encoder, parameter paths as HF's. A snapshot's
//! decoder and LM head (a whole `T5ForConditionalGeneration`), and the tied
//! `encoder.embed_tokens.weight` copy of `shared.weight`, are not read.

pub mod config;
pub mod model;

use std::path::Path;

use burn::tensor::{Bool, Int, Tensor, TensorData, backend::Backend};
use starvla_core::tensor_io::{LoadOptions, load_module};
use starvla_core::{Error, Result};
use tokenizers::Tokenizer;

pub use config::{DenseActivation, T5Config};
pub use model::{T5EncoderModel, T5EncoderOutput, relative_position_bucket};

use crate::qwen3_vl::weights::{Precision, cast_module, load_snapshot_tensors};

/// Whether a snapshot tensor is one the encoder reads.
fn is_encoder_tensor(name: &str) -> bool {
    name == "shared.weight" || (name.starts_with("encoder.") && name != "encoder.embed_tokens.weight")
}

impl<B: Backend> T5EncoderModel<B> {
    /// The encoder of the HF snapshot in `dir` (`config.json`, `model.safetensors` or shards), in
    /// `precision`. Every encoder tensor must be present; a snapshot that has only the tied copy
    /// `encoder.embed_tokens.weight` gives the embedding from it.
    pub fn from_dir(dir: &Path, precision: Precision, device: &B::Device) -> Result<Self> {
        let cfg = T5Config::from_file(&dir.join("config.json"))?;
        let mut source = load_snapshot_tensors(dir)?;
        if source.get("shared.weight").is_none() && source.get("encoder.embed_tokens.weight").is_some() {
            source = source.rename(|n| if n == "encoder.embed_tokens.weight" { "shared.weight".into() } else { n.to_string() })?;
        }
        let source = source.retain(is_encoder_tensor);
        let model = Self::init(&cfg, device)?;
        let (model, report) = load_module(model, &source, &LoadOptions::default())?;
        report.strict(&dir.display().to_string())?;
        Ok(match precision {
            Precision::F32 => model,
            other => cast_module(model, other.dtype()),
        })
    }
}

/// Token ids and mask of a batch of texts.
#[derive(Debug, Clone, PartialEq)]
pub struct T5Tokens {
    /// `[B][L]`, padded with the tokenizer's pad id to the longest (or to `max_length`).
    pub ids: Vec<Vec<u32>>,
    /// `[B][L]`, `true` at real tokens.
    pub mask: Vec<Vec<bool>>,
}

impl T5Tokens {
    /// `(input_ids [B, L], attention_mask [B, L])` on `device`.
    pub fn tensors<B: Backend>(&self, device: &B::Device) -> (Tensor<B, 2, Int>, Tensor<B, 2, Bool>) {
        let (b, l) = (self.ids.len(), self.ids.first().map_or(0, Vec::len));
        let ids: Vec<i64> = self.ids.iter().flatten().map(|&i| i as i64).collect();
        let mask: Vec<bool> = self.mask.iter().flatten().copied().collect();
        (Tensor::from_data(TensorData::new(ids, [b, l]), device), Tensor::from_data(TensorData::new(mask, [b, l]), device))
    }
}

/// `T5TokenizerFast` from a `tokenizer.json` (its template appends `</s>`).
pub struct T5Tokenizer {
    tokenizer: Tokenizer,
    pad_id: u32,
    origin: String,
}

impl T5Tokenizer {
    /// Reads `dir/tokenizer.json`; the pad token is `<pad>` (T5's id 0).
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let path = dir.join("tokenizer.json");
        let origin = path.display().to_string();
        let tokenizer = Tokenizer::from_file(&path).map_err(|e| Error::Parse { file: origin.clone(), message: e.to_string() })?;
        let pad_id = tokenizer.token_to_id("<pad>").ok_or_else(|| Error::Parse { file: origin.clone(), message: "no `<pad>` token".into() })?;
        Ok(Self { tokenizer, pad_id, origin })
    }

    /// Encodes `texts` with the special tokens, truncated to `max_length` (Cosmos: 512) and padded
    /// to the longest, or to `max_length` with `pad_to_max` (as Cosmos' `padding="max_length"`).
    pub fn encode(&self, texts: &[&str], max_length: Option<usize>, pad_to_max: bool) -> Result<T5Tokens> {
        let mut ids = Vec::with_capacity(texts.len());
        for text in texts {
            let enc = self.tokenizer.encode(*text, true).map_err(|e| Error::Input(format!("{}: tokenizing {text:?}: {e}", self.origin)))?;
            let mut row = enc.get_ids().to_vec();
            if let Some(max) = max_length
                && row.len() > max
            {
                // transformers truncates the text and keeps the closing `</s>`.
                let last = *row.last().expect("a longer row is not empty");
                row.truncate(max);
                if enc.get_special_tokens_mask().last() == Some(&1) && max > 0 {
                    row[max - 1] = last;
                }
            }
            ids.push(row);
        }
        let longest = ids.iter().map(Vec::len).max().unwrap_or(0);
        let len = match max_length {
            Some(m) if pad_to_max => m,
            _ => longest,
        };
        let mask = ids.iter().map(|r| (0..len).map(|i| i < r.len()).collect()).collect();
        for row in &mut ids {
            row.resize(len, self.pad_id);
        }
        Ok(T5Tokens { ids, mask })
    }
}
