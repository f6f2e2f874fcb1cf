//! The queue in front of the model: requests of all connections wait in one bounded queue. The
//! model has no thread of its own: a request that finds the model free runs it itself, on its
//! connection's task ("leader"), taking the first queued requests, gathering more for up to
//! `max_wait` (micro-batching) while they fit `max_batch` examples, grouping them by input
//! signature (camera count, image sizes, state width) and running each group as one batch.
//! Requests that find the model busy wait for their answer, and take over as leader when the
//! previous one leaves work behind. A lone client thus pays no thread hop between its
//! connection and the model (two hops, each a futex wake-up and a scheduling delay, were most
//! of the server's share of a round trip). A panic inside the model is caught and answered as an
//! error: every other client carries on.

use std::collections::VecDeque;
use std::panic::AssertUnwindSafe;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use starvla_core::example::{Example, Matrix};
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore, oneshot};

use crate::error::{Error, Result};
use crate::predictor::Predictor;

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

/// Model calls whose previous call took less than this run straight on the leader's tokio
/// worker; slower (or not yet timed) ones first hand the worker's other tasks to another thread
/// (`block_in_place`), which itself costs a thread wake-up.
const INLINE_BELOW: Duration = Duration::from_micros(200);

/// What the model answers for one request.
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
    /// A place in the bounded queue, given back when the job leaves it.
    _room: OwnedSemaphorePermit,
}

struct Inner {
    model: Mutex<Model>,
    queue: Mutex<VecDeque<Job>>,
    room: Arc<Semaphore>,
    /// Signalled when a leader leaves with jobs still queued.
    lead: Notify,
    cfg: BatchConfig,
}

struct Model {
    policy: Box<dyn Predictor>,
    /// Duration of the last call (`None` before the first).
    last: Option<Duration>,
}

/// A handle to the model queue; cheap to clone, one per connection.
#[derive(Clone)]
pub struct ModelQueue {
    inner: Arc<Inner>,
}

/// The shape signature examples must share to run in one batch.
type Sig = (Vec<(usize, usize)>, Option<usize>);

fn signature(ex: &Example) -> Sig {
    (ex.images.iter().map(|im| (im.width(), im.height())).collect(), ex.state.as_ref().map(|s| s.cols()))
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // Model panics are caught inside the lock, so poisoning only follows a bug of ours; the
    // data (a queue, the model) stays usable either way.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl ModelQueue {
    /// Wraps `policy`; calls run on the tasks that submit requests (meant for a multi-thread
    /// tokio runtime, where slow calls leave the worker's other tasks to another thread).
    pub fn start<P: Predictor>(policy: P, cfg: BatchConfig) -> Self {
        let cap = cfg.queue_capacity.max(1);
        Self {
            inner: Arc::new(Inner {
                model: Mutex::new(Model { policy: Box::new(policy), last: None }),
                queue: Mutex::new(VecDeque::with_capacity(cap)),
                room: Arc::new(Semaphore::new(cap)),
                lead: Notify::new(),
                cfg,
            }),
        }
    }

    /// Queues examples (with their resolved embodiment keys) and waits for the answer.
    pub async fn submit(&self, examples: Vec<Example>, keys: Vec<String>) -> Answer {
        let failed = |m: &str| Answer { actions: Err(Error::Model(m.to_string())), infer_ms: 0.0, queue_ms: 0.0, batch_size: 0 };
        let Ok(room) = self.inner.room.clone().acquire_owned().await else { return failed("the model queue is closed") };
        let (reply, mut rx) = oneshot::channel();
        lock(&self.inner.queue).push_back(Job { examples, keys, enqueued: Instant::now(), reply, _room: room });
        loop {
            if let Some(ans) = self.try_lead(&mut rx) {
                return ans;
            }
            // Leadership first: a task whose answer is already in may still be the one notified.
            tokio::select! {
                biased;
                _ = self.inner.lead.notified() => {}
                ans = &mut rx => return ans.unwrap_or_else(|_| failed("the model dropped the request")),
            }
        }
    }

    /// Runs batches while this task holds the model, until its own job is answered; `None` when
    /// another task holds the model (that one, or a later leader, will answer the job).
    fn try_lead(&self, rx: &mut oneshot::Receiver<Answer>) -> Option<Answer> {
        let inner = &self.inner;
        let mut model = inner.model.try_lock().ok()?;
        let mut own = None;
        loop {
            // Gathering for `max_wait` sleeps: that, too, happens off the worker.
            let slow = !inner.cfg.max_wait.is_zero() || model.last.is_none_or(|d| d >= INLINE_BELOW);
            // block_in_place needs the multi-thread runtime (the server's); on a current-thread
            // runtime the model runs inline, blocking the loop as openpi's asyncio server does.
            if slow && multi_thread() {
                let ran = tokio::task::block_in_place(|| take_batch(inner).map(|jobs| run_jobs(&mut model, jobs)));
                if ran.is_none() {
                    break;
                }
            } else {
                let Some(jobs) = take_batch(inner) else { break };
                run_jobs(&mut model, jobs);
            }
            own = rx.try_recv().ok();
            if own.is_some() {
                break;
            }
        }
        drop(model);
        // A job queued while this task held the model found it busy: make sure someone leads.
        // (Its push came before its failed try_lock, which came before the unlock above, so this
        // check sees it.)
        if !lock(&inner.queue).is_empty() {
            inner.lead.notify_one();
        }
        own.or_else(|| rx.try_recv().ok())
    }
}

