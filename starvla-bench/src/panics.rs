//! Panics on any thread, counted. cubecl's device thread panics on a failed allocation and goes
//! on without the task, so an out-of-memory run still finishes with figures that mean nothing: a
//! row during which anything panicked says so. The first few panics print as usual; the rest are
//! only counted (an out-of-memory step can panic thousands of times).

use std::sync::atomic::{AtomicUsize, Ordering};

static PANICS: AtomicUsize = AtomicUsize::new(0);

/// Panics printed in full before the rest are only counted.
const PRINTED: usize = 3;

/// Wraps the default hook with the counter; call once at start.
pub fn install() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let n = PANICS.fetch_add(1, Ordering::Relaxed);
        if n < PRINTED {
            default(info);
        } else if n == PRINTED {
            eprintln!("starvla-bench: further panics are counted, not printed");
        }
    }));
}

/// Panics so far, on every thread.
pub fn count() -> usize {
    PANICS.load(Ordering::Relaxed)
}
