//! What the trainer reads batches from, with a cursor for exact resumption.

use starvla_core::{Conversation, Example, Result};

/// A deterministic source of training batches: batch `k` depends only on the source, the seed and
/// `k`, so a resumed run sees exactly the batches an uninterrupted run would have seen.
pub trait BatchSource {
    /// The next micro-batch.
    fn next_batch(&mut self) -> Result<Vec<Example>>;
    /// How many micro-batches have been drawn (saved in checkpoints).
    fn cursor(&self) -> u64;
    /// Continue after `cursor` micro-batches.
    fn seek(&mut self, cursor: u64);
    /// The VLM micro-batch that goes with the last action batch (co-training); `None` for a
    /// source without VLM data.
    fn next_vlm_batch(&mut self) -> Result<Option<Vec<Conversation>>> {
        Ok(None)
    }
}

/// Conversations held in memory, batch `k` drawn by `hash(seed, k, slot)` like
/// [`InMemorySource`]: the VLM side of co-training.
pub struct ConversationSource {
    conversations: Vec<Conversation>,
    batch_size: usize,
    seed: u64,
}

impl ConversationSource {
    pub fn new(conversations: Vec<Conversation>, batch_size: usize, seed: u64) -> Self {
        Self { conversations, batch_size, seed }
    }

    /// Batch `k` (deterministic in `k`, so it follows the action source's cursor on resume).
    pub fn batch(&self, k: u64) -> Result<Vec<Conversation>> {
        if self.conversations.is_empty() {
            return Err(starvla_core::Error::Input("datasets.vlm_data holds no conversation".into()));
        }
        Ok((0..self.batch_size as u64)
            .map(|slot| {
                let h = mix(mix(self.seed ^ 0x5f3759df ^ mix(k)) ^ slot);
                self.conversations[(h % self.conversations.len() as u64) as usize].clone()
            })
            .collect())
    }
}

/// Co-training: every action micro-batch comes with a VLM micro-batch; one cursor for both.
pub struct CoTrainSource<S: BatchSource> {
    pub vla: S,
    pub vlm: ConversationSource,
    last: u64,
}

impl<S: BatchSource> CoTrainSource<S> {
    pub fn new(vla: S, vlm: ConversationSource) -> Self {
        Self { vla, vlm, last: 0 }
    }
}

impl<S: BatchSource> BatchSource for CoTrainSource<S> {
    fn next_batch(&mut self) -> Result<Vec<Example>> {
        self.last = self.vla.cursor();
        self.vla.next_batch()
    }
    fn cursor(&self) -> u64 {
        self.vla.cursor()
    }
    fn seek(&mut self, cursor: u64) {
        self.vla.seek(cursor);
    }
    fn next_vlm_batch(&mut self) -> Result<Option<Vec<Conversation>>> {
        self.vlm.batch(self.last).map(Some)
    }
}

/// SplitMix64 as a hash for seeding per-(seed, batch, slot) draws.
pub use starvla_core::rng::mix;

/// Examples held in memory, sampled with replacement by `hash(seed, batch, slot)`.
pub struct InMemorySource {
    examples: Vec<Example>,
    batch_size: usize,
    seed: u64,
    cursor: u64,
}

impl InMemorySource {
    pub fn new(examples: Vec<Example>, batch_size: usize, seed: u64) -> Self {
        Self { examples, batch_size, seed, cursor: 0 }
    }

    pub fn len(&self) -> usize {
        self.examples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.examples.is_empty()
    }
}

impl BatchSource for InMemorySource {
    fn next_batch(&mut self) -> Result<Vec<Example>> {
        if self.examples.is_empty() {
            return Err(starvla_core::Error::Input("the training set is empty".into()));
        }
        let k = self.cursor;
        self.cursor += 1;
        Ok((0..self.batch_size as u64)
            .map(|slot| {
                let h = mix(mix(self.seed ^ mix(k)) ^ slot);
                self.examples[(h % self.examples.len() as u64) as usize].clone()
            })
            .collect())
    }

    fn cursor(&self) -> u64 {
        self.cursor
    }

    fn seek(&mut self, cursor: u64) {
        self.cursor = cursor;
    }
}

/// The VLM side of co-training from `datasets.vlm_data` (LLaVA json through starvla-data),
/// `None` when the config has none.
pub fn conversation_source(cfg: &starvla_core::config::TrainConfig) -> Result<Option<ConversationSource>> {
    let Some(vlm) = &cfg.datasets.vlm_data else {
        return Ok(None);
    };
    #[cfg(feature = "lerobot")]
    {
        let samples = starvla_data::vlm::vlm_samples(vlm, None)?;
        let conversations = samples.iter().map(|s| s.load()).collect::<Result<Vec<_>>>()?;
        Ok(Some(ConversationSource::new(conversations, vlm.per_device_batch_size.max(1), cfg.seed)))
    }
    #[cfg(not(feature = "lerobot"))]
    {
        let _ = vlm;
        Err(starvla_core::Error::Unsupported("datasets.vlm_data: reading VLM data needs the `lerobot` feature of starvla-train (starvla-data)".into()))
    }
}
