//! The queue in front of the model: requests of all connections wait in one bounded queue; one
//! worker takes the first, gathers more for up to `max_wait` (micro-batching) while they fit
//! `max_batch` examples, groups them by input signature (camera count, image sizes, state width)
//! and runs each group as one batch. A panic inside the model is caught and answered as an error:
//! the worker and every other client carry on.

use std::panic::AssertUnwindSafe;
use std::time::{Duration, Instant};

use starvla_core::example::{Example, Matrix};
use tokio::sync::{mpsc, oneshot};

use crate::error::{Error, Result};
use crate::policy::Policy;

/// Micro-batching settings.
#[derive(Debug, Clone, Copy)]
pub struct BatchConfig {
    /// Most examples per model call (`1` turns batching off).
    pub max_batch: usize,
    /// Longest a request waits for others to join its batch. Zero (the default) batches only
    /// requests that queued while the model was busy, so a lone client never waits.
    pub max_wait: Duration,
    /// Requests that may wait at once; a client beyond this waits for room (backpressure).
    pub queue_capacity: usize,
}

impl Default for BatchConfig {
    fn default() -> Self {
        Self { max_batch: 8, max_wait: Duration::ZERO, queue_capacity: 256 }
    }
}

/// What the worker answers for one request.
#[derive(Debug)]
pub struct Answer {
    pub actions: Result<Vec<Matrix>>,
    /// Model time of the batch this request ran in.
    pub infer_ms: f64,
    /// Time between enqueueing and the start of its batch.
    pub queue_ms: f64,
    /// Examples in that batch.
    pub batch_size: usize,
}

struct Job {
    examples: Vec<Example>,
    keys: Vec<String>,
    enqueued: Instant,
    reply: oneshot::Sender<Answer>,
}

/// A handle to the model queue; cheap to clone, one per connection.
#[derive(Clone)]
pub struct ModelQueue {
    tx: mpsc::Sender<Job>,
}

/// The shape signature examples must share to run in one batch.
type Sig = (Vec<(usize, usize)>, Option<usize>);

fn signature(ex: &Example) -> Sig {
    (ex.images.iter().map(|im| (im.width(), im.height())).collect(), ex.state.as_ref().map(|s| s.cols()))
}

impl ModelQueue {
    /// Starts the worker on its own OS thread (the model blocks; connections stay on tokio).
    pub fn start<P: Policy>(policy: P, cfg: BatchConfig) -> Self {
        let (tx, rx) = mpsc::channel(cfg.queue_capacity.max(1));
        std::thread::Builder::new()
            .name("starvla-model".into())
            .spawn(move || worker(policy, rx, cfg))
            .expect("spawning the model thread");
        Self { tx }
    }

    /// Queues examples (with their resolved embodiment keys) and waits for the answer.
    pub async fn submit(&self, examples: Vec<Example>, keys: Vec<String>) -> Answer {
        let (reply, rx) = oneshot::channel();
        let job = Job { examples, keys, enqueued: Instant::now(), reply };
        let failed = |m: &str| Answer { actions: Err(Error::Model(m.to_string())), infer_ms: 0.0, queue_ms: 0.0, batch_size: 0 };
        if self.tx.send(job).await.is_err() {
            return failed("the model worker has stopped");
        }
        rx.await.unwrap_or_else(|_| failed("the model worker dropped the request"))
    }
}

/// The next queued job, waiting at most until `deadline` (`None`: only what is queued now).
fn gather(rx: &mut mpsc::Receiver<Job>, deadline: Option<Instant>) -> Option<Job> {
    loop {
        match rx.try_recv() {
            Ok(j) => return Some(j),
            Err(mpsc::error::TryRecvError::Disconnected) => return None,
            Err(mpsc::error::TryRecvError::Empty) => {
                let now = Instant::now();
                match deadline {
                    Some(d) if now < d => std::thread::sleep((d - now).min(Duration::from_micros(50))),
                    _ => return None,
                }
            }
        }
    }
}

fn worker<P: Policy>(mut policy: P, mut rx: mpsc::Receiver<Job>, cfg: BatchConfig) {
    let max_batch = cfg.max_batch.max(1);
    while let Some(first) = rx.blocking_recv() {
        let mut jobs = vec![first];
        let mut n = jobs[0].examples.len();
        let deadline = (!cfg.max_wait.is_zero()).then(|| Instant::now() + cfg.max_wait);
        while n < max_batch {
            match gather(&mut rx, deadline) {
                Some(j) => {
                    n += j.examples.len();
                    jobs.push(j);
                }
                None => break,
            }
        }
        // Group by signature, keeping arrival order; a request whose own examples differ in
        // shape runs alone (the model then reports the mismatch to that client only).
        let mut groups: Vec<(Option<Sig>, Vec<Job>)> = Vec::new();
        for j in jobs {
            let sig = signature(&j.examples[0]);
            let sig = j.examples.iter().all(|e| signature(e) == sig).then_some(sig);
            match groups.iter_mut().find(|(s, _)| sig.is_some() && *s == sig) {
                Some((_, g)) => g.push(j),
                None => groups.push((sig, vec![j])),
            }
        }
        for (_, group) in groups {
            let started = Instant::now();
            let examples: Vec<Example> = group.iter().flat_map(|j| j.examples.iter().cloned()).collect();
            let keys: Vec<String> = group.iter().flat_map(|j| j.keys.iter().cloned()).collect();
            let result = std::panic::catch_unwind(AssertUnwindSafe(|| policy.predict(&examples, &keys))).unwrap_or_else(|panic| {
                let msg = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "unknown panic".into());
                Err(Error::Model(format!("the model panicked: {msg}")))
            });
            let infer_ms = started.elapsed().as_secs_f64() * 1e3;
            let total: usize = group.iter().map(|j| j.examples.len()).sum();
            let mut result = result.and_then(|all| {
                if all.len() == total { Ok(all) } else { Err(Error::Model(format!("the model returned {} action chunks for {total} examples", all.len()))) }
            });
            for j in group {
                let queue_ms = started.duration_since(j.enqueued).as_secs_f64() * 1e3;
                let actions = match &mut result {
                    Ok(all) => Ok(all.drain(..j.examples.len()).collect()),
                    Err(e) => Err(Error::Model(strip_model(e))),
                };
                let _ = j.reply.send(Answer { actions, infer_ms, queue_ms, batch_size: total });
            }
        }
    }
}

fn strip_model(e: &Error) -> String {
    match e {
        Error::Model(m) => m.clone(),
        other => other.to_string(),
    }
}
