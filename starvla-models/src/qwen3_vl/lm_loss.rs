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

/// The positions a causal-LM loss reads: for each `(b, l)` whose next label `labels[b][l + 1]` is
/// not `-100`, its row `b * L + l` and that target, checked against the vocabulary of `v`.
fn labelled_positions(labels: &[Vec<i64>], b: usize, l: usize, v: usize) -> Result<(Vec<i64>, Vec<i64>)> {
    if labels.len() != b || labels.iter().any(|r| r.len() != l) {
        return Err(Error::Input(format!("labels must be [{b}, {l}] like the sequences")));
    }
    if l < 2 {
        return Err(Error::Input("a causal-LM loss needs sequences of at least 2 tokens".into()));
    }
    let (mut rows, mut targets) = (Vec::new(), Vec::new());
    for (i, row) in labels.iter().enumerate() {
        for (j, &t) in row[1..].iter().enumerate() {
            if t == IGNORE_INDEX {
                continue;
            }
            if t < 0 || t as usize >= v {
                return Err(Error::Input(format!("label {t} is outside the vocabulary of {v}")));
            }
            rows.push((i * l + j) as i64);
            targets.push(t);
        }
    }
    if rows.is_empty() {
        return Err(Error::Input("every label is -100: nothing to compute a loss on".into()));
    }
    Ok((rows, targets))
}

/// Mean cross-entropy of `logits` `[N, V]` (one row per labelled position) against `targets`, in f32.
fn mean_cross_entropy<B: Backend>(logits: Tensor<B, 2>, targets: Vec<i64>) -> Tensor<B, 1> {
    let n = targets.len();
    let device = logits.device();
    let logp = log_softmax(logits.cast(DType::F32), 1);
    let idx = Tensor::<B, 2, Int>::from_data(TensorData::new(targets, [n, 1]), &device);
    logp.gather(1, idx).sum().neg().div_scalar(n as f64)
}

/// Mean cross-entropy of `logits` `[B, L, V]` at position `l` against `labels[b][l + 1]`
/// (transformers' `ForCausalLMLoss`), labels `-100` ignored; computed in f32.
pub fn causal_lm_loss<B: Backend>(logits: Tensor<B, 3>, labels: &[Vec<i64>]) -> Result<Tensor<B, 1>> {
    let [b, l, v] = logits.dims();
    let (rows, targets) = labelled_positions(labels, b, l, v)?;
    let idx = Tensor::<B, 1, Int>::from_data(TensorData::new(rows.clone(), [rows.len()]), &logits.device());
    Ok(mean_cross_entropy(logits.reshape([b * l, v]).select(0, idx), targets))
}

/// [`causal_lm_loss`] of the logits `logits_of` gives for the final hidden states `hidden`
/// `[B, L, H]`, computed only at the labelled positions: the language-model head runs on those
/// rows alone (an answer of tens of tokens in a prompt of hundreds), so the `[B, L, V]` logits,
/// their f32 copy and their gradient are never formed. The same value as over all positions.
pub fn causal_lm_loss_at_labels<B: Backend>(
    hidden: Tensor<B, 3>,
    labels: &[Vec<i64>],
    vocab: usize,
    logits_of: impl Fn(Tensor<B, 3>) -> Tensor<B, 3>,
) -> Result<Tensor<B, 1>> {
    let [b, l, h] = hidden.dims();
    let (rows, targets) = labelled_positions(labels, b, l, vocab)?;
    let n = rows.len();
    let idx = Tensor::<B, 1, Int>::from_data(TensorData::new(rows, [n]), &hidden.device());
    let picked = hidden.reshape([b * l, h]).select(0, idx).reshape([1, n, h]);
    let logits = logits_of(picked);
    let v = logits.dims()[2];
    Ok(mean_cross_entropy(logits.reshape([n, v]), targets))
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
        causal_lm_loss_at_labels(last, &labels, self.model.vocab_rows(), |h| self.model.logits(h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;

    type B = NdArray<f32>;

    /// The loss over the labelled rows only equals the loss over every position's logits, and
    /// both equal the cross-entropy written out by hand.
    #[test]
    fn labelled_rows_give_the_full_loss() {
        let d = Default::default();
        let (b, l, h, v) = (2, 5, 4, 7);
        let hidden = Tensor::<B, 3>::random([b, l, h], Distribution::Normal(0.0, 1.0), &d);
        let w = Tensor::<B, 2>::random([h, v], Distribution::Normal(0.0, 1.0), &d);
        let head = |x: Tensor<B, 3>| {
            let [b, l, h] = x.dims();
            x.reshape([b * l, h]).matmul(w.clone()).reshape([b, l, v])
        };
        let labels = vec![vec![IGNORE_INDEX, 3, IGNORE_INDEX, 6, 0], vec![IGNORE_INDEX, IGNORE_INDEX, 2, 2, IGNORE_INDEX]];
        let full: f32 = causal_lm_loss(head(hidden.clone()), &labels).unwrap().into_scalar();
        let rows: f32 = causal_lm_loss_at_labels(hidden.clone(), &labels, v, head).unwrap().into_scalar();
        let logits: Vec<f32> = head(hidden).into_data().iter::<f32>().collect();
        let mut sum = 0.0f64;
        let mut count = 0;
        for (i, row) in labels.iter().enumerate() {
            for (j, &t) in row[1..].iter().enumerate() {
                if t == IGNORE_INDEX {
                    continue;
                }
                let z = &logits[(i * l + j) * v..(i * l + j + 1) * v];
                let lse = z.iter().map(|&x| (x as f64).exp()).sum::<f64>().ln();
                sum += lse - z[t as usize] as f64;
                count += 1;
            }
        }
        let by_hand = (sum / count as f64) as f32;
        assert!((full - by_hand).abs() < 1e-5, "{full} vs {by_hand}");
        assert!((rows - by_hand).abs() < 1e-5, "{rows} vs {by_hand}");
        let bad = vec![vec![IGNORE_INDEX; l]; b];
        assert!(causal_lm_loss_at_labels(Tensor::<B, 3>::zeros([b, l, h], &d), &bad, v, |x| x).is_err());
    }
}
