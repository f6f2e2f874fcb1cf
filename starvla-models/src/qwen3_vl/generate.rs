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

/// Which tokens sequence `b` may emit next, given the tokens it has emitted so far (FAST allows
/// only the action tokens that keep its answer decodable); an empty list is an error.
pub type AllowedNext<'a> = &'a dyn Fn(usize, &[u32]) -> Result<Vec<u32>>;

/// [`greedy`] restricted, at every step, to the tokens `allowed` names for each sequence (the
/// argmax over those only). `None` allows every token.
pub fn greedy_constrained<B: Backend>(
    model: &Qwen3VlForConditionalGeneration<B>,
    config: &Qwen3VlConfig,
    batch: &MultimodalBatch,
    options: &GenerateOptions,
    allowed: Option<AllowedNext<'_>>,
) -> Result<Vec<Vec<u32>>> {
    let b = batch.batch_size();
    let v = model.vocab_rows();
    let device = model.model.language_model.embed_tokens.weight.device();
    // `[B, 1, V]`: 0 where a sequence may go, -inf elsewhere (a finished sequence: anywhere, it
    // is padded over).
    let bias = |out: &[Vec<u32>], done: &[bool]| -> Result<Option<Tensor<B, 3>>> {
        let Some(allowed) = allowed else { return Ok(None) };
        let mut rows = vec![f32::NEG_INFINITY; b * v];
        for (i, row) in rows.chunks_mut(v).enumerate() {
            if done[i] {
                row.fill(0.0);
                continue;
            }
            let ids = allowed(i, &out[i])?;
            if ids.is_empty() {
                return Err(starvla_core::Error::Input(format!("generation: no token may follow sequence {i}'s {} tokens", out[i].len())));
            }
            for id in ids {
                *row.get_mut(id as usize).ok_or_else(|| starvla_core::Error::Input(format!("allowed token {id} is outside the vocabulary of {v}")))? = 0.0;
            }
        }
        Ok(Some(Tensor::<B, 3>::from_data(TensorData::new(rows, [b, 1, v]), &device)))
    };
    let mut out = vec![Vec::with_capacity(options.max_new_tokens); b];
    if options.max_new_tokens == 0 {
        return Ok(out);
    }
    let mut cache = KvCache::new(model.num_layers());
    let prefill = model.forward(config, batch, false, Some(&mut cache))?;
    let base = prefill.rope.next_positions(&batch.attention_mask);
    let mut mask: Vec<bool> = batch.attention_mask.iter().flatten().copied().collect();
    let mut len = batch.seq_len();
    let mut done = vec![false; b];
    let mut next = argmax_last(model, prefill.hidden_states.last().expect("final hidden").clone(), bias(&out, &done)?.as_ref());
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
        next = argmax_last(model, hidden.last().expect("final hidden").clone(), bias(&out, &done)?.as_ref());
    }
    Ok(out)
}
