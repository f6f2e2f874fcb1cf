//! Greedy decoding with a KV cache (HF `generate(do_sample=False)`), left-padded batches.
//!
//! After the prompt, the new token of sequence `b` at step `s` sits at position
//! `real_len_b + s + rope_delta_b` on all three RoPE axes, as HF's generation computes it.

use burn::tensor::{Bool, Int, Tensor, TensorData, backend::Backend};
use starvla_core::Result;

use super::config::Qwen3VlConfig;
use super::text::KvCache;
use super::{MultimodalBatch, Qwen3VlForConditionalGeneration};

/// Options of [`greedy`].
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    pub max_new_tokens: usize,
    /// Stop a sequence at any of these tokens (it is kept); empty: always `max_new_tokens`.
    pub eos_token_ids: Vec<u32>,
    /// Written after a sequence has stopped.
    pub pad_token_id: u32,
}

fn argmax_last<B: Backend>(model: &Qwen3VlForConditionalGeneration<B>, hidden: Tensor<B, 3>, bias: Option<&Tensor<B, 3>>) -> Vec<u32> {
    let [_, l, _] = hidden.dims();
    let mut logits = model.logits(hidden.narrow(1, l - 1, 1)); // [B, 1, V]
    if let Some(bias) = bias {
        logits = logits.cast(burn::tensor::DType::F32) + bias.clone();
    }
    logits.argmax(2).into_data().iter::<i64>().map(|x| x as u32).collect()
}

/// The stop tokens of a snapshot: `eos_token_id` (a number or a list) of
/// `generation_config.json`, else `<|im_end|>` when the vocabulary has it.
pub fn eos_token_ids(dir: &std::path::Path, im_end: Option<u32>) -> Result<Vec<u32>> {
    let path = dir.join("generation_config.json");
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(|e| starvla_core::Error::io(&path, e))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| starvla_core::Error::Parse { file: path.display().to_string(), message: e.to_string() })?;
        let ids: Vec<u32> = match v.get("eos_token_id") {
            Some(serde_json::Value::Number(n)) => n.as_u64().map(|x| vec![x as u32]).unwrap_or_default(),
            Some(serde_json::Value::Array(a)) => a.iter().filter_map(|x| x.as_u64()).map(|x| x as u32).collect(),
            _ => Vec::new(),
        };
        if !ids.is_empty() {
            return Ok(ids);
        }
    }
    Ok(im_end.into_iter().collect())
}

/// Generates up to `max_new_tokens` per prompt; returns only the new tokens, `[B][T]`.
pub fn greedy<B: Backend>(
    model: &Qwen3VlForConditionalGeneration<B>,
    config: &Qwen3VlConfig,
    batch: &MultimodalBatch,
    options: &GenerateOptions,
) -> Result<Vec<Vec<u32>>> {
    greedy_constrained(model, config, batch, options, None)
}

/// [`greedy`] restricted to the `allowed` token ids (the argmax over those only; FAST decodes
/// over its action tokens and the end token). `None` allows every token.
pub fn greedy_constrained<B: Backend>(
    model: &Qwen3VlForConditionalGeneration<B>,
    config: &Qwen3VlConfig,
    batch: &MultimodalBatch,
    options: &GenerateOptions,
    allowed: Option<&[u32]>,
) -> Result<Vec<Vec<u32>>> {
    let b = batch.batch_size();
    let bias = match allowed {
        Some(ids) => {
            let v = model.vocab_rows();
            let mut row = vec![f32::NEG_INFINITY; v];
            for &i in ids {
                let slot = row.get_mut(i as usize).ok_or_else(|| starvla_core::Error::Input(format!("allowed token {i} is outside the vocabulary of {v}")))?;
                *slot = 0.0;
            }
            let device = model.model.language_model.embed_tokens.weight.device();
            Some(Tensor::<B, 3>::from_data(TensorData::new(row, [1, 1, v]), &device))
        }
        None => None,
    };
    let mut out = vec![Vec::with_capacity(options.max_new_tokens); b];
    if options.max_new_tokens == 0 {
        return Ok(out);
    }
    let device = model.model.language_model.embed_tokens.weight.device();
    let mut cache = KvCache::new(model.num_layers());
    let prefill = model.forward(config, batch, false, Some(&mut cache))?;
    let base = prefill.rope.next_positions(&batch.attention_mask);
    let mut mask: Vec<bool> = batch.attention_mask.iter().flatten().copied().collect();
    let mut len = batch.seq_len();
    let mut next = argmax_last(model, prefill.hidden_states.last().expect("final hidden").clone(), bias.as_ref());
    let mut done = vec![false; b];
    for step in 0..options.max_new_tokens {
        for (i, tok) in next.iter_mut().enumerate() {
            if done[i] {
                *tok = options.pad_token_id;
            }
            out[i].push(*tok);
            if options.eos_token_ids.contains(tok) {
                done[i] = true;
            }
        }
        if step + 1 == options.max_new_tokens || done.iter().all(|&d| d) {
            break;
        }
        // One new column of the key mask per step.
        let mut grown = Vec::with_capacity(b * (len + 1));
        for i in 0..b {
            grown.extend_from_slice(&mask[i * len..(i + 1) * len]);
            grown.push(true);
        }
        mask = grown;
        len += 1;
        let key_mask = Tensor::<B, 2, Bool>::from_data(TensorData::new(mask.clone(), [b, len]), &device);
        let ids: Vec<i64> = next.iter().map(|&t| t as i64).collect();
        let embeds = model.model.language_model.embed(Tensor::<B, 2, Int>::from_data(TensorData::new(ids, [b, 1]), &device));
        let pos: Vec<i64> = (0..3).flat_map(|_| base.iter().map(|p| p + step as i64)).collect();
        let pos = Tensor::<B, 3, Int>::from_data(TensorData::new(pos, [3, b, 1]), &device);
        let hidden = model.model.language_model.forward(embeds, pos, &key_mask, None, Some(&mut cache), false);
        next = argmax_last(model, hidden.last().expect("final hidden").clone(), bias.as_ref());
    }
    Ok(out)
}
