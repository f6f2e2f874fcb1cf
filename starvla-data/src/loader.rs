//! A multi-threaded prefetching loader over a [`Mixture`] with a bounded queue and a
//! deterministic order for a seed.
//!
//! Batch `b` of epoch `e` holds items `b * batch_size .. (b + 1) * batch_size` of that epoch,
//! each a pure function of `(epoch, index, seed)`, so the batches are the same whatever the
//! number of workers. Workers build whole batches (batch `b` goes to worker `b % workers`) and
//! send them through a bounded channel of `queue_batches`; the consumer re-orders them.
//!
//! Memory bound: a worker starts batch `b` only when `b < consumed + queue_batches`, so at most
//! `queue_batches + 1` batches exist at once (queued, re-ordering or being built) plus the one
//! the consumer holds: about `(queue_batches + 2) * batch_size` examples, whose images
//! (`cameras * H * W * 3` bytes each) dominate.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use starvla_core::{Example, Result};

use crate::mixture::Mixture;

/// Loader settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoaderOptions {
    pub batch_size: usize,
    pub workers: usize,
    /// Bounded queue length, in batches.
    pub queue_batches: usize,
    pub epoch: u64,
    /// Stop after this many batches (`None`: the epoch, `len / batch_size` batches).
    pub max_batches: Option<usize>,
    /// Start at this batch of the epoch (a resumed run continues mid-epoch without decoding the
    /// batches it already trained on).
    pub start_batch: usize,
}

impl Default for LoaderOptions {
    fn default() -> Self {
        Self { batch_size: 16, workers: 4, queue_batches: 8, epoch: 0, max_batches: None, start_batch: 0 }
    }
}

impl LoaderOptions {
    /// From `datasets.vla_data`: `per_device_batch_size`, `num_workers` (default 4) and
    /// `prefetch_factor` batches per worker (default 2) as the queue bound.
    pub fn from_config(cfg: &starvla_core::config::VlaDataConfig, epoch: u64) -> Self {
        let workers = cfg.num_workers.unwrap_or(4).max(1);
        Self {
            batch_size: cfg.per_device_batch_size.max(1),
            workers,
            queue_batches: workers * cfg.prefetch_factor.unwrap_or(2).max(1),
            epoch,
            max_batches: None,
            start_batch: 0,
        }
    }
}

/// Iterator over batches; dropping it stops the workers.
pub struct Loader {
    rx: Option<Receiver<(usize, Result<Vec<Example>>)>>,
    workers: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    consumed: Arc<AtomicUsize>,
    pending: BTreeMap<usize, Result<Vec<Example>>>,
    next: usize,
    total: usize,
}

impl Loader {
    pub fn new(mixture: Arc<Mixture>, o: LoaderOptions) -> Self {
        let batch = o.batch_size.max(1);
        let total = o.max_batches.unwrap_or(mixture.len() / batch);
        let workers = o.workers.max(1);
        let (tx, rx): (SyncSender<_>, _) = sync_channel(o.queue_batches.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let start = o.start_batch.min(total);
        let consumed = Arc::new(AtomicUsize::new(start));
        let window = o.queue_batches.max(1);
        let handles = (0..workers)
            .map(|w| {
                let (tx, stop, mixture, consumed) = (tx.clone(), stop.clone(), mixture.clone(), consumed.clone());
                std::thread::spawn(move || {
                    let mut b = start + w;
                    while b < total && !stop.load(Ordering::Relaxed) {
                        if b >= consumed.load(Ordering::Acquire) + window {
                            std::thread::sleep(std::time::Duration::from_micros(200));
                            continue;
                        }
                        let items: Result<Vec<Example>> = (b * batch..(b + 1) * batch)
                            .map(|i| mixture.get(o.epoch, i as u64))
                            .collect::<Result<Vec<_>>>()
                            .and_then(|v| starvla_core::example::validate_batch(&v).map(|()| v));
                        if tx.send((b, items)).is_err() {
                            return;
                        }
                        b += workers;
                    }
                })
            })
            .collect();
        Self { rx: Some(rx), workers: handles, stop, consumed, pending: BTreeMap::new(), next: start, total }
    }

    /// Number of batches in this loader's epoch (it yields those from `start_batch` on).
    pub fn num_batches(&self) -> usize {
        self.total
    }
}

impl Iterator for Loader {
    type Item = Result<Vec<Example>>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.total {
            return None;
        }
        loop {
            if let Some(b) = self.pending.remove(&self.next) {
                self.next += 1;
                self.consumed.store(self.next, Ordering::Release);
                return Some(b);
            }
            match self.rx.as_ref()?.recv() {
                Ok((i, b)) => {
                    self.pending.insert(i, b);
                }
                Err(_) => return None,
            }
        }
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rx.take(); // unblocks senders
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}