fn multi_thread() -> bool {
    matches!(tokio::runtime::Handle::try_current().map(|h| h.runtime_flavor()), Ok(tokio::runtime::RuntimeFlavor::MultiThread))
}

/// The jobs of the next model call: the first queued one, plus those that fit `max_batch`
/// examples and arrive within `max_wait` (zero: only those already queued).
fn take_batch(inner: &Inner) -> Option<Vec<Job>> {
    let max_batch = inner.cfg.max_batch.max(1);
    let first = lock(&inner.queue).pop_front()?;
    let mut n = first.examples.len();
    let mut jobs = vec![first];
    let deadline = (!inner.cfg.max_wait.is_zero()).then(|| Instant::now() + inner.cfg.max_wait);
    while n < max_batch {
        let next = lock(&inner.queue).pop_front();
        match next {
            Some(j) => {
                n += j.examples.len();
                jobs.push(j);
            }
            None => {
                let now = Instant::now();
                match deadline {
                    Some(d) if now < d => std::thread::sleep((d - now).min(Duration::from_micros(50))),
                    _ => break,
                }
            }
        }
    }
    Some(jobs)
}

/// Runs `jobs` on the model, grouped by input signature, and answers each.
fn run_jobs(model: &mut Model, jobs: Vec<Job>) {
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
    for (_, mut group) in groups {
        let started = Instant::now();
        let counts: Vec<usize> = group.iter().map(|j| j.examples.len()).collect();
        // The examples move into the batch (no copy of the image bytes).
        let examples: Vec<Example> = group.iter_mut().flat_map(|j| std::mem::take(&mut j.examples)).collect();
        let keys: Vec<String> = group.iter_mut().flat_map(|j| std::mem::take(&mut j.keys)).collect();
        let policy = &mut model.policy;
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| policy.predict(&examples, &keys))).unwrap_or_else(|panic| {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(Error::Model(format!("the model panicked: {msg}")))
        });
        let took = started.elapsed();
        model.last = Some(took);
        let infer_ms = took.as_secs_f64() * 1e3;
        let total = examples.len();
        drop(examples);
        let mut result = result.and_then(|all| {
            if all.len() == total { Ok(all) } else { Err(Error::Model(format!("the model returned {} action chunks for {total} examples", all.len()))) }
        });
        for (j, count) in group.into_iter().zip(counts) {
            let queue_ms = started.duration_since(j.enqueued).as_secs_f64() * 1e3;
            let actions = match &mut result {
                Ok(all) => Ok(all.drain(..count).collect()),
                Err(e) => Err(Error::Model(strip_model(e))),
            };
            let _ = j.reply.send(Answer { actions, infer_ms, queue_ms, batch_size: total });
        }
    }
}

fn strip_model(e: &Error) -> String {
    match e {
        Error::Model(m) => m.clone(),
        other => other.to_string(),
    }
}
