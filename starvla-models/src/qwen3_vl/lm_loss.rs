//! The causal-LM loss with HF `labels` semantics (shifted inside, `-100` ignored, mean over the
//! batch's labelled tokens), over chat conversations (VLM co-training) and over FAST's action
//! token sequences.

use burn::tensor::activation::log_softmax;
use burn::tensor::{DType, Int, Tensor, TensorData, backend::Backend};
use starvla_core::{Error, Result};

use super::backbone::QwenBackbone;
use super::chat::{IMAGE_PAD, expand_image_pads};
use super::processor::ProcessedImage;
use super::{MultimodalBatch, left_pad};
use starvla_core::Conversation;

/// The label HF ignores.
pub const IGNORE_INDEX: i64 = -100;

/// Mean cross-entropy of `logits` `[B, L, V]` at position `l` against `labels[b][l + 1]`
/// (transformers' `ForCausalLMLoss`), labels `-100` ignored; computed in f32.
pub fn causal_lm_loss<B: Backend>(logits: Tensor<B, 3>, labels: &[Vec<i64>]) -> Result<Tensor<B, 1>> {
    let [b, l, v] = logits.dims();
    if labels.len() != b || labels.iter().any(|r| r.len() != l) {
        return Err(Error::Input(format!("labels must be [{b}, {l}] like the logits")));
    }
    if l < 2 {
        return Err(Error::Input("a causal-LM loss needs sequences of at least 2 tokens".into()));
    }
    let mut targets = Vec::with_capacity(b * (l - 1));
    let mut weights = Vec::with_capacity(b * (l - 1));
    for row in labels {
        for &t in &row[1..] {
            if t == IGNORE_INDEX {
                targets.push(0i64);
                weights.push(0f32);
            } else if t < 0 || t as usize >= v {
                return Err(Error::Input(format!("label {t} is outside the vocabulary of {v}")));
            } else {
                targets.push(t);
                weights.push(1.0);
            }
        }
    }
    let count = weights.iter().sum::<f32>();
    if count == 0.0 {
        return Err(Error::Input("every label is -100: nothing to compute a loss on".into()));
    }
    let device = logits.device();
    let n = b * (l - 1);
    let logp = log_softmax(logits.narrow(1, 0, l - 1).reshape([n, v]).cast(DType::F32), 1);
    let idx = Tensor::<B, 2, Int>::from_data(TensorData::new(targets, [n, 1]), &device);
    let w = Tensor::<B, 2>::from_data(TensorData::new(weights, [n, 1]), &device);
    let picked = logp.gather(1, idx) * w;
    Ok(picked.sum().neg().div_scalar(count))
}

impl<B: Backend> QwenBackbone<B> {
    /// Ids and labels of conversations tokenised segment by segment (special tokens never merge
    /// across segments, so this equals tokenising the whole text), `<|image_pad|>` expanded to
    /// each image's visual tokens; left-padded, labels `-100` on padding and non-loss segments.
    pub fn tokenize_chats(&self, samples: &[Conversation]) -> Result<(MultimodalBatch, Vec<Vec<i64>>)> {
        let merge = self.processor.config.merge_size;
        let mut rows = Vec::with_capacity(samples.len());
        let mut label_rows = Vec::with_capacity(samples.len());
        let mut images = Vec::new();
        for (i, s) in samples.iter().enumerate() {
            let processed: Vec<ProcessedImage> = s.images.iter().map(|im| self.processor.process(im)).collect::<Result<_>>()?;
            let tokens: Vec<usize> = processed.iter().map(|p| p.num_tokens(merge)).collect();
            let pads: usize = s.segments.iter().map(|g| g.text.matches(IMAGE_PAD).count()).sum();
            if pads != tokens.len() {
                return Err(Error::Input(format!("conversation {i} has {pads} image placeholders for {} images", tokens.len())));
            }
            let (mut ids, mut labels, mut used) = (Vec::new(), Vec::new(), 0);
            for seg in &s.segments {
                let n = seg.text.matches(IMAGE_PAD).count();
                let t = self.tokenizer.encode(&expand_image_pads(&seg.text, &tokens[used..used + n])?)?;
                used += n;
                labels.extend(t.iter().map(|&x| if seg.loss { x as i64 } else { IGNORE_INDEX }));
                ids.extend(t);
            }
            rows.push(ids);
            label_rows.push(labels);
            images.extend(processed);
        }
        let batch = left_pad(rows, self.tokenizer.pad_id, images);
        let l = batch.seq_len();
        let labels = label_rows
            .into_iter()
            .map(|r| {
                let mut row = vec![IGNORE_INDEX; l - r.len()];
                row.extend(r);
                row
            })
            .collect();
        Ok((batch, labels))
    }

    /// The causal-LM loss of a batch of conversations, labels on the loss segments only
    /// (StarVLA's `forward_vlm` -> `vlm_loss`).
    pub fn lm_loss(&self, samples: &[Conversation]) -> Result<Tensor<B, 1>> {
        let (batch, labels) = self.tokenize_chats(samples)?;
        let out = self.model.forward(&self.config, &batch, false, None)?;
        let last = out.hidden_states.last().expect("final hidden").clone();
        causal_lm_loss(self.model.logits(last), &labels)
    }
}
